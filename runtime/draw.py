"""Overlays for people: the tracked skeleton and glove outline over the frame, tiny images inset."""

from __future__ import annotations

import cv2
import numpy as np

from colorglove.runtime.glove import PALETTE_RGB
from colorglove.runtime.hand import KEYPOINT_PARENT

_PALETTE_BGR = PALETTE_RGB[:, ::-1].copy()


def tiny_to_bgr(tiny: np.ndarray, scale: int = 3) -> np.ndarray:
    """(40, 40) labels -> (40*scale, 40*scale, 3) BGR picture (background dark grey)."""
    img = _PALETTE_BGR[tiny].copy()
    img[tiny == 0] = (40, 40, 40)
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def draw_result(frame: np.ndarray, result, glove=None, matched_tiny: np.ndarray | None = None,
                camera=None) -> np.ndarray:
    """A copy of ``frame`` with the result drawn on it: skeleton, the glove model's outline (with
    ``glove`` and ``camera``), the crop, and the query and matched tiny images inset."""
    out = frame.copy()
    h, w = out.shape[:2]
    if not result.found:
        cv2.putText(out, "no hand", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (0, 0, 255), 2, cv2.LINE_AA)
        return out
    if glove is not None and camera is not None and result.pose is not None:
        outline = model_outline(camera.project(glove.skin(result.pose).astype(np.float64)))
        cv2.polylines(out, [np.round(outline).astype(np.int32)], True, (255, 255, 0), 1, cv2.LINE_AA)
    kp = result.keypoints_px
    for i in range(1, len(kp)):
        a, b = kp[i], kp[KEYPOINT_PARENT[i]]
        if np.all(np.isfinite([a, b])):
            cv2.line(out, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), (255, 255, 255), 2, cv2.LINE_AA)
    for p in kp:
        if np.all(np.isfinite(p)):
            cv2.circle(out, tuple(np.round(p).astype(int)), 3, (0, 0, 0), -1, cv2.LINE_AA)
    c = result.crop
    if c is not None:
        x0, y0 = int(c.cx - c.half_size), int(c.cy - c.half_size)
        x1, y1 = int(c.cx + c.half_size), int(c.cy + c.half_size)
        cv2.rectangle(out, (x0, y0), (x1, y1), (200, 200, 200), 1)
    insets = [tiny_to_bgr(result.tiny)] if result.tiny is not None else []
    if matched_tiny is not None:
        insets.append(tiny_to_bgr(matched_tiny))
    x = w - 4
    for img in insets:
        ih, iw = img.shape[:2]
        x -= iw
        if x >= 0 and ih + 4 <= h:
            out[4 : 4 + ih, x : x + iw] = img
        x -= 4
    ms = result.timings_ms.get("total", float("nan"))
    cv2.putText(out, f"{ms:.0f} ms", (10, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def model_outline(vertices_px: np.ndarray) -> np.ndarray:
    """(M, 2) convex outline of projected mesh vertices (a cheap silhouette for the overlay)."""
    pts = np.asarray(vertices_px, dtype=np.float32)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 3:
        return pts
    return cv2.convexHull(pts).reshape(-1, 2)
