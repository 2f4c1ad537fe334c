"""Fit the 26-DOF hand model to sequences of 3-D keypoints (inverse kinematics on points).

Readers turn recorded joint positions into ``(T, 21, 3)`` mm keypoints in
MediaPipe order; ``fit_sequence`` then finds, frame by frame, the pose within
the joint limits whose forward kinematics best matches them.

The solver is a projected Levenberg-Marquardt on the 26-vector: the
Jacobian of the global part is analytic (translation: identity; rotation:
a left-multiplied increment ``exp([w]) R``, so axis-angle never degenerates),
the finger columns are forward differences of one batched FK call.  Finger
angles are clipped to the limits after every step, and an angle held at a
limit by the gradient is frozen for that step (a simple active set).  Each
frame starts from the previous one (temporal continuity) with a small
penalty ``temporal_weight * (q - q_prev)`` on the finger angles; the first
frame, and any frame whose fit stays poor, (re)starts from a Kabsch fit of
the palm keypoints with several thumb guesses.

STB (Zhang et al. 2017) labels a palm centre instead of the wrist.  The
reader estimates the wrist by reflecting the middle MCP through the palm
centre (``WRIST_FROM_PALM_CENTRE``: the palm centre is taken to lie halfway
between the wrist and the middle MCP).  The STB palm is rigid, so this is a
point fixed in the hand frame, exactly what the model needs; its fitted
residual says nothing about real accuracy and ``stb_measured_mask`` leaves
it out of reports.  The sequence B1Counting is a left hand: the reader
mirrors it (negates camera x) so that the right-hand model fits it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np
import scipy.io

from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import (
    FINGER_SLICE,
    LOWER_LIMITS,
    N_DOF,
    N_KEYPOINTS,
    PALM_KEYPOINTS,
    ROTATION,
    TRANSLATION,
    UPPER_LIMITS,
    Finger,
    FingerDof,
    Keypoint,
    Skeleton,
    calibrate_bone_lengths,
    calibrate_scale,
    dof_index,
    finger_joints,
    hand_frames,
    matrix_to_rotvec,
    rotvec_to_matrix,
)

#: Wrist = palm centre + this * (palm centre - middle MCP), for STB (dimensionless).
WRIST_FROM_PALM_CENTRE = 1.0
#: STB joint index for each MediaPipe keypoint (STB: palm centre, then little, ring,
#: middle, index, thumb, each base -> tip).  MediaPipe 0 (wrist) has no STB joint.
_STB_FROM_MEDIAPIPE = np.array(
    [0, 17, 18, 19, 20, 13, 14, 15, 16, 9, 10, 11, 12, 5, 6, 7, 8, 1, 2, 3, 4], dtype=np.int64
)
#: Fits whose RMS keypoint residual exceeds this (mm) are retried from scratch.
RESTART_RMS_MM = 6.0
#: Thumb (CMC flex, CMC abd, MCP, IP) guesses, degrees, for a fresh start.
_THUMB_GUESSES_DEG = ((0, 0, 0, 0), (35, 40, 30, 30), (45, 15, 10, 10), (10, 50, 20, 40))


class Calibration(IntEnum):
    """How ``fit_sequence`` adapts the skeleton to the keypoints before fitting."""

    NONE = 0  # use the skeleton as given
    SCALE = 1  # one global scale (least squares on bone lengths)
    BONES = 2  # per-bone lengths and palm layout (calibrate_bone_lengths)


@dataclass(frozen=True)
class StbSequence:
    """An STB sequence in this project's conventions.

    keypoints: (T, 21, 3) float64 mm, camera frame (mirrored if ``mirrored``),
        MediaPipe order; keypoint 0 is the estimated wrist.
    palm_centre: (T, 3) float64 mm, the labelled palm centre, same frame.
    mirrored: True when camera x was negated to turn a left hand into a right one.
    """

    keypoints: np.ndarray
    palm_centre: np.ndarray
    mirrored: bool


@dataclass(frozen=True)
class FitResult:
    """poses (T, 26) float64 (see colorglove.runtime.hand); skeleton used; residuals_mm (T, 21) float64
    distances between fitted and given keypoints (NaN where a keypoint was missing)."""

    poses: np.ndarray
    skeleton: Skeleton
    residuals_mm: np.ndarray
    seconds: float = 0.0
    restarts: int = 0
    extras: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------
# Readers
# ---------------------------------------------------------------------------


def _is_left_hand(kp: np.ndarray) -> bool:
    """True when fingers flex towards -z of a right-hand frame built from the palm (a left hand)."""
    T = hand_frames(kp)
    z = T[:, :3, 2]
    tips = [Keypoint.INDEX_TIP, Keypoint.MIDDLE_TIP, Keypoint.RING_TIP, Keypoint.LITTLE_TIP]
    mcps = [Keypoint.INDEX_MCP, Keypoint.MIDDLE_MCP, Keypoint.RING_MCP, Keypoint.LITTLE_MCP]
    along = np.einsum("tkc,tc->tk", kp[:, tips] - kp[:, mcps], z)
    return bool(np.nanmedian(along) < 0)


def load_stb(path: str | Path, *, mirror: bool | None = None) -> StbSequence:
    """Read an STB label file (``handPara``, (3, 21, T) mm) into MediaPipe order.

    mirror: negate camera x (turning a left hand into a right one); None
    decides from the data (fingers must flex towards the palm side).
    """
    path = Path(path)
    try:
        raw = scipy.io.loadmat(str(path))["handPara"]
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"cannot read STB labels from {path}: {exc}") from exc
    if raw.ndim != 3 or raw.shape[:2] != (3, 21):
        raise InputError(f"{path}: handPara must be (3, 21, T), got shape {raw.shape}")
    stb = np.transpose(np.asarray(raw, dtype=np.float64), (2, 1, 0))  # (T, 21, 3)
    kp = stb[:, _STB_FROM_MEDIAPIPE].copy()
    palm = stb[:, 0].copy()
    kp[:, Keypoint.WRIST] = palm + WRIST_FROM_PALM_CENTRE * (palm - kp[:, Keypoint.MIDDLE_MCP])
    if mirror is None:
        mirror = _is_left_hand(kp)
    if mirror:
        kp[..., 0] *= -1.0
        palm[..., 0] *= -1.0
    return StbSequence(keypoints=kp, palm_centre=palm, mirrored=bool(mirror))


def read_stb(path: str | Path) -> np.ndarray:
    """STB labels as (T, 21, 3) float64 mm keypoints, MediaPipe order, wrist estimated (see module notes)."""
    return load_stb(path).keypoints


def stb_measured_mask() -> np.ndarray:
    """(21,) bool: keypoints STB actually labels (all but the estimated wrist)."""
    m = np.ones(N_KEYPOINTS, dtype=bool)
    m[Keypoint.WRIST] = False
    return m


def read_keypoints_array(path: str | Path) -> np.ndarray:
    """Keypoints (T, 21, 3) float64 mm from a ``.npy`` array or a JSON list of frames of 21 [x, y, z]."""
    path = Path(path)
    try:
        if path.suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        elif path.suffix == ".json":
            arr = np.asarray(json.loads(path.read_text()), dtype=np.float64)
        else:
            raise InputError(f"{path}: expected a .npy or .json keypoint file, got suffix {path.suffix!r}")
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read keypoints from {path}: {exc}") from exc
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (N_KEYPOINTS, 3):
        raise InputError(f"{path}: expected keypoints of shape (T, 21, 3), got {arr.shape}")
    return arr


# ---------------------------------------------------------------------------
# Solver
# ---------------------------------------------------------------------------


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (R (3, 3), t (3,)) minimising sum |R src_i + t - dst_i|^2 for points (K, 3)."""
    cs, cd = src.mean(0), dst.mean(0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    S = np.eye(3)
    S[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ S @ U.T
    return R, cd - R @ cs


def _skew(v: np.ndarray) -> np.ndarray:
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    return K


@dataclass
class _Problem:
    obs: np.ndarray  # (21, 3) mm camera frame, NaN rows missing
    mask: np.ndarray  # (21,) bool
    sk: Skeleton
    q_prev: np.ndarray | None  # (20,) finger angles of the last frame
    temporal_weight: float  # mm per radian
    lo: np.ndarray  # (20,) rad
    hi: np.ndarray


def _residual(pb: _Problem, t: np.ndarray, R: np.ndarray, qf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stacked residual (mm) and the hand-frame joints (21, 3)."""
    joints = finger_joints(qf[None], pb.sk)
    world = joints[0] @ R.T + t
    r = (world - pb.obs)[pb.mask].ravel()
    if pb.q_prev is not None and pb.temporal_weight > 0:
        r = np.concatenate([r, pb.temporal_weight * (qf - pb.q_prev)])
    return r, joints[0]


def _jacobian(pb: _Problem, t: np.ndarray, R: np.ndarray, qf: np.ndarray, joints: np.ndarray) -> np.ndarray:
    eps = 1e-6
    m = pb.mask
    n_pts = int(m.sum())
    rows = 3 * n_pts + (20 if (pb.q_prev is not None and pb.temporal_weight > 0) else 0)
    J = np.zeros((rows, N_DOF))
    J[: 3 * n_pts, 0:3] = np.tile(np.eye(3), (n_pts, 1))
    # d(exp([w]) R p)/dw at w=0 = -[R p]_x
    J[: 3 * n_pts, 3:6] = -_skew(joints[m] @ R.T).reshape(-1, 3)
    pert = qf[None] + eps * np.eye(20)
    jp = finger_joints(pert, pb.sk)
    d = (jp - joints[None]) / eps  # (20, 21, 3) hand frame
    J[: 3 * n_pts, 6:] = (d[:, m] @ R.T).reshape(20, -1).T
    if rows > 3 * n_pts:
        J[3 * n_pts :, 6:] = pb.temporal_weight * np.eye(20)
    return J


def _solve_frame(pb: _Problem, t: np.ndarray, R: np.ndarray, qf: np.ndarray, iterations: int):
    """Projected Levenberg-Marquardt from (t, R, qf); returns (t, R, qf, cost)."""
    qf = np.clip(qf, pb.lo, pb.hi)
    r, joints = _residual(pb, t, R, qf)
    cost = float(r @ r)
    mu = 1e-3
    for _ in range(iterations):
        J = _jacobian(pb, t, R, qf, joints)
        g = J.T @ r
        A = J.T @ J
        # Active set: finger angles pinned at a limit by the gradient do not move this step.
        free = np.ones(N_DOF, dtype=bool)
        free[6:] = ~(((qf <= pb.lo + 1e-9) & (g[6:] > 0)) | ((qf >= pb.hi - 1e-9) & (g[6:] < 0)))
        Af, gf = A[np.ix_(free, free)], g[free]
        improved = False
        for _ in range(8):
            H = Af + mu * (np.diag(np.diag(Af)) + np.eye(Af.shape[0]))
            step = np.zeros(N_DOF)
            step[free] = -np.linalg.solve(H, gf)
            t_n = t + step[:3]
            R_n = rotvec_to_matrix(step[3:6]) @ R
            q_n = np.clip(qf + step[6:], pb.lo, pb.hi)
            r_n, joints_n = _residual(pb, t_n, R_n, q_n)
            c_n = float(r_n @ r_n)
            if c_n < cost:
                improved = True
                mu = max(mu / 3.0, 1e-9)
                break
            mu *= 4.0
        if not improved:
            break
        rel = (cost - c_n) / max(cost, 1e-12)
        t, R, qf, r, joints, cost = t_n, R_n, q_n, r_n, joints_n, c_n
        if rel < 1e-7 or cost < 1e-14:
            break
    return t, R, qf, cost


def _fresh_starts(pb: _Problem) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    palm = [int(k) for k in PALM_KEYPOINTS if pb.mask[k]]
    if len(palm) < 3:
        raise InputError(f"need at least 3 of the palm keypoints {list(map(int, PALM_KEYPOINTS))}, got {palm}")
    R, t = kabsch(pb.sk.rest_keypoints[palm], pb.obs[palm])
    starts = []
    for guess in _THUMB_GUESSES_DEG:
        qf = np.zeros(20)
        for dof, a in zip(FingerDof, guess, strict=True):
            qf[dof_index(Finger.THUMB, dof) - 6] = np.deg2rad(a)
        starts.append((t.copy(), R.copy(), qf))
    return starts


def _calibrated(keypoints: np.ndarray, skeleton: Skeleton, calibrate: bool | Calibration) -> Skeleton:
    mode = Calibration.BONES if calibrate is True else Calibration.NONE if calibrate is False else calibrate
    if not isinstance(mode, Calibration):
        raise ValueError(f"calibrate must be a bool or a Calibration, got {calibrate!r}")
    if mode == Calibration.BONES:
        return calibrate_bone_lengths(keypoints)
    if mode == Calibration.SCALE:
        return skeleton.scaled(calibrate_scale(keypoints, skeleton))
    return skeleton


def fit_sequence(
    keypoints: np.ndarray,
    skeleton: Skeleton,
    *,
    calibrate: bool | Calibration = True,
    temporal_weight: float = 5.0,
    iterations: int = 20,
    first_iterations: int = 60,
    restart_rms_mm: float = RESTART_RMS_MM,
) -> FitResult:
    """Fit poses to keypoints ``(T, 21, 3)`` mm, camera frame, MediaPipe order (NaN rows = missing).

    calibrate: True (= Calibration.BONES), False (= NONE) or a Calibration.
    temporal_weight: mm of residual per radian of finger-angle change from
    the previous frame (0 disables the temporal term).  iterations: LM
    iterations per frame (first_iterations for fresh starts).  A frame whose
    RMS residual exceeds ``restart_rms_mm`` is refitted from fresh starts and
    the better fit kept.
    Returns a FitResult with poses (T, 26) inside the joint limits.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (N_KEYPOINTS, 3) or kp.shape[0] == 0:
        raise InputError(f"keypoints must be (T, 21, 3) mm with T >= 1, got shape {kp.shape}")
    if temporal_weight < 0 or iterations < 1 or first_iterations < 1:
        raise ValueError(
            f"need temporal_weight >= 0 and iterations >= 1, got {temporal_weight!r}, {iterations!r}, {first_iterations!r}"
        )
    start_time = time.perf_counter()
    sk = _calibrated(kp, skeleton, calibrate)
    lo, hi = LOWER_LIMITS[FINGER_SLICE], UPPER_LIMITS[FINGER_SLICE]
    n = kp.shape[0]
    poses = np.zeros((n, N_DOF))
    residuals = np.full((n, N_KEYPOINTS), np.nan)
    state = None
    restarts = 0
    for i in range(n):
        mask = np.all(np.isfinite(kp[i]), axis=1)
        pb = _Problem(kp[i], mask, sk, None if state is None else state[2], temporal_weight, lo, hi)
        best = None
        if state is not None:
            best = _solve_frame(pb, *state, iterations)
        n_res = 3 * int(mask.sum())
        if best is None or best[3] > restart_rms_mm**2 * n_res / 3:
            if best is not None:
                restarts += 1
            fresh = _Problem(kp[i], mask, sk, None, 0.0, lo, hi)
            for start in _fresh_starts(fresh):
                cand = _solve_frame(fresh, *start, first_iterations)
                if state is not None:  # compare on the same (temporal) objective
                    cand = _solve_frame(pb, *cand[:3], 3)
                if best is None or cand[3] < best[3]:
                    best = cand
        t, R, qf, _ = best
        state = (t, R, qf)
        poses[i, TRANSLATION] = t
        poses[i, ROTATION] = matrix_to_rotvec(R)
        poses[i, FINGER_SLICE] = qf
        joints = finger_joints(qf[None], sk)
        fitted = joints[0] @ R.T + t
        residuals[i, mask] = np.linalg.norm(fitted - kp[i], axis=1)[mask]
    return FitResult(poses=poses, skeleton=sk, residuals_mm=residuals,
                     seconds=time.perf_counter() - start_time, restarts=restarts)


def run(
    cfg,
    artifacts: str | Path,
    source: str | Path,
    *,
    out: str | Path | None = None,
    calibrate: bool = True,
    overwrite: bool = False,
) -> Path:
    """Stage `fit-keypoints`: fit the hand model to a keypoint sequence; writes a fitted-poses artifact.

    source: an STB ``.mat`` (``load_stb``), or a ``.npy`` / ``.json`` array of
    (T, 21, 3) MediaPipe-order keypoints in mm.  The output (default
    ``stb_poses.h5`` in the artifacts folder) holds the (T, 26) poses, the
    calibrated skeleton and the per-joint residuals in mm.
    """
    import json

    from colorglove.pipeline import stages
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.errors import InputError
    from colorglove.runtime.hand import default_skeleton

    source = Path(source)
    if not source.is_file():
        raise InputError(f"keypoint file {source} does not exist")
    import hashlib

    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    p = stages.plan(cfg, artifacts, "colorglove.fitted_poses", sections=("hand",), overwrite=overwrite, out=out,
                    extra={"source_sha256": digest, "calibrate": calibrate})
    if p.current:
        return p.out
    if source.suffix == ".mat":
        seq = load_stb(source)
        keypoints, measured, mirrored = seq.keypoints, stb_measured_mask(), seq.mirrored
    else:
        keypoints = read_keypoints_array(source)
        measured, mirrored = np.ones(N_KEYPOINTS, bool), False
    res = fit_sequence(keypoints, default_skeleton(cfg["hand"]["scale"]), calibrate=calibrate)
    meas = res.residuals_mm[:, measured]
    stats = {
        "median_mm": float(np.nanmedian(meas)), "p95_mm": float(np.nanpercentile(meas, 95)),
        "max_mm": float(np.nanmax(meas)), "seconds": res.seconds, "frames": int(len(keypoints)),
        "restarts": int(res.restarts), "mirrored": bool(mirrored),
    }
    import logging

    logging.getLogger("colorglove").info(
        "fitted %d frames in %.1f s: residual median %.2f mm, p95 %.2f mm (measured joints)",
        stats["frames"], stats["seconds"], stats["median_mm"], stats["p95_mm"],
    )
    art.write_artifact(
        p.out, "colorglove.fitted_poses", config=cfg, depends=p.depends,
        datasets={
            "poses": res.poses, "residuals_mm": res.residuals_mm, "measured_joints": measured,
            "skeleton": {"rest_keypoints": res.skeleton.rest_keypoints, "axes": res.skeleton.axes},
        },
        attrs={"source": str(source), "fit": json.dumps(stats)},
    )
    return p.out


def main(argv: list[str]) -> int:
    """``python -m colorglove.pipeline.stages.fit_keypoints STB.mat [N]``: fit and print residual statistics."""
    seq = load_stb(argv[0])
    n = int(argv[1]) if len(argv) > 1 else seq.keypoints.shape[0]
    from colorglove.runtime.hand import default_skeleton

    res = fit_sequence(seq.keypoints[:n], default_skeleton())
    meas = res.residuals_mm[:, stb_measured_mask()]
    print(f"frames {n}, mirrored {seq.mirrored}, {res.seconds:.1f} s, restarts {res.restarts}")
    print(f"measured joints: median {np.nanmedian(meas):.2f} mm, p95 {np.nanpercentile(meas, 95):.2f} mm, "
          f"max {np.nanmax(meas):.2f} mm")
    allr = res.residuals_mm
    print(f"all 21 (wrist estimated): median {np.nanmedian(allr):.2f} mm, p95 {np.nanpercentile(allr, 95):.2f} mm")
    per = np.nanmedian(res.residuals_mm, axis=0)
    print("per-keypoint median mm:", " ".join(f"{Keypoint(k).name}={v:.1f}" for k, v in enumerate(per)))
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(main(sys.argv[1:]))
