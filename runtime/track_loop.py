"""Tracking a source end to end: frames -> Tracker -> JSONL (+ overlay video).

The JSONL is a header record then one frame record per frame, in the schema of
``colorglove.runtime.output`` (docs/output.md).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from colorglove.runtime import safe_io
from colorglove.runtime.draw import draw_result
from colorglove.runtime.errors import InputError
from colorglove.runtime.output import dumps, frame_record, header_record
from colorglove.runtime.tracker import Tracker
from colorglove.runtime.video import open_source

log = logging.getLogger("colorglove")


def track_source(
    source: str | int,
    artifacts: Path | str,
    out: Path | str,
    *,
    overlay: Path | str | None = None,
    ik: bool | None = None,
    smooth: bool | None = None,
    max_frames: int | None = None,
    pipelined: bool | None = None,
    on_frame: Callable[..., bool] | None = None,
    hand_length_mm: float | None = None,
    hand: str = "right",
    options: dict[str, Any] | None = None,
) -> str:
    """Track every frame of ``source``; returns a one-line summary.

    ``ik`` / ``smooth`` given override the settings stored with the artifacts (None: keep them);
    ``options``: more tracker settings for this run (``TrackerSettings`` names, e.g. from
    ``TrackerSettings.overrides`` of ``track --set``).

    Each line is a record of ``colorglove.runtime.output`` (a header, then one record per frame;
    docs/output.md).  Results are written and flushed as they come into a temporary file beside
    ``out`` (``colorglove.runtime.safe_io.StreamingOutput``) that replaces
    ``out`` at the end, so a source that fails midway (a truncated video, an
    unreadable image, Ctrl-C) keeps every frame tracked before the failure
    and a failure before the first frame leaves a previous ``out`` as it was.
    ``out`` or ``overlay`` equal to the source (or to an artifact) is refused
    before anything is opened; both are locked against a second writer.
    ``pipelined`` (default: for camera indices) runs capture and image
    processing in a second process (``colorglove.runtime.pipelined``): frames that
    arrive while busy are dropped, so latency stays bounded on a live camera.
    ``on_frame(index, t, frame, result, tracker)`` is called after each frame is written
    (the live window); returning False stops the run there, as the end of the source would.
    ``hand_length_mm``: the user's hand, wrist crease to middle fingertip (``Tracker.set_hand_length``).
    ``hand``: "right" or "left"; a left hand is tracked mirrored (``colorglove.runtime.handedness``:
    its results are in the captured frame, and the header says ``"handedness": "Left"``).  It runs in
    one process: the pipelined capture process does not flip frames.
    """
    from colorglove.runtime import handedness

    left = handedness.check_hand(hand) == "left"
    live = isinstance(source, int) or str(source).isdigit()
    if left and pipelined:
        log.info("--hand left tracks in one process (the pipelined capture does not mirror frames)")
    if pipelined is None or left:
        pipelined = live and not left
    artifact_files = {f"artifact {p.name}": p for p in Path(artifacts).glob("*.h5")}
    safe_io.check_distinct({"--out": out, "--overlay": overlay}, {**safe_io.source_paths(source), **artifact_files})
    overlay_tmp = safe_io.temp_path(overlay) if overlay is not None else None
    overlay_lock = safe_io.FileLock(overlay).acquire() if overlay is not None else None
    try:
        writer = safe_io.StreamingOutput(out)
    except BaseException:
        if overlay_lock is not None:
            overlay_lock.release()
        raise
    video = None
    n = found = 0
    ms = []

    def emit(index, t, frame, result, tracker):
        nonlocal video, n, found
        if n == 0:  # the schema's header (colorglove.runtime.output), once the frame's size gives its camera
            extra = {"handedness": "Left", "mirrored": True} if left else {}
            size = result.image_size or (None if frame is None else (frame.shape[1], frame.shape[0]))
            camera = tracker.camera_of(size)
            writer.write_line(dumps(header_record(camera, source=source, **extra)))
        writer.write_line(dumps(frame_record(index, t, result)))
        n += 1
        found += int(result.found)
        ms.append(result.timings_ms.get("total", np.nan))
        if overlay is not None and frame is not None:
            if video is None:
                fourcc = "MJPG" if str(overlay).endswith(".avi") else "mp4v"
                video = cv2.VideoWriter(str(overlay_tmp), cv2.VideoWriter_fourcc(*fourcc), 30.0,
                                        (frame.shape[1], frame.shape[0]))
                if not video.isOpened():
                    raise safe_io.OutputError(f"cannot write the overlay video {overlay} (unwritable folder or "
                                              f"unknown extension; use .avi or .mp4)")
            matched = tracker.database.tiny[result.neighbours[0]] if result.found else None
            camera = tracker.camera_for(frame.shape[1], frame.shape[0])
            # the model outline is the right-hand mesh's: drawn for a right hand only
            video.write(draw_result(frame, result, None if left else tracker.glove, matched, camera))
        return on_frame is None or frame is None or on_frame(index, t, frame, result, tracker) is not False

    options = {**(options or {}), **{name: value for name, value in (("ik", ik), ("smooth", smooth))
                                     if value is not None}}
    summary_extra = ""
    ok = False
    try:
        if pipelined:
            from contextlib import closing

            from colorglove.runtime.pipelined import PipelinedTracker

            with PipelinedTracker(artifacts, **options) as pt:
                pt.tracker.set_hand_length(hand_length_mm)  # estimate (stage B) is the only part it changes
                results = pt.track(source, max_frames=max_frames, drop=True,
                                   with_frames=overlay is not None or on_frame is not None)
                with closing(results):
                    for index, t, result, *rest in results:
                        if not emit(index, t, rest[0] if rest else None, result, pt.tracker):
                            break
                summary_extra = f"; colour table: {pt.tracker.colors_source} calibration; {pt.stats.summary()}"
        else:
            tracker = Tracker.from_artifacts(artifacts, **options)
            tracker.set_hand_length(hand_length_mm)
            summary_extra = f"; colour table: {tracker.colors_source} calibration" + ("; left hand" if left else "")
            hand_tracker = handedness.for_hand(tracker, hand)
            for index, t, frame in open_source(source):  # any frame size: never resized (Tracker.camera_for)
                if not emit(index, t, frame, hand_tracker.process(frame), tracker):
                    break
                if max_frames is not None and n >= max_frames:
                    break
        ok = True
    except InputError as exc:
        kept = f"results so far kept in {out}" if writer.records else f"nothing tracked; {out} left as it was"
        raise InputError(f"{exc} ({kept})") from exc
    finally:
        try:
            writer.close() if ok else writer.abort()
        finally:
            if video is not None:
                video.release()
                if overlay_tmp.exists():
                    safe_io.commit(overlay_tmp, Path(overlay))
            if overlay_tmp is not None and overlay_tmp.exists():
                overlay_tmp.unlink()
            if overlay_lock is not None:
                overlay_lock.release()
    timed = [t for t in ms if np.isfinite(t)]
    # A frame rejected before the tracker ran has no time; a clip of only those says so, not "nan ms".
    speed = f"median {np.median(timed):.1f} ms per frame" if timed else "no frame timed"
    return f"{n} frames, hand found in {found}, {speed}; results in {out}{summary_extra}"
