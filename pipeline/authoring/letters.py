"""The American Sign Language finger-spelling alphabet (right hand): one canonical finger
configuration per letter (``ASL_LETTERS``) and its intended palm orientation (``ASL_ORIENTATION``;
several letters differ mainly by it).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from colorglove.pipeline.authoring.fingers import (
    FIST,
    HELD,
    STRAIGHT,
    TH_ACROSS_FINGERS,
    TH_ACROSS_PALM,
    TH_ALONGSIDE,
    TH_HOLD_LITTLE,
    TH_HOLD_MIDDLE,
    TH_HOLD_RING_LITTLE,
    TH_OUT,
    PoseLibraryError,
    ang,
    curl,
)

#: Letters that need motion; their entry is the static start shape.
MOTION_LETTERS = frozenset({"J", "Z"})

ASL_LETTERS: dict[str, np.ndarray] = {
    # A: fist, thumb straight up alongside the radial side of the index (not across).
    "A": ang(TH_ALONGSIDE, FIST, FIST, FIST, FIST),
    # B: four fingers straight up and together, thumb folded across the palm.
    "B": ang(TH_ACROSS_PALM, (0, -3, 0, 0), (0, 0, 0, 0), (0, 2, 0, 0), (0, 4, 0, 0)),
    # C: all fingers curved together, thumb curved opposite: the hand draws a C (seen from the side).
    "C": ang((-16, 34, 50, 48), curl(30, 50), curl(30, 50), curl(30, 50), curl(30, 50)),
    # D: index straight up; middle, ring and little curve down to touch the thumb tip.
    "D": ang((23, 36, 38, 45), STRAIGHT, curl(50, 80), curl(55, 80), curl(60, 75)),
    # E: fingers curled down, tips resting on the thumb tucked under them across the palm.
    "E": ang((40, 10, 60, 70), (35, 0, 80, 80), (35, 0, 80, 80), (35, 0, 80, 80), (40, 0, 80, 80)),
    # F: index tip touches the thumb tip (a circle); middle, ring, little straight and spread.
    "F": ang((18, 36, 14, 27), curl(45, 60), (0, 0, 0, 0), (0, -5, 0, 0), (0, -10, 0, 0)),
    # G: index points sideways, thumb parallel above it; other fingers curled (orientation!).
    "G": ang((32, 5, 0, 0), (10, 0, 0, 0), FIST, FIST, FIST),
    # H: index and middle straight together, pointing sideways; thumb on the curled ring.
    "H": ang(TH_HOLD_RING_LITTLE, (5, -3, 0, 0), (5, 3, 0, 0), HELD, HELD),
    # I: little finger straight up; the others in a fist, thumb across them.
    "I": ang(TH_ACROSS_FINGERS, FIST, FIST, FIST, (0, -5, 0, 0)),
    # J: starts as I, then the little finger draws a J (motion; static start).
    "J": ang(TH_ACROSS_FINGERS, FIST, FIST, FIST, (0, -5, 0, 0)),
    # K: index up, middle angled forward, thumb tip up between them on the middle's PIP.
    "K": ang((25, -6, 64, 0), (0, 8, 0, 0), (50, -5, 0, 0), HELD, HELD),
    # L: index straight up and thumb out to the side: an L; others curled.
    "L": ang(TH_OUT, STRAIGHT, FIST, FIST, FIST),
    # M: thumb tucked under index, middle and ring (tip between ring and little); those three
    # fingers drape over it, the little finger curled.
    "M": ang((48, -7, 70, 40), (70, 0, 95, 45), (70, 0, 95, 45), (70, 0, 95, 45), FIST),
    # N: thumb tucked under index and middle (tip between middle and ring).
    "N": ang((31, 0, 70, 44), (70, 0, 95, 45), (70, 0, 95, 45), FIST, FIST),
    # O: all fingertips curve round to meet the thumb tip: an O (seen from the side).
    "O": ang((-4, 40, 70, 15), curl(45, 65), curl(45, 65), curl(45, 65), curl(45, 65)),
    # P: the K shape turned so the index points forward and the middle down.
    "P": ang((25, -6, 64, 0), (0, 8, 0, 0), (50, -5, 0, 0), HELD, HELD),
    # Q: the G shape turned so index and thumb point down.
    "Q": ang((32, 5, 0, 0), (10, 0, 0, 0), FIST, FIST, FIST),
    # R: index and middle up and crossed (middle over the back of the index), thumb on
    # ring and little.  Approximated by abduction towards each other, with the index a
    # little flexed so the two pass one in front of the other instead of through.
    "R": ang(TH_HOLD_RING_LITTLE, (20, -12, 5, 0), (-5, 10, 0, 0), HELD, HELD),
    # S: fist, thumb across the front of the index and middle middle phalanges.
    "S": ang(TH_ACROSS_FINGERS, FIST, FIST, FIST, FIST),
    # T: fist with the thumb tip poking up between index and middle (index curled over it).
    "T": ang((10, -1, 70, 50), (65, 0, 85, 40), FIST, FIST, FIST),
    # U: index and middle straight up together; thumb holds ring and little down.
    "U": ang(TH_HOLD_RING_LITTLE, (0, -3, 0, 0), (0, 3, 0, 0), HELD, HELD),
    # V: index and middle straight up and spread; thumb holds ring and little down.
    "V": ang(TH_HOLD_RING_LITTLE, (0, 12, 0, 0), (0, -10, 0, 0), HELD, HELD),
    # W: index, middle and ring straight up and spread; thumb holds the little finger.
    "W": ang(TH_HOLD_LITTLE, (0, 12, 0, 0), (0, 0, 0, 0), (0, -10, 0, 0), HELD),
    # X: index hooked (MCP slightly bent, PIP and DIP bent); others curled, thumb on them.
    "X": ang((19, 30, 56, 36), (25, 0, 85, 55), FIST, FIST, FIST),
    # Y: thumb and little finger out; index, middle and ring curled.
    "Y": ang(TH_OUT, FIST, FIST, FIST, (0, -20, 0, 0)),
    # Z: index points (as in "one") and draws a Z (motion; static start).
    "Z": ang(TH_HOLD_MIDDLE, STRAIGHT, FIST, FIST, FIST),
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


#: (3, 3) hand-to-camera rotation of the reference orientation: palm facing the
#: camera, fingers up, thumb to the image's right (a right hand).
PALM_FACING_CAMERA = _camera_axes_to_matrix(_FINGERS_UP, _PALM_TO_CAMERA)
#: The same as a rotation vector, radians (the ``q[3:6]`` of that orientation).
PALM_FACING_CAMERA_ROTVEC = Rotation.from_matrix(PALM_FACING_CAMERA).as_rotvec()

#: Intended palm orientation per letter: rotation vector (3,), radians, in the hand
#: frame, relative to ``PALM_FACING_CAMERA``: the letter's hand-to-camera rotation is
#: ``PALM_FACING_CAMERA @ R(ASL_ORIENTATION[letter])`` (see ``asl_global_rotation``).
#: Zero for letters signed with the palm towards the viewer.
ASL_ORIENTATION: dict[str, np.ndarray] = {
    letter: (
        Rotation.from_matrix(PALM_FACING_CAMERA.T @ _camera_axes_to_matrix(*_ORIENTATION_AXES[letter])).as_rotvec()
        if letter in _ORIENTATION_AXES
        else np.zeros(3)
    )
    for letter in ASL_LETTERS
}


def asl_global_rotation(letter: str) -> np.ndarray:
    """The hand-to-camera rotation vector ``q[3:6]`` (3,), radians, of ``letter`` as signed."""
    if letter not in ASL_ORIENTATION:
        raise PoseLibraryError(f"unknown letter {letter!r}; expected one of A..Z")
    return Rotation.from_matrix(PALM_FACING_CAMERA @ Rotation.from_rotvec(ASL_ORIENTATION[letter]).as_matrix()).as_rotvec()
