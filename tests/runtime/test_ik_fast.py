"""The compiled IK (colorglove.runtime.ik_fast) against the numpy reference (colorglove.runtime.ik, colorglove.runtime.hand).

A synthetic skinned point set (points along the default skeleton's bones,
each weighted on one or two parts) stands in for the glove mesh: the
kinematics and skinning only see vertices and weights.

colorglove.runtime.hand.skin rounds transforms and vertices to float32, and that
rounding alone moves colorglove.runtime.ik.solve by ~1e-4 rad after 10 iterations (the
numeric Jacobian differences a few float32 ulps); ik_fast blends in float64.
So the exact equality (1e-6 rad / 1e-4 mm) is checked against colorglove.runtime.ik.solve
with its skinning patched to float64, and against the shipped float32 solver
the fast one must reach an objective no worse and a pose close by.
"""

from __future__ import annotations

import numpy as np
import pytest

import colorglove.runtime.ik as ik
from colorglove.runtime.camera import Camera
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import (
    LOWER_LIMITS,
    N_DOF,
    N_PARTS,
    UPPER_LIMITS,
    bone_transforms,
    default_skeleton,
    finger_keypoints,
    skin,
)
from colorglove.runtime.ik import Priors
from colorglove.runtime.ik_fast import bone_transforms_fast, project_vertices_fast, skin_fast, solve_fast

N_VERTICES = 300  # synthetic mesh size
N_CORR = 20  # correspondences per IK problem, as in a tracked frame


@pytest.fixture(scope="module")
def skeleton():
    return default_skeleton(1.05)


@pytest.fixture(scope="module")
def mesh(skeleton):
    """(rest_vertices (V, 3) float32 mm hand frame, weights (V, 16) float32): points along the bones.

    Each point lies on a random segment (or the palm), a few mm off it, and is
    weighted on its own part and, near the proximal joint, partly on the parent.
    """
    rng = np.random.default_rng(7)
    kp = skeleton.rest_keypoints
    v = np.empty((N_VERTICES, 3))
    w = np.zeros((N_VERTICES, N_PARTS))
    for i in range(N_VERTICES):
        part = int(rng.integers(0, N_PARTS))
        if part == 0:
            v[i] = kp[[0, 5, 9, 13, 17]].mean(0) + rng.normal(0, 20, 3)
            w[i, 0] = 1.0
            continue
        f, s = divmod(part - 1, 3)
        a, b = finger_keypoints(f)[s], finger_keypoints(f)[s + 1]
        t = rng.uniform(0, 1)
        v[i] = kp[a] + t * (kp[b] - kp[a]) + rng.normal(0, 4, 3)
        parent = 0 if s == 0 else part - 1
        share = max(0.0, 0.5 - t) if rng.uniform() < 0.6 else 0.0
        w[i, part] += 1.0 - share
        w[i, parent] += share
    return v.astype(np.float32), w.astype(np.float32)


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 26) poses within the joint limits, 300-450 mm in front of the camera."""
    q = np.zeros((n, N_DOF))
    q[:, :3] = rng.normal([0.0, 0.0, 380.0], [30.0, 30.0, 25.0], (n, 3))
    q[:, 3:6] = rng.normal(0.0, 1.0, (n, 3))
    q[:, 6:] = rng.uniform(LOWER_LIMITS[6:], UPPER_LIMITS[6:], (n, 20))
    return q


def _skin64(rest_vertices, weights, transforms):
    """colorglove.runtime.hand.skin in float64 (inputs rounded to float32 first, like ik_fast)."""
    v = np.asarray(rest_vertices, np.float32).astype(np.float64)
    w = np.asarray(weights, np.float32).astype(np.float64)
    T = np.asarray(transforms, np.float64)
    single = T.ndim == 3
    T = T[None] if single else T
    M = (w @ T[:, :, :3, :].reshape(T.shape[0], N_PARTS, 12)).reshape(T.shape[0], -1, 3, 4)
    out = np.einsum("nvij,vj->nvi", M[..., :3], v) + M[..., 3]
    return out[0] if single else out


def _distorted_camera() -> Camera:
    c = Camera.default()
    return Camera(
        c.width,
        c.height,
        c.fx,
        c.fy * 1.01,
        c.cx + 3.0,
        c.cy - 2.0,
        np.array([-0.12, 0.05, 1e-3, -5e-4, -0.01]),
    )


def _problems(skeleton, mesh, n: int, seed: int):
    """Seeded IK problems: (q_init, vertex_ids, targets_px, q_prior, q_previous or None, camera)."""
    rng = np.random.default_rng(seed)
    rv, w = mesh
    out = []
    for i, qt in enumerate(_random_poses(rng, n)):
        cam = _distorted_camera() if i % 3 == 2 else Camera.default()
        vids = rng.choice(N_VERTICES, N_CORR, replace=False)
        c = ik.project_vertices(qt[None], rv[vids], w[vids], skeleton, cam)[0] + rng.normal(
            0, 1.5, (N_CORR, 2)
        )
        if i % 4 == 1:
            c[:2] += rng.normal(0, 40, (2, 2))  # two mismatched patches: the Huber weights must act
        q0 = qt + np.r_[rng.normal(0, 8, 3), rng.normal(0, 0.08, 23)]
        if i % 5 == 3:
            q0[6:] += 0.6  # start beyond the joint limits: the clipping must act
        prev = qt + rng.normal(0, 0.02, N_DOF) if i % 2 else None
        out.append((q0, vids, c, qt + rng.normal(0, 0.05, N_DOF), prev, cam))
    return out


def _kwargs(skeleton, mesh, q_prior, q_previous, camera, iterations=10):
    return dict(
        rest_vertices=mesh[0],
        weights=mesh[1],
        skeleton=skeleton,
        camera=camera,
        priors=Priors.default(),
        q_prior=q_prior,
        q_previous=q_previous,
        iterations=iterations,
    )


def _objective(q, vids, c, skeleton, mesh, q_prior, q_previous, camera) -> float:
    """The Huber objective whose IRLS Gauss-Newton colorglove.runtime.ik runs, in float64 (dimensionless)."""
    pri = Priors.default()
    pts = _skin64(mesh[0][vids], mesh[1][vids], bone_transforms(q, skeleton))
    e = np.linalg.norm(c - camera.project(pts), axis=1) / np.sqrt(pri.r_px2)
    k = ik.HUBER_K
    rho = np.where(e <= k, e**2, 2 * k * e - k**2)
    total = rho.sum() + np.sum((q - q_prior) ** 2 / pri.q_var)
    if q_previous is not None:
        total += np.sum((q - q_previous) ** 2 / pri.p_var)
    return float(total)


# --------------------------------------------------------------------------- kinematics and skinning


def test_bone_transforms_match_runtime_hand(skeleton):
    q = _random_poses(np.random.default_rng(0), 64)
    np.testing.assert_allclose(
        bone_transforms_fast(q, skeleton), bone_transforms(q, skeleton), rtol=0, atol=1e-9
    )
    assert bone_transforms_fast(q[0], skeleton).shape == (N_PARTS, 4, 4)


def test_skin_matches_runtime_hand(skeleton, mesh):
    q = _random_poses(np.random.default_rng(1), 64)
    q[0, 6:] = 0.0  # rest fingers
    q[1, 3:6] = 0.0  # no global rotation (the small-angle branch)
    ids = np.random.default_rng(2).choice(N_VERTICES, 40, replace=False)
    rv, w = mesh[0][ids], mesh[1][ids]
    got = skin_fast(q, rv, w, skeleton)
    T = bone_transforms(q, skeleton)
    assert got.dtype == np.float32 and got.shape == (64, 40, 3)
    # float32 like colorglove.runtime.hand.skin: within 1e-4 mm (a few float32 ulps at 400 mm)
    assert np.abs(got - skin(rv, w, T)).max() < 1e-4
    # and the float64 blend itself is exact
    pts = _skin64(rv, w, T)
    cam = _distorted_camera()
    np.testing.assert_allclose(
        project_vertices_fast(q, rv, w, skeleton, cam), cam.project(pts), rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(
        project_vertices_fast(q, rv, w, skeleton, Camera.default()),
        Camera.default().project(pts),
        rtol=0,
        atol=1e-9,
    )


def test_skin_rejects_bad_shapes(skeleton, mesh):
    with pytest.raises(
        InputError, match=r"rest_vertices \(V, 3\) and weights \(V, 16\).*\(5, 3\) and \(4, 16\)"
    ):
        skin_fast(np.zeros(N_DOF), np.zeros((5, 3)), np.zeros((4, 16)), skeleton)
    with pytest.raises(InputError, match=r"q must be .*got shape \(25,\)"):
        skin_fast(np.zeros(25), mesh[0], mesh[1], skeleton)


# --------------------------------------------------------------------------- the solver


def test_solve_fast_equals_solve_at_equal_precision(skeleton, mesh, monkeypatch):
    """Same algorithm: with colorglove.runtime.ik skinning in float64 the two solvers agree to rounding."""
    monkeypatch.setattr(ik, "skin", _skin64)
    for q0, vids, c, qp, prev, cam in _problems(skeleton, mesh, 16, seed=3):
        kw = _kwargs(skeleton, mesh, qp, prev, cam)
        a = ik.solve(q0, vids, c, **kw)
        b = solve_fast(q0, vids, c, **kw)
        assert a.iterations == b.iterations
        assert np.abs(a.pose[3:] - b.pose[3:]).max() < 1e-6  # rad
        assert np.abs(a.pose[:3] - b.pose[:3]).max() < 1e-4  # mm
        assert abs(a.residual_px - b.residual_px) < 1e-6
        assert np.all(b.pose >= LOWER_LIMITS) and np.all(b.pose <= UPPER_LIMITS)


def test_solve_fast_equals_the_plain_loop_bit_for_bit(skeleton, mesh, monkeypatch):
    """Issue 19's faster kernel (global steps reuse the fingers' transforms, sparse skinning and
    Gauss-Newton matrix) gives the very floats of the loop it replaced: every pose, residual and
    iteration count equal, with and without distortion, outliers, clipping and the P term."""
    from colorglove.runtime import ik_fast

    problems = _problems(skeleton, mesh, 24, seed=13)
    fast = [solve_fast(q0, vids, c, **_kwargs(skeleton, mesh, qp, prev, cam))
            for q0, vids, c, qp, prev, cam in problems]
    monkeypatch.setattr(ik_fast, "_gauss_newton", ik_fast._gauss_newton_plain)  # solve_fast looks it up per call
    for (q0, vids, c, qp, prev, cam), got in zip(problems, fast, strict=True):
        want = solve_fast(q0, vids, c, **_kwargs(skeleton, mesh, qp, prev, cam))
        np.testing.assert_array_equal(got.pose, want.pose)
        assert got.residual_px == want.residual_px and got.iterations == want.iterations
    assert len({r.iterations for r in fast}) > 1 or fast[0].iterations == 10  # not all trivially stopped


def test_solve_fast_no_worse_than_shipped_solve(skeleton, mesh):
    """Against the float32 solver: an objective no worse and a pose close by.

    Neither solver is an exact minimiser after 10 iterations (IRLS weights,
    clipping, float32 noise in the shipped Jacobian), so a single problem may
    end up to 1e-5 relative worse; on the median the float64 one is better.
    """
    rel = []
    for q0, vids, c, qp, prev, cam in _problems(skeleton, mesh, 12, seed=4):
        kw = _kwargs(skeleton, mesh, qp, prev, cam)
        a = ik.solve(q0, vids, c, **kw)
        b = solve_fast(q0, vids, c, **kw)
        oa = _objective(a.pose, vids, c, skeleton, mesh, qp, prev, cam)
        ob = _objective(b.pose, vids, c, skeleton, mesh, qp, prev, cam)
        start = _objective(np.clip(q0, LOWER_LIMITS, UPPER_LIMITS), vids, c, skeleton, mesh, qp, prev, cam)
        assert ob < start
        assert ob <= oa * (1 + 1e-5)
        rel.append((ob - oa) / oa)
        assert np.abs(a.pose[3:] - b.pose[3:]).max() < 5e-3  # rad
        assert np.abs(a.pose[:3] - b.pose[:3]).max() < 0.2  # mm
        assert abs(a.residual_px - b.residual_px) < 0.01
    assert np.median(rel) <= 0.0


def test_solve_fast_edge_cases_match(skeleton, mesh):
    q0, vids, c, qp, prev, cam = _problems(skeleton, mesh, 1, seed=5)[0]
    q0 = q0.copy()
    q0[6] = 3.0  # beyond the limit
    kw = _kwargs(skeleton, mesh, qp, prev, cam)
    # no correspondences: the clipped start, NaN residual, one (empty) iteration
    a = ik.solve(q0, np.zeros(0, np.int64), np.zeros((0, 2)), **kw)
    b = solve_fast(q0, np.zeros(0, np.int64), np.zeros((0, 2)), **kw)
    assert b.iterations == a.iterations == 1 and np.isnan(b.residual_px) and np.isnan(a.residual_px)
    np.testing.assert_array_equal(b.pose, a.pose)
    assert b.pose[6] == UPPER_LIMITS[6]
    # zero iterations: the clipped start and its residual
    a = ik.solve(q0, vids, c, **{**kw, "iterations": 0})
    b = solve_fast(q0, vids, c, **{**kw, "iterations": 0})
    assert b.iterations == a.iterations == 0
    np.testing.assert_array_equal(b.pose, a.pose)
    assert abs(a.residual_px - b.residual_px) < 1e-3


def test_solve_fast_rejects_bad_input(skeleton, mesh):
    q0, vids, c, qp, prev, cam = _problems(skeleton, mesh, 1, seed=6)[0]
    kw = _kwargs(skeleton, mesh, qp, prev, cam)
    with pytest.raises(InputError, match=r"targets_px must be \(20, 2\).*got shape \(19, 2\)"):
        solve_fast(q0, vids, c[:19], **kw)
    with pytest.raises(InputError, match=rf"vertex_ids must lie in 0..{N_VERTICES - 1}, got 0..{N_VERTICES}"):
        solve_fast(q0, np.r_[vids[:-2], 0, N_VERTICES], c, **kw)
    with pytest.raises(InputError, match=r"q_init must be \(26,\), got shape \(20,\)"):
        solve_fast(q0[:20], vids, c, **kw)
    with pytest.raises(InputError, match=r"q_previous must be \(26,\) or None, got shape \(3,\)"):
        solve_fast(q0, vids, c, **{**kw, "q_previous": np.zeros(3)})


def test_warm_up_compiles_every_kernel():
    from colorglove.runtime import ik_fast

    ik_fast.warm_up()
    for kernel in (ik_fast._gauss_newton, ik_fast._best_of_starts, ik_fast._pixels_batch, ik_fast._transforms_batch):
        assert kernel.signatures, f"{kernel.__name__} was not compiled"


def test_compiled_matrix_to_rotvec_matches_scipy_at_every_angle():
    """The tilt search's compiled conversion (Shepperd's quaternion) against scipy's, from tiny
    angles to a half turn, on every branch of the method."""
    from colorglove.runtime import ik_fast
    from colorglove.runtime.rotations import matrix_to_rotvec, rotvec_to_matrix

    rng = np.random.default_rng(21)
    axis = rng.normal(size=(400, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.r_[rng.uniform(0.0, np.pi - 1e-3, 380), np.full(10, 1e-9), np.full(10, np.pi - 1e-4)]
    R = rotvec_to_matrix(axis * angle[:, None])
    out = np.empty(3)
    for m, want in zip(R, matrix_to_rotvec(R), strict=True):
        ik_fast._matrix_to_rotvec(np.ascontiguousarray(m), out)
        np.testing.assert_allclose(out, want, rtol=0, atol=1e-9)
