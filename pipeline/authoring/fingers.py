"""Finger configurations: limits, the degrees-per-finger notation the pose tables use, checks.

A finger configuration is ``(20,)`` float64, radians: ``q[6:26]`` of the 26-vector of
``colorglove.runtime.hand`` (``FINGER_SLICE``), thumb first, four angles per finger in ``FingerDof``
order; ``ang`` takes degrees per finger so that the tables read like anatomy.
"""

from __future__ import annotations

import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import (
    FINGER_SLICE,
    LOWER_LIMITS,
    N_FINGER_DOF,
    UPPER_LIMITS,
    Finger,
    FingerDof,
)

#: (20,) float64 finger-angle limits, radians (the finger part of the 26-vector limits).
FINGER_LOWER = LOWER_LIMITS[FINGER_SLICE].copy()
FINGER_UPPER = UPPER_LIMITS[FINGER_SLICE].copy()


#: DIP flexion follows PIP flexion: DIP ~ ratio * PIP (the oblique retinacular ligament).
DIP_PIP_RATIO = 2.0 / 3.0


class PoseLibraryError(InputError):
    """Bad input to a pose-library function."""


Quad = tuple[float, float, float, float]


def ang(thumb: Quad, index: Quad, middle: Quad, ring: Quad, little: Quad) -> np.ndarray:
    """A finger configuration from degrees, one (FLEX1, ABDUCT, FLEX2, FLEX3) per finger.

    Returns ``(20,)`` float64, radians.
    """
    return np.deg2rad(np.array([*thumb, *index, *middle, *ring, *little], dtype=np.float64))


def finger_slot(finger: Finger, dof: FingerDof) -> int:
    """Index of one angle in a 20-vector finger configuration."""
    return 4 * int(finger) + int(dof)


# Recurring finger shapes, degrees (MCP flex, abduction, PIP flex, DIP flex).
STRAIGHT: Quad = (0.0, 0.0, 0.0, 0.0)
FIST: Quad = (85.0, 0.0, 100.0, 55.0)  # tight curl, fingertip on the palm
FIST_LOOSE: Quad = (75.0, 0.0, 95.0, 50.0)  # curled, fingertips just off the palm
HELD: Quad = (80.0, 0.0, 100.0, 55.0)  # curled finger held down by the thumb
RELAXED: Quad = (20.0, 0.0, 30.0, 18.0)

# Thumb shapes, degrees (CMC flex, CMC abduction, MCP flex, IP flex).  Named by
# where the thumb tip ends up; checked against FK pictures.
TH_ALONGSIDE: Quad = (0.0, 0.0, 53.0, 38.0)  # A: up the radial side of the fist, tip at the index PIP
TH_ACROSS_PALM: Quad = (49.0, 0.0, 51.0, 85.0)  # B: folded across the palm, tip by the ring MCP
TH_ACROSS_FINGERS: Quad = (10.0, 35.0, 54.0, 48.0)  # S: across the front of the curled fingers
TH_HOLD_RING_LITTLE: Quad = (50.0, 27.0, 31.0, 54.0)  # U/V: tip on the curled ring finger
TH_HOLD_LITTLE: Quad = (60.0, 14.0, 54.0, 31.0)  # W: tip on the curled little finger
TH_HOLD_MIDDLE: Quad = (29.0, 31.0, 35.0, 61.0)  # one/X: tip on the middle's middle phalanx
TH_OUT: Quad = (-20.0, 5.0, 0.0, 0.0)  # L/Y: out to the side, about 90 deg from the index
TH_RELAXED: Quad = (10.0, 30.0, 10.0, 10.0)


def curl(mcp: float, pip: float, abd: float = 0.0, dip: float | None = None) -> Quad:
    """One finger's quad, degrees, with DIP defaulting to the physiological 2/3 of PIP."""
    return (mcp, abd, pip, DIP_PIP_RATIO * pip if dip is None else dip)


def check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise PoseLibraryError(f"rng must be a numpy Generator (np.random.default_rng(seed)), got {type(rng).__name__}")
    return rng


def check_configs(configs: np.ndarray, name: str) -> np.ndarray:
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
    arr = check_configs(configs, "configs")
    return np.all((arr >= FINGER_LOWER - tolerance) & (arr <= FINGER_UPPER + tolerance), axis=1)
