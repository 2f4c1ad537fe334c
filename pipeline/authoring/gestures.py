"""Common gestures, grasps of cylinders and spheres at several apertures, counting (``GESTURES``).
"""

from __future__ import annotations

import numpy as np

from colorglove.pipeline.authoring.fingers import (
    FIST,
    HELD,
    RELAXED,
    STRAIGHT,
    TH_ACROSS_FINGERS,
    TH_ACROSS_PALM,
    TH_HOLD_LITTLE,
    TH_HOLD_MIDDLE,
    TH_HOLD_RING_LITTLE,
    TH_OUT,
    TH_RELAXED,
    Quad,
    ang,
    curl,
)


def _cylinder_grasp(diameter_mm: float, thumb: Quad | None = None) -> np.ndarray:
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
    return ang(thumb, *fingers)


def _sphere_grasp(diameter_mm: float, thumb: Quad | None = None) -> np.ndarray:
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
    return ang(thumb, *fingers)


#: Apertures of the grasps, millimetres (object diameter).
CYLINDER_DIAMETERS_MM = (25.0, 45.0, 70.0)
SPHERE_DIAMETERS_MM = (40.0, 60.0, 85.0)
# Thumbs of the narrow grasps, degrees: the formula's thumb runs into the fingers
# there, these wrap over the index and middle instead (found by a clearance search
# against FK and checked in the gesture sheet).
_GRASP_THUMBS: dict[tuple[str, float], Quad] = {
    ("cylinder", 25.0): (-19.0, 54.0, 58.0, 85.0),
    ("cylinder", 45.0): (-17.0, 67.0, 15.0, 84.0),
    ("sphere", 40.0): (-3.0, 52.0, 22.0, 65.0),
}

GESTURES: dict[str, np.ndarray] = {
    # all four fingers curled tight, thumb across the front of index and middle
    "fist": ang(TH_ACROSS_FINGERS, FIST, FIST, FIST, FIST),
    # flat hand, fingers together, thumb alongside
    "flat": ang((25, 5, 5, 0), (0, -2, 0, 0), STRAIGHT, (0, 2, 0, 0), (0, 3, 0, 0)),
    # all five spread as wide as they go
    "spread": ang((-18, 10, 0, 0), (0, 18, 0, 0), (0, 2, 0, 0), (0, -12, 0, 0), (0, -18, 0, 0)),
    # index points, the others curled, thumb on the middle finger
    "point": ang(TH_HOLD_MIDDLE, STRAIGHT, FIST, FIST, FIST),
    # precision pinch: thumb and index tips together, others relaxed and curled
    "pinch": ang((19, 43, 19, 25), curl(45, 55), curl(45, 60), curl(50, 65), curl(55, 70)),
    # "OK": thumb and index form a ring, the others straight and spread a little
    "ok": ang((18, 36, 14, 27), curl(45, 60), (0, 0, 0, 0), (5, -5, 0, 0), (10, -10, 0, 0)),
    # fist with the thumb straight up
    "thumbs_up": ang((28, 14, 9, 14), FIST, FIST, FIST, FIST),
    # index and middle up in a V, thumb holds ring and little
    "victory": ang(TH_HOLD_RING_LITTLE, (0, 12, 0, 0), (0, -10, 0, 0), HELD, HELD),
    # "call me": thumb and little out (like Y), the others curled
    "call": ang(TH_OUT, FIST, FIST, FIST, (0, -20, 0, 0)),
    # "rock": index and little up, middle and ring held by the thumb
    "rock": ang((33, 30, 28, 61), (0, 8, 0, 0), HELD, HELD, (0, -12, 0, 0)),
    # claw: MCPs straight, PIPs and DIPs bent, fingers a little spread
    "claw": ang((0, 40, 20, 30), (5, 10, 75, 55), (5, 0, 75, 55), (5, -6, 75, 55), (5, -12, 75, 55)),
    # relaxed hand at rest: a gentle cascade of flexion towards the little finger
    "rest": ang(TH_RELAXED, RELAXED, (25, 0, 35, 22), (30, -2, 40, 26), (35, -5, 45, 30)),
    **{f"cylinder_{int(d)}mm": _cylinder_grasp(d, _GRASP_THUMBS.get(("cylinder", d))) for d in CYLINDER_DIAMETERS_MM},
    **{f"sphere_{int(d)}mm": _sphere_grasp(d, _GRASP_THUMBS.get(("sphere", d))) for d in SPHERE_DIAMETERS_MM},
    # counting on the fingers, Western style: index first, thumb last
    "count_1": ang(TH_HOLD_MIDDLE, STRAIGHT, FIST, FIST, FIST),
    "count_2": ang(TH_HOLD_RING_LITTLE, (0, 10, 0, 0), (0, -8, 0, 0), HELD, HELD),
    "count_3": ang(TH_HOLD_LITTLE, (0, 12, 0, 0), (0, 0, 0, 0), (0, -10, 0, 0), HELD),
    "count_4": ang(TH_ACROSS_PALM, (0, 10, 0, 0), (0, 2, 0, 0), (0, -6, 0, 0), (0, -14, 0, 0)),
    "count_5": ang((-18, 10, 0, 0), (0, 14, 0, 0), (0, 2, 0, 0), (0, -8, 0, 0), (0, -15, 0, 0)),
}
