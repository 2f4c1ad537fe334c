"""Compiled inverse kinematics: ``colorglove.runtime.ik.solve`` as one numba loop (docs/method.md section 7).

``solve_fast`` has the signature and the semantics of ``colorglove.runtime.ik.solve``:
the same Gauss-Newton update, the same numeric Jacobian (forward differences
with ``colorglove.runtime.ik._STEP``: 27 skinnings of the M corresponded vertices per
iteration), the same Huber weights, the same convergence rule, the same
projection onto the joint limits and the same ``IKResult``.  Only the
arithmetic moved: the Python loops over fingers and segments of
``colorglove.runtime.hand.bone_transforms`` and the small batched numpy products became
scalar loops compiled by numba (about 30x faster for 20 correspondences).

The compiled forward kinematics follows ``colorglove.runtime.hand`` line by line:

- per finger, Rodrigues rotations about the skeleton's four joint axes;
  ``D1 = AB @ F1`` for the fingers but ``D1 = F1 @ AB`` for the thumb
  (azimuth, then elevation), ``D2 = D1 @ F2``, ``D3 = D2 @ F3``;
- joints chained from the rest offsets, part transforms
  ``[D | j_s - D @ j_s^rest]`` (the palm is the identity), then the global
  ``[R(q[3:6]) | q[0:3]]`` in front;
- linear blend skinning: the weight-blended 3x4 matrix applied to the vertex;
- ``colorglove.runtime.camera.Camera.project``: pinhole plus OpenCV's k1 k2 p1 p2 k3
  distortion when any term is non-zero.

One deliberate difference: ``colorglove.runtime.hand.skin`` blends in float32, this
module in float64 (from the same float32-rounded vertices and weights).
Float32 rounding (a few ulps, ~1e-4 mm at 400 mm) is what the numpy solver's
finite differences see, and it alone moves ``colorglove.runtime.ik.solve`` by ~1e-4 rad
after 10 iterations and keeps it from meeting its convergence rule; in
float64 the two solvers agree to ~1e-12 rad (tests/runtime/test_ik_fast.py
patches colorglove.runtime.ik to float64 to show it), and against the shipped float32
solver this one reaches an objective no worse and often stops earlier.

Frames and units as in ``colorglove.runtime.hand``: rest vertices mm in the hand frame,
skinned vertices mm in the camera frame, pixels in OpenCV's convention.

The first call of a process compiles the kernels (~10-20 s on this machine,
once; numba then caches them beside this file and later processes load them
in ~1 s).  Call ``warm_up()`` at start-up to keep that out of the first frame.
Kernels use numpy's error model (a division by zero gives inf/NaN, as numpy
would, instead of raising).
"""

from __future__ import annotations

import numba
import numpy as np

from colorglove.runtime.camera import Camera
from colorglove.runtime.config import SCHEMA
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import LOWER_LIMITS, N_DOF, N_PARTS, UPPER_LIMITS, Skeleton
from colorglove.runtime.ik import _STEP, HUBER_K, IKResult, Priors

#: Rows of a part's skinning matrix that are stored: the top 3x4 block of the 4x4 transform.
_N_ROWS = 3
#: Global pose parameters (translation, rotation) at the front of q: a step in one moves every part.
_N_GLOBAL = 6
#: Convergence rule of colorglove.runtime.ik.solve: stop when every angle step is below this (radians) ...
_CONVERGED_RAD = 1e-5
#: ... and every translation step below this (mm).
_CONVERGED_MM = 1e-2
#: Ridge added to the Gauss-Newton matrix, as in colorglove.runtime.ik.solve (keeps it invertible with flat priors).
_RIDGE = 1e-9
#: Smallest depth, mm, used in the perspective division (as Camera.project).
_MIN_DEPTH_MM = 1e-6
#: Smallest rotation angle, radians, whose axis is normalised (as colorglove.runtime.kinematics.global_rotation_matrix).
_SMALL_ANGLE = 1e-12
#: Smallest residual norm in the Huber weight's division (as colorglove.runtime.ik.solve), in sigmas.
_HUBER_EPS = 1e-12


# --------------------------------------------------------------------------- kernels


@numba.njit(cache=True, error_model="numpy")
def _rot_about(x: float, y: float, z: float, angle: float, R: np.ndarray) -> None:
    """Rodrigues rotation about the unit axis (x, y, z) by ``angle`` radians into R (3, 3), as hand._rot_about."""
    s = np.sin(angle)
    c = np.cos(angle)
    C = 1.0 - c
    R[0, 0] = c + x * x * C
    R[0, 1] = x * y * C - z * s
    R[0, 2] = x * z * C + y * s
    R[1, 0] = y * x * C + z * s
    R[1, 1] = c + y * y * C
    R[1, 2] = y * z * C - x * s
    R[2, 0] = z * x * C - y * s
    R[2, 1] = z * y * C + x * s
    R[2, 2] = c + z * z * C


@numba.njit(cache=True, error_model="numpy")
def _matmul3(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out (3, 3) = A (3, 3) @ B (3, 3); out must not alias A or B."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@numba.njit(cache=True, error_model="numpy")
def _palm_transform(q: np.ndarray, T: np.ndarray, Rg: np.ndarray) -> None:
    """The global rotation Rg (3, 3) of pose q (26,) (colorglove.runtime.kinematics.global_rotation_matrix) and T[0], the palm's [Rg | t]."""
    rx, ry, rz = q[3], q[4], q[5]
    theta = np.sqrt(rx * rx + ry * ry + rz * rz)
    div = theta if theta > _SMALL_ANGLE else 1.0
    _rot_about(rx / div, ry / div, rz / div, theta, Rg)
    for i in range(3):
        for j in range(3):
            T[0, i, j] = Rg[i, j]  # the palm is the identity in the hand frame
        T[0, i, 3] = q[i]


@numba.njit(cache=True, error_model="numpy")
def _finger_rotations(f: int, q: np.ndarray, axes: np.ndarray, scratch: np.ndarray) -> None:
    """Finger f's joint rotations at pose q (26,): F1, AB, F2, F3 in scratch[0..3] and its base rotation D in scratch[5].

    axes: (5, 4, 3) unit joint axes.  D is the first segment's rotation in the hand frame; the
    later segments' are D @ F2 and D @ F2 @ F3 (``_bend_segment``).  Shared by the skinning
    transforms and the keypoints, so both chain the same floats.
    """
    F1 = scratch[0]
    AB = scratch[1]
    D = scratch[5]
    base = 6 + 4 * f
    _rot_about(axes[f, 0, 0], axes[f, 0, 1], axes[f, 0, 2], q[base], F1)
    _rot_about(axes[f, 1, 0], axes[f, 1, 1], axes[f, 1, 2], q[base + 1], AB)
    _rot_about(axes[f, 2, 0], axes[f, 2, 1], axes[f, 2, 2], q[base + 2], scratch[2])
    _rot_about(axes[f, 3, 0], axes[f, 3, 1], axes[f, 3, 2], q[base + 3], scratch[3])
    if f == 0:
        _matmul3(F1, AB, D)  # thumb: azimuth, then elevation
    else:
        _matmul3(AB, F1, D)  # fingers: abduction, then flexion about the abducted axis


@numba.njit(cache=True, error_model="numpy")
def _bend_segment(s: int, scratch: np.ndarray) -> None:
    """D (scratch[5]) <- D @ F2 (s == 1) or D @ F3 (s == 2): the rotation of segment s of the chain."""
    D = scratch[5]
    Dn = scratch[6]
    _matmul3(D, scratch[2] if s == 1 else scratch[3], Dn)
    for i in range(3):
        for j in range(3):
            D[i, j] = Dn[i, j]


@numba.njit(cache=True, error_model="numpy")
def _advance_joint(D: np.ndarray, rest: np.ndarray, k: int, joint: np.ndarray) -> None:
    """joint (3,) <- joint + D @ (rest[k + 1] - rest[k]): the next joint of a chain, hand frame, mm."""
    o0 = rest[k + 1, 0] - rest[k, 0]
    o1 = rest[k + 1, 1] - rest[k, 1]
    o2 = rest[k + 1, 2] - rest[k, 2]
    n0 = joint[0] + (D[0, 0] * o0 + D[0, 1] * o1 + D[0, 2] * o2)
    n1 = joint[1] + (D[1, 0] * o0 + D[1, 1] * o1 + D[1, 2] * o2)
    n2 = joint[2] + (D[2, 0] * o0 + D[2, 1] * o1 + D[2, 2] * o2)
    joint[0], joint[1], joint[2] = n0, n1, n2


@numba.njit(cache=True, error_model="numpy")
def _finger_transforms(
    f: int,
    q: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    Rg: np.ndarray,
    T: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """T[1 + 3f .. 3 + 3f] (3, 4) of finger f at pose q (26,), given the global rotation Rg (3, 3).

    rest: (21, 3) float64 mm rest keypoints, hand frame; axes: (5, 4, 3) unit
    joint axes.  scratch: (8, 3, 3) float64 work space (slots 0-3, 5-7).
    """
    D = scratch[5]
    tl = scratch[7, 0]
    joint = scratch[7, 1]
    _finger_rotations(f, q, axes, scratch)
    k0 = 1 + 4 * f  # base keypoint of the chain (MCP, thumb CMC)
    for a in range(3):
        joint[a] = rest[k0, a]
    for s in range(3):
        if s > 0:
            _bend_segment(s, scratch)
        k = k0 + s
        # local part transform [D | j_s - D @ j_s^rest]: the segment pivots about its proximal joint
        for a in range(3):
            tl[a] = joint[a] - (D[a, 0] * rest[k, 0] + D[a, 1] * rest[k, 1] + D[a, 2] * rest[k, 2])
        p = 1 + 3 * f + s
        for i in range(3):
            for j in range(3):
                T[p, i, j] = Rg[i, 0] * D[0, j] + Rg[i, 1] * D[1, j] + Rg[i, 2] * D[2, j]
            T[p, i, 3] = Rg[i, 0] * tl[0] + Rg[i, 1] * tl[1] + Rg[i, 2] * tl[2] + q[i]
        _advance_joint(D, rest, k, joint)  # j_{s+1} = j_s + D_s @ (rest_{s+1} - rest_s)


@numba.njit(cache=True, error_model="numpy")
def _bone_transforms(
    q: np.ndarray, rest: np.ndarray, axes: np.ndarray, T: np.ndarray, scratch: np.ndarray
) -> None:
    """Skinning transforms of one pose, as colorglove.runtime.hand.bone_transforms.

    q: (26,) float64 pose.  rest: (21, 3) float64 mm rest keypoints, hand
    frame; axes: (5, 4, 3) unit joint axes.  T: (16, 3, 4) float64 output,
    the top three rows of each part's rest-to-posed transform (mm, hand frame
    to camera frame).  scratch: (8, 3, 3) float64 work space.
    """
    Rg = scratch[4]
    _palm_transform(q, T, Rg)
    for f in range(5):
        _finger_transforms(f, q, rest, axes, Rg, T, scratch)


@numba.njit(cache=True, error_model="numpy")
def _skin_vertex(T: np.ndarray, rv: np.ndarray, w: np.ndarray, v: int, out: np.ndarray) -> None:
    """Linear blend skinning of vertex v, as colorglove.runtime.hand.skin but in float64.

    T: (16, 3, 4) float64 from _bone_transforms; rv: (M, 3) float64 mm rest
    vertices, hand frame; w: (M, 16) float64 weights.  out: (M, 3) float64
    mm, camera frame (row v written).  The blended 3x4 matrix is applied to the vertex.
    """
    x, y, z = rv[v, 0], rv[v, 1], rv[v, 2]
    for i in range(_N_ROWS):
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        m3 = 0.0
        for p in range(N_PARTS):
            wp = w[v, p]
            if wp != 0.0:  # skin weights are sparse (~1.5 parts per vertex); zeros add nothing
                m0 += wp * T[p, i, 0]
                m1 += wp * T[p, i, 1]
                m2 += wp * T[p, i, 2]
                m3 += wp * T[p, i, 3]
        out[v, i] = m0 * x + m1 * y + m2 * z + m3


@numba.njit(cache=True, error_model="numpy")
def _skin(T: np.ndarray, rv: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    """_skin_vertex of every vertex: out (M, 3) float64 mm, camera frame."""
    for v in range(rv.shape[0]):
        _skin_vertex(T, rv, w, v, out)


@numba.njit(cache=True, error_model="numpy")
def _lu_solve(A: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """x = A^-1 b by LU with partial pivoting (what np.linalg.solve does); A (n, n) and b (n,) are overwritten.

    Hand-written because numba's np.linalg.solve costs ~10 s of compilation
    for a 26 x 26 system that takes microseconds.
    """
    n = A.shape[0]
    for k in range(n):
        piv = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                piv = i
        if piv != k:
            for j in range(n):
                A[k, j], A[piv, j] = A[piv, j], A[k, j]
            b[k], b[piv] = b[piv], b[k]
        d = A[k, k]
        for i in range(k + 1, n):
            factor = A[i, k] / d
            if factor != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= factor * A[k, j]
                b[i] -= factor * b[k]
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= A[i, j] * x[j]
        x[i] = acc / A[i, i]


@numba.njit(cache=True, error_model="numpy")
def _project_point(P: np.ndarray, v: int, cam: np.ndarray, distort: bool, out: np.ndarray) -> None:
    """Camera.project of row v of P (M, 3) mm camera frame into row v of out (M, 2) pixels.

    cam: (9,) float64 fx, fy, cx, cy, k1, k2, p1, p2, k3; distort: whether
    any distortion term is non-zero (Camera.project skips them otherwise).
    """
    z = max(P[v, 2], _MIN_DEPTH_MM)
    x = P[v, 0] / z
    y = P[v, 1] / z
    if distort:
        k1, k2, p1, p2, k3 = cam[4], cam[5], cam[6], cam[7], cam[8]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2**3
        x, y = (
            x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
        )
    out[v, 0] = cam[0] * x + cam[2]
    out[v, 1] = cam[1] * y + cam[3]


@numba.njit(cache=True, error_model="numpy")
def _project(P: np.ndarray, cam: np.ndarray, distort: bool, out: np.ndarray) -> None:
    """_project_point of every row: P (M, 3) mm camera frame -> out (M, 2) pixels."""
    for v in range(P.shape[0]):
        _project_point(P, v, cam, distort, out)


@numba.njit(cache=True, error_model="numpy")
def _pixels(
    q: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    rv: np.ndarray,
    w: np.ndarray,
    cam: np.ndarray,
    distort: bool,
    T: np.ndarray,
    scratch: np.ndarray,
    P: np.ndarray,
    out: np.ndarray,
) -> None:
    """Pixels out (M, 2) of the M rest vertices skinned at pose q (26,); T, scratch, P are work space."""
    _bone_transforms(q, rest, axes, T, scratch)
    _skin(T, rv, w, P)
    _project(P, cam, distort, out)


@numba.njit(cache=True, error_model="numpy")
def _sparse_weights(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each vertex's non-zero skin weights, parts ascending: counts (M,), parts (M, 16), weights (M, 16).

    w: (M, 16) float64.  ``_skin_row`` sums the same non-zero terms in the same order as
    ``_skin_vertex`` (which skips the zeros with a branch per part), so the sums are bit-identical.
    """
    m = w.shape[0]
    count = np.zeros(m, np.int64)
    parts = np.zeros((m, N_PARTS), np.int64)
    wts = np.zeros((m, N_PARTS))
    for v in range(m):
        for p in range(N_PARTS):
            if w[v, p] != 0.0:
                parts[v, count[v]] = p
                wts[v, count[v]] = w[v, p]
                count[v] += 1
    return count, parts, wts


@numba.njit(cache=True, error_model="numpy")
def _skin_row(
    T: np.ndarray, rv: np.ndarray, count: np.ndarray, parts: np.ndarray, wts: np.ndarray, v: int, i: int
) -> float:
    """Row i (camera-frame coordinate i, mm) of vertex v skinned by T (16, 3, 4): ``_skin_vertex``'s arithmetic."""
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    m3 = 0.0
    for j in range(count[v]):
        p = parts[v, j]
        wp = wts[v, j]
        m0 += wp * T[p, i, 0]
        m1 += wp * T[p, i, 1]
        m2 += wp * T[p, i, 2]
        m3 += wp * T[p, i, 3]
    return m0 * rv[v, 0] + m1 * rv[v, 1] + m2 * rv[v, 2] + m3


@numba.njit(cache=True, error_model="numpy")
def _local_transforms(
    q: np.ndarray, rest: np.ndarray, axes: np.ndarray, L: np.ndarray, scratch: np.ndarray, Rc: np.ndarray
) -> None:
    """Every finger part's hand-frame transform ``[D | j_s - D @ j_s^rest]`` (3, 4) into L[1..15], as
    ``_finger_transforms`` computes them before the global rotation (the same floats); L[0] unused.

    They do not depend on the global DOFs q[0:6], so the Jacobian's six global steps reuse them.
    Rc (5, 4, 3, 3): each finger's four joint rotations F1, AB, F2, F3 at q, kept for the finger
    steps (``_finger_step_transforms``: a step in one joint leaves the other three as they are).
    """
    D = scratch[5]
    joint = scratch[7, 1]
    for f in range(5):
        _finger_rotations(f, q, axes, scratch)
        for r in range(4):
            for i in range(3):
                for j in range(3):
                    Rc[f, r, i, j] = scratch[r, i, j]
        k0 = 1 + 4 * f
        for a in range(3):
            joint[a] = rest[k0, a]
        for s in range(3):
            if s > 0:
                _bend_segment(s, scratch)
            k = k0 + s
            p = 1 + 3 * f + s
            for a in range(3):
                L[p, a, 0] = D[a, 0]
                L[p, a, 1] = D[a, 1]
                L[p, a, 2] = D[a, 2]
                L[p, a, 3] = joint[a] - (D[a, 0] * rest[k, 0] + D[a, 1] * rest[k, 1] + D[a, 2] * rest[k, 2])
            _advance_joint(D, rest, k, joint)


@numba.njit(cache=True, error_model="numpy")
def _finger_step_transforms(
    f: int,
    joint_index: int,
    q: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    Rg: np.ndarray,
    T: np.ndarray,
    scratch: np.ndarray,
    Rc: np.ndarray,
) -> None:
    """``_finger_transforms(f, q, ...)`` when q differs from the pose of ``Rc`` (5, 4, 3, 3) only in finger
    f's joint ``joint_index`` (0..3): the other three rotations are taken from Rc instead of being
    recomputed (the same floats: Rodrigues of the same angle), the rest as ``_finger_transforms``."""
    for r in range(4):
        if r == joint_index:
            _rot_about(axes[f, r, 0], axes[f, r, 1], axes[f, r, 2], q[6 + 4 * f + r], scratch[r])
        else:
            for i in range(3):
                for j in range(3):
                    scratch[r, i, j] = Rc[f, r, i, j]
    if f == 0:
        _matmul3(scratch[0], scratch[1], scratch[5])  # thumb: azimuth, then elevation (as _finger_rotations)
    else:
        _matmul3(scratch[1], scratch[0], scratch[5])
    D = scratch[5]
    tl = scratch[7, 0]
    joint = scratch[7, 1]
    k0 = 1 + 4 * f
    for a in range(3):
        joint[a] = rest[k0, a]
    for s in range(3):
        if s > 0:
            _bend_segment(s, scratch)
        k = k0 + s
        for a in range(3):
            tl[a] = joint[a] - (D[a, 0] * rest[k, 0] + D[a, 1] * rest[k, 1] + D[a, 2] * rest[k, 2])
        p = 1 + 3 * f + s
        for i in range(3):
            for j in range(3):
                T[p, i, j] = Rg[i, 0] * D[0, j] + Rg[i, 1] * D[1, j] + Rg[i, 2] * D[2, j]
            T[p, i, 3] = Rg[i, 0] * tl[0] + Rg[i, 1] * tl[1] + Rg[i, 2] * tl[2] + q[i]
        _advance_joint(D, rest, k, joint)


@numba.njit(cache=True, error_model="numpy")
def _globalize(Rg: np.ndarray, q: np.ndarray, L: np.ndarray, T: np.ndarray) -> None:
    """T[1..15] = [Rg @ D | Rg @ tl + q[0:3]] from the hand-frame transforms L: ``_finger_transforms``'s last step."""
    for p in range(1, N_PARTS):
        for i in range(3):
            for j in range(3):
                T[p, i, j] = Rg[i, 0] * L[p, 0, j] + Rg[i, 1] * L[p, 1, j] + Rg[i, 2] * L[p, 2, j]
            T[p, i, 3] = Rg[i, 0] * L[p, 0, 3] + Rg[i, 1] * L[p, 1, 3] + Rg[i, 2] * L[p, 2, 3] + q[i]


@numba.njit(cache=True, error_model="numpy")
def _gauss_newton(
    q: np.ndarray,
    c: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    rv: np.ndarray,
    w: np.ndarray,
    cam: np.ndarray,
    distort: bool,
    step: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    r_px2: float,
    q_inv: np.ndarray,
    p_inv: np.ndarray,
    q_prior: np.ndarray,
    qh: np.ndarray,
    iterations: int,
    huber_k: float,
) -> tuple[np.ndarray, int, float]:
    """``_gauss_newton_weighted`` with every correspondence at weight 1 (the paper's R term): the tracker's IK."""
    return _gauss_newton_weighted(q, c, rest, axes, rv, w, cam, distort, step, lo, hi, r_px2, q_inv, p_inv,
                                  q_prior, qh, iterations, huber_k, np.ones(rv.shape[0]))


@numba.njit(cache=True, error_model="numpy")
def _gauss_newton_weighted(
    q: np.ndarray,
    c: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    rv: np.ndarray,
    w: np.ndarray,
    cam: np.ndarray,
    distort: bool,
    step: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    r_px2: float,
    q_inv: np.ndarray,
    p_inv: np.ndarray,
    q_prior: np.ndarray,
    qh: np.ndarray,
    iterations: int,
    huber_k: float,
    pair_weight: np.ndarray,
) -> tuple[np.ndarray, int, float]:
    """The loop of colorglove.runtime.ik.solve; q (26,) is updated in place.  Returns (q, iterations run, RMS px).

    pair_weight: (M,) multiplies each correspondence's 1 / r_px2 (its Huber test stays in units of
    sqrt(r_px2)); all ones is the reference, bit for bit (x * 1.0 is x).  The label refinement
    (colorglove.runtime.refine_labels) weighs its dense pairs this way against the centroids.

    The numeric Jacobian is the reference's (a full re-skinning per step, in effect), computed
    with less work but the same floats (issue 19: the tilt search runs this nine times a frame):
    a translation step changes one coordinate of every vertex, so only that row is re-skinned; a
    rotation step changes only the global rotation, so the fingers' hand-frame transforms (their
    20 Rodrigues rotations) are kept; a finger step recomputes only its own joint's rotation;
    skinning visits only a vertex's non-zero weights; and the Gauss-Newton matrix leaves out the products with a finger column on a vertex that finger
    does not move (exact zeros in the reference, so the sums are unchanged).
    tests/runtime/test_ik_fast.py checks the result bit for bit against the plain loop.
    """
    m = rv.shape[0]
    nd = q.shape[0]
    T = np.empty((N_PARTS, _N_ROWS, 4))
    T0 = np.empty((N_PARTS, _N_ROWS, 4))
    L = np.zeros((N_PARTS, _N_ROWS, 4))
    Rc = np.empty((5, 4, 3, 3))
    Rg0 = np.empty((3, 3))
    Rk = np.empty((3, 3))
    scratch = np.empty((8, 3, 3))
    P0 = np.empty((m, 3))
    P = np.empty((m, 3))
    f0 = np.empty((m, 2))
    fk = np.empty((m, 2))
    J = np.empty((2 * m, nd))
    r = np.empty(2 * m)
    wr = np.empty(2 * m)
    H = np.empty((nd, nd))
    g = np.empty(nd)
    qk = np.empty(nd)
    dq = np.empty(nd)
    count, parts, wts = _sparse_weights(w)
    # moves[f, v]: vertex v has weight on a part of finger f; members[f, :n_members[f]]: those v, ascending
    moves = np.zeros((5, m), np.bool_)
    for v in range(m):
        for p in range(1, N_PARTS):
            if w[v, p] != 0.0:
                moves[(p - 1) // 3, v] = True
    members = np.zeros((5, max(m, 1)), np.int64)
    n_members = np.zeros(5, np.int64)
    for f in range(5):
        for v in range(m):
            if moves[f, v]:
                members[f, n_members[f]] = v
                n_members[f] += 1
    finger_of = np.full(nd, -1, np.int64)  # -1: a global column (every vertex)
    for k in range(_N_GLOBAL, nd):
        finger_of[k] = (k - _N_GLOBAL) // 4
    sigma = np.sqrt(r_px2)
    it = 0
    for _ in range(iterations):
        it += 1  # counted as colorglove.runtime.ik.solve does: an empty problem stops at iteration 1
        if m == 0:
            break
        _palm_transform(q, T0, Rg0)
        _local_transforms(q, rest, axes, L, scratch, Rc)
        _globalize(Rg0, q, L, T0)
        for v in range(m):
            for i in range(3):
                P0[v, i] = _skin_row(T0, rv, count, parts, wts, v, i)
        _project(P0, cam, distort, f0)
        for k in range(_N_GLOBAL):
            qk[:] = q
            qk[k] += step[k]
            if k < 3:  # translation: only T[:, k, 3], so only coordinate k of each vertex, changes
                T[:, :, :] = T0
                T[0, k, 3] = qk[k]
                for p in range(1, N_PARTS):
                    T[p, k, 3] = Rg0[k, 0] * L[p, 0, 3] + Rg0[k, 1] * L[p, 1, 3] + Rg0[k, 2] * L[p, 2, 3] + qk[k]
                P[:, :] = P0
                for v in range(m):
                    P[v, k] = _skin_row(T, rv, count, parts, wts, v, k)
            else:  # rotation: a new Rg over the same hand-frame transforms
                _palm_transform(qk, T, Rk)
                _globalize(Rk, qk, L, T)
                for v in range(m):
                    for i in range(3):
                        P[v, i] = _skin_row(T, rv, count, parts, wts, v, i)
            _project(P, cam, distort, fk)
            for v in range(m):
                J[2 * v, k] = (fk[v, 0] - f0[v, 0]) / step[k]
                J[2 * v + 1, k] = (fk[v, 1] - f0[v, 1]) / step[k]
        # A finger step moves only that finger's three parts: recompute those (the same
        # arithmetic as a full _bone_transforms, so the same bits) and only the vertices
        # they weigh on; every other vertex has exactly zero difference, as in colorglove.runtime.ik.
        T[:, :, :] = T0
        for k in range(_N_GLOBAL, nd):
            qk[:] = q
            qk[k] += step[k]
            f = finger_of[k]
            _finger_step_transforms(f, (k - _N_GLOBAL) % 4, qk, rest, axes, Rg0, T, scratch, Rc)
            for v in range(m):
                if moves[f, v]:
                    for i in range(3):
                        P[v, i] = _skin_row(T, rv, count, parts, wts, v, i)
                    _project_point(P, v, cam, distort, fk)
                    J[2 * v, k] = (fk[v, 0] - f0[v, 0]) / step[k]
                    J[2 * v + 1, k] = (fk[v, 1] - f0[v, 1]) / step[k]
                else:
                    J[2 * v, k] = 0.0
                    J[2 * v + 1, k] = 0.0
            for p in range(1 + 3 * f, 4 + 3 * f):  # back to q's transforms for the next step
                for i in range(3):
                    for j in range(4):
                        T[p, i, j] = T0[p, i, j]
        for v in range(m):
            dx = c[v, 0] - f0[v, 0]
            dy = c[v, 1] - f0[v, 1]
            r[2 * v] = dx
            r[2 * v + 1] = dy
            e = np.sqrt(dx * dx + dy * dy) / sigma
            hub = 1.0 if e <= huber_k else huber_k / max(e, _HUBER_EPS)
            hub = hub * pair_weight[v]
            wr[2 * v] = hub / r_px2
            wr[2 * v + 1] = hub / r_px2
        for a in range(nd):
            fa = finger_of[a]
            ga = 0.0
            if fa < 0:
                for i in range(2 * m):
                    ga += J[i, a] * (wr[i] * r[i])
            else:
                for n in range(n_members[fa]):
                    i = 2 * members[fa, n]
                    ga += J[i, a] * (wr[i] * r[i])
                    ga += J[i + 1, a] * (wr[i + 1] * r[i + 1])
            g[a] = ga + q_inv[a] * (q_prior[a] - q[a]) + p_inv[a] * (qh[a] - q[a])
            for b in range(a, nd):
                fb = finger_of[b]
                hab = 0.0
                if fb < 0:  # then fa < 0 too (a <= b): every row
                    for i in range(2 * m):
                        hab += J[i, a] * (J[i, b] * wr[i])
                else:  # only the vertices column b's finger moves (and a's, when a is a finger column)
                    for n in range(n_members[fb]):
                        v = members[fb, n]
                        if fa >= 0 and fa != fb and not moves[fa, v]:
                            continue
                        i = 2 * v
                        hab += J[i, a] * (J[i, b] * wr[i])
                        hab += J[i + 1, a] * (J[i + 1, b] * wr[i + 1])
                H[a, b] = hab
                H[b, a] = hab
            H[a, a] += q_inv[a] + p_inv[a] + _RIDGE
        _lu_solve(H, g, dq)
        small = True
        for a in range(nd):
            qa = q[a] + dq[a]
            q[a] = min(max(qa, lo[a]), hi[a])
            tol = _CONVERGED_MM if a < 3 else _CONVERGED_RAD
            if not abs(dq[a]) < tol:  # a NaN step does not count as converged (as in colorglove.runtime.ik)
                small = False
        if small:
            break
    residual = np.nan
    if m > 0:
        _pixels(q, rest, axes, rv, w, cam, distort, T, scratch, P, f0)
        acc = 0.0
        for v in range(m):
            dx = c[v, 0] - f0[v, 0]
            dy = c[v, 1] - f0[v, 1]
            acc += dx * dx + dy * dy
        residual = np.sqrt(acc / m)
    return q, it, residual


@numba.njit(cache=True, error_model="numpy")
def _gauss_newton_plain(
    q: np.ndarray,
    c: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    rv: np.ndarray,
    w: np.ndarray,
    cam: np.ndarray,
    distort: bool,
    step: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    r_px2: float,
    q_inv: np.ndarray,
    p_inv: np.ndarray,
    q_prior: np.ndarray,
    qh: np.ndarray,
    iterations: int,
    huber_k: float,
) -> tuple[np.ndarray, int, float]:
    """``_gauss_newton`` as it was written first, a full re-skinning per Jacobian column: kept as the
    reference the faster loop must match bit for bit (tests/runtime/test_ik_fast.py); not used to track."""
    m = rv.shape[0]
    nd = q.shape[0]
    T = np.empty((N_PARTS, _N_ROWS, 4))
    T0 = np.empty((N_PARTS, _N_ROWS, 4))
    Rg0 = np.empty((3, 3))
    scratch = np.empty((8, 3, 3))
    P = np.empty((m, 3))
    f0 = np.empty((m, 2))
    fk = np.empty((m, 2))
    J = np.empty((2 * m, nd))
    r = np.empty(2 * m)
    wr = np.empty(2 * m)
    H = np.empty((nd, nd))
    g = np.empty(nd)
    qk = np.empty(nd)
    dq = np.empty(nd)
    # moves[f, v]: vertex v has weight on a part of finger f
    moves = np.zeros((5, m), np.bool_)
    for v in range(m):
        for p in range(1, N_PARTS):
            if w[v, p] != 0.0:
                moves[(p - 1) // 3, v] = True
    sigma = np.sqrt(r_px2)
    it = 0
    for _ in range(iterations):
        it += 1  # counted as colorglove.runtime.ik.solve does: an empty problem stops at iteration 1
        if m == 0:
            break
        _pixels(q, rest, axes, rv, w, cam, distort, T0, scratch, P, f0)
        Rg0[:, :] = scratch[4]  # the global rotation at q, left there by _pixels
        for k in range(nd):
            qk[:] = q
            qk[k] += step[k]
            if k < _N_GLOBAL:  # a global step moves every part
                _pixels(qk, rest, axes, rv, w, cam, distort, T, scratch, P, fk)
                for v in range(m):
                    J[2 * v, k] = (fk[v, 0] - f0[v, 0]) / step[k]
                    J[2 * v + 1, k] = (fk[v, 1] - f0[v, 1]) / step[k]
                continue
            # A finger step moves only that finger's three parts: recompute those (the same
            # arithmetic as a full _bone_transforms, so the same bits) and only the vertices
            # they weigh on; every other vertex has exactly zero difference, as in colorglove.runtime.ik.
            f = (k - _N_GLOBAL) // 4
            T[:, :, :] = T0
            _finger_transforms(f, qk, rest, axes, Rg0, T, scratch)
            for v in range(m):
                if moves[f, v]:
                    _skin_vertex(T, rv, w, v, P)
                    _project_point(P, v, cam, distort, fk)
                    J[2 * v, k] = (fk[v, 0] - f0[v, 0]) / step[k]
                    J[2 * v + 1, k] = (fk[v, 1] - f0[v, 1]) / step[k]
                else:
                    J[2 * v, k] = 0.0
                    J[2 * v + 1, k] = 0.0
        for v in range(m):
            dx = c[v, 0] - f0[v, 0]
            dy = c[v, 1] - f0[v, 1]
            r[2 * v] = dx
            r[2 * v + 1] = dy
            e = np.sqrt(dx * dx + dy * dy) / sigma
            hub = 1.0 if e <= huber_k else huber_k / max(e, _HUBER_EPS)
            wr[2 * v] = hub / r_px2
            wr[2 * v + 1] = hub / r_px2
        for a in range(nd):
            ga = 0.0
            for i in range(2 * m):
                ga += J[i, a] * (wr[i] * r[i])
            g[a] = ga + q_inv[a] * (q_prior[a] - q[a]) + p_inv[a] * (qh[a] - q[a])
            for b in range(a, nd):
                hab = 0.0
                for i in range(2 * m):
                    hab += J[i, a] * (J[i, b] * wr[i])
                H[a, b] = hab
                H[b, a] = hab
            H[a, a] += q_inv[a] + p_inv[a] + _RIDGE
        _lu_solve(H, g, dq)
        small = True
        for a in range(nd):
            qa = q[a] + dq[a]
            q[a] = min(max(qa, lo[a]), hi[a])
            tol = _CONVERGED_MM if a < 3 else _CONVERGED_RAD
            if not abs(dq[a]) < tol:  # a NaN step does not count as converged (as in colorglove.runtime.ik)
                small = False
        if small:
            break
    residual = np.nan
    if m > 0:
        _pixels(q, rest, axes, rv, w, cam, distort, T, scratch, P, f0)
        acc = 0.0
        for v in range(m):
            dx = c[v, 0] - f0[v, 0]
            dy = c[v, 1] - f0[v, 1]
            acc += dx * dx + dy * dy
        residual = np.sqrt(acc / m)
    return q, it, residual


@numba.njit(cache=True, error_model="numpy")
def _rotation_angle_deg(rv_a: np.ndarray, rv_b: np.ndarray) -> float:
    """Angle, degrees, of the rotation between two axis-angle rotations (3,) (tilt_search.rotation_angle_deg)."""
    Ra = np.empty((3, 3))
    Rb = np.empty((3, 3))
    ta = np.sqrt(rv_a[0] * rv_a[0] + rv_a[1] * rv_a[1] + rv_a[2] * rv_a[2])
    da = ta if ta > _SMALL_ANGLE else 1.0
    _rot_about(rv_a[0] / da, rv_a[1] / da, rv_a[2] / da, ta, Ra)
    tb = np.sqrt(rv_b[0] * rv_b[0] + rv_b[1] * rv_b[1] + rv_b[2] * rv_b[2])
    db = tb if tb > _SMALL_ANGLE else 1.0
    _rot_about(rv_b[0] / db, rv_b[1] / db, rv_b[2] / db, tb, Rb)
    tr = 0.0  # trace(Ra^T Rb)
    for i in range(3):
        for j in range(3):
            tr += Ra[i, j] * Rb[i, j]
    return np.degrees(np.arccos(min(1.0, max(-1.0, (tr - 1.0) / 2.0))))


@numba.njit(cache=True, error_model="numpy")
def _pick(score: np.ndarray, taken: np.ndarray) -> int:
    """The first not-taken index, replaced by any later one with a strictly smaller score (so a NaN
    score never wins over a number, ties go to the earlier start); -1 when all are taken."""
    pick = -1
    for s in range(score.shape[0]):
        if taken[s]:
            continue
        if pick < 0 or score[s] < score[pick]:
            pick = s
    return pick


@numba.njit(cache=True, error_model="numpy")
def _best_of_starts(
    starts: np.ndarray,
    priors_q: np.ndarray,
    qhs: np.ndarray,
    has_previous: bool,
    c: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    rv: np.ndarray,
    w: np.ndarray,
    cam: np.ndarray,
    distort: bool,
    step: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    r_px2: float,
    q_inv: np.ndarray,
    p_inv: np.ndarray,
    first: int,
    total: int,
    keep: int,
    temporal_weight: float,
    huber_k: float,
) -> tuple[np.ndarray, int, float, int]:
    """``_gauss_newton`` from S starts (S, 26) for ``first`` iterations each, the ``keep`` best by score
    (RMS px + temporal_weight * degrees from qhs' rotation / 10 when ``has_previous``) on to
    ``total``, the best of those returned: (pose (26,), iterations, RMS px, index of its start).

    priors_q: (S, 26) each start's Q-prior centre; qhs: (S, 26) the P term's pose (the previous
    frame's, or anything when p_inv is zero).  With keep 1 this is
    ``colorglove.runtime.tilt_search.solve_tilts`` in one compiled call.
    """
    n = starts.shape[0]
    nd = starts.shape[1]
    poses = np.empty((n, nd))
    its = np.zeros(n, np.int64)
    res = np.empty(n)
    score = np.empty(n)
    for s in range(n):
        q = starts[s].copy()
        q, it, rr = _gauss_newton(q, c, rest, axes, rv, w, cam, distort, step, lo, hi, r_px2, q_inv, p_inv,
                                  priors_q[s], qhs[s], first, huber_k)
        poses[s] = q
        its[s] = it
        res[s] = rr
        score[s] = rr
        if has_previous and temporal_weight > 0.0:
            score[s] += temporal_weight * _rotation_angle_deg(q[3:6], qhs[s, 3:6]) / 10.0
    taken = np.zeros(n, np.bool_)
    final = np.full(n, np.inf)
    for _ in range(min(max(keep, 1), n)):
        s = _pick(score, taken)
        taken[s] = True
        # A Gauss-Newton step depends only on the current pose, so going on from the screened pose
        # is the same as having run that start for ``total`` iterations (unless it had converged).
        if total > first and its[s] >= first:
            q = poses[s].copy()
            q, it, rr = _gauss_newton(q, c, rest, axes, rv, w, cam, distort, step, lo, hi, r_px2, q_inv, p_inv,
                                      priors_q[s], qhs[s], total - first, huber_k)
            poses[s] = q
            its[s] += it
            res[s] = rr
            if keep > 1:  # the choice among the finished ones, on their final fit
                score[s] = rr
                if has_previous and temporal_weight > 0.0:
                    score[s] += temporal_weight * _rotation_angle_deg(q[3:6], qhs[s, 3:6]) / 10.0
        final[s] = score[s]
    best = _pick(final, ~taken)
    return poses[best], its[best], res[best], best


@numba.njit(cache=True, error_model="numpy")
def _matrix_to_rotvec(R: np.ndarray, out: np.ndarray) -> None:
    """Axis-angle (3,) of rotation matrix R (3, 3), angle in [0, pi], into out (Shepperd's
    quaternion, then the angle; agrees with ``colorglove.runtime.rotations.matrix_to_rotvec`` to rounding)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = np.sqrt(tr + 1.0) * 2.0
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if w < 0.0:  # the short way round: angle in [0, pi]
        w, x, y, z = -w, -x, -y, -z
    n = np.sqrt(x * x + y * y + z * z)
    scale = 2.0 * np.arctan2(n, w) / n if n > _SMALL_ANGLE else 2.0 / w
    out[0], out[1], out[2] = x * scale, y * scale, z * scale


@numba.njit(cache=True, error_model="numpy")
def _tilted_poses(q: np.ndarray, palm: np.ndarray, tilts_rad: np.ndarray) -> np.ndarray:
    """(S, 26) poses q (26,) turned about the palm centre ``palm`` (3,) mm, hand frame, by the
    hand-frame rotation vectors (tx, ty, 0) of ``tilts_rad`` (S, 2) radians; fingers unchanged, a
    zero tilt gives q itself (``colorglove.runtime.tilt_search.tilted`` for each row)."""
    n = tilts_rad.shape[0]
    out = np.empty((n, q.shape[0]))
    R = np.empty((3, 3))
    Rt = np.empty((3, 3))
    R2 = np.empty((3, 3))
    rv = np.empty(3)
    theta = np.sqrt(q[3] * q[3] + q[4] * q[4] + q[5] * q[5])
    div = theta if theta > _SMALL_ANGLE else 1.0
    _rot_about(q[3] / div, q[4] / div, q[5] / div, theta, R)
    centre = np.empty(3)
    for i in range(3):
        centre[i] = q[i] + R[i, 0] * palm[0] + R[i, 1] * palm[1] + R[i, 2] * palm[2]
    for s in range(n):
        out[s] = q
        tx, ty = tilts_rad[s, 0], tilts_rad[s, 1]
        if tx == 0.0 and ty == 0.0:
            continue
        a = np.sqrt(tx * tx + ty * ty)
        _rot_about(tx / a, ty / a, 0.0, a, Rt)
        _matmul3(R, Rt, R2)
        _matrix_to_rotvec(R2, rv)
        for i in range(3):
            out[s, 3 + i] = rv[i]
            out[s, i] = centre[i] - (R2[i, 0] * palm[0] + R2[i, 1] * palm[1] + R2[i, 2] * palm[2])
    return out


def tilted_poses_fast(pose: np.ndarray, palm_centre: np.ndarray, tilts_deg: np.ndarray) -> np.ndarray:
    """Compiled ``tilt_search.tilted`` for several tilts: (S, 26) from ``pose`` (26,) camera frame,
    ``palm_centre`` (3,) mm hand frame and ``tilts_deg`` (S, 2) degrees about hand x, then y."""
    q = np.ascontiguousarray(pose, dtype=np.float64)
    if q.shape != (N_DOF,):
        raise InputError(f"pose must be ({N_DOF},), got shape {q.shape}")
    pc = np.ascontiguousarray(palm_centre, dtype=np.float64).ravel()
    tilts = np.ascontiguousarray(np.deg2rad(np.asarray(tilts_deg, dtype=np.float64)).reshape(-1, 2))
    return _tilted_poses(q, pc, tilts)


@numba.njit(cache=True, error_model="numpy")
def _fit_then_tilts(
    q_nn: np.ndarray,
    palm: np.ndarray,
    tilts_rad: np.ndarray,
    q_previous: np.ndarray,
    has_previous: bool,
    c: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    rv: np.ndarray,
    w: np.ndarray,
    cam: np.ndarray,
    distort: bool,
    step: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    r_px2: float,
    q_inv: np.ndarray,
    p_inv: np.ndarray,
    total: int,
    tilt_iterations: int,
    temporal_weight: float,
    huber_k: float,
) -> tuple[np.ndarray, int, float]:
    """The single solve from the blend q_nn (26,) (``total`` iterations), then ``_best_of_starts`` over
    the tilts ``tilts_rad`` (S, 2) of that fit about ``palm`` (3,), each with its Q prior on the same
    tilt of q_nn, ``tilt_iterations`` each: (pose (26,), iterations in all, RMS px).  Without a
    residual (no correspondence) or with tilt_iterations <= 0, the single solve's result."""
    nd = q_nn.shape[0]
    q = np.empty(nd)
    for a in range(nd):
        q[a] = min(max(q_nn[a], lo[a]), hi[a])
    qh = q_previous.copy() if has_previous else q.copy()
    q, it, rr = _gauss_newton(q, c, rest, axes, rv, w, cam, distort, step, lo, hi, r_px2, q_inv, p_inv, q_nn, qh,
                              total, huber_k)
    if not np.isfinite(rr) or tilt_iterations <= 0:
        return q, it, rr
    blends = _tilted_poses(q_nn, palm, tilts_rad)
    starts = _tilted_poses(q, palm, tilts_rad)
    n = starts.shape[0]
    qhs = np.empty((n, nd))
    for s in range(n):
        for a in range(nd):
            starts[s, a] = min(max(starts[s, a], lo[a]), hi[a])
            qhs[s, a] = q_previous[a] if has_previous else starts[s, a]
    pose, it2, rr2, _ = _best_of_starts(starts, blends, qhs, has_previous, c, rest, axes, rv, w, cam, distort, step,
                                        lo, hi, r_px2, q_inv, p_inv, tilt_iterations, tilt_iterations, 1,
                                        temporal_weight, huber_k)
    return pose, it + it2, rr2


@numba.njit(cache=True, error_model="numpy")
def _palm_cosine(q: np.ndarray, palm: np.ndarray) -> float:
    """|cos| of the angle between the palm normal (hand +z) of pose q (26,) and the line of sight to
    the palm centre ``palm`` (3,) mm, hand frame; NaN for a non-finite pose or a centre at the camera."""
    R = np.empty((3, 3))
    theta = np.sqrt(q[3] * q[3] + q[4] * q[4] + q[5] * q[5])
    div = theta if theta > _SMALL_ANGLE else 1.0
    _rot_about(q[3] / div, q[4] / div, q[5] / div, theta, R)
    c0 = q[0] + R[0, 0] * palm[0] + R[0, 1] * palm[1] + R[0, 2] * palm[2]
    c1 = q[1] + R[1, 0] * palm[0] + R[1, 1] * palm[1] + R[1, 2] * palm[2]
    c2 = q[2] + R[2, 0] * palm[0] + R[2, 1] * palm[1] + R[2, 2] * palm[2]
    norm = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    if not (np.isfinite(norm) and norm > 0.0):
        return np.nan
    return abs(R[0, 2] * c0 + R[1, 2] * c1 + R[2, 2] * c2) / norm


def palm_cosine_fast(pose: np.ndarray, palm_centre: np.ndarray) -> float:
    """Compiled ``colorglove.runtime.frontal.palm_cosine`` (scipy's rotation costs more than the tilt
    search's own glue): pose (26,) camera frame, palm_centre (3,) mm hand frame."""
    return float(_palm_cosine(np.ascontiguousarray(pose, dtype=np.float64),
                              np.ascontiguousarray(palm_centre, dtype=np.float64).ravel()))


@numba.njit(cache=True, error_model="numpy")
def _pixels_batch(
    q: np.ndarray,
    rest: np.ndarray,
    axes: np.ndarray,
    rv: np.ndarray,
    w: np.ndarray,
    cam: np.ndarray,
    distort: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Skinned points (N, M, 3) mm camera frame and their pixels (N, M, 2) for poses q (N, 26)."""
    n, m = q.shape[0], rv.shape[0]
    T = np.empty((N_PARTS, _N_ROWS, 4))
    scratch = np.empty((8, 3, 3))
    pts = np.empty((n, m, 3))
    px = np.empty((n, m, 2))
    for i in range(n):
        _bone_transforms(q[i], rest, axes, T, scratch)
        _skin(T, rv, w, pts[i])
        _project(pts[i], cam, distort, px[i])
    return pts, px


@numba.njit(cache=True, error_model="numpy")
def _transforms_batch(q: np.ndarray, rest: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """(N, 16, 3, 4) float64 transforms of poses q (N, 26)."""
    out = np.empty((q.shape[0], N_PARTS, _N_ROWS, 4))
    scratch = np.empty((8, 3, 3))
    for i in range(q.shape[0]):
        _bone_transforms(q[i], rest, axes, out[i], scratch)
    return out


@numba.njit(cache=True, error_model="numpy")
def _keypoints_batch(q: np.ndarray, rest: np.ndarray, axes: np.ndarray, out: np.ndarray) -> None:
    """colorglove.runtime.kinematics.forward_kinematics: keypoints out (N, 21, 3) float64 mm, camera frame,
    of poses q (N, 26).  rest: (21, 3) float64 mm rest keypoints, hand frame; axes: (5, 4, 3) unit axes.

    The joints are chained as in ``_finger_transforms`` (the hand frame's joint positions its
    part transforms pivot about), then moved by the global [Rg | t]: the palm's keypoints are
    their rest positions moved, each finger's next joint is the last one plus the posed segment.
    """
    scratch = np.empty((8, 3, 3))
    T = np.empty((N_PARTS, _N_ROWS, 4))
    Rg = scratch[4]
    D = scratch[5]
    joint = np.empty(3)
    for n in range(q.shape[0]):
        qn = q[n]
        _palm_transform(qn, T, Rg)
        t0, t1, t2 = qn[0], qn[1], qn[2]
        for i in range(3):  # the wrist: the hand frame's origin at rest
            out[n, 0, i] = Rg[i, 0] * rest[0, 0] + Rg[i, 1] * rest[0, 1] + Rg[i, 2] * rest[0, 2] + qn[i]
        for f in range(5):
            _finger_rotations(f, qn, axes, scratch)
            k0 = 1 + 4 * f
            for a in range(3):
                joint[a] = rest[k0, a]
            for s in range(4):
                k = k0 + s
                out[n, k, 0] = Rg[0, 0] * joint[0] + Rg[0, 1] * joint[1] + Rg[0, 2] * joint[2] + t0
                out[n, k, 1] = Rg[1, 0] * joint[0] + Rg[1, 1] * joint[1] + Rg[1, 2] * joint[2] + t1
                out[n, k, 2] = Rg[2, 0] * joint[0] + Rg[2, 1] * joint[1] + Rg[2, 2] * joint[2] + t2
                if s == 3:
                    break
                if s > 0:
                    _bend_segment(s, scratch)
                _advance_joint(D, rest, k, joint)


# --------------------------------------------------------------------------- Python surface


def _camera_params(camera: Camera) -> tuple[np.ndarray, bool]:
    """(9,) float64 fx fy cx cy k1 k2 p1 p2 k3 and whether distortion applies (as Camera.project)."""
    # plain Python lists: np.r_ and np.any cost ~40 us here, more than a whole IK iteration
    dist = np.asarray(camera.distortion, dtype=np.float64).ravel()[:5].tolist()
    dist += [0.0] * (5 - len(dist))
    cam = np.array([camera.fx, camera.fy, camera.cx, camera.cy, *dist], dtype=np.float64)
    return cam, any(d != 0.0 for d in dist)


def _skeleton_arrays(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    rest = np.ascontiguousarray(skeleton.rest_keypoints, dtype=np.float64)
    axes = np.ascontiguousarray(skeleton.axes, dtype=np.float64)
    return rest, axes


def _mesh_arrays(
    rest_vertices: np.ndarray, weights: np.ndarray, ids: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous float64 (M, 3) vertices and (M, 16) weights (rows ``ids`` only, when given)."""
    rv = np.asarray(rest_vertices)
    w = np.asarray(weights)
    if rv.ndim != 2 or rv.shape[1] != 3 or w.shape != (rv.shape[0], N_PARTS):
        raise InputError(
            f"expected rest_vertices (V, 3) and weights (V, {N_PARTS}), got {rv.shape} and {w.shape}"
        )
    if ids is not None:
        if ids.size and (ids.min() < 0 or ids.max() >= rv.shape[0]):
            raise InputError(f"vertex_ids must lie in 0..{rv.shape[0] - 1}, got {ids.min()}..{ids.max()}")
        rv, w = rv[ids], w[ids]
    # rounded to float32 first, as colorglove.runtime.hand.skin does, then blended in float64
    if rv.dtype != np.float32:
        rv = rv.astype(np.float32)
    if w.dtype != np.float32:
        w = w.astype(np.float32)
    return rv.astype(np.float64), w.astype(np.float64)


def _poses(q: np.ndarray, name: str) -> tuple[np.ndarray, bool]:
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q2 = np.ascontiguousarray(q[None] if single else q)
    if q2.ndim != 2 or q2.shape[1] != N_DOF:
        raise InputError(f"{name} must be ({N_DOF},) or (N, {N_DOF}), got shape {q.shape}")
    return q2, single


def _inverse_variances(var: np.ndarray, name: str) -> np.ndarray:
    """(26,) float64 1 / var of a Priors diagonal (a scalar is broadcast)."""
    v = np.asarray(var, dtype=np.float64)
    if v.shape != (N_DOF,):
        if v.ndim != 0:
            raise InputError(f"priors.{name} must be ({N_DOF},) variances, got shape {v.shape}")
        v = np.full(N_DOF, float(v))
    return 1.0 / v


def bone_transforms_fast(q: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Compiled colorglove.runtime.hand.bone_transforms: poses q (N, 26) or (26,) -> (N, 16, 4, 4) or (16, 4, 4) float64.

    Maps rest-pose points of each part (mm, hand frame) to posed points (mm, camera frame).
    """
    q2, single = _poses(q, "q")
    rest, axes = _skeleton_arrays(skeleton)
    top = _transforms_batch(q2, rest, axes)
    out = np.zeros((q2.shape[0], N_PARTS, 4, 4))
    out[:, :, :3, :] = top
    out[:, :, 3, 3] = 1.0
    return out[0] if single else out


def skin_fast(
    q: np.ndarray, rest_vertices: np.ndarray, weights: np.ndarray, skeleton: Skeleton
) -> np.ndarray:
    """Compiled colorglove.runtime.hand.skin(rest_vertices, weights, bone_transforms(q, skeleton)).

    q: (N, 26) or (26,) poses.  rest_vertices: (M, 3) mm hand frame and
    weights (M, 16) of the few chosen vertices (any M; the solver uses <= 40).
    Returns (N, M, 3) float32 mm, camera frame ((M, 3) for one pose).
    """
    q2, single = _poses(q, "q")
    rest, axes = _skeleton_arrays(skeleton)
    rv, w = _mesh_arrays(rest_vertices, weights)
    cam, distort = _camera_params(Camera.default())
    pts, _ = _pixels_batch(q2, rest, axes, rv, w, cam, distort)
    pts = pts.astype(np.float32)
    return pts[0] if single else pts


def project_vertices_fast(
    q: np.ndarray, rest_vertices: np.ndarray, weights: np.ndarray, skeleton: Skeleton, camera: Camera
) -> np.ndarray:
    """Compiled colorglove.runtime.ik.project_vertices: pixels (N, M, 2) float64 of M rest vertices at poses q (N, 26)."""
    q2, _ = _poses(q, "q")
    rest, axes = _skeleton_arrays(skeleton)
    rv, w = _mesh_arrays(rest_vertices, weights)
    cam, distort = _camera_params(camera)
    return _pixels_batch(q2, rest, axes, rv, w, cam, distort)[1]


def forward_kinematics_fast(q: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Compiled colorglove.runtime.kinematics.forward_kinematics: keypoints of poses q (N, 26) or (26,)
    -> (N, 21, 3) or (21, 3) float64 mm, camera frame, MediaPipe keypoint order.

    Agrees with the numpy reference to ~1e-13 mm (the global rotation is the same Rodrigues
    formula written another way; tests/runtime/test_pose_fast.py checks 1e-9).
    """
    q2, single = _poses(q, "q")
    rest, axes = _skeleton_arrays(skeleton)
    out = np.empty((q2.shape[0], rest.shape[0], 3))
    _keypoints_batch(q2, rest, axes, out)
    return out[0] if single else out


def project_points_fast(points: np.ndarray, camera: Camera) -> np.ndarray:
    """Compiled ``Camera.project``: points (M, 3) mm camera frame -> (M, 2) float64 pixels (OpenCV convention),
    distortion applied when the camera has any."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must be (M, 3) mm, got shape {p.shape}")
    cam, distort = _camera_params(camera)
    out = np.empty((p.shape[0], 2))
    _project(p, cam, distort, out)
    return out


def _correspondence_arrays(
    vertex_ids: np.ndarray, targets_px: np.ndarray, rest_vertices: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Checked (M, 2) float64 targets, px, and the M corresponded vertices' (M, 3) rest positions and (M, 16) weights."""
    vids = np.asarray(vertex_ids, dtype=np.int64).ravel()
    c = np.ascontiguousarray(targets_px, dtype=np.float64)
    if c.size == 0 and vids.size == 0:
        c = np.zeros((0, 2))
    if c.shape != (vids.size, 2):
        raise InputError(
            f"targets_px must be ({vids.size}, 2) for {vids.size} vertex ids, got shape {np.shape(targets_px)}"
        )
    rv, w = _mesh_arrays(rest_vertices, weights, vids)
    return c, rv, w


def solve_fast(
    q_init: np.ndarray,
    vertex_ids: np.ndarray,
    targets_px: np.ndarray,
    *,
    rest_vertices: np.ndarray,
    weights: np.ndarray,
    skeleton: Skeleton,
    camera: Camera,
    priors: Priors,
    q_prior: np.ndarray,
    q_previous: np.ndarray | None = None,
    iterations: int = SCHEMA["track"]["ik_iterations"].default,
) -> IKResult:
    """Gauss-Newton IK from ``q_init``: ``colorglove.runtime.ik.solve`` compiled, same arguments and result.

    q_init: (26,) pose.  vertex_ids: (M,) mesh vertex indices; targets_px:
    (M, 2) their observed pixels (OpenCV convention).  rest_vertices (V, 3)
    mm hand frame and weights (V, 16) of the whole mesh.  q_prior: (26,)
    blended pose (Q term); q_previous: (26,) last frame's pose or None (P
    term off).  Returns IKResult(pose (26,) float64, RMS residual px (NaN
    without correspondences), iterations run).
    """
    q = np.asarray(q_init, dtype=np.float64)
    if q.shape != (N_DOF,):
        raise InputError(f"q_init must be ({N_DOF},), got shape {q.shape}")
    q = np.minimum(np.maximum(q, LOWER_LIMITS), UPPER_LIMITS)  # np.clip; a fresh array, updated in place
    c, rv, w = _correspondence_arrays(vertex_ids, targets_px, rest_vertices, weights)
    qp = np.ascontiguousarray(q_prior, dtype=np.float64).ravel()
    if qp.shape != (N_DOF,):
        raise InputError(f"q_prior must be ({N_DOF},), got shape {np.shape(q_prior)}")
    q_inv = _inverse_variances(priors.q_var, "q_var")
    if q_previous is not None:
        qh = np.ascontiguousarray(q_previous, dtype=np.float64).ravel()
        if qh.shape != (N_DOF,):
            raise InputError(f"q_previous must be ({N_DOF},) or None, got shape {np.shape(q_previous)}")
        p_inv = _inverse_variances(priors.p_var, "p_var")
    else:
        qh, p_inv = q.copy(), np.zeros(N_DOF)
    rest, axes = _skeleton_arrays(skeleton)
    cam, distort = _camera_params(camera)
    q, it, residual = _gauss_newton(
        q,
        c,
        rest,
        axes,
        rv,
        w,
        cam,
        distort,
        _STEP,
        LOWER_LIMITS,
        UPPER_LIMITS,
        float(priors.r_px2),
        q_inv,
        p_inv,
        qp,
        qh,
        int(iterations),
        HUBER_K,
    )
    return IKResult(q, float(residual), int(it))



def solve_starts_fast(
    starts: np.ndarray,
    vertex_ids: np.ndarray,
    targets_px: np.ndarray,
    *,
    rest_vertices: np.ndarray,
    weights: np.ndarray,
    skeleton: Skeleton,
    camera: Camera,
    priors: Priors,
    q_previous: np.ndarray | None = None,
    iterations: int = SCHEMA["track"]["ik_iterations"].default,
    start_iterations: int | None = None,
    keep: int = 1,
    temporal_weight: float = 0.0,
    priors_q: np.ndarray | None = None,
) -> tuple[IKResult, int]:
    """The best of several IK starts in one compiled call (the tilt search's solver, issue 19).

    starts: (S, 26) poses; each start is also its own Q-prior centre (``solve_fast`` with
    ``q_init = q_prior = starts[s]``) unless ``priors_q`` (S, 26) gives the centres.  Every start runs ``start_iterations`` (default: all
    ``iterations``) Gauss-Newton steps; the ``keep`` with the smallest score (RMS reprojection,
    px, plus ``temporal_weight`` px per 10 degrees of rotation from ``q_previous``, when given)
    go on to ``iterations`` and the best of those, by the same score, is returned with the index
    of its start.  Other arguments as ``solve_fast``.  With ``keep`` 1 the result is, start for
    start, what ``solve_fast`` called once per start and once more for the chosen one gives
    (``colorglove.runtime.tilt_search.solve_tilts``): only the Python between the calls is gone.
    """
    q0 = np.ascontiguousarray(starts, dtype=np.float64)
    if q0.ndim != 2 or q0.shape[1] != N_DOF or q0.shape[0] == 0:
        raise InputError(f"starts must be (S, {N_DOF}) with S >= 1, got shape {q0.shape}")
    if keep < 1:
        raise InputError(f"keep must be at least 1, got {keep}")
    centres = q0 if priors_q is None else np.ascontiguousarray(priors_q, dtype=np.float64)
    if centres.shape != q0.shape:
        raise InputError(f"priors_q must be {q0.shape} like the starts, got shape {centres.shape}")
    c, rv, w = _correspondence_arrays(vertex_ids, targets_px, rest_vertices, weights)
    init = np.minimum(np.maximum(q0, LOWER_LIMITS), UPPER_LIMITS)  # as solve_fast clips q_init (not the prior)
    q_inv = _inverse_variances(priors.q_var, "q_var")
    if q_previous is not None:
        qh = np.ascontiguousarray(q_previous, dtype=np.float64).ravel()
        if qh.shape != (N_DOF,):
            raise InputError(f"q_previous must be ({N_DOF},) or None, got shape {np.shape(q_previous)}")
        qhs, p_inv = np.ascontiguousarray(np.broadcast_to(qh, q0.shape)), _inverse_variances(priors.p_var, "p_var")
    else:
        qhs, p_inv = init.copy(), np.zeros(N_DOF)  # what solve_fast passes without a previous pose
    total = int(iterations)
    first = total if start_iterations is None else max(1, min(int(start_iterations), total)) if total > 0 else 0
    rest, axes = _skeleton_arrays(skeleton)
    cam, distort = _camera_params(camera)
    q, it, residual, chosen = _best_of_starts(
        init, centres, qhs, q_previous is not None, c, rest, axes, rv, w, cam, distort, _STEP, LOWER_LIMITS,
        UPPER_LIMITS, float(priors.r_px2), q_inv, p_inv, first, total, int(keep), float(temporal_weight), HUBER_K,
    )
    return IKResult(q, float(residual), int(it)), int(chosen)



def solve_from_fit_fast(
    pose_nn: np.ndarray,
    palm_centre: np.ndarray,
    tilts_deg: np.ndarray,
    vertex_ids: np.ndarray,
    targets_px: np.ndarray,
    *,
    rest_vertices: np.ndarray,
    weights: np.ndarray,
    skeleton: Skeleton,
    camera: Camera,
    priors: Priors,
    q_previous: np.ndarray | None = None,
    iterations: int = SCHEMA["track"]["ik_iterations"].default,
    tilt_iterations: int = 1,
    temporal_weight: float = 0.0,
) -> IKResult:
    """The tilt search from the blend's fit in one compiled call (``tilt_search.solve_tilts_fast`` with
    ``from_fit``): ``solve_fast`` from ``pose_nn`` (26,), then the tilts ``tilts_deg`` (S, 2) degrees
    (hand x, then y, about ``palm_centre`` (3,) mm, hand frame) of its result, each with the Q prior
    on the same tilt of the blend, ``tilt_iterations`` Gauss-Newton steps each; the smallest RMS
    px plus ``temporal_weight`` px per 10 degrees from ``q_previous`` wins (the first tilt on ties).
    Other arguments as ``solve_fast``; ``IKResult.iterations`` counts both phases.
    """
    q = np.ascontiguousarray(pose_nn, dtype=np.float64)
    if q.shape != (N_DOF,):
        raise InputError(f"pose_nn must be ({N_DOF},), got shape {q.shape}")
    c, rv, w = _correspondence_arrays(vertex_ids, targets_px, rest_vertices, weights)
    q_inv = _inverse_variances(priors.q_var, "q_var")
    if q_previous is not None:
        qh = np.ascontiguousarray(q_previous, dtype=np.float64).ravel()
        if qh.shape != (N_DOF,):
            raise InputError(f"q_previous must be ({N_DOF},) or None, got shape {np.shape(q_previous)}")
        p_inv = _inverse_variances(priors.p_var, "p_var")
    else:
        qh, p_inv = np.zeros(N_DOF), np.zeros(N_DOF)
    tilts = np.ascontiguousarray(np.deg2rad(np.asarray(tilts_deg, dtype=np.float64)).reshape(-1, 2))
    pc = np.ascontiguousarray(palm_centre, dtype=np.float64).ravel()
    rest, axes = _skeleton_arrays(skeleton)
    cam, distort = _camera_params(camera)
    pose, it, residual = _fit_then_tilts(
        q, pc, tilts, qh, q_previous is not None, c, rest, axes, rv, w, cam, distort, _STEP, LOWER_LIMITS,
        UPPER_LIMITS, float(priors.r_px2), q_inv, p_inv, int(iterations), int(tilt_iterations),
        float(temporal_weight), HUBER_K,
    )
    return IKResult(pose, float(residual), int(it))


def warm_up(tilt_search: bool = True) -> None:
    """Compile (or load from numba's cache) every kernel with a tiny problem: call once at start-up.

    tilt_search: also the tilt search's kernels (``colorglove.runtime.tilt_search``); a tracker
    with the search off leaves them out, because their machine code alone holds about 10 MB
    resident (the search, turned on later, loads them on its first frame)."""
    from colorglove.runtime.hand import default_skeleton

    sk = default_skeleton()
    rv = np.array([[0.0, 50.0, 0.0], [10.0, 120.0, 0.0]], np.float32)
    w = np.zeros((2, N_PARTS), np.float32)
    w[0, 0] = 1.0
    w[1, 7] = 1.0
    q = np.zeros(N_DOF)
    q[2] = 500.0
    targets = project_vertices_fast(q, rv, w, sk, Camera.default())[0]
    solve_fast(
        q,
        np.arange(2),
        targets,
        rest_vertices=rv,
        weights=w,
        skeleton=sk,
        camera=Camera.default(),
        priors=Priors.default(),
        q_prior=q,
        iterations=1,
    )
    palm_cosine_fast(q, np.zeros(3))
    bone_transforms_fast(q, sk)
    project_points_fast(forward_kinematics_fast(q, sk), Camera.default())
    if not tilt_search:
        return
    solve_starts_fast(
        np.stack([q, q]), np.arange(2), targets, rest_vertices=rv, weights=w, skeleton=sk, camera=Camera.default(),
        priors=Priors.default(), q_previous=q, iterations=2, start_iterations=1, keep=2, temporal_weight=1.0,
    )
    tilted_poses_fast(q, np.zeros(3), np.array([[0.0, 0.0], [1.0, -1.0]]))
    solve_from_fit_fast(
        q, np.zeros(3), np.array([[0.0, 0.0], [1.0, -1.0]]), np.arange(2), targets, rest_vertices=rv, weights=w,
        skeleton=sk, camera=Camera.default(), priors=Priors.default(), q_previous=q, iterations=1,
        tilt_iterations=1, temporal_weight=1.0,
    )
