"""The 26-DOF hand's layout: the pose vector, its joint limits, keypoints and skinned parts.

This module is the one place where the layout of the pose vector is written
down.  Everything else (fitting, sampling, rendering, IK, tracking) indexes
the vector through the constants below, never through bare integers.

Pose vector ``q``: ``(26,)`` float64 (or ``(N, 26)`` batched).

====== ============================== ===========================================
index  meaning                        units / frame
====== ============================== ===========================================
0..2   global translation             mm, camera frame; position of the wrist
                                      keypoint (MediaPipe keypoint 0)
3..5   global rotation                axis-angle (rotation vector), radians;
                                      rotates the hand frame into the camera frame
6..9   thumb:  CMC flexion, CMC abduction, MCP flexion, IP flexion   (radians)
10..13 index:  MCP flexion, MCP abduction, PIP flexion, DIP flexion  (radians)
14..17 middle: same four
18..21 ring:   same four
22..25 little: same four
====== ============================== ===========================================

Frames.  The *hand frame* of a right hand has its origin at the wrist, +y
pointing from the wrist towards the middle finger's MCP joint, +x towards
the thumb (radial) side, +z out of the palm (palmar normal), so x, y, z is
right-handed.  Positive flexion curls a finger towards +z (into the palm);
positive abduction swings a finger towards the thumb (+x).  The *camera
frame* is OpenCV's: x right, y down, z forward from the camera, mm.

Finger configuration: the 20 finger angles ``q[6:26]``, i.e. the pose with
the global part removed (``FINGER_SLICE``).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from colorglove.runtime.errors import InputError

N_DOF = 26
TRANSLATION = slice(0, 3)  # mm, camera frame
ROTATION = slice(3, 6)  # axis-angle, radians
GLOBAL_SLICE = slice(0, 6)
FINGER_SLICE = slice(6, 26)
N_FINGER_DOF = 20


class Finger(IntEnum):
    THUMB = 0
    INDEX = 1
    MIDDLE = 2
    RING = 3
    LITTLE = 4


class FingerDof(IntEnum):
    """The four angles of one finger, in the order they appear in ``q``.

    For the thumb the same slots hold CMC flexion, CMC abduction, MCP
    flexion and IP flexion.
    """

    FLEX1 = 0  # MCP flexion (thumb: CMC flexion)
    ABDUCT = 1  # MCP abduction (thumb: CMC abduction)
    FLEX2 = 2  # PIP flexion (thumb: MCP flexion)
    FLEX3 = 3  # DIP flexion (thumb: IP flexion)


def dof_index(finger: Finger, dof: FingerDof) -> int:
    """Index into the 26-vector of one finger angle."""
    return 6 + 4 * int(finger) + int(dof)


class Keypoint(IntEnum):
    """The 21 keypoints, in MediaPipe's order."""

    WRIST = 0
    THUMB_CMC = 1
    THUMB_MCP = 2
    THUMB_IP = 3
    THUMB_TIP = 4
    INDEX_MCP = 5
    INDEX_PIP = 6
    INDEX_DIP = 7
    INDEX_TIP = 8
    MIDDLE_MCP = 9
    MIDDLE_PIP = 10
    MIDDLE_DIP = 11
    MIDDLE_TIP = 12
    RING_MCP = 13
    RING_PIP = 14
    RING_DIP = 15
    RING_TIP = 16
    LITTLE_MCP = 17
    LITTLE_PIP = 18
    LITTLE_DIP = 19
    LITTLE_TIP = 20


N_KEYPOINTS = 21

# Anatomical joint limits, degrees, per finger and slot (FLEX1, ABDUCT, FLEX2, FLEX3).
# Fingers: MCP -20..90 (slight hyperextension), abduction -20..20, PIP 0..110, DIP -5..90.
# Thumb: CMC flexion -20..60, CMC abduction -10..70, MCP -10..70, IP -15..85.
_LIMITS_DEG = {
    Finger.THUMB: ((-20.0, 60.0), (-10.0, 70.0), (-10.0, 70.0), (-15.0, 85.0)),
    Finger.INDEX: ((-20.0, 90.0), (-20.0, 20.0), (0.0, 110.0), (-5.0, 90.0)),
    Finger.MIDDLE: ((-20.0, 90.0), (-15.0, 15.0), (0.0, 110.0), (-5.0, 90.0)),
    Finger.RING: ((-20.0, 90.0), (-15.0, 15.0), (0.0, 110.0), (-5.0, 90.0)),
    Finger.LITTLE: ((-20.0, 90.0), (-20.0, 25.0), (0.0, 110.0), (-5.0, 90.0)),
}


def _limits() -> tuple[np.ndarray, np.ndarray]:
    lo = np.full(N_DOF, -np.inf)
    hi = np.full(N_DOF, np.inf)
    for finger, slots in _LIMITS_DEG.items():
        for dof, (a, b) in zip(FingerDof, slots, strict=True):
            i = dof_index(finger, dof)
            lo[i], hi[i] = np.deg2rad(a), np.deg2rad(b)
    return lo, hi


#: (26,) float64 lower and upper joint limits, radians; +-inf for the global part.
LOWER_LIMITS, UPPER_LIMITS = _limits()


def clip_to_limits(q: np.ndarray) -> np.ndarray:
    """Clip ``(..., 26)`` poses to the joint limits (global part untouched)."""
    return np.clip(q, LOWER_LIMITS, UPPER_LIMITS)


N_BONES = 20  # 4 per finger: wrist->base (MCP, or thumb CMC), then three segments
N_PARTS = 16


class Part(IntEnum):
    """The 16 rigid parts of the skinned hand: palm, then 3 segments per finger."""

    PALM = 0  # palm, back of the hand, wrist and cuff (carries the finger metacarpals)
    THUMB_METACARPAL = 1
    THUMB_PROXIMAL = 2
    THUMB_DISTAL = 3
    INDEX_PROXIMAL = 4
    INDEX_MIDDLE = 5
    INDEX_DISTAL = 6
    MIDDLE_PROXIMAL = 7
    MIDDLE_MIDDLE = 8
    MIDDLE_DISTAL = 9
    RING_PROXIMAL = 10
    RING_MIDDLE = 11
    RING_DISTAL = 12
    LITTLE_PROXIMAL = 13
    LITTLE_MIDDLE = 14
    LITTLE_DISTAL = 15


def finger_part(finger: Finger, segment: int) -> Part:
    """The part of segment ``segment`` (0 proximal .. 2 distal) of ``finger``."""
    if segment not in (0, 1, 2):
        raise InputError(f"segment must be 0, 1 or 2, got {segment!r}")
    return Part(1 + 3 * int(finger) + segment)


def finger_keypoints(finger: Finger) -> tuple[int, int, int, int]:
    """The four keypoints of a finger's chain, base (MCP / thumb CMC) to tip."""
    b = 1 + 4 * int(finger)
    return (b, b + 1, b + 2, b + 3)


#: (21,) parent keypoint of each keypoint (the wrist is its own parent).
KEYPOINT_PARENT = np.array([0] + [k - 1 if (k - 1) % 4 else 0 for k in range(1, 21)], dtype=np.int64)
#: (16,) parent part of each part (the palm is its own parent).
PART_PARENT = np.array([0] + [0 if (p - 1) % 3 == 0 else p - 1 for p in range(1, 16)], dtype=np.int64)
#: Palm keypoints: rigid with Part.PALM (wrist, thumb CMC and the four MCPs).
PALM_KEYPOINTS = (
    Keypoint.WRIST,
    Keypoint.THUMB_CMC,
    Keypoint.INDEX_MCP,
    Keypoint.MIDDLE_MCP,
    Keypoint.RING_MCP,
    Keypoint.LITTLE_MCP,
)
