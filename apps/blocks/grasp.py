"""Grasping in the blocks scene: when a block is held, and the springs that hold it.

Grasp (the paper: "when we detect that a block is within the grasp of the hand, it is
connected to the hand with weak, critically damped springs").  A grasp of block b
starts when, in one frame,

- the thumb tip and another fingertip (index or middle) are each within
  ``CONTACT_M`` of b's surface, on opposite sides of it (b's centre lies between
  them along the line joining them), and
- the hand is closing: their distance (the aperture) has shrunk by at least
  ``CLOSING_M`` over the last ``CLOSING_FRAMES`` frames.

It ends when the hand opens: the aperture grows ``RELEASE_M`` past the smallest it
reached during the grasp, or the hand is lost for more than ``LOST_FRAMES`` frames.

Springs.  At the start the block's pose is stored relative to the *grip frame*:
origin at the midpoint of the two tips, axes of the hand frame.  Each physics step
a linear spring and an angular spring pull the block towards that pose carried by
the current grip frame, with damping ``2 sqrt(k m)`` (critically damped), on the
block's velocity relative to the grip's.  The springs are weak (natural frequency
``SPRING_HZ``), so they also carry the block's weight (gravity compensated while
held): without that a weak spring lets the block sag out of the fingers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from colorglove.runtime.hand import Keypoint

CONTACT_M = 0.014
CLOSING_M = 0.002
CLOSING_FRAMES = 3
RELEASE_M = 0.010
LOST_FRAMES = 3
#: Natural frequency of the grasp springs, Hz (weak: the block lags a fast hand).
SPRING_HZ = 4.0
#: The fingertips that may oppose the thumb.
OPPOSING_TIPS = (Keypoint.INDEX_TIP, Keypoint.MIDDLE_TIP)


def box_distance(p: np.ndarray, centre: np.ndarray, rot: np.ndarray, half: float) -> float:
    """Distance, m, from point ``p`` (3,) to a cube (``centre`` (3,), ``rot`` (3, 3) body-to-world,
    half side ``half`` m); 0 inside."""
    local = rot.T @ (p - centre)
    return float(np.linalg.norm(np.maximum(np.abs(local) - half, 0.0)))


@dataclass
class Grasp:
    """A held block: its index, the opposing fingertip, and its pose in the grip frame."""

    block: int
    finger: int
    rel_pos: np.ndarray
    rel_rot: np.ndarray
    min_aperture: float
    start_frame: int


def find_grasp(kp_world: np.ndarray, apertures: dict[int, list[float]], blocks_pos: np.ndarray,
               blocks_rot: np.ndarray, half: float) -> tuple[int, int] | None:
    """(block, opposing tip) grasped this frame, or None.

    kp_world: (21, 3) m.  apertures: per opposing tip, its recent apertures (m, oldest
    first, this frame last).  blocks_pos (B, 3), blocks_rot (B, 3, 3): world.
    """
    thumb = kp_world[Keypoint.THUMB_TIP]
    for finger in OPPOSING_TIPS:
        hist = apertures[finger]
        if len(hist) <= CLOSING_FRAMES or hist[-1 - CLOSING_FRAMES] - hist[-1] < CLOSING_M:
            continue
        tip = kp_world[finger]
        for b in range(len(blocks_pos)):
            c, r = blocks_pos[b], blocks_rot[b]
            if box_distance(thumb, c, r, half) > CONTACT_M or box_distance(tip, c, r, half) > CONTACT_M:
                continue
            if (c - thumb) @ (tip - thumb) > 0 and (c - tip) @ (thumb - tip) > 0:
                return b, int(finger)
    return None


def rotvec_of(r: np.ndarray) -> np.ndarray:
    """(3,) rotation vector of a (3, 3) rotation."""
    from colorglove.runtime.rotations import matrix_to_rotvec

    return matrix_to_rotvec(r[None])[0]


def spring_wrench(pos, rot, vel, omega, target_pos, target_rot, target_vel, mass, inertia,
                  gravity: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
    """(force (3,) N, torque (3,) N m), world, of the grasp springs on a block.

    pos (3,) m, rot (3, 3), vel (3,) m/s, omega (3,) rad/s: the block; target_*: where
    the grip carries it; mass kg, inertia kg m^2 (a cube's, isotropic)."""
    w = 2 * np.pi * SPRING_HZ
    k, c = mass * w * w, 2 * mass * w  # c = 2 sqrt(k m): critically damped
    kr, cr = inertia * w * w, 2 * inertia * w
    force = k * (target_pos - pos) + c * (target_vel - vel) + np.array([0.0, 0.0, mass * gravity])
    torque = kr * rotvec_of(target_rot @ rot.T) - cr * omega
    return force, torque
