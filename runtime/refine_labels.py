"""Refine the fitted pose against the observed labels themselves (issue 19, lever 1).

The paper's IK fits one vertex per patch to the patch's observed centroid: 20 numbers for 26
DOFs, blind to how a patch's pixels spread.  After it, this step fits the mesh to the label
image, keeping the paper's terms (the blend as prior Q, the previous frame's pose P, the
centroids R) and adding one dense term, an ICP per colour between the labels the model shows
and the labels observed:

- the frame's labels inside the crop are sampled on a grid of ``GRID`` x ``GRID`` pixels (finer
  than the 40x40 tiny image the search sees);
- the mesh is skinned at the current pose, projected and rendered at the same samples (front
  faces, z-buffered): the model's label image; a vertex is visible when its normal faces the
  camera and it lies within ``Z_TOLERANCE_MM`` of the rendered surface;
- where the two images disagree, pairs: an observed sample of colour c that the model does not
  show as c pulls the nearest visible model point of colour c (data to model: cover what is
  seen), and a visible model point of colour c on a sample not observed as c is pulled to the
  nearest sample observed as c (model to data: show only what is seen); pairs longer than
  ``GATE_PX`` are dropped (clutter, a wrong colour).  Where the images agree there is no pair,
  so the true pose has almost none: pairing every pixel with its nearest vertex instead pulls
  a patch's border vertices inwards (their pixels all lie on one side), which shrank the
  projected hand and pushed it away from the camera (measured: the wrist's depth error up
  2-6 mm on medley);
- the pairs of one vertex are merged into one correspondence at their mean pixel, weighted by
  their count; one sample's pair weighs ``weight * n_centroids / n_glove_samples`` against a
  centroid's 1, so a fully mismatched image would weigh ``weight`` times the centroid term;
- Gauss-Newton on the IK's own compiled kernel (``ik_fast._gauss_newton_weighted``: the same
  priors, Huber weights and joint limits) for ``iterations`` steps, then the pairs are
  re-found; ``rounds`` times.

Only a subset of the mesh takes part as model points (every ``VERTEX_STRIDE``-th vertex of each
patch; the render uses the whole mesh): the kernel's numeric Jacobian costs per correspondence.
Without labels or without centroid pairs the pose is returned unchanged (pipelined mode hands
the crop's labels across when the refinement is on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from colorglove.runtime.camera import Camera
from colorglove.runtime.glove import N_COLORS, Glove
from colorglove.runtime.hand import LOWER_LIMITS, N_DOF, N_PARTS, UPPER_LIMITS, Skeleton
from colorglove.runtime.ik import _STEP, HUBER_K, Priors
from colorglove.runtime.ik_fast import (
    _camera_params,
    _gauss_newton_weighted,
    _inverse_variances,
    _mesh_arrays,
    _pixels,
    _skeleton_arrays,
)
from colorglove.runtime.normalize import Crop

#: Label samples across the crop's side (the tiny image has 40).
GRID = 64
#: Every this-many-th vertex of a patch is a model point (1966 vertices, about 100 per patch).
VERTEX_STRIDE = 4
#: Longest data-model pair kept, px.
GATE_PX = 25.0
#: How far behind the rendered surface at its nearest sample a vertex may lie and still be
#: visible, mm (a finger is about 18 mm thick; the render is linear in screen space).
Z_TOLERANCE_MM = 8.0
#: Weight of a model-to-data pair against a data-to-model pair.
MODEL_TO_DATA = 1.0


@dataclass(frozen=True)
class LabelModel:
    """What the refinement needs of a glove, computed once.

    rest_vertices (V, 3) and weights (V, 16) float64 (rounded through float32 as the IK does);
    faces (F, 3) int64; vertex_color (V,) int64 colour label 1..N_COLORS; model_points (K,) int64
    ids of the vertices used as model points.
    """

    rest_vertices: np.ndarray
    weights: np.ndarray
    faces: np.ndarray
    vertex_color: np.ndarray
    model_points: np.ndarray

    @classmethod
    def of(cls, glove: Glove, vertex_stride: int = VERTEX_STRIDE) -> LabelModel:
        rv, w = _mesh_arrays(glove.rest_vertices, glove.weights)
        faces = np.ascontiguousarray(glove.faces, dtype=np.int64)
        vertex_patch = np.full(len(rv), -1, np.int64)
        for k in range(3):
            vertex_patch[faces[:, k]] = glove.face_patch
        vertex_color = np.where(vertex_patch >= 0, glove.patch_color[np.maximum(vertex_patch, 0)], 0).astype(np.int64)
        points = [np.flatnonzero(vertex_patch == p)[::vertex_stride] for p in range(glove.n_patches)]
        return cls(rv, w, faces, vertex_color, np.sort(np.concatenate(points)).astype(np.int64))


@numba.njit(cache=True, error_model="numpy")
def _nearest_index(values: np.ndarray, x: float) -> int:
    """Index of the entry of the ascending ``values`` nearest to x."""
    i = _sorted_index(values, x, False)
    if i <= 0:
        return 0
    if i >= values.shape[0]:
        return values.shape[0] - 1
    return i if values[i] - x < x - values[i - 1] else i - 1


@numba.njit(cache=True, error_model="numpy")
def _sorted_index(values: np.ndarray, x: float, right: bool) -> int:
    """``np.searchsorted(values, x, side="right" if right else "left")`` for the evenly spread ascending
    samples of ``label_grid``: a guess from the mean spacing, then a step or two (binary search cost
    about 0.1 ms a round on 8,000 calls)."""
    n = values.shape[0]
    if not x == x:  # NaN sorts last, as in numpy
        return n
    span = values[n - 1] - values[0]
    g = (x - values[0]) * ((n - 1) / span) if span > 0.0 else 0.0
    i = 0 if g <= 0.0 else (n if g >= n else int(g))
    if right:
        while i > 0 and values[i - 1] > x:
            i -= 1
        while i < n and values[i] <= x:
            i += 1
    else:
        while i > 0 and values[i - 1] >= x:
            i -= 1
        while i < n and values[i] < x:
            i += 1
    return i


@numba.njit(cache=True, error_model="numpy")
def _render(P: np.ndarray, f: np.ndarray, faces: np.ndarray, vertex_color: np.ndarray, xs: np.ndarray,
            ys: np.ndarray, z_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """The model's label image at the sample pixels, and which vertices are visible.

    P (V, 3) mm camera frame and f (V, 2) px: the skinned, projected mesh.  xs (W,), ys (H,):
    the sample columns and rows, px, ascending.  Returns (rendered (H, W) int64 colour, 0 where no
    front face covers the sample; visible (V,) bool: the vertex's normal faces the camera and it
    lies at most ``z_tol`` mm behind the rendered depth at its nearest sample).
    """
    V = P.shape[0]
    H, W = ys.shape[0], xs.shape[0]
    normal = np.zeros((V, 3))
    rendered = np.zeros((H, W), np.int64)
    depth = np.full((H, W), np.inf)
    for t in range(faces.shape[0]):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        e1x, e1y, e1z = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
        e2x, e2y, e2z = P[c, 0] - P[a, 0], P[c, 1] - P[a, 1], P[c, 2] - P[a, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        for k in (a, b, c):
            normal[k, 0] += nx
            normal[k, 1] += ny
            normal[k, 2] += nz
        if nx * P[a, 0] + ny * P[a, 1] + nz * P[a, 2] >= 0.0:  # faces away (outward winding)
            continue
        ax, ay, bx, by, cx, cy = f[a, 0], f[a, 1], f[b, 0], f[b, 1], f[c, 0], f[c, 1]
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if area == 0.0 or not np.isfinite(area):
            continue
        i0 = _sorted_index(xs, min(ax, bx, cx), False)
        i1 = _sorted_index(xs, max(ax, bx, cx), True)
        j0 = _sorted_index(ys, min(ay, by, cy), False)
        j1 = _sorted_index(ys, max(ay, by, cy), True)
        for j in range(j0, j1):
            y = ys[j]
            for i in range(i0, i1):
                x = xs[i]
                wa = ((bx - x) * (cy - y) - (by - y) * (cx - x)) / area
                wb = ((cx - x) * (ay - y) - (cy - y) * (ax - x)) / area
                wc = 1.0 - wa - wb
                if wa < 0.0 or wb < 0.0 or wc < 0.0:
                    continue
                z = wa * P[a, 2] + wb * P[b, 2] + wc * P[c, 2]
                if z < depth[j, i]:
                    depth[j, i] = z
                    rendered[j, i] = vertex_color[a]
    visible = np.zeros(V, np.bool_)
    for v in range(V):
        if normal[v, 0] * P[v, 0] + normal[v, 1] * P[v, 1] + normal[v, 2] * P[v, 2] >= 0.0:
            continue
        z = depth[_nearest_index(ys, f[v, 1]), _nearest_index(xs, f[v, 0])]
        visible[v] = not P[v, 2] > z + z_tol  # an empty cell (inf): a silhouette vertex, visible
    return rendered, visible


@numba.njit(cache=True, error_model="numpy")
def _dense_pairs(
    f: np.ndarray, visible: np.ndarray, rendered: np.ndarray, observed: np.ndarray, xs: np.ndarray,
    ys: np.ndarray, vertex_color: np.ndarray, model_points: np.ndarray, n_colors: int, gate: float,
    model_to_data: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertex ids (M,), mean target px (M, 2), pair weights (M,)): where the model's labels and the
    observed ones disagree, per colour.

    Data to model: an observed sample of colour c that the model does not show as c pulls the
    nearest visible model point of colour c.  Model to data: a visible model point of colour c on
    a sample not observed as c is pulled to the nearest sample observed as c (weight
    ``model_to_data``).  Where the two agree there is no pair, so the truth has (almost) none.
    """
    K = model_points.shape[0]
    H, W = observed.shape
    count = np.zeros(K)
    sx = np.zeros(K)
    sy = np.zeros(K)
    gate2 = gate * gate
    # the samples and the visible model points of each colour, in ascending order (counting sorts)
    smp_start = np.zeros(n_colors + 2, np.int64)
    pts_start = np.zeros(n_colors + 2, np.int64)
    for s in range(H * W):
        c = observed[s // W, s % W]
        if 1 <= c <= n_colors:
            smp_start[c + 1] += 1
    for k in range(K):
        v = model_points[k]
        if visible[v] and 1 <= vertex_color[v] <= n_colors:
            pts_start[vertex_color[v] + 1] += 1
    for c in range(1, n_colors + 1):
        smp_start[c + 1] += smp_start[c]
        pts_start[c + 1] += pts_start[c]
    smp_all = np.empty(smp_start[n_colors + 1], np.int64)
    pts_all = np.empty(pts_start[n_colors + 1], np.int64)
    fill = smp_start.copy()
    for s in range(H * W):
        c = observed[s // W, s % W]
        if 1 <= c <= n_colors:
            smp_all[fill[c]] = s
            fill[c] += 1
    fill = pts_start.copy()
    for k in range(K):
        v = model_points[k]
        if visible[v] and 1 <= vertex_color[v] <= n_colors:
            pts_all[fill[vertex_color[v]]] = k
            fill[vertex_color[v]] += 1
    for c in range(1, n_colors + 1):
        smp = smp_all[smp_start[c]:smp_start[c + 1]]
        pts = pts_all[pts_start[c]:pts_start[c + 1]]
        n_smp, n_pts = smp.shape[0], pts.shape[0]
        if n_pts == 0 or n_smp == 0:
            continue
        for a in range(n_smp):  # data -> model
            s = smp[a]
            j, i = s // W, s % W
            if rendered[j, i] == c:
                continue
            best, best_d = -1, gate2
            for b in range(n_pts):
                v = model_points[pts[b]]
                dx = f[v, 0] - xs[i]
                dy = f[v, 1] - ys[j]
                d = dx * dx + dy * dy
                if d < best_d:
                    best, best_d = pts[b], d
            if best >= 0:
                count[best] += 1.0
                sx[best] += xs[i]
                sy[best] += ys[j]
        if model_to_data <= 0.0:
            continue
        for b in range(n_pts):  # model -> data
            k = pts[b]
            v = model_points[k]
            if observed[_nearest_index(ys, f[v, 1]), _nearest_index(xs, f[v, 0])] == c:
                continue
            best, best_d = -1, gate2
            for a in range(n_smp):
                s = smp[a]
                dx = f[v, 0] - xs[s % W]
                dy = f[v, 1] - ys[s // W]
                d = dx * dx + dy * dy
                if d < best_d:
                    best, best_d = s, d
            if best >= 0:
                count[k] += model_to_data
                sx[k] += model_to_data * xs[best % W]
                sy[k] += model_to_data * ys[best // W]
    m = 0
    for k in range(K):
        if count[k] > 0.0:
            m += 1
    ids = np.empty(m, np.int64)
    targets = np.empty((m, 2))
    counts = np.empty(m)
    j = 0
    for k in range(K):
        if count[k] > 0.0:
            ids[j] = model_points[k]
            targets[j, 0] = sx[k] / count[k]
            targets[j, 1] = sy[k] / count[k]
            counts[j] = count[k]
            j += 1
    return ids, targets, counts


@numba.njit(cache=True, error_model="numpy")
def _refine_rounds(
    q: np.ndarray, c_centroid: np.ndarray, centroid_ids: np.ndarray, rest: np.ndarray, axes: np.ndarray,
    mesh_rv: np.ndarray, mesh_w: np.ndarray, faces: np.ndarray, vertex_color: np.ndarray, model_points: np.ndarray,
    observed: np.ndarray, xs: np.ndarray, ys: np.ndarray, cam: np.ndarray, distort: bool, step: np.ndarray,
    lo: np.ndarray, hi: np.ndarray, r_px2: float, q_inv: np.ndarray, p_inv: np.ndarray, q_prior: np.ndarray,
    qh: np.ndarray, rounds: int, iterations: int, huber_k: float, sample_weight: float, gate: float,
    z_tol: float, model_to_data: float, n_colors: int,
) -> np.ndarray:
    """``rounds`` of (skin and render the mesh, pair, Gauss-Newton): q (26,) updated in place and returned.

    One compiled call per frame (the Python loop between the kernels cost about 0.3 ms a frame).
    """
    V = mesh_rv.shape[0]
    P = np.empty((V, 3))
    f = np.empty((V, 2))
    T = np.empty((N_PARTS, 3, 4))
    scratch = np.empty((8, 3, 3))
    n = c_centroid.shape[0]
    for _ in range(rounds):
        _pixels(q, rest, axes, mesh_rv, mesh_w, cam, distort, T, scratch, P, f)
        rendered, visible = _render(P, f, faces, vertex_color, xs, ys, z_tol)
        ids, targets, counts = _dense_pairs(f, visible, rendered, observed, xs, ys, vertex_color, model_points,
                                            n_colors, gate, model_to_data)
        m = ids.shape[0]
        if m == 0:  # the model's labels agree with the observed ones
            break
        c = np.empty((n + m, 2))
        rv = np.empty((n + m, 3))
        w = np.empty((n + m, N_PARTS))
        pw = np.empty(n + m)
        for j in range(n + m):
            v = centroid_ids[j] if j < n else ids[j - n]
            rv[j] = mesh_rv[v]
            w[j] = mesh_w[v]
            if j < n:
                c[j] = c_centroid[j]
                pw[j] = 1.0
            else:
                c[j] = targets[j - n]
                pw[j] = counts[j - n] * sample_weight
        q, _, _ = _gauss_newton_weighted(q, c, rest, axes, rv, w, cam, distort, step, lo, hi, r_px2, q_inv, p_inv,
                                         q_prior, qh, iterations, huber_k, pw)
    return q


@numba.njit(cache=True, error_model="numpy")
def _label_grid(labels: np.ndarray, x_start: float, y_start: float, step: float, grid: int,
                n_colors: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``label_grid``'s arrays (one compiled call: the numpy version cost 0.12 ms a frame)."""
    h, w = labels.shape
    xs = np.empty(grid)
    ys = np.empty(grid)
    nx = ny = 0
    for i in range(grid):
        offset = step * (i + 0.5)
        x = np.floor(x_start + offset)
        y = np.floor(y_start + offset)
        if 0 <= x < w:
            xs[nx] = x
            nx += 1
        if 0 <= y < h:
            ys[ny] = y
            ny += 1
    observed = np.empty((ny, nx), np.int64)
    for j in range(ny):
        for i in range(nx):
            c = labels[int(ys[j]), int(xs[i])]
            observed[j, i] = c if c <= n_colors else 0
    return observed, xs[:nx].copy(), ys[:ny].copy()


def label_grid(labels: np.ndarray, crop: Crop, grid: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(observed (H, W) int64 labels at the sample pixels, columns xs (W,) px, rows ys (H,) px).

    labels: (H, W) uint8 GloveColor labels of the whole frame.  The grid has ``grid`` (default
    ``GRID``) points across the crop's side (fewer on a crop under ``grid`` pixels across), at
    least one pixel apart (so ascending and distinct), inside the crop, clipped to the frame; positions are OpenCV pixels (continuous coordinates have pixel centres
    at +0.5, so pixel index i is OpenCV's i).  Labels above N_COLORS count as background.
    """
    grid = GRID if grid is None else grid
    # a crop under ``grid`` pixels across gets one sample per pixel, all inside the crop (what
    # pipelined mode hands over: colorglove.runtime.pipelined)
    n = min(grid, max(1, int(2.0 * crop.half_size)))
    step = 2.0 * crop.half_size / n
    return _label_grid(np.ascontiguousarray(labels), float(crop.cx - crop.half_size),
                       float(crop.cy - crop.half_size), float(step), int(n), N_COLORS)


def dense_pairs(model: LabelModel, pose: np.ndarray, skeleton: Skeleton, camera: Camera,
                observed: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertex ids (M,), targets (M, 2) px, pair weights (M,)) of ``pose`` (26,) against ``label_grid``'s samples."""
    rest, axes = _skeleton_arrays(skeleton)
    cam, distort = _camera_params(camera)
    V = len(model.rest_vertices)
    P, f = np.empty((V, 3)), np.empty((V, 2))
    _pixels(np.ascontiguousarray(pose, dtype=np.float64), rest, axes, model.rest_vertices, model.weights, cam,
            distort, np.empty((N_PARTS, 3, 4)), np.empty((8, 3, 3)), P, f)
    rendered, visible = _render(P, f, model.faces, model.vertex_color, xs, ys, Z_TOLERANCE_MM)
    return _dense_pairs(f, visible, rendered, observed, xs, ys, model.vertex_color, model.model_points, N_COLORS,
                        GATE_PX, MODEL_TO_DATA)


def refine_against_labels(
    pose: np.ndarray,
    labels: np.ndarray,
    crop: Crop,
    vertex_ids: np.ndarray,
    targets_px: np.ndarray,
    *,
    model: LabelModel,
    skeleton: Skeleton,
    camera: Camera,
    priors: Priors,
    q_prior: np.ndarray,
    q_previous: np.ndarray | None,
    rounds: int,
    iterations: int,
    weight: float,
) -> np.ndarray:
    """The pose (26,) refined by ``rounds`` ICP rounds of ``iterations`` Gauss-Newton steps (module docstring).

    pose: (26,) the IK's fit (the start).  labels: (H, W) uint8 frame labels; crop: the frame's crop.
    vertex_ids (N,), targets_px (N, 2): the IK's centroid correspondences (kept, at weight 1).
    q_prior: the blend (Q term); q_previous: the previous frame's pose or None (P term off).
    weight: the dense term's weight, were every glove sample mismatched, in units of the centroid term.  Returns a new array;
    ``pose`` itself when there is nothing to fit (no centroid pairs, no glove samples).
    """
    n_centroids = len(vertex_ids)
    if rounds <= 0 or n_centroids == 0 or weight <= 0.0:
        return pose
    observed, xs, ys = label_grid(labels, crop)
    n_samples = int(np.count_nonzero(observed))
    if n_samples == 0:
        return pose
    # one sample's pair weighs this: were every glove sample mismatched, the dense term would weigh
    # ``weight`` times the centroid term
    sample_weight = weight * n_centroids / n_samples
    rest, axes = _skeleton_arrays(skeleton)
    cam, distort = _camera_params(camera)
    q = np.array(pose, dtype=np.float64)
    if q_previous is not None:
        qh, p_inv = np.ascontiguousarray(q_previous, dtype=np.float64), _inverse_variances(priors.p_var, "p_var")
    else:
        qh, p_inv = q.copy(), np.zeros(N_DOF)
    return _refine_rounds(
        q, np.ascontiguousarray(targets_px, dtype=np.float64).reshape(-1, 2),
        np.ascontiguousarray(vertex_ids, dtype=np.int64), rest, axes, model.rest_vertices, model.weights,
        model.faces, model.vertex_color, model.model_points, observed, xs, ys, cam, distort, _STEP, LOWER_LIMITS,
        UPPER_LIMITS, float(priors.r_px2), _inverse_variances(priors.q_var, "q_var"), p_inv,
        np.ascontiguousarray(q_prior, dtype=np.float64), qh, int(rounds), int(iterations), HUBER_K, sample_weight,
        GATE_PX, Z_TOLERANCE_MM, MODEL_TO_DATA, N_COLORS)
