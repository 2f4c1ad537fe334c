"""Inverse kinematics on patch-centroid correspondences (docs/method.md section 7).

Minimizes, over the 26-DOF pose q,

    ||f(q) - c||^2_R  +  ||q - qp||^2_Q  (+ ||q - qh||^2_P)

where f projects the corresponded mesh vertices through the camera, c are
the observed patch centroids (pixels), qp is the blended database pose (the
prior) and qh the previous frame's pose (the temporal term).  Gauss-Newton:

    dq = (J^T R^-1 J + Q^-1 + P^-1)^-1 (J^T R^-1 (c - f) + Q^-1 (qp - q) + P^-1 (qh - q))

with a numeric Jacobian from one batched forward-kinematics call per
iteration (27 poses, only the corresponded vertices skinned: docs/speed-notes.md
measured this as the fastest numpy option), Huber weights on the image
residuals so that a mismatched patch cannot drag the hand, and projection
onto the joint limits after every step.  Rotations are axis-angle vectors;
steps are small, so their differences are taken component-wise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from colorglove.runtime.camera import Camera
from colorglove.runtime.config import SCHEMA
from colorglove.runtime.hand import LOWER_LIMITS, N_DOF, UPPER_LIMITS, Skeleton, bone_transforms, skin

#: Finite-difference steps: 0.05 mm for translation, 1e-3 rad for angles.
_STEP = np.r_[np.full(3, 0.05), np.full(N_DOF - 3, 1e-3)]
#: Huber threshold in units of the residual's standard deviation.
HUBER_K = 2.0


@dataclass(frozen=True)
class Priors:
    """The covariances of docs/method.md section 7, as diagonals (variances).

    r_px2: variance of a centroid observation, pixels^2 (R = r_px2 * I).
    q_var: (26,) variances of the blended pose about the truth (Q), mm^2 / rad^2.
    p_var: (26,) variances of the pose between frames (P), mm^2 / rad^2.
    """

    r_px2: float
    q_var: np.ndarray
    p_var: np.ndarray

    @classmethod
    def default(cls) -> Priors:
        """Hand-set values used until `learn-priors` has measured them on a training clip:
        3 px centroid noise; blended pose off by ~30 mm in position, ~15 degrees in rotation and
        ~15 degrees per finger angle; frame-to-frame motion ~10 mm and ~8 degrees."""
        q = np.r_[np.full(3, 30.0**2), np.full(3, np.deg2rad(15) ** 2), np.full(20, np.deg2rad(15) ** 2)]
        p = np.r_[np.full(3, 10.0**2), np.full(3, np.deg2rad(8) ** 2), np.full(20, np.deg2rad(8) ** 2)]
        return cls(9.0, q, p)


@dataclass
class IKResult:
    pose: np.ndarray  # (26,)
    residual_px: float  # RMS reprojection residual of the correspondences after the fit
    iterations: int


def project_vertices(
    q: np.ndarray, rest_vertices: np.ndarray, weights: np.ndarray, skeleton: Skeleton, camera: Camera
) -> np.ndarray:
    """Pixels (N, M, 2) of M chosen rest vertices (M, 3) skinned at poses q (N, 26)."""
    v = skin(rest_vertices, weights, bone_transforms(q, skeleton))
    return camera.project(v.astype(np.float64))


def solve(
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
    """Gauss-Newton IK from ``q_init``.

    vertex_ids: (M,) mesh vertex indices; targets_px: (M, 2) their observed
    pixels (OpenCV convention).  q_prior: (26,) blended pose (Q term);
    q_previous: (26,) last frame's pose or None (P term off).
    """
    q = np.clip(np.asarray(q_init, dtype=np.float64).copy(), LOWER_LIMITS, UPPER_LIMITS)
    vids = np.asarray(vertex_ids, dtype=np.int64)
    c = np.asarray(targets_px, dtype=np.float64)
    rv, w = rest_vertices[vids], weights[vids]
    q_inv = 1.0 / priors.q_var
    p_inv = 1.0 / priors.p_var if q_previous is not None else np.zeros(N_DOF)
    qh = q_previous if q_previous is not None else q
    sigma = np.sqrt(priors.r_px2)
    residual = np.nan
    it = 0
    for it in range(1, iterations + 1):  # noqa: B007 - `it`, the iterations run, is returned
        if len(vids) == 0:
            break
        batch = np.repeat(q[None], N_DOF + 1, axis=0)
        batch[1:] += np.diag(_STEP)
        f = project_vertices(batch, rv, w, skeleton, camera)  # (27, M, 2)
        r = (c - f[0]).ravel()  # (2M,)
        J = ((f[1:] - f[0]) / _STEP[:, None, None]).reshape(N_DOF, -1).T  # (2M, 26)
        # Huber weights per correspondence (both coordinates share one weight)
        e = np.linalg.norm((c - f[0]), axis=1) / sigma
        hub = np.where(e <= HUBER_K, 1.0, HUBER_K / np.maximum(e, 1e-12))
        wr = np.repeat(hub, 2) / priors.r_px2
        H = J.T @ (J * wr[:, None]) + np.diag(q_inv + p_inv)
        g = J.T @ (wr * r) + q_inv * (q_prior - q) + p_inv * (qh - q)
        dq = np.linalg.solve(H + 1e-9 * np.eye(N_DOF), g)
        q = np.clip(q + dq, LOWER_LIMITS, UPPER_LIMITS)
        if np.abs(dq[3:]).max() < 1e-5 and np.abs(dq[:3]).max() < 1e-2:
            break
    if len(vids):
        f = project_vertices(q[None], rv, w, skeleton, camera)[0]
        residual = float(np.sqrt(np.mean(np.sum((c - f) ** 2, axis=1))))
    return IKResult(q, residual, it)
