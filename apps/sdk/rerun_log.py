"""``colorglove track --rerun FILE.rrd``: every frame into a Rerun recording, for researchers.

    with RerunLog("run.rrd") as log:
        log.log(index, timestamp_s, frame_bgr, result)

Open the file with the Rerun viewer (``rerun run.rrd``).  Entities, on the ``frame`` timeline (the
frame index) and the ``time`` timeline (the frame's timestamp, seconds):

- ``camera/image``: the frame, JPEG-compressed (quality ``JPEG_QUALITY``);
- ``camera/keypoints``: the 21 keypoints, OpenCV pixels, labelled with MediaPipe's names and coloured
  per finger as MediaPipe draws them; ``camera/skeleton``: the 21 connections as 2-D line strips;
- ``hand/keypoints`` and ``hand/skeleton``: the same in 3-D, millimetres, camera frame (x right,
  y down, z forward);
- ``status/found``, ``status/confidence``, ``status/reprojection_px`` and ``timings/<stage>``
  (milliseconds, one scalar series per entry of ``TrackResult.timings_ms``).

A frame without a hand clears the keypoints and skeletons (2-D and 3-D) and logs
``status/found`` 0.  Needs the ``rerun`` extra (``pip install 'colorglove[rerun]'``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from colorglove.runtime.errors import ConfigError

#: JPEG quality of the logged frames (raw 640x480 frames would be ~0.9 MB each).
JPEG_QUALITY = 80


def _style():
    from colorglove.runtime.draw import KEYPOINT_BGR, STYLED_CONNECTIONS

    kp_rgb = np.array(KEYPOINT_BGR, dtype=np.uint8)[:, ::-1]
    pairs = np.array([(a, b) for a, b, _, _ in STYLED_CONNECTIONS])
    conn_rgb = np.array([c for _, _, c, _ in STYLED_CONNECTIONS], dtype=np.uint8)[:, ::-1]
    return kp_rgb, pairs, conn_rgb


class RerunLog:
    """Writes a Rerun recording (.rrd) of tracked frames; ``path``'s folder is created if needed.

    The file is written as it goes (Rerun streams to it) and is complete after ``close``.
    """

    def __init__(self, path: Path | str, application_id: str = "colorglove"):
        try:
            import rerun as rr
        except ImportError as exc:
            raise ConfigError("--rerun needs the rerun extra: pip install 'colorglove[rerun]'") from exc
        from colorglove.runtime.output import KEYPOINT_NAMES

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rr = rr
        self._rec = rr.RecordingStream(application_id)
        self._rec.save(str(self.path))
        self._names = list(KEYPOINT_NAMES)
        self._kp_rgb, self._pairs, self._conn_rgb = _style()
        self.logged = 0

    def log(self, index: int, timestamp_s: float, frame_bgr: np.ndarray | None, result) -> None:
        """Log one frame: (H, W, 3) uint8 BGR ``frame_bgr`` (or None: no picture) and its ``TrackResult``."""
        rr, rec = self._rr, self._rec
        rec.set_time("frame", sequence=int(index))
        rec.set_time("time", duration=float(timestamp_s))
        if frame_bgr is not None:
            rec.log("camera/image", rr.Image(np.ascontiguousarray(frame_bgr[:, :, ::-1])).compress(JPEG_QUALITY))
        found = bool(result.found) and result.keypoints_px is not None
        rec.log("status/found", rr.Scalars(float(found)))
        confidence = getattr(result, "confidence", None)
        if confidence is not None and np.isfinite(confidence):
            rec.log("status/confidence", rr.Scalars(float(confidence)))
        if found:
            px = np.asarray(result.keypoints_px, dtype=np.float32)
            mm = np.asarray(result.keypoints_mm, dtype=np.float32)
            rec.log("camera/keypoints", rr.Points2D(px, labels=self._names, colors=self._kp_rgb, radii=3.0))
            rec.log("camera/skeleton", rr.LineStrips2D(px[self._pairs], colors=self._conn_rgb))
            rec.log("hand/keypoints", rr.Points3D(mm, labels=self._names, colors=self._kp_rgb, radii=3.0))
            rec.log("hand/skeleton", rr.LineStrips3D(mm[self._pairs], colors=self._conn_rgb))
            if np.isfinite(result.reprojection_px):
                rec.log("status/reprojection_px", rr.Scalars(float(result.reprojection_px)))
        else:
            for entity in ("camera/keypoints", "camera/skeleton", "hand/keypoints", "hand/skeleton"):
                rec.log(entity, rr.Clear(recursive=False))
        for stage, ms in result.timings_ms.items():
            if ms is not None and np.isfinite(ms):
                rec.log(f"timings/{stage}", rr.Scalars(float(ms)))
        self.logged += 1

    def close(self) -> None:
        """Flush and finish the file (idempotent)."""
        if self._rec is not None:
            self._rec.flush()
            self._rec.disconnect()
            self._rec = None

    def __enter__(self) -> RerunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
