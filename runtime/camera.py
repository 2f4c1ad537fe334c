"""Pinhole camera: intrinsics, distortion, projection.

Convention: OpenCV's.  Camera frame x right, y down, z forward, millimetres;
pixel coordinates with the centre of pixel (0, 0) at (0, 0), so a point
projects to u = fx * x / z + cx.  (``colorglove.runtime.normalize`` uses continuous
coordinates with pixel centres at +0.5; convert with its
``PIXEL_CENTRE_OFFSET``.)

The documented default, for when no calibration exists: a 640x480 webcam
with a 4 mm lens on a 1/3-inch sensor (4.8 mm wide), i.e. fx = fy = 533 px
(a 62 degree horizontal field of view), principal point at the image centre,
no distortion.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from colorglove.runtime import artifacts as art
from colorglove.runtime.config import SCHEMA

# The default webcam: the ``[synth]`` camera's defaults (one place for them: the schema).
DEFAULT_WIDTH = SCHEMA["synth"]["width"].default  # pixels
DEFAULT_HEIGHT = SCHEMA["synth"]["height"].default  # pixels
DEFAULT_FOCAL_MM = SCHEMA["synth"]["focal_mm"].default  # lens focal length, mm
DEFAULT_SENSOR_WIDTH_MM = SCHEMA["synth"]["sensor_width_mm"].default  # 1/3-inch sensor, mm


@dataclass(frozen=True)
class Camera:
    """Intrinsics (pixels) and distortion (OpenCV's k1 k2 p1 p2 k3) of one camera."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))

    @classmethod
    def from_lens(
        cls,
        width: int = DEFAULT_WIDTH,
        height: int = DEFAULT_HEIGHT,
        focal_mm: float = DEFAULT_FOCAL_MM,
        sensor_width_mm: float = DEFAULT_SENSOR_WIDTH_MM,
    ) -> Camera:
        """An ideal pinhole with square pixels from a lens and sensor size."""
        f = focal_mm / sensor_width_mm * width
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @classmethod
    def default(cls) -> Camera:
        return cls.from_lens()

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) mm camera frame -> (..., 2) pixels (distortion applied when present)."""
        p = np.asarray(points, dtype=np.float64)
        z = np.maximum(p[..., 2], 1e-6)
        x, y = p[..., 0] / z, p[..., 1] / z
        if np.any(self.distortion):
            k1, k2, p1, p2, k3 = self.distortion[:5]
            r2 = x * x + y * y
            radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2**3
            x, y = (
                x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
            )
        return np.stack([self.fx * x + self.cx, self.fy * y + self.cy], axis=-1)

    def project_jacobian(self, points: np.ndarray) -> np.ndarray:
        """(N, 2, 3) derivative of the undistorted projection with respect to the 3-D point."""
        p = np.asarray(points, dtype=np.float64)
        z = np.maximum(p[:, 2], 1e-6)
        j = np.zeros((len(p), 2, 3))
        j[:, 0, 0] = self.fx / z
        j[:, 0, 2] = -self.fx * p[:, 0] / z**2
        j[:, 1, 1] = self.fy / z
        j[:, 1, 2] = -self.fy * p[:, 1] / z**2
        return j

    def backproject(self, pixels: np.ndarray, depth_mm: np.ndarray | float) -> np.ndarray:
        """(..., 2) pixels at depth z (mm) -> (..., 3) camera-frame points (distortion ignored)."""
        px = np.asarray(pixels, dtype=np.float64)
        z = np.asarray(depth_mm, dtype=np.float64)
        x = (px[..., 0] - self.cx) / self.fx * z
        y = (px[..., 1] - self.cy) / self.fy * z
        return np.stack([x, y, np.broadcast_to(z, x.shape)], axis=-1)

    def undistort_points(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) distorted pixels -> ideal pinhole pixels (identity without distortion)."""
        if not np.any(self.distortion):
            return np.asarray(pixels, dtype=np.float64)
        import cv2

        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        out = cv2.undistortPoints(pts, self.K, self.distortion, P=self.K)
        return out.reshape(-1, 2)

    def to_datasets(self) -> dict[str, np.ndarray]:
        return {
            "K": self.K,
            "distortion": np.asarray(self.distortion, dtype=np.float64),
            "image_size": np.array([self.width, self.height], dtype=np.int64),
        }

    @classmethod
    def from_datasets(cls, d: dict) -> Camera:
        K = np.asarray(d["K"])
        w, h = (int(v) for v in d["image_size"])
        return cls(w, h, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), np.asarray(d["distortion"]))

    @classmethod
    def load(cls, path: Path | str) -> Camera:
        with art.open_artifact(path, "colorglove.camera") as a:
            return cls.from_datasets({k: a[k] for k in ("K", "distortion", "image_size")})
