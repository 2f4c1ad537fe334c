"""Rotations as arrays: axis-angle vectors, unit quaternions (w, x, y, z), matrices, on scipy's ``Rotation``.

scipy's ``Rotation`` does the conversions; this module fixes the project's conventions
around it: quaternions scalar first (w, x, y, z), as stored in the artifacts; batched
over any leading dimensions; plain arrays in and out.  The only rotation code of our
own left elsewhere is what scipy cannot do: the numba kernels of
``colorglove.runtime.ik_fast`` (tested against scipy), the per-joint Rodrigues of
forward kinematics, and the conversions that sampled the database
(``colorglove.pipeline.geometry.database_rotations``, frozen so that the database does
not change by a bit).

scipy is imported on first use, not with this module: the tracker's per-frame path runs on
those numba kernels and never calls in here, and ``scipy.spatial.transform`` costs a tracking
process 24 MB of resident memory (issue 18's limit is 300 MB).
"""

from __future__ import annotations

import functools

import numpy as np


@functools.cache
def _rotation():
    """scipy's ``Rotation`` class, imported on first use (see the module's docstring)."""
    from scipy.spatial.transform import Rotation

    return Rotation


def _batched(values: np.ndarray, width: int) -> tuple[np.ndarray, tuple[int, ...]]:
    a = np.asarray(values, dtype=np.float64)
    return a.reshape(-1, width), a.shape[:-1]


def rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle (radians) -> (..., 3, 3) rotation matrices.

    scipy's ``Rotation.from_rotvec(rv).as_matrix()`` in numpy, operation for operation, so bit
    for bit the same (tests/runtime/test_rotations.py checks it): the tracker calls it when it
    loads a database, and that need not import scipy (see the module's docstring)."""
    flat, lead = _batched(rv, 3)
    x, y, z = flat[:, 0], flat[:, 1], flat[:, 2]
    angle = np.sqrt(x * x + y * y + z * z)
    small = angle <= 1e-3  # sin(angle / 2) / angle by its Taylor series there, as scipy
    a2 = angle * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(small, 0.5 - a2 / 48 + a2 * a2 / 3840, np.sin(angle / 2) / angle)
    qx, qy, qz, qw = scale * x, scale * y, scale * z, np.cos(angle / 2)
    x2, y2, z2, w2 = qx * qx, qy * qy, qz * qz, qw * qw
    xy, zw, xz, yw, yz, xw = qx * qy, qz * qw, qx * qz, qy * qw, qy * qz, qx * qw
    m = np.empty((len(flat), 3, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 0, 2] = x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)
    m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = 2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)
    m[:, 2, 0], m[:, 2, 1], m[:, 2, 2] = 2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2
    return m.reshape(lead + (3, 3))


def matrix_to_rotvec(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) axis-angle, angle in [0, pi]."""
    a = np.asarray(m, dtype=np.float64)
    return _rotation().from_matrix(a.reshape(-1, 3, 3)).as_rotvec().reshape(a.shape[:-2] + (3,))


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z) with w >= 0."""
    a = np.asarray(m, dtype=np.float64)
    q = _rotation().from_matrix(a.reshape(-1, 3, 3)).as_quat(canonical=True, scalar_first=True)
    return q.reshape(a.shape[:-2] + (4,))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z), not necessarily unit -> (..., 3, 3)."""
    flat, lead = _batched(q, 4)
    return _rotation().from_quat(flat, scalar_first=True).as_matrix().reshape(lead + (3, 3))


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3) axis-angle with angle in [0, pi]."""
    flat, lead = _batched(q, 4)
    return _rotation().from_quat(flat, scalar_first=True).as_rotvec().reshape(lead + (3,))


def rotvec_to_quat(rv: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 4) unit quaternions (w, x, y, z), w >= 0 (angles up to pi)."""
    flat, lead = _batched(rv, 3)
    return _rotation().from_rotvec(flat).as_quat(scalar_first=True).reshape(lead + (4,))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product a * b of (..., 4) unit quaternions (rotation b first, then a), broadcast like numpy."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    fa, lead = _batched(a, 4)
    ra, rb = _rotation().from_quat(fa, scalar_first=True), _rotation().from_quat(b.reshape(-1, 4), scalar_first=True)
    return (ra * rb).as_quat(scalar_first=True).reshape(lead + (4,))


def random_quaternions(n: int, rng: np.random.Generator, *, max_angle: float | None = None) -> np.ndarray:
    """(n, 4) random unit quaternions (w, x, y, z): uniform over SO(3), or with angle uniform in
    [0, max_angle] about a uniformly random axis when ``max_angle`` is given.

    Drawn from ``rng`` (normal 4-vectors, normalized) rather than ``Rotation.random``, so that a
    seed keeps giving the rotations it gave.
    """
    if max_angle is None:
        q = rng.normal(size=(n, 4))
        return q / np.linalg.norm(q, axis=1, keepdims=True)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0.0, max_angle, size=(n, 1))
    return rotvec_to_quat(axis * angle)


def average_quaternions(q: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted rotation average (Markley et al. 2007, scipy's ``Rotation.mean``).

    q: (N, 4) unit quaternions (w, x, y, z), weights: (N,) non-negative.  Sign-invariant,
    so q and -q (the same rotation) count the same.  Returns (4,) with w >= 0.
    """
    r = _rotation().from_quat(np.asarray(q, dtype=np.float64), scalar_first=True)
    return r.mean(weights=np.asarray(weights, dtype=np.float64)).as_quat(canonical=True, scalar_first=True)
