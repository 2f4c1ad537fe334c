"""A cheap self-intersection test of finger configurations: capsules around the FK skeleton's
finger segments and a slab for the palm.
"""

from __future__ import annotations

import numpy as np

from colorglove.pipeline.authoring.fingers import (
    check_configs,
)
from colorglove.runtime.hand import (
    FINGER_SLICE,
    N_DOF,
    N_FINGER_DOF,
    Finger,
    Keypoint,
)

#: Capsule radius of each finger's segments at scale 1, millimetres (half a finger's width).
CAPSULE_RADIUS_MM = {
    Finger.THUMB: 9.5,
    Finger.INDEX: 8.5,
    Finger.MIDDLE: 8.5,
    Finger.RING: 8.0,
    Finger.LITTLE: 7.0,
}
#: Two capsules of different fingers interpenetrate deeply when their axes come
#: closer than this fraction of the sum of their radii (touching fingers are at 1.0,
#: soft tissue squeezes to about 0.7-0.8).
CAPSULE_OVERLAP_FRACTION = 0.6
#: A fingertip (joint centre) closer to the palm's mid-plane than this, millimetres at
#: scale 1, on the palmar side and inside the palm's outline, has gone deep
#: through the palm (the palm's skin is about 12 mm in front of the joint centres,
#: a fingertip resting on it is about 12 + 7 mm in front).
PALM_PENETRATION_MM = 4.0
#: Dorsal extent of the palm slab below its mid-plane, millimetres at scale 1.
PALM_DORSAL_MM = 15.0


#: Capsule segments (keypoint from, keypoint to, finger).  The thumb's metacarpal
#: lies inside the thenar eminence, the fingers' metacarpals inside the palm: the
#: palm slab test covers those.
_SEGMENTS: tuple[tuple[Keypoint, Keypoint, Finger], ...] = (
    (Keypoint.THUMB_MCP, Keypoint.THUMB_IP, Finger.THUMB),
    (Keypoint.THUMB_IP, Keypoint.THUMB_TIP, Finger.THUMB),
    (Keypoint.INDEX_MCP, Keypoint.INDEX_PIP, Finger.INDEX),
    (Keypoint.INDEX_PIP, Keypoint.INDEX_DIP, Finger.INDEX),
    (Keypoint.INDEX_DIP, Keypoint.INDEX_TIP, Finger.INDEX),
    (Keypoint.MIDDLE_MCP, Keypoint.MIDDLE_PIP, Finger.MIDDLE),
    (Keypoint.MIDDLE_PIP, Keypoint.MIDDLE_DIP, Finger.MIDDLE),
    (Keypoint.MIDDLE_DIP, Keypoint.MIDDLE_TIP, Finger.MIDDLE),
    (Keypoint.RING_MCP, Keypoint.RING_PIP, Finger.RING),
    (Keypoint.RING_PIP, Keypoint.RING_DIP, Finger.RING),
    (Keypoint.RING_DIP, Keypoint.RING_TIP, Finger.RING),
    (Keypoint.LITTLE_MCP, Keypoint.LITTLE_PIP, Finger.LITTLE),
    (Keypoint.LITTLE_PIP, Keypoint.LITTLE_DIP, Finger.LITTLE),
    (Keypoint.LITTLE_DIP, Keypoint.LITTLE_TIP, Finger.LITTLE),
)
_TIPS = (Keypoint.THUMB_TIP, Keypoint.INDEX_TIP, Keypoint.MIDDLE_TIP, Keypoint.RING_TIP, Keypoint.LITTLE_TIP)


def _segment_pairs() -> tuple[np.ndarray, np.ndarray]:
    a, b = [], []
    for i, (_, _, fi) in enumerate(_SEGMENTS):
        for j in range(i + 1, len(_SEGMENTS)):
            if _SEGMENTS[j][2] != fi:
                a.append(i)
                b.append(j)
    return np.array(a), np.array(b)


_PAIR_A, _PAIR_B = _segment_pairs()


def segment_distances(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Closest distance between segments p0-p1 and q0-q1, batched.

    All inputs (..., 3) float, same units; returns (...,) in those units.
    Ericson, Real-Time Collision Detection, 5.1.9, vectorized with the
    degenerate (zero-length) cases handled by clamping.
    """
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    eps = 1e-12
    denom = a * e - b * b
    # s on the infinite lines, clamped; parallel segments take s = 0
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    # q degenerate (a point): s is the projection of q0 on p, t = 0
    s = np.where(e > eps, s, np.clip(-c / np.maximum(a, eps), 0.0, 1.0))
    s = np.where(a > eps, s, 0.0)
    t = np.where(e > eps, (b * s + f) / np.maximum(e, eps), 0.0)
    # t out of [0, 1]: clamp it and recompute s for the clamped t
    t_c = np.clip(t, 0.0, 1.0)
    s = np.where((t != t_c) & (a > eps), np.clip((t_c * b - c) / np.maximum(a, eps), 0.0, 1.0), s)
    t = t_c
    closest = (p0 + d1 * s[..., None]) - (q0 + d2 * t[..., None])
    return np.linalg.norm(closest, axis=-1)


def fk_keypoints(finger_configs: np.ndarray, skeleton: object) -> np.ndarray:
    """(N, 21, 3) keypoints, mm, hand frame, of finger configurations with a zero global part."""
    from colorglove.runtime.hand import forward_kinematics

    q = np.zeros((finger_configs.shape[0], N_DOF))
    q[:, FINGER_SLICE] = finger_configs
    kp = np.asarray(forward_kinematics(q, skeleton), dtype=np.float64)
    return kp.reshape(finger_configs.shape[0], len(Keypoint), 3)


_REFERENCE_PALM_MM: list[float] = []


def _skeleton_scale(skeleton: object) -> float:
    """Size of ``skeleton`` relative to ``default_skeleton(1.0)``, from its palm length."""
    from colorglove.runtime.hand import default_skeleton

    def palm_length(skel: object) -> float:
        kp = fk_keypoints(np.zeros((1, N_FINGER_DOF)), skel)[0]
        return float(np.linalg.norm(kp[Keypoint.MIDDLE_MCP] - kp[Keypoint.WRIST]))

    if not _REFERENCE_PALM_MM:
        _REFERENCE_PALM_MM.append(palm_length(default_skeleton(1.0)))
    return palm_length(skeleton) / _REFERENCE_PALM_MM[0]


def intersection_margins(finger_configs: np.ndarray, skeleton: object) -> tuple[np.ndarray, np.ndarray]:
    """How close each pose comes to the two self-intersection criteria.

    Returns (capsule, palm), each (N,) float64: ``capsule`` the smallest
    axis distance between segments of different fingers divided by the sum of
    their radii (``self_intersects`` flags < ``CAPSULE_OVERLAP_FRACTION``);
    ``palm`` the smallest palmar depth, mm at scale 1, of a fingertip inside
    the palm's outline over its mid-plane (+inf when no tip is over the palm;
    flagged < ``PALM_PENETRATION_MM``).
    """
    configs = check_configs(finger_configs, "finger_configs")
    scale = _skeleton_scale(skeleton)
    kp = fk_keypoints(configs, skeleton)
    seg0 = kp[:, [s[0] for s in _SEGMENTS]]
    seg1 = kp[:, [s[1] for s in _SEGMENTS]]
    radius = np.array([CAPSULE_RADIUS_MM[s[2]] for s in _SEGMENTS]) * scale
    dist = segment_distances(seg0[:, _PAIR_A], seg1[:, _PAIR_A], seg0[:, _PAIR_B], seg1[:, _PAIR_B])
    capsule = (dist / (radius[_PAIR_A] + radius[_PAIR_B])).min(axis=1)

    # Palm slab: plane through wrist, index MCP and little MCP; +normal is palmar.
    wrist = kp[:, Keypoint.WRIST]
    imcp = kp[:, Keypoint.INDEX_MCP]
    lmcp = kp[:, Keypoint.LITTLE_MCP]
    mmcp = kp[:, Keypoint.MIDDLE_MCP]
    normal = np.cross(imcp - wrist, lmcp - wrist)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    along = mmcp - wrist
    length = np.linalg.norm(along, axis=1, keepdims=True)
    along /= length
    across = np.cross(along, normal)  # towards the little finger
    width = np.abs(np.einsum("ni,ni->n", lmcp - imcp, across))  # MCP row span, mm
    centre_x = np.einsum("ni,ni->n", 0.5 * (imcp + lmcp) - wrist, across)
    tips = kp[:, list(_TIPS)] - wrist[:, None]
    u = np.einsum("nki,ni->nk", tips, along) / length  # 0 at the wrist, 1 at the MCP row
    v = np.einsum("nki,ni->nk", tips, across) - centre_x[:, None]
    depth = np.einsum("nki,ni->nk", tips, normal)
    # The outline narrows towards the wrist (about 70 % of the MCP span at the wrist);
    # the proximal 15 % is the carpus, where nothing reaches anyway.
    half_w = 0.5 * width[:, None] * (0.7 + 0.3 * np.clip(u, 0.0, 1.0))
    inside = (u > 0.15) & (u < 1.0) & (np.abs(v) < half_w) & (depth > -PALM_DORSAL_MM * scale)
    palm = np.where(inside, depth / scale, np.inf).min(axis=1)
    return capsule, palm


def self_intersects(finger_configs: np.ndarray, skeleton: object) -> np.ndarray:
    """Cheap self-intersection test of finger configurations on the FK skeleton.

    finger_configs: (N, 20) float, radians (or one (20,)); skeleton: a
    ``colorglove.runtime.hand.Skeleton``.  Returns (N,) bool.

    Finger segments (proximal, middle, distal phalanges; the thumb's proximal
    and distal) are capsules of radius ``CAPSULE_RADIUS_MM`` scaled with the
    skeleton.  A pose is flagged when segments of different fingers come closer
    than ``CAPSULE_OVERLAP_FRACTION`` of their radius sum (fingers side by
    side or touching stay well above it), or when a fingertip inside the palm's
    outline sinks to within ``PALM_PENETRATION_MM`` of the palm's mid-plane.
    Vectorized: about 90 segment pairs per pose in numpy.
    """
    capsule, palm = intersection_margins(finger_configs, skeleton)
    return (capsule < CAPSULE_OVERLAP_FRACTION) | (palm < PALM_PENETRATION_MM)
