"""Frame sources (camera index, video file, folder of images) and the JSONL result writer.

A source yields ``(index, timestamp_s, frame_bgr)``.  A file or folder that
ends early or holds an unreadable frame raises ``InputError`` *after* the
frames read so far have been yielded, so the caller keeps what it tracked.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

import cv2
import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.output import dumps

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")

# OpenCV and its FFmpeg backend print their own warnings to stderr for the very
# failures this module reports as one InputError ("can't open camera by index",
# "[mjpeg] overread" on a truncated file), which would turn the CLI's one-line
# message into several.  FFmpeg reads this level (-8: quiet) at its first use;
# a user who wants the codec's chatter back sets it in the environment.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


@contextmanager
def _quiet_opencv():
    """Silence OpenCV's own log while opening or reading a source (its failures become our InputError)."""
    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    if logging is None:
        yield
        return
    previous = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        logging.setLogLevel(previous)


def open_source(source: str | int) -> Iterator[tuple[int, float, np.ndarray]]:
    """Frames from a camera index (``0``), a video file or a folder of images (sorted by name)."""
    if isinstance(source, int) or (isinstance(source, str) and source.isdigit()):
        return _camera(int(source))
    path = Path(source)
    if path.is_dir():
        return _folder(path)
    if path.is_file():
        return _video(path)
    raise InputError(f"source {source!r} is neither a camera index, a video file nor a folder of images")


def read_video(path: str | Path) -> list[np.ndarray]:
    """Every frame of a video file as ``(H, W, 3) uint8`` BGR images (``InputError`` when unreadable)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"video {path} does not exist")
    return [frame for _, _, frame in _video(path)]


def _video(path: Path) -> Iterator[tuple[int, float, np.ndarray]]:
    with _quiet_opencv():
        cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"cannot read video {path}: not a video file OpenCV can decode")
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    expected = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    i = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            yield i, i / fps, frame
            i += 1
    finally:
        cap.release()
    if i == 0:
        raise InputError(f"video {path} has no readable frames")
    if expected and i < expected:
        raise InputError(f"video {path} ended after {i} of {expected} frames (truncated?); {i} frames were tracked")


def _folder(path: Path) -> Iterator[tuple[int, float, np.ndarray]]:
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(f"folder {path} holds no images ({', '.join(IMAGE_SUFFIXES)})")
    for i, f in enumerate(files):
        with _quiet_opencv():
            frame = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if frame is None:
            raise InputError(f"cannot read image {f}; {i} frames before it were tracked")
        yield i, i / 30.0, frame


def _camera(index: int) -> Iterator[tuple[int, float, np.ndarray]]:
    with _quiet_opencv():
        cap = cv2.VideoCapture(index)
    if not cap.isOpened():
        raise InputError(f"no camera at index {index} (is one connected, and free?)")
    t0 = time.perf_counter()
    i = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                raise InputError(f"camera {index} stopped delivering frames after {i} frames")
            yield i, time.perf_counter() - t0, frame
            i += 1
    finally:
        cap.release()


def result_record(index: int, timestamp: float, result) -> dict:
    """One JSONL line of a ``TrackResult``: ``colorglove.runtime.output.frame_record`` (kept for old callers)."""
    from colorglove.runtime.output import frame_record

    return frame_record(index, timestamp, result)


class JsonlWriter:
    """Appends one JSON object per line and flushes each, so a crash keeps every written frame."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] = self.path.open("w")

    def write(self, record: dict) -> None:
        self._f.write(dumps(record) + "\n")  # NaN -> null: valid JSON whatever the record holds
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> JsonlWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
