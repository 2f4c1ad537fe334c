"""Tracking a source end to end: frames -> Tracker -> JSONL (+ overlay video)."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from runtime.draw import draw_result
from runtime.errors import InputError
from runtime.tracker import Tracker
from runtime.video import JsonlWriter, open_source, result_record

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
) -> str:
    """Track every frame of ``source``; returns a one-line summary.

    Results are written as they come, so a source that fails midway (a
    truncated video, an unreadable image) keeps every frame tracked before
    the failure; the error is raised after the file is closed.
    """
    tracker = Tracker.from_artifacts(artifacts, ik=ik, smooth=smooth)
    writer = JsonlWriter(out)
    video = None
    n = found = 0
    ms = []
    try:
        for index, t, frame in open_source(source):
            if frame.shape[:2] != (tracker.camera.height, tracker.camera.width):
                frame = cv2.resize(frame, (tracker.camera.width, tracker.camera.height))
            result = tracker.process(frame)
            writer.write(result_record(index, t, result))
            n += 1
            found += int(result.found)
            ms.append(result.timings_ms.get("total", np.nan))
            if overlay is not None:
                if video is None:
                    fourcc = "MJPG" if str(overlay).endswith(".avi") else "mp4v"
                    video = cv2.VideoWriter(str(overlay), cv2.VideoWriter_fourcc(*fourcc), 30.0,
                                            (frame.shape[1], frame.shape[0]))
                matched = tracker.database.tiny[result.neighbours[0]] if result.found else None
                video.write(draw_result(frame, result, tracker.glove, matched))
            if max_frames is not None and n >= max_frames:
                break
    except InputError as exc:
        writer.close()
        if video is not None:
            video.release()
        raise InputError(f"{exc} (results so far kept in {out})") from exc
    writer.close()
    if video is not None:
        video.release()
    return (f"{n} frames, hand found in {found}, median {np.nanmedian(ms) if ms else float('nan'):.1f} ms "
            f"per frame; results in {out}")
