"""Tracking a source end to end: frames -> Tracker -> JSONL (+ overlay video)."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from colorglove.runtime.draw import draw_result
from colorglove.runtime.errors import InputError
from colorglove.runtime.tracker import Tracker
from colorglove.runtime.video import JsonlWriter, open_source, result_record

log = logging.getLogger("colorglove")


def track_source(
    source: str | int,
    artifacts: Path | str,
    out: Path | str,
    *,
    overlay: Path | str | None = None,
    ik: bool = True,
    smooth: bool = True,
    max_frames: int | None = None,
    pipelined: bool | None = None,
) -> str:
    """Track every frame of ``source``; returns a one-line summary.

    Results are written as they come, so a source that fails midway (a
    truncated video, an unreadable image) keeps every frame tracked before
    the failure; the error is raised after the file is closed.
    ``pipelined`` (default: for camera indices) runs capture and image
    processing in a second process (``colorglove.runtime.pipelined``): frames that
    arrive while busy are dropped, so latency stays bounded on a live camera.
    """
    live = isinstance(source, int) or str(source).isdigit()
    if pipelined is None:
        pipelined = live
    writer = JsonlWriter(out)
    video = None
    n = found = 0
    ms = []

    def emit(index, t, frame, result, tracker):
        nonlocal video, n, found
        writer.write(result_record(index, t, result))
        n += 1
        found += int(result.found)
        ms.append(result.timings_ms.get("total", np.nan))
        if overlay is not None and frame is not None:
            if video is None:
                fourcc = "MJPG" if str(overlay).endswith(".avi") else "mp4v"
                video = cv2.VideoWriter(str(overlay), cv2.VideoWriter_fourcc(*fourcc), 30.0,
                                        (frame.shape[1], frame.shape[0]))
            matched = tracker.database.tiny[result.neighbours[0]] if result.found else None
            video.write(draw_result(frame, result, tracker.glove, matched, tracker.camera))

    summary_extra = ""
    try:
        if pipelined:
            from contextlib import closing

            from colorglove.runtime.pipelined import PipelinedTracker

            with PipelinedTracker(artifacts, ik=ik, smooth=smooth) as pt:
                results = pt.track(source, max_frames=max_frames, drop=True, with_frames=overlay is not None)
                with closing(results):
                    for index, t, result, *rest in results:
                        emit(index, t, rest[0] if rest else None, result, pt.tracker)
                summary_extra = f"; {pt.stats.summary()}"
        else:
            tracker = Tracker.from_artifacts(artifacts, ik=ik, smooth=smooth)
            for index, t, frame in open_source(source):
                if frame.shape[:2] != (tracker.camera.height, tracker.camera.width):
                    frame = cv2.resize(frame, (tracker.camera.width, tracker.camera.height))
                emit(index, t, frame, tracker.process(frame), tracker)
                if max_frames is not None and n >= max_frames:
                    break
    except InputError as exc:
        raise InputError(f"{exc} (results so far kept in {out})") from exc
    finally:
        writer.close()
        if video is not None:
            video.release()
    return (f"{n} frames, hand found in {found}, median {np.nanmedian(ms) if ms else float('nan'):.1f} ms "
            f"per frame; results in {out}{summary_extra}")
