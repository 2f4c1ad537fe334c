"""The natural hand-pose library: the finger configurations the database covers.

The paper recorded 18,000 finger configurations with a data glove: the sign
language alphabet, common gestures and random jiggling of the fingers
(Wang & Popovic 2009, section 4.2).  We have no data glove, so this module
authors them:

* ``ASL_LETTERS``: one canonical configuration per letter of the American
  Sign Language finger-spelling alphabet (right hand), with the intended palm
  orientation in ``ASL_ORIENTATION`` (several letters differ mainly by it).
* ``GESTURES``: common gestures, grasps at several apertures, counting.
* ``variations``: natural, coupled noise around one configuration.
* ``jiggle_trajectories``: smooth random finger motion with physiological
  coupling (DIP follows PIP, neighbours flex together, abduction narrows as
  the fingers flex).
* ``self_intersects``: a cheap capsule test on the FK skeleton.
* ``collect``: the whole mix, filtered, labelled by source.
* ``letter_sheet`` / ``gesture_sheet``: pictures to check the poses by eye.

A finger configuration is ``(20,)`` float64, radians: ``q[6:26]`` of the
26-vector of ``colorglove.runtime.hand`` (``FINGER_SLICE``), thumb first, four angles per
finger in ``FingerDof`` order.  Index ``4 * finger + dof`` into it; the
``_ang`` helper below takes degrees per finger so that the tables read like
anatomy.

Sign conventions (from ``colorglove.runtime.hand``): positive flexion curls towards the
palm (+z of the hand frame), positive abduction swings a finger towards the
thumb (+x).  So for a spread hand the index abducts positively and the ring
and little fingers negatively.  The thumb's slots are CMC flexion, CMC
abduction, MCP flexion and IP flexion; their axes are documented in
``colorglove.runtime.hand``: the thumb angles below were checked against pictures of
``forward_kinematics`` (``letter_sheet``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import (
    FINGER_SLICE,
    LOWER_LIMITS,
    N_DOF,
    N_FINGER_DOF,
    UPPER_LIMITS,
    Finger,
    FingerDof,
    Keypoint,
)

# --------------------------------------------------------------------------
# Constants (units in the comments)
# --------------------------------------------------------------------------

#: (20,) float64 finger-angle limits, radians (the finger part of the 26-vector limits).
FINGER_LOWER = LOWER_LIMITS[FINGER_SLICE].copy()
FINGER_UPPER = UPPER_LIMITS[FINGER_SLICE].copy()

#: Default frame rate of jiggle trajectories, frames per second (a webcam's 30 Hz).
JIGGLE_FPS = 30.0
#: Default length of one jiggle trajectory, seconds (the paper's test sequences are 10 s).
JIGGLE_SECONDS = 10.0
#: Band of the jiggle latent signals, Hz: slow enough to be smooth at 30 fps,
#: fast enough to sweep the joint range within a few seconds.
JIGGLE_FREQ_HZ = (0.04, 0.45)
#: Number of sinusoids summed per latent signal.
JIGGLE_N_SINES = 6
#: Correlation of the curl of adjacent fingers (index-middle, middle-ring, ring-little);
#: fingers k apart correlate rho**k.  Fingers share flexor tendons and muscle
#: (flexor digitorum profundus), so neighbours flex together.
NEIGHBOUR_CURL_CORRELATION = 0.65
#: DIP flexion follows PIP flexion: DIP ~ ratio * PIP (the oblique retinacular ligament).
DIP_PIP_RATIO = 2.0 / 3.0
#: Std of the DIP deviation from ratio * PIP, degrees.
DIP_NOISE_DEG = 4.0
#: Abduction narrows with MCP flexion: |abduction| scales by 1 - k * (MCP flexion / 90 deg)
#: (collateral ligaments tighten in flexion; a fist cannot spread).
ABDUCTION_NARROWING = 0.8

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

#: Fraction of ``collect``'s ``n_total`` per generated source (documented choice):
#: letters dominate the paper's list; the jiggle covers what no author thought of;
#: transitions (random blends of two library poses) fill the space between letters
#: and gestures that finger-spelling and gesturing pass through.
COLLECT_FRACTIONS = {"asl": 0.30, "gesture": 0.25, "jiggle": 0.40, "transition": 0.05}
#: Default spread of ``variations``, degrees.
VARIATION_SIGMA_DEG = 6.0
#: Real frames out of limits by less than this are clipped, beyond it rejected, radians.
REAL_LIMIT_TOLERANCE = math.radians(2.0)

REJECT_NON_FINITE = "non_finite"
REJECT_OUT_OF_LIMITS = "out_of_limits"
REJECT_SELF_INTERSECTION = "self_intersection"
REJECT_REASONS = (REJECT_NON_FINITE, REJECT_OUT_OF_LIMITS, REJECT_SELF_INTERSECTION)


class PoseLibraryError(InputError):
    """Bad input to a pose-library function."""


# --------------------------------------------------------------------------
# Authoring helpers
# --------------------------------------------------------------------------

_Quad = tuple[float, float, float, float]


def _ang(thumb: _Quad, index: _Quad, middle: _Quad, ring: _Quad, little: _Quad) -> np.ndarray:
    """A finger configuration from degrees, one (FLEX1, ABDUCT, FLEX2, FLEX3) per finger.

    Returns ``(20,)`` float64, radians.
    """
    return np.deg2rad(np.array([*thumb, *index, *middle, *ring, *little], dtype=np.float64))


def finger_slot(finger: Finger, dof: FingerDof) -> int:
    """Index of one angle in a 20-vector finger configuration."""
    return 4 * int(finger) + int(dof)


# Recurring finger shapes, degrees (MCP flex, abduction, PIP flex, DIP flex).
_STRAIGHT: _Quad = (0.0, 0.0, 0.0, 0.0)
_FIST: _Quad = (85.0, 0.0, 100.0, 55.0)  # tight curl, fingertip on the palm
_FIST_LOOSE: _Quad = (75.0, 0.0, 95.0, 50.0)  # curled, fingertips just off the palm
_HELD: _Quad = (80.0, 0.0, 100.0, 55.0)  # curled finger held down by the thumb
_RELAXED: _Quad = (20.0, 0.0, 30.0, 18.0)

# Thumb shapes, degrees (CMC flex, CMC abduction, MCP flex, IP flex).  Named by
# where the thumb tip ends up; checked against FK pictures.
_TH_ALONGSIDE: _Quad = (0.0, 0.0, 53.0, 38.0)  # A: up the radial side of the fist, tip at the index PIP
_TH_ACROSS_PALM: _Quad = (49.0, 0.0, 51.0, 85.0)  # B: folded across the palm, tip by the ring MCP
_TH_ACROSS_FINGERS: _Quad = (10.0, 35.0, 54.0, 48.0)  # S: across the front of the curled fingers
_TH_HOLD_RING_LITTLE: _Quad = (50.0, 27.0, 31.0, 54.0)  # U/V: tip on the curled ring finger
_TH_HOLD_LITTLE: _Quad = (60.0, 14.0, 54.0, 31.0)  # W: tip on the curled little finger
_TH_HOLD_MIDDLE: _Quad = (29.0, 31.0, 35.0, 61.0)  # one/X: tip on the middle's middle phalanx
_TH_OUT: _Quad = (-20.0, 5.0, 0.0, 0.0)  # L/Y: out to the side, about 90 deg from the index
_TH_RELAXED: _Quad = (10.0, 30.0, 10.0, 10.0)


def _curl(mcp: float, pip: float, abd: float = 0.0, dip: float | None = None) -> _Quad:
    """One finger's quad, degrees, with DIP defaulting to the physiological 2/3 of PIP."""
    return (mcp, abd, pip, DIP_PIP_RATIO * pip if dip is None else dip)


# --------------------------------------------------------------------------
# ASL finger-spelling alphabet (right hand)
# --------------------------------------------------------------------------

#: Letters that need motion; their entry is the static start shape.
MOTION_LETTERS = frozenset({"J", "Z"})

ASL_LETTERS: dict[str, np.ndarray] = {
    # A: fist, thumb straight up alongside the radial side of the index (not across).
    "A": _ang(_TH_ALONGSIDE, _FIST, _FIST, _FIST, _FIST),
    # B: four fingers straight up and together, thumb folded across the palm.
    "B": _ang(_TH_ACROSS_PALM, (0, -3, 0, 0), (0, 0, 0, 0), (0, 2, 0, 0), (0, 4, 0, 0)),
    # C: all fingers curved together, thumb curved opposite: the hand draws a C (seen from the side).
    "C": _ang((-16, 34, 50, 48), _curl(30, 50), _curl(30, 50), _curl(30, 50), _curl(30, 50)),
    # D: index straight up; middle, ring and little curve down to touch the thumb tip.
    "D": _ang((23, 36, 38, 45), _STRAIGHT, _curl(50, 80), _curl(55, 80), _curl(60, 75)),
    # E: fingers curled down, tips resting on the thumb tucked under them across the palm.
    "E": _ang((40, 10, 60, 70), (35, 0, 80, 80), (35, 0, 80, 80), (35, 0, 80, 80), (40, 0, 80, 80)),
    # F: index tip touches the thumb tip (a circle); middle, ring, little straight and spread.
    "F": _ang((18, 36, 14, 27), _curl(45, 60), (0, 0, 0, 0), (0, -5, 0, 0), (0, -10, 0, 0)),
    # G: index points sideways, thumb parallel above it; other fingers curled (orientation!).
    "G": _ang((32, 5, 0, 0), (10, 0, 0, 0), _FIST, _FIST, _FIST),
    # H: index and middle straight together, pointing sideways; thumb on the curled ring.
    "H": _ang(_TH_HOLD_RING_LITTLE, (5, -3, 0, 0), (5, 3, 0, 0), _HELD, _HELD),
    # I: little finger straight up; the others in a fist, thumb across them.
    "I": _ang(_TH_ACROSS_FINGERS, _FIST, _FIST, _FIST, (0, -5, 0, 0)),
    # J: starts as I, then the little finger draws a J (motion; static start).
    "J": _ang(_TH_ACROSS_FINGERS, _FIST, _FIST, _FIST, (0, -5, 0, 0)),
    # K: index up, middle angled forward, thumb tip up between them on the middle's PIP.
    "K": _ang((25, -6, 64, 0), (0, 8, 0, 0), (50, -5, 0, 0), _HELD, _HELD),
    # L: index straight up and thumb out to the side: an L; others curled.
    "L": _ang(_TH_OUT, _STRAIGHT, _FIST, _FIST, _FIST),
    # M: thumb tucked under index, middle and ring (tip between ring and little); those three
    # fingers drape over it, the little finger curled.
    "M": _ang((48, -7, 70, 40), (70, 0, 95, 45), (70, 0, 95, 45), (70, 0, 95, 45), _FIST),
    # N: thumb tucked under index and middle (tip between middle and ring).
    "N": _ang((31, 0, 70, 44), (70, 0, 95, 45), (70, 0, 95, 45), _FIST, _FIST),
    # O: all fingertips curve round to meet the thumb tip: an O (seen from the side).
    "O": _ang((-4, 40, 70, 15), _curl(45, 65), _curl(45, 65), _curl(45, 65), _curl(45, 65)),
    # P: the K shape turned so the index points forward and the middle down.
    "P": _ang((25, -6, 64, 0), (0, 8, 0, 0), (50, -5, 0, 0), _HELD, _HELD),
    # Q: the G shape turned so index and thumb point down.
    "Q": _ang((32, 5, 0, 0), (10, 0, 0, 0), _FIST, _FIST, _FIST),
    # R: index and middle up and crossed (middle over the back of the index), thumb on
    # ring and little.  Approximated by abduction towards each other, with the index a
    # little flexed so the two pass one in front of the other instead of through.
    "R": _ang(_TH_HOLD_RING_LITTLE, (20, -12, 5, 0), (-5, 10, 0, 0), _HELD, _HELD),
    # S: fist, thumb across the front of the index and middle middle phalanges.
    "S": _ang(_TH_ACROSS_FINGERS, _FIST, _FIST, _FIST, _FIST),
    # T: fist with the thumb tip poking up between index and middle (index curled over it).
    "T": _ang((10, -1, 70, 50), (65, 0, 85, 40), _FIST, _FIST, _FIST),
    # U: index and middle straight up together; thumb holds ring and little down.
    "U": _ang(_TH_HOLD_RING_LITTLE, (0, -3, 0, 0), (0, 3, 0, 0), _HELD, _HELD),
    # V: index and middle straight up and spread; thumb holds ring and little down.
    "V": _ang(_TH_HOLD_RING_LITTLE, (0, 12, 0, 0), (0, -10, 0, 0), _HELD, _HELD),
    # W: index, middle and ring straight up and spread; thumb holds the little finger.
    "W": _ang(_TH_HOLD_LITTLE, (0, 12, 0, 0), (0, 0, 0, 0), (0, -10, 0, 0), _HELD),
    # X: index hooked (MCP slightly bent, PIP and DIP bent); others curled, thumb on them.
    "X": _ang((19, 30, 56, 36), (25, 0, 85, 55), _FIST, _FIST, _FIST),
    # Y: thumb and little finger out; index, middle and ring curled.
    "Y": _ang(_TH_OUT, _FIST, _FIST, _FIST, (0, -20, 0, 0)),
    # Z: index points (as in "one") and draws a Z (motion; static start).
    "Z": _ang(_TH_HOLD_MIDDLE, _STRAIGHT, _FIST, _FIST, _FIST),
}


# Palm orientation of each letter, relative to the palm facing the camera with the
# fingers up.  Written as where the fingers (hand +y) and the palm normal (hand +z)
# point, in the camera frame (x right = signer's left, y down, z away from the
# camera towards the signer).
_FINGERS_UP = (0.0, -1.0, 0.0)
_PALM_TO_CAMERA = (0.0, 0.0, -1.0)
_ORIENTATION_AXES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # C and O: palm faces the signer's left, so the viewer sees the letter's outline.
    "C": (_FINGERS_UP, (1.0, 0.0, 0.0)),
    "O": (_FINGERS_UP, (1.0, 0.0, 0.0)),
    # G and H: fingers point to the signer's left, palm towards the signer, thumb on top.
    "G": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "H": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    # P: the K shape with the index pointing forward and down, palm down.
    "P": ((0.0, 0.5, -math.sqrt(0.75)), (0.0, math.sqrt(0.75), 0.5)),
    # Q: the G shape with index and thumb pointing down, palm towards the signer.
    "Q": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
}


def _camera_axes_to_matrix(fingers: tuple[float, ...], palm: tuple[float, ...]) -> np.ndarray:
    """Hand-to-camera rotation whose +y column is ``fingers`` and +z column is ``palm``."""
    y = np.asarray(fingers, dtype=np.float64)
    z = np.asarray(palm, dtype=np.float64)
    y = y / np.linalg.norm(y)
    z = z - (z @ y) * y
    z = z / np.linalg.norm(z)
    return np.stack([np.cross(y, z), y, z], axis=1)


def _matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_rotvec()


def _rotvec_to_matrix(v: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(v, dtype=np.float64)).as_matrix()


#: (3, 3) hand-to-camera rotation of the reference orientation: palm facing the
#: camera, fingers up, thumb to the image's right (a right hand).
PALM_FACING_CAMERA = _camera_axes_to_matrix(_FINGERS_UP, _PALM_TO_CAMERA)
#: The same as a rotation vector, radians (the ``q[3:6]`` of that orientation).
PALM_FACING_CAMERA_ROTVEC = _matrix_to_rotvec(PALM_FACING_CAMERA)

#: Intended palm orientation per letter: rotation vector (3,), radians, in the hand
#: frame, relative to ``PALM_FACING_CAMERA``: the letter's hand-to-camera rotation is
#: ``PALM_FACING_CAMERA @ R(ASL_ORIENTATION[letter])`` (see ``asl_global_rotation``).
#: Zero for letters signed with the palm towards the viewer.
ASL_ORIENTATION: dict[str, np.ndarray] = {
    letter: (
        _matrix_to_rotvec(PALM_FACING_CAMERA.T @ _camera_axes_to_matrix(*_ORIENTATION_AXES[letter]))
        if letter in _ORIENTATION_AXES
        else np.zeros(3)
    )
    for letter in ASL_LETTERS
}


def asl_global_rotation(letter: str) -> np.ndarray:
    """The hand-to-camera rotation vector ``q[3:6]`` (3,), radians, of ``letter`` as signed."""
    if letter not in ASL_ORIENTATION:
        raise PoseLibraryError(f"unknown letter {letter!r}; expected one of A..Z")
    return _matrix_to_rotvec(PALM_FACING_CAMERA @ _rotvec_to_matrix(ASL_ORIENTATION[letter]))


# --------------------------------------------------------------------------
# Gestures and grasps
# --------------------------------------------------------------------------


def _cylinder_grasp(diameter_mm: float, thumb: _Quad | None = None) -> np.ndarray:
    """Power grasp of a cylinder of ``diameter_mm``: fingers wrap, thumb opposes.

    Flexion per joint grows as the object narrows: each phalanx is a chord of a
    circle of radius (object radius + finger half-width), so the bend between
    consecutive phalanges is about their mean length over that radius.
    """
    radius = diameter_mm / 2.0 + 8.5  # mm, axis of the fingers
    # mean phalanx lengths of the middle finger, mm (proximal, middle, distal)
    per_joint = np.rad2deg(np.array([40.0 / 2.0, (40.0 + 25.0) / 2.0, (25.0 + 21.0) / 2.0]) / radius)
    mcp = float(min(per_joint[0] + 35.0, 85.0))
    pip = float(min(per_joint[1], 105.0))
    dip = float(min(per_joint[2], 80.0))
    fingers = [(mcp, a, pip, dip) for a in (2.0, 0.0, -2.0, -4.0)]
    # thumb wraps the other way round the cylinder; wider object, more abduction
    if thumb is None:
        thumb = (float(np.clip(45.0 - 0.3 * diameter_mm, 0.0, 50.0)), float(np.clip(30.0 + 0.4 * diameter_mm, 0.0, 65.0)), 25.0, 20.0)
    return _ang(thumb, *fingers)


def _sphere_grasp(diameter_mm: float, thumb: _Quad | None = None) -> np.ndarray:
    """Grasp of a ball of ``diameter_mm``: fingers spread round it, thumb opposes."""
    radius = diameter_mm / 2.0 + 8.5
    per_joint = np.rad2deg(np.array([40.0 / 2.0, (40.0 + 25.0) / 2.0, (25.0 + 21.0) / 2.0]) / radius)
    mcp = float(min(per_joint[0] + 20.0, 80.0))
    pip = float(min(per_joint[1] * 0.9, 100.0))
    dip = float(min(per_joint[2] * 0.9, 75.0))
    spread = float(np.clip(0.15 * diameter_mm, 4.0, 14.0))  # degrees, wider ball, wider spread
    fingers = [(mcp, spread, pip, dip), (mcp, 0.3 * spread, pip, dip), (mcp, -0.6 * spread, pip, dip), (mcp, -spread, pip, dip)]
    if thumb is None:
        thumb = (float(np.clip(40.0 - 0.2 * diameter_mm, 0.0, 50.0)), float(np.clip(35.0 + 0.35 * diameter_mm, 0.0, 65.0)), 20.0, 20.0)
    return _ang(thumb, *fingers)


#: Apertures of the grasps, millimetres (object diameter).
CYLINDER_DIAMETERS_MM = (25.0, 45.0, 70.0)
SPHERE_DIAMETERS_MM = (40.0, 60.0, 85.0)
# Thumbs of the narrow grasps, degrees: the formula's thumb runs into the fingers
# there, these wrap over the index and middle instead (found by a clearance search
# against FK and checked in the gesture sheet).
_GRASP_THUMBS: dict[tuple[str, float], _Quad] = {
    ("cylinder", 25.0): (-19.0, 54.0, 58.0, 85.0),
    ("cylinder", 45.0): (-17.0, 67.0, 15.0, 84.0),
    ("sphere", 40.0): (-3.0, 52.0, 22.0, 65.0),
}

GESTURES: dict[str, np.ndarray] = {
    # all four fingers curled tight, thumb across the front of index and middle
    "fist": _ang(_TH_ACROSS_FINGERS, _FIST, _FIST, _FIST, _FIST),
    # flat hand, fingers together, thumb alongside
    "flat": _ang((25, 5, 5, 0), (0, -2, 0, 0), _STRAIGHT, (0, 2, 0, 0), (0, 3, 0, 0)),
    # all five spread as wide as they go
    "spread": _ang((-18, 10, 0, 0), (0, 18, 0, 0), (0, 2, 0, 0), (0, -12, 0, 0), (0, -18, 0, 0)),
    # index points, the others curled, thumb on the middle finger
    "point": _ang(_TH_HOLD_MIDDLE, _STRAIGHT, _FIST, _FIST, _FIST),
    # precision pinch: thumb and index tips together, others relaxed and curled
    "pinch": _ang((19, 43, 19, 25), _curl(45, 55), _curl(45, 60), _curl(50, 65), _curl(55, 70)),
    # "OK": thumb and index form a ring, the others straight and spread a little
    "ok": _ang((18, 36, 14, 27), _curl(45, 60), (0, 0, 0, 0), (5, -5, 0, 0), (10, -10, 0, 0)),
    # fist with the thumb straight up
    "thumbs_up": _ang((28, 14, 9, 14), _FIST, _FIST, _FIST, _FIST),
    # index and middle up in a V, thumb holds ring and little
    "victory": _ang(_TH_HOLD_RING_LITTLE, (0, 12, 0, 0), (0, -10, 0, 0), _HELD, _HELD),
    # "call me": thumb and little out (like Y), the others curled
    "call": _ang(_TH_OUT, _FIST, _FIST, _FIST, (0, -20, 0, 0)),
    # "rock": index and little up, middle and ring held by the thumb
    "rock": _ang((33, 30, 28, 61), (0, 8, 0, 0), _HELD, _HELD, (0, -12, 0, 0)),
    # claw: MCPs straight, PIPs and DIPs bent, fingers a little spread
    "claw": _ang((0, 40, 20, 30), (5, 10, 75, 55), (5, 0, 75, 55), (5, -6, 75, 55), (5, -12, 75, 55)),
    # relaxed hand at rest: a gentle cascade of flexion towards the little finger
    "rest": _ang(_TH_RELAXED, _RELAXED, (25, 0, 35, 22), (30, -2, 40, 26), (35, -5, 45, 30)),
    **{f"cylinder_{int(d)}mm": _cylinder_grasp(d, _GRASP_THUMBS.get(("cylinder", d))) for d in CYLINDER_DIAMETERS_MM},
    **{f"sphere_{int(d)}mm": _sphere_grasp(d, _GRASP_THUMBS.get(("sphere", d))) for d in SPHERE_DIAMETERS_MM},
    # counting on the fingers, Western style: index first, thumb last
    "count_1": _ang(_TH_HOLD_MIDDLE, _STRAIGHT, _FIST, _FIST, _FIST),
    "count_2": _ang(_TH_HOLD_RING_LITTLE, (0, 10, 0, 0), (0, -8, 0, 0), _HELD, _HELD),
    "count_3": _ang(_TH_HOLD_LITTLE, (0, 12, 0, 0), (0, 0, 0, 0), (0, -10, 0, 0), _HELD),
    "count_4": _ang(_TH_ACROSS_PALM, (0, 10, 0, 0), (0, 2, 0, 0), (0, -6, 0, 0), (0, -14, 0, 0)),
    "count_5": _ang((-18, 10, 0, 0), (0, 14, 0, 0), (0, 2, 0, 0), (0, -8, 0, 0), (0, -15, 0, 0)),
}


# --------------------------------------------------------------------------
# Variations and jiggling
# --------------------------------------------------------------------------

_LONG_FINGERS = (Finger.INDEX, Finger.MIDDLE, Finger.RING, Finger.LITTLE)


def _neighbour_cholesky() -> np.ndarray:
    """(4, 4) Cholesky factor of the curl correlation of the four long fingers."""
    k = np.arange(4)
    corr = NEIGHBOUR_CURL_CORRELATION ** np.abs(k[:, None] - k[None, :])
    return np.linalg.cholesky(corr)


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise PoseLibraryError(f"rng must be a numpy Generator (np.random.default_rng(seed)), got {type(rng).__name__}")
    return rng


def _check_configs(configs: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(configs, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != N_FINGER_DOF:
        raise PoseLibraryError(f"{name} must be (N, {N_FINGER_DOF}) finger configurations, got shape {np.shape(configs)}")
    return arr


def clip_fingers(configs: np.ndarray) -> np.ndarray:
    """Clip ``(..., 20)`` finger configurations (radians) to the joint limits."""
    return np.clip(configs, FINGER_LOWER, FINGER_UPPER)


def within_limits(configs: np.ndarray, *, tolerance: float = 1e-9) -> np.ndarray:
    """``(N,)`` bool: every angle of each ``(N, 20)`` configuration within limits (+- tolerance, rad)."""
    arr = _check_configs(configs, "configs")
    return np.all((arr >= FINGER_LOWER - tolerance) & (arr <= FINGER_UPPER + tolerance), axis=1)


def variations(base: np.ndarray, n: int, rng: np.random.Generator, *, sigma_deg: float = VARIATION_SIGMA_DEG) -> np.ndarray:
    """Natural variations around one finger configuration.

    base: (20,) float, radians.  Returns (n, 20) float64, radians, within limits.

    The noise respects the hand's coupling: each long finger gets a curl
    offset shared by its MCP, PIP and DIP (neighbouring fingers' curls
    correlated, ``NEIGHBOUR_CURL_CORRELATION``), plus smaller independent
    per-joint noise; DIP noise follows 2/3 of the PIP noise; abduction noise
    shrinks as the finger flexes.  ``sigma_deg`` is the std of the per-finger
    curl offset; the per-joint and thumb terms are fractions of it.
    """
    _check_rng(rng)
    base = np.asarray(base, dtype=np.float64)
    if base.shape != (N_FINGER_DOF,):
        raise PoseLibraryError(f"base must be a ({N_FINGER_DOF},) finger configuration, got shape {base.shape}")
    if int(n) != n or n < 0:
        raise PoseLibraryError(f"n must be a non-negative integer, got {n!r}")
    if not (sigma_deg >= 0.0 and math.isfinite(sigma_deg)):
        raise PoseLibraryError(f"sigma_deg must be finite and >= 0, got {sigma_deg!r}")
    n = int(n)
    sigma = math.radians(sigma_deg)
    out = np.repeat(base[None, :], n, axis=0)
    curl = (rng.standard_normal((n, 4)) @ _neighbour_cholesky().T) * sigma
    joint = rng.standard_normal((n, 4, 3)) * (0.5 * sigma)
    abd = rng.standard_normal((n, 4)) * (0.5 * sigma)
    for k, finger in enumerate(_LONG_FINGERS):
        i = finger_slot(finger, FingerDof.FLEX1)
        mcp_noise = curl[:, k] + joint[:, k, 0]
        pip_noise = curl[:, k] + joint[:, k, 1]
        dip_noise = DIP_PIP_RATIO * pip_noise + 0.5 * joint[:, k, 2]
        out[:, i + FingerDof.FLEX1] += mcp_noise
        out[:, i + FingerDof.FLEX2] += pip_noise
        out[:, i + FingerDof.FLEX3] += dip_noise
        flex_frac = np.clip(out[:, i + FingerDof.FLEX1] / (math.pi / 2.0), 0.0, 1.0)
        out[:, i + FingerDof.ABDUCT] += abd[:, k] * (1.0 - ABDUCTION_NARROWING * flex_frac)
    t = finger_slot(Finger.THUMB, FingerDof.FLEX1)
    out[:, t : t + 4] += rng.standard_normal((n, 4)) * (0.7 * sigma)
    return clip_fingers(out)


def _smooth_latents(n_frames: int, n_signals: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """(n_frames, n_signals) smooth signals of unit variance: sums of random low-frequency sinusoids."""
    t = np.arange(n_frames, dtype=np.float64) / fps
    lo, hi = JIGGLE_FREQ_HZ
    freq = rng.uniform(lo, hi, size=(n_signals, JIGGLE_N_SINES))
    phase = rng.uniform(0.0, 2.0 * math.pi, size=(n_signals, JIGGLE_N_SINES))
    amp = math.sqrt(2.0 / JIGGLE_N_SINES)  # each sinusoid has variance amp^2/2: the sum has 1
    arg = 2.0 * math.pi * t[:, None, None] * freq[None] + phase[None]
    return amp * np.sin(arg).sum(axis=2)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _one_jiggle(n_frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """One smooth coupled trajectory, (n_frames, 20) float64 radians within limits."""
    lat = _smooth_latents(n_frames, 18, fps, rng)
    lo, hi = FINGER_LOWER, FINGER_UPPER
    out = np.zeros((n_frames, N_FINGER_DOF))
    # Per-trajectory habits: how much this trajectory curls overall, how it spreads.
    bias = rng.normal(0.0, 0.8)
    gain = 1.8  # latent to logit; makes the extremes (fist, flat) common
    curl = lat[:, 0:4] @ _neighbour_cholesky().T  # neighbours flex together
    diff = lat[:, 4:8]  # MCP-vs-PIP: flat-hand bending vs hooking
    spread_common = lat[:, 8]
    spread_own = lat[:, 9:13]
    dip_noise = lat[:, 13:17] * math.radians(DIP_NOISE_DEG)
    # Fan pattern of a spread hand: index towards the thumb, ring and little away.
    fan = np.array([1.0, 0.15, -0.7, -1.0])
    for k, finger in enumerate(_LONG_FINGERS):
        i = finger_slot(finger, FingerDof.FLEX1)
        s = slice(i, i + 4)
        mcp_lo, abd_lo, pip_lo, dip_lo = lo[s]
        mcp_hi, abd_hi, pip_hi, dip_hi = hi[s]
        mcp = mcp_lo + (mcp_hi - mcp_lo) * _sigmoid(gain * (curl[:, k] + 0.6 * diff[:, k]) + bias)
        pip = pip_lo + (pip_hi - pip_lo) * _sigmoid(gain * (curl[:, k] - 0.6 * diff[:, k]) + bias)
        dip = DIP_PIP_RATIO * pip + dip_noise[:, k]
        flex_frac = np.clip(mcp / (math.pi / 2.0), 0.0, 1.0)
        half = 0.5 * (abd_hi - abd_lo)
        centre = 0.5 * (abd_hi + abd_lo)
        spread = np.tanh(0.8 * fan[k] * (spread_common + 0.5) + 0.35 * spread_own[:, k])
        abd = (centre + half * spread) * (1.0 - ABDUCTION_NARROWING * flex_frac)
        out[:, s] = np.stack([mcp, abd, pip, dip], axis=1)
    # Thumb: its own motion, partly in synergy with the overall curl (grasping).
    t = finger_slot(Finger.THUMB, FingerDof.FLEX1)
    mean_curl = curl.mean(axis=1)
    thumb_lat = lat[:, 14:18].copy()
    thumb_lat[:, 0] = 0.7 * thumb_lat[:, 0] + 0.5 * mean_curl
    thumb_lat[:, 2] = 0.7 * thumb_lat[:, 2] + 0.5 * mean_curl
    thumb_lat[:, 3] = 0.6 * thumb_lat[:, 3] + 0.6 * thumb_lat[:, 2]  # IP follows MCP
    ts = slice(t, t + 4)
    out[:, ts] = lo[ts] + (hi[ts] - lo[ts]) * _sigmoid(1.5 * thumb_lat)
    return clip_fingers(out)


def jiggle_trajectories(
    n_samples: int,
    rng: np.random.Generator,
    *,
    n_trajectories: int | None = None,
    fps: float = JIGGLE_FPS,
) -> np.ndarray:
    """Random jiggling of the fingers: smooth coupled trajectories within the limits.

    Returns (n_samples, 20) float64, radians: ``n_trajectories`` consecutive
    trajectories (default: one per ``JIGGLE_SECONDS`` of frames at ``fps``),
    each a run of frames ``1/fps`` seconds apart.  Every angle is driven by a
    latent signal that is a sum of low-frequency sinusoids
    (``JIGGLE_FREQ_HZ``), mapped through a sigmoid onto the joint range, with
    the coupling of a real hand: curls of neighbouring fingers correlated,
    MCP and PIP sharing most of a finger's curl, DIP = 2/3 PIP + small noise,
    abduction fanning the fingers and narrowing as the MCP flexes.
    """
    _check_rng(rng)
    if int(n_samples) != n_samples or n_samples < 0:
        raise PoseLibraryError(f"n_samples must be a non-negative integer, got {n_samples!r}")
    if not (fps > 0.0 and math.isfinite(fps)):
        raise PoseLibraryError(f"fps must be finite and > 0, got {fps!r}")
    n_samples = int(n_samples)
    if n_trajectories is None:
        n_trajectories = max(1, int(round(n_samples / (JIGGLE_SECONDS * fps))))
    if int(n_trajectories) != n_trajectories or n_trajectories < 1:
        raise PoseLibraryError(f"n_trajectories must be a positive integer, got {n_trajectories!r}")
    n_trajectories = min(int(n_trajectories), max(n_samples, 1))
    lengths = np.full(n_trajectories, n_samples // n_trajectories)
    lengths[: n_samples % n_trajectories] += 1
    parts = [_one_jiggle(int(m), fps, rng) for m in lengths if m > 0]
    return np.concatenate(parts, axis=0) if parts else np.zeros((0, N_FINGER_DOF))


def trajectory_boundaries(n_samples: int, n_trajectories: int) -> np.ndarray:
    """Start index of each trajectory in ``jiggle_trajectories(n_samples, n_trajectories=...)``."""
    n_trajectories = min(int(n_trajectories), max(int(n_samples), 1))
    lengths = np.full(n_trajectories, n_samples // n_trajectories)
    lengths[: n_samples % n_trajectories] += 1
    return np.concatenate([[0], np.cumsum(lengths)[:-1]])


# --------------------------------------------------------------------------
# Self-intersection
# --------------------------------------------------------------------------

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


def _fk_keypoints(finger_configs: np.ndarray, skeleton: object) -> np.ndarray:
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
        kp = _fk_keypoints(np.zeros((1, N_FINGER_DOF)), skel)[0]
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
    configs = _check_configs(finger_configs, "finger_configs")
    scale = _skeleton_scale(skeleton)
    kp = _fk_keypoints(configs, skeleton)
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


# --------------------------------------------------------------------------
# The collection
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class PoseCollection:
    """The natural finger configurations the database is sampled from.

    finger_configs: (M, 20) float32, radians.  source: (M,) str, one label per
    row: ``"asl:A"``, ``"gesture:fist"``, ``"jiggle"``, ``"transition"``,
    ``"real:<name>"``.  rejected: poses dropped, per reason
    (``REJECT_REASONS``); rejected_by_source: the same per source kind
    (the label before the colon).
    """

    finger_configs: np.ndarray
    source: np.ndarray
    rejected: dict[str, int]
    rejected_by_source: dict[str, int] = field(default_factory=dict)

    def composition(self) -> dict[str, int]:
        """Number of rows per source kind (``asl``, ``gesture``, ``jiggle``, ...)."""
        kinds = np.array([s.split(":", 1)[0] for s in self.source.tolist()])
        names, counts = np.unique(kinds, return_counts=True)
        return {str(k): int(c) for k, c in zip(names, counts, strict=True)}


class _Filter:
    """Drops bad poses and counts why."""

    def __init__(self, skeleton: object) -> None:
        self.skeleton = skeleton
        self.rejected = {r: 0 for r in REJECT_REASONS}
        self.by_source: dict[str, int] = {}

    def __call__(self, configs: np.ndarray, kind: str, *, tolerance: float = 1e-9) -> np.ndarray:
        configs = np.asarray(configs, dtype=np.float64).reshape(-1, N_FINGER_DOF)
        finite = np.all(np.isfinite(configs), axis=1)
        inside = np.zeros(len(configs), dtype=bool)
        inside[finite] = within_limits(configs[finite], tolerance=tolerance)
        ok = finite & inside
        good = clip_fingers(configs[ok])  # within tolerance: clip the last bit
        hits = self_intersects(good, self.skeleton) if len(good) else np.zeros(0, dtype=bool)
        n_bad = {
            REJECT_NON_FINITE: int((~finite).sum()),
            REJECT_OUT_OF_LIMITS: int((finite & ~inside).sum()),
            REJECT_SELF_INTERSECTION: int(hits.sum()),
        }
        for reason, count in n_bad.items():
            self.rejected[reason] += count
        self.by_source[kind] = self.by_source.get(kind, 0) + sum(n_bad.values())
        return good[~hits]

    def fill(self, generate: Callable[[int], np.ndarray], n: int, kind: str, *, max_rounds: int = 30) -> np.ndarray:
        """Generate until ``n`` poses pass, oversampling by the acceptance rate seen so far."""
        parts: list[np.ndarray] = []
        have = tried = 0
        for _ in range(max_rounds):
            if have >= n:
                break
            need = n - have
            rate = max(have / tried, 0.05) if tried else 0.8
            m = int(math.ceil(1.1 * need / rate)) + 2
            kept = self(generate(m), kind)
            tried += m
            parts.append(kept)
            have += len(kept)
        got = np.concatenate(parts, axis=0) if parts else np.zeros((0, N_FINGER_DOF))
        return got[:n]


def _split(total: int, n_parts: int) -> list[int]:
    base = [total // n_parts] * n_parts
    for i in range(total % n_parts):
        base[i] += 1
    return base


def collect(
    rng: np.random.Generator,
    *,
    n_total: int = 18000,
    extra_sequences: Mapping[str, np.ndarray] | None = None,
    skeleton: object | None = None,
    sigma_deg: float = VARIATION_SIGMA_DEG,
) -> PoseCollection:
    """The collection of natural finger configurations (the paper's 18,000).

    ``n_total`` generated poses split by ``COLLECT_FRACTIONS``: ASL letters
    (each canonical pose plus its ``variations``), gestures (likewise),
    ``jiggle_trajectories``, and transitions (a random blend of two library
    poses).  Then every frame of each ``extra_sequences[name]`` ((T, 20)
    radians, e.g. a fitted real sequence), labelled ``"real:<name>"``.  Poses
    that are not finite, out of limits (real frames: by more than
    ``REAL_LIMIT_TOLERANCE``; within it they are clipped) or self-intersecting
    on ``skeleton`` (default ``default_skeleton(1.0)``) are dropped and
    counted; generated sources are topped up so at least ``n_total`` remain.
    Deterministic for a given ``rng`` state.
    """
    _check_rng(rng)
    if int(n_total) != n_total or n_total < 0:
        raise PoseLibraryError(f"n_total must be a non-negative integer, got {n_total!r}")
    n_total = int(n_total)
    if skeleton is None:
        from colorglove.runtime.hand import default_skeleton

        skeleton = default_skeleton(1.0)
    extra = dict(extra_sequences or {})
    for name, seq in extra.items():
        shape = np.shape(seq)
        if len(shape) != 2 or shape[1] != N_FINGER_DOF:
            raise PoseLibraryError(f"extra_sequences[{name!r}] must be (T, {N_FINGER_DOF}) radians, got shape {shape}")

    filt = _Filter(skeleton)
    configs: list[np.ndarray] = []
    labels: list[np.ndarray] = []

    def add(rows: np.ndarray, label: str) -> None:
        configs.append(rows)
        labels.append(np.full(len(rows), label, dtype=object))

    n_asl = int(round(COLLECT_FRACTIONS["asl"] * n_total))
    n_gesture = int(round(COLLECT_FRACTIONS["gesture"] * n_total))
    n_jiggle = int(round(COLLECT_FRACTIONS["jiggle"] * n_total))
    n_transition = max(0, n_total - n_asl - n_gesture - n_jiggle)

    for kind, table, n_kind in (("asl", ASL_LETTERS, n_asl), ("gesture", GESTURES, n_gesture)):
        for (name, base), n_one in zip(table.items(), _split(n_kind, len(table)), strict=True):
            if n_one == 0:
                continue
            canonical = filt(base[None, :], kind)
            rest = filt.fill(lambda m, b=base: variations(b, m, rng, sigma_deg=sigma_deg), n_one - len(canonical), kind)
            add(np.concatenate([canonical, rest], axis=0), f"{kind}:{name}")

    add(filt.fill(lambda m: jiggle_trajectories(m, rng), n_jiggle, "jiggle"), "jiggle")

    library = np.stack([*ASL_LETTERS.values(), *GESTURES.values()])

    def blends(m: int) -> np.ndarray:
        i = rng.integers(0, len(library), size=m)
        j = rng.integers(0, len(library), size=m)
        w = rng.uniform(0.0, 1.0, size=(m, 1))
        return (1.0 - w) * library[i] + w * library[j]

    add(filt.fill(blends, n_transition, "transition"), "transition")

    for name, seq in extra.items():
        add(filt(np.asarray(seq, dtype=np.float64), "real", tolerance=REAL_LIMIT_TOLERANCE), f"real:{name}")

    all_configs = np.concatenate(configs, axis=0).astype(np.float32) if configs else np.zeros((0, N_FINGER_DOF), np.float32)
    all_labels = np.concatenate(labels).astype(str) if labels else np.zeros(0, dtype=str)
    return PoseCollection(
        finger_configs=all_configs,
        source=all_labels,
        rejected=dict(filt.rejected),
        rejected_by_source=dict(filt.by_source),
    )


# --------------------------------------------------------------------------
# Pictures
# --------------------------------------------------------------------------

_BONES: tuple[tuple[Keypoint, Keypoint], ...] = (
    (Keypoint.WRIST, Keypoint.THUMB_CMC),
    (Keypoint.THUMB_CMC, Keypoint.THUMB_MCP),
    (Keypoint.THUMB_MCP, Keypoint.THUMB_IP),
    (Keypoint.THUMB_IP, Keypoint.THUMB_TIP),
    (Keypoint.WRIST, Keypoint.INDEX_MCP),
    (Keypoint.INDEX_MCP, Keypoint.INDEX_PIP),
    (Keypoint.INDEX_PIP, Keypoint.INDEX_DIP),
    (Keypoint.INDEX_DIP, Keypoint.INDEX_TIP),
    (Keypoint.MIDDLE_MCP, Keypoint.MIDDLE_PIP),
    (Keypoint.MIDDLE_PIP, Keypoint.MIDDLE_DIP),
    (Keypoint.MIDDLE_DIP, Keypoint.MIDDLE_TIP),
    (Keypoint.RING_MCP, Keypoint.RING_PIP),
    (Keypoint.RING_PIP, Keypoint.RING_DIP),
    (Keypoint.RING_DIP, Keypoint.RING_TIP),
    (Keypoint.WRIST, Keypoint.LITTLE_MCP),
    (Keypoint.LITTLE_MCP, Keypoint.LITTLE_PIP),
    (Keypoint.LITTLE_PIP, Keypoint.LITTLE_DIP),
    (Keypoint.LITTLE_DIP, Keypoint.LITTLE_TIP),
    (Keypoint.INDEX_MCP, Keypoint.MIDDLE_MCP),
    (Keypoint.MIDDLE_MCP, Keypoint.RING_MCP),
    (Keypoint.RING_MCP, Keypoint.LITTLE_MCP),
)
_FINGER_COLOURS = ("tab:red", "tab:orange", "tab:green", "tab:blue", "tab:purple")


def _bone_colour(a: Keypoint, b: Keypoint) -> str:
    if b <= Keypoint.THUMB_TIP and b != Keypoint.WRIST:
        return _FINGER_COLOURS[0]
    if a in (Keypoint.INDEX_MCP, Keypoint.MIDDLE_MCP, Keypoint.RING_MCP) and b in (
        Keypoint.MIDDLE_MCP,
        Keypoint.RING_MCP,
        Keypoint.LITTLE_MCP,
    ):
        return "0.4"
    return _FINGER_COLOURS[1 + (int(b) - 5) // 4]


def _view_points(points: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Hand-frame points (..., 3) to plot axes: x = image right, y = depth, z = image up."""
    cam = points @ (PALM_FACING_CAMERA @ rotation).T  # camera frame: x right, y down, z forward
    return np.stack([cam[..., 0], cam[..., 2], -cam[..., 1]], axis=-1)


def _mesh_or_none(skeleton: object) -> object | None:
    try:
        from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh  # noqa: F401
        from colorglove.runtime.hand import skin  # noqa: F401
    except ImportError:
        return None
    try:
        return build_hand_mesh(skeleton, target_faces=2000)  # coarse: matplotlib draws every face
    except Exception:  # a mesh module still being written must not break the sheet
        return None


def _skinned_vertices(mesh: object, config: np.ndarray, skeleton: object) -> tuple[np.ndarray, np.ndarray] | None:
    """(V, 3) vertices and (F, 3) faces of the skinned mesh at ``config``, or None."""
    try:
        from colorglove.runtime.hand import bone_transforms, skin

        q = np.zeros(N_DOF)
        q[FINGER_SLICE] = config
        verts = skin(mesh.rest_vertices, mesh.weights, bone_transforms(q, skeleton))
        faces = mesh.faces
        return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces)
    except Exception:  # API not settled yet: fall back to the skeleton drawing
        return None


def _draw_sheet(
    path_png: str | Path,
    poses: Mapping[str, np.ndarray],
    skeleton: object,
    *,
    rotations: Mapping[str, np.ndarray] | None,
    n_cols: int,
    title: str,
    mesh: bool,
    elev: float,
    azim: float,
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    path = Path(path_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(poses)
    configs = np.stack([poses[n] for n in names])
    kps = _fk_keypoints(configs, skeleton)
    hand_mesh = _mesh_or_none(skeleton) if mesh else None
    n_rows = int(math.ceil(len(names) / n_cols))
    fig = plt.figure(figsize=(2.6 * n_cols, 2.8 * n_rows))
    for k, name in enumerate(names):
        ax = fig.add_subplot(n_rows, n_cols, k + 1, projection="3d")
        rot = _rotvec_to_matrix(rotations[name]) if rotations is not None else np.eye(3)
        pts = _view_points(kps[k], rot)
        skinned = _skinned_vertices(hand_mesh, configs[k], skeleton) if hand_mesh is not None else None
        if skinned is not None:
            verts, faces = skinned
            v = _view_points(verts, rot)
            poly = Poly3DCollection(v[faces], facecolor="0.85", edgecolor="0.55", linewidths=0.1, alpha=0.6)
            ax.add_collection3d(poly)
        for a, b in _BONES:
            seg = pts[[a, b]]
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=_bone_colour(a, b), lw=2.2)
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=5, c="k", depthshade=False)
        centre = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
        half = 0.5 * float((pts.max(axis=0) - pts.min(axis=0)).max()) + 10.0
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
        label = name + (" (motion: start)" if name in MOTION_LETTERS and rotations is not None else "")
        ax.set_title(label, fontsize=12)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def letter_sheet(
    path_png: str | Path,
    skeleton: object,
    *,
    oriented: bool = True,
    mesh: bool = True,
    elev: float = 10.0,
    azim: float = -75.0,
) -> Path:
    """Draw the 26 canonical letters, labelled, and return the PNG's path.

    Skeleton lines (thumb red, index orange, middle green, ring blue, little
    purple) from the viewer's side (the camera looks at the palm, a little
    from the right), with the skinned mesh under them when
    ``colorglove.pipeline.geometry.hand_mesh.build_hand_mesh`` is available.  ``oriented`` turns
    each hand to its ``ASL_ORIENTATION``.
    """
    rotations = ASL_ORIENTATION if oriented else {k: np.zeros(3) for k in ASL_LETTERS}
    return _draw_sheet(
        path_png, ASL_LETTERS, skeleton, rotations=rotations, n_cols=7,
        title="ASL finger-spelling alphabet (right hand, viewer's side)", mesh=mesh, elev=elev, azim=azim,
    )


def gesture_sheet(
    path_png: str | Path,
    skeleton: object,
    *,
    mesh: bool = True,
    elev: float = 10.0,
    azim: float = -75.0,
) -> Path:
    """Draw every gesture of ``GESTURES``, palm towards the viewer, labelled; return the PNG's path."""
    return _draw_sheet(
        path_png, GESTURES, skeleton, rotations=None, n_cols=6,
        title="Gestures and grasps (right hand, palm side)", mesh=mesh, elev=elev, azim=azim,
    )
