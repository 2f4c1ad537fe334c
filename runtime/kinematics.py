"""The hand's kinematics: the skeleton (joint axes, bone lengths), forward kinematics,
linear-blend skinning of the glove mesh (``HandMesh``), and calibrating the skeleton from
measured keypoints.  Layout, units and frames: ``colorglove.runtime.hand_layout``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from colorglove.runtime import rotations as _rotations
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand_layout import (
    FINGER_SLICE,
    KEYPOINT_PARENT,
    N_BONES,
    N_DOF,
    N_FINGER_DOF,
    N_KEYPOINTS,
    N_PARTS,
    PALM_KEYPOINTS,
    ROTATION,
    TRANSLATION,
    Finger,
    FingerDof,
    Keypoint,
    Part,
    finger_keypoints,
)

#
# Joint axes (all unit vectors in the hand frame, fixed at the rest pose).
#
# Fingers (index..little).  The MCP is abduction about the abduction axis
# -z (so that a positive angle swings the finger towards +x, the thumb), then
# flexion about the finger's lateral axis ``a = d x z`` (d = rest direction
# of the finger in the palm plane), so that a positive angle turns d towards
# +z, into the palm.  PIP and DIP flex about the same lateral axis.  In
# matrices, with rotations relative to the rest pose:
#     D_prox = Rot(-z, abd) @ Rot(a, mcp);  D_mid = D_prox @ Rot(a, pip);
#     D_dist = D_mid @ Rot(a, dip)
# i.e. abduction first, then flexion about the abducted lateral axis.
#
# Thumb.  Its rest direction d_t (CMC -> MCP) lies in the palm plane, rotated
# THUMB_REST_ANGLE_DEG from the index direction towards +x.  The CMC is two
# rotations that act like azimuth and elevation about the palm normal:
#     D_meta = Rot(+z, cmc_flex) @ Rot(d_t x z, cmc_abd)
# Positive CMC flexion (azimuth) swings the thumb in the palm plane towards
# the index and then across the palm towards the little finger; positive CMC
# abduction (elevation) lifts it out of the palm plane towards +z, in front of
# the palm.  Together they reach opposition (thumb in front of the fingers:
# ASL S, T, E, M, N) and adduction alongside the index (ASL A).  The thumb's
# MCP and IP flex about ``c = d_t x n_t`` where the flexion direction
# ``n_t = cos(tilt) * (z x d_t) + sin(tilt) * z`` is tilted out of the palm
# plane by THUMB_FLEX_TILT_DEG: the thumb nail faces sideways in a relaxed
# hand, so its phalanges curl partly across the palm and partly into it.

#: Angle, degrees, between the index and the thumb metacarpal at rest (in the palm plane).
THUMB_REST_ANGLE_DEG = 40.0
#: Tilt, degrees, of the thumb's MCP/IP flexion direction out of the palm plane.
THUMB_FLEX_TILT_DEG = 35.0
#: Finger rest directions fan out from a point this far proximal of the wrist,
#: as a fraction of the wrist-to-middle-MCP distance (adducted fingers are not parallel).
FAN_ORIGIN_FRACTION = 1.1

#: Default palm layout at scale 1, mm, hand frame: wrist, thumb CMC and the four MCPs.
_DEFAULT_PALM_MM = {
    Keypoint.WRIST: (0.0, 0.0, 0.0),
    Keypoint.THUMB_CMC: (22.0, 26.0, 6.0),
    Keypoint.INDEX_MCP: (23.0, 88.0, 0.0),
    Keypoint.MIDDLE_MCP: (0.0, 92.0, 0.0),
    Keypoint.RING_MCP: (-19.0, 86.0, 0.0),
    Keypoint.LITTLE_MCP: (-36.0, 76.0, 0.0),
}
#: Default phalanx lengths at scale 1, mm (thumb: metacarpal, proximal, distal;
#: fingers: proximal, middle, distal to the tip).  Wrist to middle tip: 92+46+28+24 = 190 mm.
_DEFAULT_PHALANGES_MM = {
    Finger.THUMB: (46.0, 32.0, 27.0),
    Finger.INDEX: (42.0, 25.0, 22.0),
    Finger.MIDDLE: (46.0, 28.0, 24.0),
    Finger.RING: (44.0, 27.0, 23.0),
    Finger.LITTLE: (34.0, 20.0, 20.0),
}


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _rot_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: unit ``axis (..., 3)`` and ``angle (...)`` radians -> ``(..., 3, 3)``."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    shape = np.broadcast_shapes(axis.shape[:-1], angle.shape)
    x, y, z = (np.broadcast_to(axis[..., i], shape) for i in range(3))
    s, c = np.sin(angle), np.cos(angle)
    C = 1.0 - c
    R = np.empty(shape + (3, 3))
    R[..., 0, 0] = c + x * x * C
    R[..., 0, 1] = x * y * C - z * s
    R[..., 0, 2] = x * z * C + y * s
    R[..., 1, 0] = y * x * C + z * s
    R[..., 1, 1] = c + y * y * C
    R[..., 1, 2] = y * z * C - x * s
    R[..., 2, 0] = z * x * C - y * s
    R[..., 2, 1] = z * y * C + x * s
    R[..., 2, 2] = c + z * z * C
    return R


# Axis-angle <-> matrix conversions live in colorglove.runtime.rotations (scipy; re-exported here,
# where the pose vector's rotation part is defined).
rotvec_to_matrix = _rotations.rotvec_to_matrix
matrix_to_rotvec = _rotations.matrix_to_rotvec


def global_rotation_matrix(rv: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle (radians) -> (..., 3, 3): the closed-form Rodrigues of forward kinematics.

    Forward kinematics keeps its own closed form, like its per-joint ``_rot_about`` and the
    numba kernels of ``colorglove.runtime.ik_fast`` that mirror it: every database render was
    posed through it, and scipy's ``Rotation`` (``rotvec_to_matrix``) differs in the last bits
    (tests/runtime/test_rotations.py checks they agree to 1e-12).
    """
    rv = np.asarray(rv, dtype=np.float64)
    theta = np.linalg.norm(rv, axis=-1, keepdims=True)
    small = theta < 1e-12
    axis = rv / np.where(small, 1.0, theta)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zeros = np.zeros_like(x)
    k = np.stack([zeros, -z, y, z, zeros, -x, -y, x, zeros], axis=-1).reshape(rv.shape[:-1] + (3, 3))
    th = theta[..., None]
    eye = np.broadcast_to(np.eye(3), k.shape)
    r = eye + np.sin(th) * k + (1.0 - np.cos(th)) * (k @ k)
    return np.where(small[..., None], eye, r)


@dataclass(frozen=True)
class Skeleton:
    """The hand's rest geometry and joint axes.

    rest_keypoints: (21, 3) float64, mm, hand frame, at q = 0 (fingers
        straight and adducted, palm flat, thumb in the palm plane); the wrist
        (keypoint 0) is the origin.
    axes: (5, 4, 3) float64 unit vectors, hand frame: the rotation axis of
        each finger's four angles, in FingerDof order (see the module notes
        on joint axes; for the fingers ABDUCT is -z).
    """

    rest_keypoints: np.ndarray
    axes: np.ndarray

    def __post_init__(self) -> None:
        kp = np.asarray(self.rest_keypoints, dtype=np.float64)
        ax = np.asarray(self.axes, dtype=np.float64)
        if kp.shape != (N_KEYPOINTS, 3) or not np.all(np.isfinite(kp)):
            raise InputError(f"rest_keypoints must be finite (21, 3), got shape {kp.shape}")
        if ax.shape != (5, 4, 3):
            raise InputError(f"axes must be (5, 4, 3), got shape {ax.shape}")
        if np.abs(np.linalg.norm(ax, axis=-1) - 1.0).max() > 1e-6:
            raise InputError("axes must be unit vectors")
        kp.setflags(write=False)
        ax.setflags(write=False)
        object.__setattr__(self, "rest_keypoints", kp)
        object.__setattr__(self, "axes", ax)

    # -- bone lengths -------------------------------------------------------
    def bone_lengths(self) -> np.ndarray:
        """(20,) float64 mm: per finger (Finger order) wrist->base, then the 3 segments."""
        return measure_bone_lengths(self.rest_keypoints)

    def with_bone_lengths(self, lengths: np.ndarray) -> Skeleton:
        """Same directions and axes, bones rescaled to ``lengths (20,)`` mm."""
        lengths = np.asarray(lengths, dtype=np.float64)
        if lengths.shape != (N_BONES,) or not np.all(lengths > 0):
            raise InputError(f"lengths must be (20,) positive mm, got {lengths!r}")
        old = self.rest_keypoints
        new = np.zeros_like(old)
        for f in Finger:
            chain = (0,) + finger_keypoints(f)
            for s in range(4):
                a, b = chain[s], chain[s + 1]
                new[b] = new[a] + _unit(old[b] - old[a]) * lengths[4 * f + s]
        return Skeleton(new, self.axes)

    @classmethod
    def from_bone_lengths(cls, lengths: np.ndarray) -> Skeleton:
        """The default layout (directions and axes) with bone lengths ``lengths (20,)`` mm."""
        return default_skeleton().with_bone_lengths(lengths)

    def scaled(self, scale: float) -> Skeleton:
        """Uniformly scaled copy (``scale`` > 0, dimensionless)."""
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"scale must be a positive number, got {scale!r}")
        return Skeleton(self.rest_keypoints * float(scale), self.axes)


def measure_bone_lengths(keypoints: np.ndarray) -> np.ndarray:
    """Bone lengths of keypoints ``(..., 21, 3)`` mm -> ``(..., 20)`` mm (Skeleton.bone_lengths order)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    child = np.arange(1, N_KEYPOINTS)
    return np.linalg.norm(kp[..., child, :] - kp[..., KEYPOINT_PARENT[child], :], axis=-1)


def build_skeleton(
    palm: np.ndarray,
    phalanges: np.ndarray,
    *,
    thumb_rest_angle_deg: float = THUMB_REST_ANGLE_DEG,
    thumb_flex_tilt_deg: float = THUMB_FLEX_TILT_DEG,
    directions: np.ndarray | None = None,
) -> Skeleton:
    """A skeleton from its palm layout and phalanx lengths.

    palm: (6, 3) float64 mm, hand frame: the PALM_KEYPOINTS (wrist first, at
        the origin; the middle MCP should lie on +y).
    phalanges: (5, 3) float64 mm: per finger the three segment lengths from
        the base joint (MCP, thumb CMC) to the tip.
    Finger rest directions fan out in the palm plane from a point
    FAN_ORIGIN_FRACTION * |middle MCP| proximal of the wrist; the thumb's is
    the index direction turned ``thumb_rest_angle_deg`` towards +x.
    directions: optional (5, 3) rest directions (hand frame, projected onto
    the palm plane) replacing those rules, e.g. measured by calibration.
    """
    palm = np.asarray(palm, dtype=np.float64)
    phal = np.asarray(phalanges, dtype=np.float64)
    if palm.shape != (6, 3) or phal.shape != (5, 3) or not np.all(phal > 0):
        raise InputError(f"expected palm (6, 3) and positive phalanges (5, 3), got {palm.shape}, {phal.shape}")
    kp = np.zeros((N_KEYPOINTS, 3))
    for k, p in zip(PALM_KEYPOINTS, palm, strict=True):
        kp[k] = p
    z = np.array([0.0, 0.0, 1.0])
    fan = np.array([0.0, -FAN_ORIGIN_FRACTION * np.linalg.norm(kp[Keypoint.MIDDLE_MCP]), 0.0])
    axes = np.zeros((5, 4, 3))
    dirs = {}
    for f in (Finger.INDEX, Finger.MIDDLE, Finger.RING, Finger.LITTLE):
        d = kp[finger_keypoints(f)[0]] - fan
        d[2] = 0.0  # fingers lie in the palm plane at rest
        d = _unit(d)
        dirs[f] = d
        a = _unit(np.cross(d, z))
        axes[f] = (a, -z, a, a)
    t = np.deg2rad(thumb_rest_angle_deg)
    d_t = _rot_about(-z, t) @ dirs[Finger.INDEX]
    if directions is not None:
        given = np.array(directions, dtype=np.float64)
        if given.shape != (5, 3):
            raise InputError(f"directions must be (5, 3), got {given.shape}")
        given[:, 2] = 0.0
        if np.any(np.linalg.norm(given, axis=1) < 1e-9):
            raise InputError("directions must not be parallel to the palm normal")
        given = _unit(given)
        for f in (Finger.INDEX, Finger.MIDDLE, Finger.RING, Finger.LITTLE):
            dirs[f] = given[f]
            a = _unit(np.cross(given[f], z))
            axes[f] = (a, -z, a, a)
        d_t = given[Finger.THUMB]
    tilt = np.deg2rad(thumb_flex_tilt_deg)
    n_t = np.cos(tilt) * np.cross(z, d_t) + np.sin(tilt) * z
    c_t = _unit(np.cross(d_t, n_t))
    axes[Finger.THUMB] = (z, _unit(np.cross(d_t, z)), c_t, c_t)
    dirs[Finger.THUMB] = d_t
    for f in Finger:
        chain = finger_keypoints(f)
        for s in range(3):
            kp[chain[s + 1]] = kp[chain[s]] + dirs[f] * phal[f, s]
    return Skeleton(kp, axes)


def default_skeleton(scale: float = 1.0) -> Skeleton:
    """Adult right hand, wrist to middle fingertip 190 mm at ``scale`` 1."""
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be a positive number, got {scale!r}")
    palm = np.array([_DEFAULT_PALM_MM[k] for k in PALM_KEYPOINTS]) * scale
    phal = np.array([_DEFAULT_PHALANGES_MM[f] for f in Finger]) * scale
    return build_skeleton(palm, phal)


def as_batch(q: np.ndarray, width: tuple[int, ...], name: str) -> tuple[np.ndarray, bool]:
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q2 = q[None] if single else q
    if q2.ndim != 2 or q2.shape[1] not in width:
        raise InputError(f"{name} must be (N, {' or '.join(map(str, width))}) or 1-D, got shape {q.shape}")
    return q2, single


def _finger_chain(qf: np.ndarray, sk: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Hand-frame joints ``(N, 21, 3)`` and segment rotations ``(N, 5, 3, 3, 3)`` for ``qf (N, 20)``.

    rot[n, f, s] is the rotation (relative to the rest pose, hand frame) of
    segment s of finger f.
    """
    n = qf.shape[0]
    ang = qf.reshape(n, 5, 4)
    R = _rot_about(sk.axes[None], ang)  # (N, 5, 4, 3, 3)
    F1, AB, F2, F3 = (R[:, :, i] for i in FingerDof)
    D1 = AB @ F1
    D1[:, Finger.THUMB] = F1[:, Finger.THUMB] @ AB[:, Finger.THUMB]  # azimuth, then elevation
    D2 = D1 @ F2
    D3 = D2 @ F3
    rots = np.stack([D1, D2, D3], axis=2)
    rest = sk.rest_keypoints
    joints = np.broadcast_to(rest, (n, N_KEYPOINTS, 3)).copy()
    for f in Finger:
        chain = finger_keypoints(f)
        for s in range(3):
            off = rest[chain[s + 1]] - rest[chain[s]]
            joints[:, chain[s + 1]] = joints[:, chain[s]] + rots[:, f, s] @ off
    return joints, rots


def finger_joints(qf: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Keypoints of finger vectors ``qf (N, 20)`` (or (N, 26), global part ignored): (N, 21, 3) mm, hand frame."""
    return _finger_chain(finger_vector(qf, "qf"), skeleton)[0]


def forward_kinematics(q: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Keypoints of poses ``q (N, 26)`` (or ``(26,)``): ``(N, 21, 3)`` float64 mm, camera frame.

    A single ``(26,)`` pose gives ``(21, 3)``.  MediaPipe keypoint order.
    """
    q2, single = as_batch(q, (N_DOF,), "q")
    joints, _ = _finger_chain(q2[:, FINGER_SLICE], skeleton)
    Rg = global_rotation_matrix(q2[:, ROTATION])
    out = joints @ np.swapaxes(Rg, 1, 2) + q2[:, None, TRANSLATION]
    return out[0] if single else out


def local_transforms(qf: np.ndarray, sk: Skeleton) -> np.ndarray:
    """Hand-frame rest-to-posed transforms ``(N, 16, 4, 4)`` for finger vectors ``qf (N, 20)``."""
    joints, rots = _finger_chain(qf, sk)
    n = qf.shape[0]
    T = np.zeros((n, N_PARTS, 4, 4))
    T[:, :, 3, 3] = 1.0
    T[:, Part.PALM, :3, :3] = np.eye(3)
    rest = sk.rest_keypoints
    for f in Finger:
        chain = finger_keypoints(f)
        for s in range(3):
            p = 1 + 3 * f + s
            D = rots[:, f, s]
            T[:, p, :3, :3] = D
            # p' = j_s' + D (p - j_s^rest): the segment pivots about its proximal joint.
            T[:, p, :3, 3] = joints[:, chain[s]] - D @ rest[chain[s]]
    return T


def bone_transforms(q: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Skinning transforms of poses ``q (N, 26)``: ``(N, 16, 4, 4)`` float64 (``(16, 4, 4)`` for one pose).

    ``T[n, p] @ [x, y, z, 1]`` maps a rest-pose point of part ``p`` (mm, hand
    frame) to its posed position (mm, camera frame): the inverse rest
    transform is already folded in, ready for linear blend skinning.
    """
    q2, single = as_batch(q, (N_DOF,), "q")
    T = local_transforms(q2[:, FINGER_SLICE], skeleton)
    G = np.zeros((q2.shape[0], 4, 4))
    G[:, :3, :3] = global_rotation_matrix(q2[:, ROTATION])
    G[:, :3, 3] = q2[:, TRANSLATION]
    G[:, 3, 3] = 1.0
    out = G[:, None] @ T
    return out[0] if single else out


def skin(rest_vertices: np.ndarray, weights: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """Linear blend skinning.

    rest_vertices: (V, 3) mm, hand frame.  weights: (V, 16), rows sum to 1.
    transforms: (N, 16, 4, 4) from ``bone_transforms`` (or (16, 4, 4)).
    Returns (N, V, 3) float32 mm in the transforms' frame ((V, 3) for one pose).
    """
    v = np.asarray(rest_vertices, dtype=np.float32)
    w = np.asarray(weights, dtype=np.float32)
    T = np.asarray(transforms, dtype=np.float32)
    single = T.ndim == 3
    if single:
        T = T[None]
    if v.ndim != 2 or v.shape[1] != 3 or w.shape != (v.shape[0], N_PARTS):
        raise InputError(f"expected rest_vertices (V, 3) and weights (V, 16), got {v.shape} and {w.shape}")
    if T.ndim != 4 or T.shape[1:] != (N_PARTS, 4, 4):
        raise InputError(f"transforms must be (N, 16, 4, 4), got shape {T.shape}")
    # Blend the 3x4 matrices per vertex (one BLAS product), then apply them.
    M = (w @ T[:, :, :3, :].reshape(T.shape[0], N_PARTS, 12)).reshape(T.shape[0], -1, 3, 4)
    out = np.einsum("nvij,vj->nvi", M[..., :3], v) + M[..., 3]
    return out[0] if single else out


def finger_vector(q: np.ndarray, name: str) -> np.ndarray:
    q2, _ = as_batch(q, (N_DOF, N_FINGER_DOF), name)
    return q2[:, FINGER_SLICE] if q2.shape[1] == N_DOF else q2



def _check_keypoints(keypoints: np.ndarray) -> np.ndarray:
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim == 2:
        kp = kp[None]
    if kp.ndim != 3 or kp.shape[1:] != (N_KEYPOINTS, 3):
        raise InputError(f"keypoints must be (T, 21, 3) mm, got shape {np.shape(keypoints)}")
    return kp


def calibrate_scale(keypoints: np.ndarray, skeleton: Skeleton) -> float:
    """Least-squares global scale s minimising sum (s * L_model - L_measured)^2 over bones and frames.

    keypoints: (T, 21, 3) mm, any frame (NaN marks a missing keypoint).
    Returns s (dimensionless): ``skeleton.scaled(s)`` matches the hand.
    """
    meas = measure_bone_lengths(_check_keypoints(keypoints))
    ref = np.broadcast_to(skeleton.bone_lengths(), meas.shape)
    ok = np.isfinite(meas)
    if not ok.any():
        raise InputError("no finite bone length in keypoints")
    return float((ref[ok] * meas[ok]).sum() / (ref[ok] ** 2).sum())


def hand_frames(keypoints: np.ndarray) -> np.ndarray:
    """Hand-to-world rigid transforms ``(T, 4, 4)`` estimated from each frame's palm keypoints.

    keypoints: (T, 21, 3) mm.  Origin at the wrist, +y towards the middle
    MCP, +z = x x y with +x towards the index MCP side (right hand).
    """
    kp = _check_keypoints(keypoints)
    o = kp[:, Keypoint.WRIST]
    y = _unit(kp[:, Keypoint.MIDDLE_MCP] - o)
    v = kp[:, Keypoint.INDEX_MCP] - kp[:, Keypoint.LITTLE_MCP]
    x = _unit(v - (v * y).sum(-1, keepdims=True) * y)
    z = np.cross(x, y)
    T = np.zeros((kp.shape[0], 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, o
    T[:, 3, 3] = 1.0
    return T


#: Calibration takes a finger's rest direction from frames where its first segment rises
#: out of the palm plane by less than this (sine of the elevation, dimensionless) ...
CALIBRATION_MAX_ELEVATION = 0.5
#: ... and needs at least this many such frames, or keeps the default direction.
CALIBRATION_MIN_FRAMES = 5


def calibrate_bone_lengths(keypoints: np.ndarray) -> Skeleton:
    """A skeleton fitted to measured keypoints ``(T, 21, 3)`` mm (NaN = missing).

    Phalanx lengths are the medians over frames of the measured segments; the
    palm layout (thumb CMC and MCPs relative to the wrist) is the median of
    their positions in each frame's hand frame (``hand_frames``).  Rest
    directions are the median in-plane directions of each finger's first
    segment over the frames where it lies near the palm plane (the default
    fan where there are too few); joint axes follow ``build_skeleton``.
    """
    kp = _check_keypoints(keypoints)
    T = hand_frames(kp)
    rel = kp[:, list(PALM_KEYPOINTS)] - T[:, None, :3, 3]
    local = np.einsum("tji,tkj->tki", T[:, :3, :3], rel)  # R^T (p - o)
    with np.errstate(invalid="ignore"):
        palm = np.nanmedian(local, axis=0)
        lengths = np.nanmedian(measure_bone_lengths(kp), axis=0)
    if not (np.all(np.isfinite(palm)) and np.all(np.isfinite(lengths))):
        raise InputError("keypoints leave some palm point or bone unmeasured in every frame")
    palm[0] = 0.0
    palm[PALM_KEYPOINTS.index(Keypoint.MIDDLE_MCP), [0, 2]] = 0.0  # on +y by definition
    phal = lengths.reshape(5, 4)[:, 1:]
    default = build_skeleton(palm, phal)
    # Rest directions: the median in-plane direction of each finger's first segment over
    # the frames where it lies near the palm plane, so that the joint limits are centred
    # on this hand's own neutral spread (a fixed fan rule left STB's little finger pinned
    # at its abduction limit in most frames).
    directions = np.zeros((5, 3))
    for f in Finger:
        b0, b1 = finger_keypoints(f)[:2]
        seg = np.einsum("tji,tj->ti", T[:, :3, :3], kp[:, b1] - kp[:, b0])
        flat = np.abs(seg[:, 2]) < CALIBRATION_MAX_ELEVATION * np.linalg.norm(seg, axis=1)
        rest = default.rest_keypoints[b1] - default.rest_keypoints[b0]
        if flat.sum() >= max(CALIBRATION_MIN_FRAMES, 1):
            ang = np.median(np.arctan2(seg[flat, 0], seg[flat, 1]))
            directions[f] = (np.sin(ang), np.cos(ang), 0.0)
        else:
            directions[f] = rest
    return build_skeleton(palm, phal, directions=directions)


@dataclass(frozen=True)
class HandMesh:
    """The skinned glove surface (built offline by ``colorglove.pipeline.geometry.hand_mesh``).

    rest_vertices: (V, 3) float32, mm, hand frame, rest pose.
    faces: (F, 3) int32 vertex indices, counter-clockwise seen from outside.
    weights: (V, 16) float32 skinning weights per Part, rows sum to 1.
    vertex_normals: (V, 3) float32 unit outward normals at rest, hand frame.
    """

    rest_vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    vertex_normals: np.ndarray

    def __post_init__(self) -> None:
        v = np.asarray(self.rest_vertices, dtype=np.float32)
        f = np.asarray(self.faces, dtype=np.int32)
        w = np.asarray(self.weights, dtype=np.float32)
        nrm = np.asarray(self.vertex_normals, dtype=np.float32)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"rest_vertices must be (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= v.shape[0])):
            raise InputError(f"faces must be (F, 3) indices below {v.shape[0]}, got shape {f.shape}")
        if w.shape != (v.shape[0], N_PARTS) or np.abs(w.sum(1) - 1.0).max(initial=0.0) > 1e-4:
            raise InputError(f"weights must be (V, 16) with rows summing to 1, got shape {w.shape}")
        if nrm.shape != v.shape:
            raise InputError(f"vertex_normals must be {v.shape}, got {nrm.shape}")
        for name, arr in (("rest_vertices", v), ("faces", f), ("weights", w), ("vertex_normals", nrm)):
            object.__setattr__(self, name, arr)

    def posed_vertices(self, q: np.ndarray, skeleton: Skeleton) -> np.ndarray:
        """Vertices of poses ``q (N, 26)``: (N, V, 3) float32 mm, camera frame."""
        return skin(self.rest_vertices, self.weights, bone_transforms(q, skeleton))
