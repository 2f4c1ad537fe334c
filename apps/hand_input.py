"""What the applications read: a stream of tracked hands from a camera, a video or a recorded track.

``hand_frames(source, artifacts)`` yields one ``HandFrame`` per frame:

- a ``.jsonl`` file: a track written by ``colorglove track`` (lines with ``found``,
  ``keypoints_mm``) or a synth clip's ``truth.jsonl`` (every line a hand), replayed;
- a synth clip folder (holding ``truth.jsonl`` and ``video.avi``): its ground truth
  with ``truth=True``, else its video, tracked;
- a video file or a folder of images: tracked frame by frame through the public API
  (``Tracker.from_artifacts``, ``TrackResult``) with the artifacts folder;
- a camera index: tracked live by ``PipelinedTracker`` (frames dropped while busy).

Only ``colorglove.runtime``'s public surface is used, so the applications see exactly
what a user of the tracker sees.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.output import is_header

#: Frame rate assumed for a recording without timestamps, Hz.
DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class HandFrame:
    """One frame of hand input.

    index: frame number.  time_s: seconds from the start.  found: a hand was seen.
    keypoints_mm: (21, 3) float64, camera frame (OpenCV axes: x right, y down, z
    forward), MediaPipe order, or None without a hand.  image: the (H, W, 3) BGR frame
    when it came from a camera or video (None for a replayed track).
    """

    index: int
    time_s: float
    found: bool
    keypoints_mm: np.ndarray | None
    image: np.ndarray | None = None


def read_track(path: Path | str) -> list[HandFrame]:
    """The frames of a JSONL track (``colorglove track`` output or a synth ``truth.jsonl``)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"track {path} does not exist")
    out = []
    with path.open() as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise InputError(f"{path}:{n}: not a JSON line ({exc.msg})") from None
            if is_header(rec):  # the output schema's header record (colorglove.runtime.output)
                continue
            found = bool(rec.get("found", True)) and rec.get("keypoints_mm") is not None
            kp = None
            if found:
                kp = np.asarray(rec["keypoints_mm"], dtype=np.float64)
                if kp.shape != (21, 3):
                    raise InputError(f"{path}:{n}: keypoints_mm must be 21 x 3, got shape {kp.shape}")
            t = rec.get("timestamp_s", rec.get("time_s"))
            idx = int(rec.get("index", len(out)))
            out.append(HandFrame(idx, float(t) if t is not None else idx / DEFAULT_FPS, found, kp))
    if not out:
        raise InputError(f"track {path} holds no frames")
    return out


def hand_frames(source: str | Path, artifacts: Path | str | None = None, *, truth: bool = True,
                max_frames: int | None = None) -> Iterator[HandFrame]:
    """Hand input from ``source`` (see the module notes); ``artifacts`` is needed to track."""
    s = str(source)
    path = Path(s)
    if path.suffix == ".jsonl":
        frames = read_track(path)
        yield from frames[:max_frames] if max_frames else frames
        return
    if path.is_dir() and (path / "truth.jsonl").exists():
        if truth:
            frames = read_track(path / "truth.jsonl")
            yield from frames[:max_frames] if max_frames else frames
            return
        s = str(path / "video.avi")
    if s.isdigit():
        yield from live_frames(int(s), artifacts, max_frames=max_frames)
        return
    yield from tracked_frames(s, artifacts, max_frames=max_frames)


def live_frames(camera: int, artifacts: Path | str | None, *, max_frames: int | None = None) -> Iterator[HandFrame]:
    """A live camera tracked by ``PipelinedTracker`` (capture and image processing in a second
    process, stale frames dropped) so that the applications see the freshest hand: latency
    matters to a user grasping by eye."""
    from colorglove.runtime.pipelined import PipelinedTracker

    if artifacts is None:
        raise InputError(f"tracking camera {camera} needs the tracker's artifacts folder (--artifacts)")
    with PipelinedTracker(artifacts) as pt:
        for index, t, res, frame in pt.track(camera, max_frames=max_frames, drop=True, with_frames=True):
            kp = np.asarray(res.keypoints_mm, dtype=np.float64) if res.found else None
            yield HandFrame(index, t, bool(res.found), kp, frame)


def tracked_cache(clip: Path) -> Path:
    """Where an application's bench keeps ``clip``'s tracked results (JSONL): beside the clip's
    folder, not in it (``synth`` owns the folder and refuses to replace one holding files it did
    not write), named by the clip's stamp and the tracker's code, so a re-rendered clip or a
    changed tracker is tracked again.  (A rebuilt database with the same code is not noticed:
    give the bench a new out folder.)"""
    import hashlib

    from colorglove.runtime.stamps import code_hash

    stamp = clip / "stamp.json"
    h = hashlib.sha256(stamp.read_bytes() if stamp.exists() else b"no stamp")
    h.update(code_hash("colorglove.runtime.tracker").encode())
    return clip.parent / f"{clip.name}.tracked-{h.hexdigest()[:12]}.jsonl"


def drop_legacy_cache(clip: Path) -> None:
    """Remove the ``tracked.jsonl`` the applications' benches used to write inside a synth clip's
    folder (theirs, not synth's), so that synth may re-render the clip."""
    (Path(clip) / "tracked.jsonl").unlink(missing_ok=True)


def tracked_frames(source: str, artifacts: Path | str | None, *, max_frames: int | None = None,
                   tracker=None, record: Path | str | None = None) -> Iterator[HandFrame]:
    """Track a camera index, video or image folder with ``Tracker`` and yield its hands.

    ``tracker``: one already loaded (else ``Tracker.from_artifacts(artifacts)``);
    ``record``: also write the results as ``colorglove track`` does (JSONL), to replay later.
    """

    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import JsonlWriter, open_source, result_record

    if tracker is None:
        if artifacts is None:
            raise InputError(f"tracking {source} needs the tracker's artifacts folder (--artifacts)")
        tracker = Tracker.from_artifacts(artifacts)
    tracker.reset()
    writer = None
    if record is not None:
        record = Path(record)
        writer = JsonlWriter(record.with_name(record.name + ".partial"))
    complete = False
    try:
        for n, (index, t, frame) in enumerate(open_source(source)):
            if max_frames is not None and n >= max_frames:
                break
            res = tracker.process(frame)  # any frame size, never stretched (Tracker.camera_for)
            if writer is not None:
                writer.write(result_record(index, t, res))
            kp = np.asarray(res.keypoints_mm, dtype=np.float64) if res.found else None
            yield HandFrame(index, t, bool(res.found), kp, frame)
        complete = True
    finally:
        if writer is not None:
            writer.close()
            if complete:
                writer.path.replace(record)
