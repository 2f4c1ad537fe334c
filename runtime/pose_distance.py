"""Distances between hand poses: RMS distance of skinned vertices (over a well-spread subset
of them), the measure the database is sampled and evaluated under.
"""

from __future__ import annotations

import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.kinematics import (
    Skeleton,
    finger_vector,
    local_transforms,
    skin,
)
from colorglove.runtime.sampling import farthest_point_sampling

#: Poses skinned at once by skinned_finger_vertices (bounds the temporary memory).
_SKIN_CHUNK = 512
#: Meshes compared at once by rms_vertex_distance (keeps temporaries in cache).
_DIST_CHUNK = 1024


def select_vertex_subset(rest_vertices: np.ndarray, n: int) -> np.ndarray:
    """``n`` well-spread vertex indices ``(n,)`` int64 by farthest-point selection (deterministic).

    Pose distances over such a subset of a few hundred vertices approximate
    the full-mesh RMS closely at a fraction of the cost and memory.
    """
    v = np.asarray(rest_vertices, dtype=np.float64)
    if not (1 <= n <= v.shape[0]):
        raise InputError(f"n must be in 1..{v.shape[0]}, got {n!r}")
    start = int(np.argmin(v[:, 1]))  # the most proximal vertex: reproducible
    chosen, _ = farthest_point_sampling(lambda i: np.linalg.norm(v - v[i], axis=1), v.shape[0], n, first=start)
    return chosen


def skinned_finger_vertices(
    q: np.ndarray,
    rest_vertices: np.ndarray,
    weights: np.ndarray,
    skeleton: Skeleton,
    *,
    vertex_subset: np.ndarray | None = None,
) -> np.ndarray:
    """Skinned vertices of the finger configurations of ``q``, global pose ignored.

    q: (N, 26) or (N, 20) finger vectors (or 1-D).  rest_vertices (V, 3) mm
    and weights (V, 16) of the hand mesh.  vertex_subset: optional (K,)
    indices (see ``select_vertex_subset``) to skin only those vertices.
    Returns (N, K or V, 3) float32, mm, hand frame.  Precompute this once and
    use ``rms_vertex_distance`` for many distances (farthest-point sampling).
    """
    qf = finger_vector(q, "q")
    v = np.asarray(rest_vertices)
    w = np.asarray(weights)
    if vertex_subset is not None:
        idx = np.asarray(vertex_subset, dtype=np.int64)
        v, w = v[idx], w[idx]
    out = np.empty((qf.shape[0], v.shape[0], 3), dtype=np.float32)
    for i in range(0, qf.shape[0], _SKIN_CHUNK):
        out[i : i + _SKIN_CHUNK] = skin(v, w, local_transforms(qf[i : i + _SKIN_CHUNK], skeleton))
    return out


def rms_vertex_distance(va: np.ndarray, vb: np.ndarray, *, paired: bool = True) -> np.ndarray:
    """RMS distance, mm, between corresponding vertices of ``va (N, V, 3)`` and ``vb (N or M, V, 3)``.

    paired=True: (N,) distances of the pairs (va[i], vb[i]); vb may also be
    one (V, 3) mesh, compared with every va[i].  paired=False: (N, M) matrix.
    """
    a = np.asarray(va, dtype=np.float32)
    b = np.asarray(vb, dtype=np.float32)
    if b.ndim == 2:
        b = b[None]
    if a.ndim != 3 or b.ndim != 3 or a.shape[1:] != b.shape[1:]:
        raise InputError(f"vertex arrays must be (N, V, 3) alike, got {a.shape} and {b.shape}")
    nv = a.shape[1]
    if paired:
        if b.shape[0] not in (1, a.shape[0]):
            raise InputError(f"paired distances need as many meshes on both sides, got {a.shape[0]} and {b.shape[0]}")
        out = np.empty(a.shape[0])
        # Chunks keep the (chunk, V, 3) difference in cache: one mesh against 20,000
        # (a farthest-point step) runs ~1.5x faster than with one big temporary.
        for i in range(0, a.shape[0], _DIST_CHUNK):
            d = a[i : i + _DIST_CHUNK] - (b if b.shape[0] == 1 else b[i : i + _DIST_CHUNK])
            d = d.reshape(d.shape[0], -1)
            out[i : i + _DIST_CHUNK] = np.einsum("ni,ni->n", d, d)  # float32 sums of 3V terms: ~1e-6 relative
        return np.sqrt(out / nv)
    # |a - b|^2 = |a|^2 + |b|^2 - 2 a.b in float64 to keep the cancellation harmless.
    A = a.reshape(a.shape[0], -1).astype(np.float64)
    B = b.reshape(b.shape[0], -1).astype(np.float64)
    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * (A @ B.T)
    return np.sqrt(np.maximum(d2, 0.0) / nv)


def pose_distance(
    qa: np.ndarray,
    qb: np.ndarray,
    rest_vertices: np.ndarray,
    weights: np.ndarray,
    skeleton: Skeleton,
    *,
    paired: bool = True,
    vertex_subset: np.ndarray | None = None,
) -> np.ndarray:
    """Pose distance of the paper: RMS, mm, over corresponding skinned vertices.

    Only the finger configuration counts (global rotation and translation are
    set to identity on both sides).  qa: (N, 26 or 20); qb: (N, ...) when
    ``paired`` (or one pose), (M, ...) otherwise.  Returns (N,) or (N, M)
    float64 mm.  vertex_subset as in ``skinned_finger_vertices``.
    """
    va = skinned_finger_vertices(qa, rest_vertices, weights, skeleton, vertex_subset=vertex_subset)
    vb = skinned_finger_vertices(qb, rest_vertices, weights, skeleton, vertex_subset=vertex_subset)
    return rms_vertex_distance(va, vb, paired=paired)
