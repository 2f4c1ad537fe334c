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


# --- grasping with the tracker's errors (issue 17) -----------------------------------------
#
# The rules above are exact on the ground truth and fail on tracked poses: the thumb tip is
# off by 3-4 cm in the hand frame, the hand's depth by 2-3 cm (and by up to 9 cm on single
# frames), and the thumb-index aperture jitters by 10 mm from one frame to the next, against
# 14 mm contact and 10 mm release margins.  ``GraspRules`` replaces each absolute test by one
# that those errors do not flip:
#
# - the hand proxy and the grasp read keypoints smoothed by a one-euro filter;
# - "closed" is the aperture relative to the hand's own open aperture (the 90th percentile of
#   its recent apertures), so a tracker that makes the hand a little small or the pinch a
#   little tight (a bias) does not read as a grasp or a release;
# - closing and opening are a state with hysteresis (closed below ``close_ratio``, open again
#   above ``open_ratio`` for ``open_frames`` frames), so a wobble across one threshold is
#   not a release;
# - a block is within the grasp when the grip point (between the thumb and the finger) lies
#   in a capture region around the block's centre, longer along the camera's line of sight
#   than across it: depth is what one camera measures worst (SPEC 7);
# - a released block settles: its sideways and spinning motion is damped for ``settle_frames``
#   so that the hand's last jitter does not throw it off the stack.


@dataclass(frozen=True)
class GraspRules:
    """Grasp detection for noisy hands (see the notes above).  None of it reads the truth.

    smooth_hz, smooth_beta: one-euro filter on the keypoints (cutoff at rest, Hz; its rise
    per m/s of keypoint speed, Hz; None: no filter).  close_ratio, open_ratio: the hand is
    closed when its aperture falls below ``close_ratio`` of its open aperture, open again
    when it has come back ``open_share`` of the way from its closed aperture (the median
    since it closed) to the open one, or above ``open_ratio`` of the open one, either held
    for ``open_frames`` frames.  open_window_s: the open
    aperture is the 90th percentile of the apertures of the last ``open_window_s`` seconds
    without a grasp.  capture_frames: a grasp may start up to this many frames after the
    hand closed (the grip reaches the block a little after the fingers close on it).
    capture_across_m, capture_along_m: the capture region's half sizes across and along the
    camera's line of sight, m.  settle_frames: frames of damping after a release.
    regrasp_frames: no grasp starts this many frames after a release (a hand that lets go
    is not taken to close again on the block it has just let go by one wobble).
    """

    smooth_hz: float | None = 1.5
    smooth_beta: float = 2.0
    close_ratio: float = 0.7
    open_ratio: float = 0.9
    open_share: float = 0.3
    open_frames: int = 2
    open_window_s: float = 3.0
    capture_frames: int = 6
    capture_across_m: float = 0.03
    capture_along_m: float = 0.06
    settle_frames: int = 10
    regrasp_frames: int = 10


#: Tuned on the bench's stack clips 0-4 tracked with the 100k database (clips 5-9 held out,
#: docs/apps.md); the truth closes a pinch to 0.56 of its open aperture.
ROBUST = GraspRules()


def capture_distance(grip: np.ndarray, centre: np.ndarray, eye: np.ndarray, rules: GraspRules) -> float:
    """Normalised distance (1 at the capture region's border) from a grip point to a block's
    centre, all (3,) world m: the offset split along the line of sight from ``eye`` (the
    camera, world m) through the block, and across it."""
    d = grip - centre
    ray = centre - eye
    ray = ray / max(float(np.linalg.norm(ray)), 1e-9)
    along = float(d @ ray)
    across = float(np.linalg.norm(d - along * ray))
    return float(np.hypot(across / rules.capture_across_m, along / rules.capture_along_m))


class HandCloser:
    """The hand's open / closed state from its aperture, relative to its own open aperture.

    ``update(aperture_m, t_s, holding)`` once per frame with the hand; ``lost()`` when the
    hand is not seen.  ``closed``: the state; ``closed_for``: frames since it closed.
    """

    def __init__(self, rules: GraspRules):
        self.rules = rules
        self.closed = False
        self.closed_for = 0
        self._open_run = 0
        self._history: list[tuple[float, float]] = []  # (time s, aperture m) without a grasp
        self._closed_aps: list[float] = []  # apertures since the hand closed, m

    def open_aperture(self) -> float | None:
        """The hand's open aperture, m (None before any history)."""
        if not self._history:
            return None
        return float(np.percentile([a for _, a in self._history], 90.0))

    def update(self, aperture_m: float, t_s: float, holding: bool) -> bool:
        """Advance one frame; returns ``closed``.  ``holding``: a block is held (its apertures
        say nothing about the open hand and are left out of the reference)."""
        r = self.rules
        if not holding:
            # while a block is held the window stands still: a long carry must not empty it
            self._history.append((t_s, aperture_m))
            while self._history[0][0] < t_s - r.open_window_s:
                del self._history[0]
        ref = self.open_aperture()
        ratio = 1.0 if ref is None or ref <= 0 else aperture_m / ref
        if not self.closed:
            if ratio < r.close_ratio:
                self.closed, self.closed_for, self._open_run = True, 0, 0
                self._closed_aps = [ratio]
        else:
            self.closed_for += 1
            self._closed_aps.append(ratio)
            # the opening is measured from how far this hand closed (a tracker may hold a
            # pinch tighter than it is, then open it to less than its open aperture)
            shut = float(np.median(self._closed_aps))
            opening = ratio > min(r.open_ratio, shut + r.open_share * (1.0 - shut))
            self._open_run = self._open_run + 1 if opening else 0
            if self._open_run >= r.open_frames:
                self.closed = False
        return self.closed

    def lost(self) -> None:
        """No hand this frame: the state is kept (the lost-hand rule releases a held block)."""
        if self.closed:
            self.closed_for += 1
