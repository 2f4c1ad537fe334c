"""Compiled kernels of the pose half of a frame: carrying the neighbours' poses into the query
camera (``carry_poses``, behind ``colorglove.runtime.database.Database.poses_for_query``) and blending
them (``blend_poses_fast``, the compiled ``colorglove.runtime.tracker.blend_poses``).

Rotations follow scipy's ``Rotation`` formulas (axis-angle <-> quaternion with its Taylor
series near zero, the canonical quaternion with w >= 0, ``Rotation.mean``'s eigenvector of the
weighted outer products), written as scalar loops: scipy's per-call overhead (tens of
microseconds per conversion) was most of the numpy versions' time.  Results agree with the
references to ~1e-15, not bit for bit (tests/runtime/test_pose_fast.py checks 1e-9 on random
inputs).  Kernels use numpy's error model.  numba caches them beside this file; the first process
compiles them (a few seconds), later ones load them; ``warm_up`` does that at start-up.

Frames and units: poses (26,) as ``colorglove.runtime.hand_layout`` (mm, radians, camera frame);
pixels in OpenCV's convention unless named continuous.
"""

from __future__ import annotations

import numba
import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.normalize import PIXEL_CENTRE_OFFSET

#: Axis-angle magnitude, radians, below which scipy's rotvec <-> quaternion use Taylor series.
_TAYLOR_ANGLE = 1e-3
#: Smallest sine of the line of sight's angle to the render axis whose axis is normalised (as _rotations_between).
_MIN_SINE = 1e-12
#: Smallest blend width, in image-distance units (as colorglove.runtime.tracker.blend_weights).
_MIN_BLEND_SCALE = 1e-6


@numba.njit(cache=True, error_model="numpy")
def _rotvec_to_quat(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Axis-angle (radians) -> unit quaternion (w, x, y, z), as scipy's ``Rotation.from_rotvec``."""
    angle = np.sqrt(x * x + y * y + z * z)
    if angle <= _TAYLOR_ANGLE:
        a2 = angle * angle
        scale = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0
    else:
        scale = np.sin(0.5 * angle) / angle
    return np.cos(0.5 * angle), scale * x, scale * y, scale * z


@numba.njit(cache=True, error_model="numpy")
def carry_poses(
    poses: np.ndarray, crops: np.ndarray, idx: np.ndarray, out: np.ndarray, c_r: float,
    qx0: float, qy0: float, q_scale: float, q_half: float,
    fx: float, fy: float, cx: float, cy: float, z_unit: float, palm: np.ndarray,
) -> int:
    """``colorglove.runtime.database.Database.poses_for_query_reference`` for entries idx (k,) into out (k, 26) float64.

    poses (N, 26) and crops (N, 4: cx, cy, half_size, size in render pixels) are the database's.
    c_r: the render camera's centre, continuous pixels.  qx0, qy0: the query crop's top-left
    corner, source pixels; q_scale: its tiny pixels per source pixel; q_half: its half size.
    fx, fy, cx, cy: the query camera (px).  z_unit: depth, mm, of an entry whose crop is as
    large as the query's (distance_mm times the query focal length over the render one).
    palm: (3,) mm hand frame, the point the renders put on the optical axis.
    Returns -1, or the position in idx of an index outside the database (out is then incomplete).
    """
    for n in range(idx.size):
        i = idx[n]
        if i < 0 or i >= poses.shape[0]:
            return n
        for d in range(poses.shape[1]):
            out[n, d] = poses[i, d]
        half = crops[i, 2]
        s = crops[i, 3] / (2.0 * half)
        # render pixel -> tiny (Crop.to_tiny) -> query pixel (Crop.to_image), OpenCV convention
        ux = ((c_r - (crops[i, 0] - half)) * s) / q_scale + qx0 - PIXEL_CENTRE_OFFSET
        uy = ((c_r - (crops[i, 1] - half)) * s) / q_scale + qy0 - PIXEL_CENTRE_OFFSET
        z = z_unit * (half / q_half)
        x = (ux - cx) / fx * z
        y = (uy - cy) / fy * z
        norm = np.sqrt(x * x + y * y + z * z)
        bx, by, bz = x / norm, y / norm, z / norm
        # the smallest rotation taking the render axis (0, 0, 1) onto b: axis (0, 0, 1) x b
        sine = np.sqrt(by * by + bx * bx)
        div = sine if sine > _MIN_SINE else 1.0
        angle = np.arctan2(sine, bz)
        aw, ax, ay, az = _rotvec_to_quat(-by / div * angle, bx / div * angle, 0.0)
        bw, bx_, by_, bz_ = _rotvec_to_quat(out[n, 3], out[n, 4], out[n, 5])
        # quaternion product a * b: the entry's rotation first, then the turn onto the line of sight
        w = aw * bw - ax * bx_ - ay * by_ - az * bz_
        qx = aw * bx_ + ax * bw + ay * bz_ - az * by_
        qy = aw * by_ - ax * bz_ + ay * bw + az * bx_
        qz = aw * bz_ + ax * by_ - ay * bx_ + az * bw
        if w < 0.0:  # scipy's as_rotvec: the canonical quaternion, angle in [0, pi]
            w, qx, qy, qz = -w, -qx, -qy, -qz
        vn = np.sqrt(qx * qx + qy * qy + qz * qz)
        angle = 2.0 * np.arctan2(vn, w)
        if angle <= _TAYLOR_ANGLE:
            a2 = angle * angle
            scale = 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
        else:
            scale = angle / np.sin(0.5 * angle)
        out[n, 3] = scale * qx
        out[n, 4] = scale * qy
        out[n, 5] = scale * qz
        # translation: centre - R @ palm, R the (unit) product quaternion's matrix
        px, py, pz = palm[0], palm[1], palm[2]
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wx, wy, wz = w * qx, w * qy, w * qz
        ww = w * w
        out[n, 0] = x - ((ww + xx - yy - zz) * px + 2.0 * (xy - wz) * py + 2.0 * (xz + wy) * pz)
        out[n, 1] = y - (2.0 * (xy + wz) * px + (ww - xx + yy - zz) * py + 2.0 * (yz - wx) * pz)
        out[n, 2] = z - (2.0 * (xz - wy) * px + 2.0 * (yz + wx) * py + (ww - xx - yy + zz) * pz)
    return -1


@numba.njit(cache=True, error_model="numpy")
def _blend(poses: np.ndarray, d: np.ndarray, out: np.ndarray, K: np.ndarray) -> None:
    """The component-wise part of ``blend_poses`` and the matrix whose top eigenvector is the rotation average.

    poses: (k, 26); d: (k,) image distances.  out: (26,) the weighted sum of the poses (its rotation
    entries are overwritten later).  K: (4, 4) the weighted mean of q q^T over the poses' unit
    quaternions in scipy's (x, y, z, w) order, as ``Rotation.mean`` builds it.
    """
    k = poses.shape[0]
    dmin = d[0]
    for i in range(k):
        dmin = min(dmin, d[i])
    s = max(dmin, _MIN_BLEND_SCALE)
    w = np.empty(k)
    total = 0.0
    for i in range(k):
        w[i] = np.exp(-(d[i] ** 2 - dmin**2) / s**2)
        total += w[i]
    for i in range(k):
        w[i] /= total
    for j in range(poses.shape[1]):
        out[j] = 0.0
    for a in range(4):
        for b in range(4):
            K[a, b] = 0.0
    q = np.empty(4)
    for i in range(k):
        for j in range(poses.shape[1]):
            out[j] += poses[i, j] * w[i]
        qw, q[0], q[1], q[2] = _rotvec_to_quat(poses[i, 3], poses[i, 4], poses[i, 5])
        q[3] = qw
        for a in range(4):
            for b in range(4):
                K[a, b] += w[i] * q[a] * q[b]
    for a in range(4):
        for b in range(4):
            K[a, b] /= k


@numba.njit(cache=True, error_model="numpy")
def _quat_to_rotvec(x: float, y: float, z: float, w: float, out: np.ndarray) -> None:
    """Quaternion (x, y, z, w), any norm -> axis-angle in out[3:6], angle in [0, pi], as scipy's
    ``Rotation.from_quat(...).as_rotvec()``."""
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    angle = 2.0 * np.arctan2(np.sqrt(x * x + y * y + z * z), w)
    if angle <= _TAYLOR_ANGLE:
        a2 = angle * angle
        scale = 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
    else:
        scale = angle / np.sin(0.5 * angle)
    out[3] = scale * x
    out[4] = scale * y
    out[5] = scale * z


def blend_poses_fast(poses: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """``colorglove.runtime.tracker.blend_poses`` compiled: the Gaussian blend of poses (k, 26) at image
    distances (k,) -> (26,) float64, rotations averaged as quaternions (scipy's ``Rotation.mean``:
    the top eigenvector, by numpy's ``eigh``, of the weighted mean of q q^T)."""
    p = np.ascontiguousarray(poses, dtype=np.float64)
    d = np.ascontiguousarray(distances, dtype=np.float64).ravel()
    if p.ndim != 2 or p.shape[1] < 6 or p.shape[0] != d.size or d.size == 0:
        raise InputError(f"expected poses (k, 26) and distances (k,) with k >= 1, got {p.shape} and {d.shape}")
    out = np.empty(p.shape[1])
    K = np.empty((4, 4))
    _blend(p, d, out, K)
    v = np.linalg.eigh(K)[1][:, -1]
    _quat_to_rotvec(v[0], v[1], v[2], v[3], out)
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel here with a tiny problem: call once at start-up."""
    poses = np.zeros((2, 26))
    poses[:, 2] = 500.0
    blend_poses_fast(poses, np.array([1.0, 2.0]))
    crops = np.array([[100.0, 100.0, 50.0, 40.0]] * 2)
    carry_poses(poses, crops, np.zeros(1, np.int64), np.empty((1, 26)), 100.0, 0.0, 0.0, 0.4, 50.0,
                533.0, 533.0, 320.0, 240.0, 500.0, np.zeros(3))
