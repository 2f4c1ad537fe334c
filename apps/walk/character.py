"""A character walked by two fingertips (paper section 6.1, after Sturman and Zeltzer 1993).

World frame: metres, +z up, the ground plane at z = 0.  The character: a pelvis, a
torso and head above it, two legs of thigh, shin and foot.

Mapping.  Each frame, the hand frame is estimated from the palm keypoints
(``colorglove.runtime.hand.hand_frames``: +y from the wrist towards the middle MCP,
+x towards the thumb side, +z out of the palm).  With the palm down, +y is where the
hand walks, +x is its left (a right hand), +z is down.  The index fingertip
relative to the index MCP and the middle fingertip relative to the middle MCP,
in that frame, scaled by ``leg length / index finger length``, are the left and right
ankles' targets relative to the left and right hips.  Turning the hand about the
vertical (the camera is assumed level: camera -y is up) turns the character.

Walking.  The lowest target touches the ground: it sets the pelvis height.  One foot
is *planted* at a time (the lower one; the other takes over when it is lower by
``SWITCH_MARGIN`` leg lengths: hysteresis against jitter).  A planted foot keeps its
place on the ground (horizontally: its height may rise by up to the margin before
the other foot takes over, as the pelvis follows the lowest foot), so as its finger slides backwards under the hand the pelvis
moves forwards: alternating finger steps make the character walk, still fingers
leave it standing.  Each change of planted foot is a step.

Legs: two-bone IK from hip to ankle target with the knee bending forward (the
character's heading is the knee direction); a target out of reach leaves the ankle
as near as the leg reaches, and that distance is what ``feet_error`` reports.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from colorglove.runtime.hand import Keypoint, hand_frames

#: Body proportions, metres.
THIGH_M = 0.45
SHIN_M = 0.45
LEG_M = THIGH_M + SHIN_M
HIP_HALF_WIDTH_M = 0.11
ANKLE_HEIGHT_M = 0.06  # ankle above the ground when the foot is flat on it
FOOT_LENGTH_M = 0.22
TORSO_M = 0.55
#: A swing foot takes over as planted when it is lower than the planted one by this, leg lengths.
SWITCH_MARGIN = 0.03
#: Unit vector "up" in the camera frame (OpenCV axes, a level camera).
CAMERA_UP = np.array([0.0, -1.0, 0.0])

LEFT, RIGHT = 0, 1
#: Finger driving each foot: (tip, MCP) keypoints; the index is on the thumb side, the left.
FOOT_FINGERS = ((Keypoint.INDEX_TIP, Keypoint.INDEX_MCP), (Keypoint.MIDDLE_TIP, Keypoint.MIDDLE_MCP))


def finger_length(kp: np.ndarray) -> float:
    """Index finger length, MCP to tip along its bones, mm, of keypoints (21, 3)."""
    ch = kp[[Keypoint.INDEX_MCP, Keypoint.INDEX_PIP, Keypoint.INDEX_DIP, Keypoint.INDEX_TIP]]
    return float(np.linalg.norm(np.diff(ch, axis=0), axis=1).sum())


def foot_targets_local(kp: np.ndarray) -> tuple[np.ndarray, float]:
    """(targets (2, 3): left and right ankle relative to its hip, leg lengths, character
    axes (forward, left, up); heading (radians, about the vertical)) from keypoints
    (21, 3) mm, camera frame."""
    T = hand_frames(kp[None])[0]
    r = T[:3, :3]  # columns: hand x, y, z in the camera frame
    scale = 1.0 / max(finger_length(kp), 1e-6)
    out = np.zeros((2, 3))
    for foot, (tip, mcp) in enumerate(FOOT_FINGERS):
        v = r.T @ (kp[tip] - kp[mcp]) * scale  # hand frame
        out[foot] = (v[1], v[0], -v[2])
    # heading: the hand's forward axis seen from above, in the right-handed top view
    # (camera x, camera z, up)
    fwd = r[:, 1]
    heading = float(np.arctan2(fwd[2], fwd[0]))
    return out, heading


def two_bone_ik(hip: np.ndarray, target: np.ndarray, pole: np.ndarray, a: float = THIGH_M,
                b: float = SHIN_M) -> tuple[np.ndarray, np.ndarray]:
    """(knee (3,), ankle (3,)) of a leg from ``hip`` towards ``target`` (3,) m, bones ``a``
    and ``b`` m, the knee on the side of ``pole`` (3,) (a direction)."""
    d = target - hip
    dist = float(np.linalg.norm(d))
    u = d / dist if dist > 1e-9 else np.array([0.0, 0.0, -1.0])
    reach = float(np.clip(dist, abs(a - b) + 1e-6, a + b - 1e-6))
    cos_h = (a * a + reach * reach - b * b) / (2 * a * reach)
    sin_h = np.sqrt(max(0.0, 1 - cos_h * cos_h))
    n = pole - (pole @ u) * u
    nn = float(np.linalg.norm(n))
    if nn < 1e-9:  # the pole along the leg: any perpendicular will do
        n = np.cross(u, [0.0, 1.0, 0.0]) if abs(u[1]) < 0.9 else np.cross(u, [1.0, 0.0, 0.0])
        nn = float(np.linalg.norm(n))
    n = n / nn
    knee = hip + a * (cos_h * u + sin_h * n)
    return knee, hip + u * reach


@dataclass
class Pose:
    """The character in one frame, world frame, metres.

    pelvis: (3,).  heading: radians about +z.  hips, knees, ankles, targets: (2, 3)
    (left, right).  planted: the planted foot (LEFT or RIGHT).
    """

    pelvis: np.ndarray
    heading: float
    hips: np.ndarray
    knees: np.ndarray
    ankles: np.ndarray
    targets: np.ndarray
    planted: int

    def feet_error(self) -> np.ndarray:
        """(2,) distance of each ankle to its target, leg lengths."""
        return np.linalg.norm(self.ankles - self.targets, axis=1) / LEG_M


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Walker:
    """The stepping state machine (see the module notes); ``update`` once per frame."""

    pelvis_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    heading: float = 0.0
    planted: int | None = None
    anchor: np.ndarray = field(default_factory=lambda: np.zeros(2))
    steps: int = 0
    step_frames: list[int] = field(default_factory=list)
    distance_m: float = 0.0
    frames: int = 0
    _heading0: float | None = None
    _last: Pose | None = None

    @property
    def last(self) -> Pose | None:
        """The character's latest pose (None before any hand)."""
        return self._last

    def update(self, kp: np.ndarray | None) -> Pose | None:
        """Advance one frame with keypoints (21, 3) mm camera frame, or None (no hand:
        the character stands as it was).  Returns the character's pose (None before any hand)."""
        self.frames += 1
        if kp is None:
            return self._last
        local, hand_heading = foot_targets_local(np.asarray(kp, dtype=np.float64))
        if self._heading0 is None:
            self._heading0 = hand_heading
        # the character starts facing +x; it turns as the hand turns
        heading = float(np.angle(np.exp(1j * (hand_heading - self._heading0))))
        rot = _rot_z(heading)
        hips_local = np.array([[0.0, HIP_HALF_WIDTH_M, 0.0], [0.0, -HIP_HALF_WIDTH_M, 0.0]])
        rel = hips_local + local * LEG_M  # ankles' targets relative to the pelvis, character axes
        depth = -rel[:, 2]
        lower = int(np.argmax(depth))
        if self.planted is None:
            self.planted = lower
            self.anchor = self.pelvis_xy + (rot @ rel[lower])[:2]
        elif lower != self.planted and depth[lower] > depth[self.planted] + SWITCH_MARGIN * LEG_M:
            # touchdown of the other foot: it becomes the anchor where its target is now
            self.planted = lower
            self.anchor = self.pelvis_xy + (rot @ rel[lower])[:2]
            self.steps += 1
            self.step_frames.append(self.frames - 1)
        new_xy = self.anchor - (rot @ rel[self.planted])[:2]
        self.distance_m += float(np.linalg.norm(new_xy - self.pelvis_xy))
        self.pelvis_xy = new_xy
        self.heading = heading
        pelvis = np.array([new_xy[0], new_xy[1], float(depth.max()) + ANKLE_HEIGHT_M])
        targets = pelvis + rel @ rot.T
        hips = pelvis + hips_local @ rot.T
        pole = rot @ np.array([1.0, 0.0, 0.0])
        knees, ankles = np.zeros((2, 3)), np.zeros((2, 3))
        for f in (LEFT, RIGHT):
            knees[f], ankles[f] = two_bone_ik(hips[f], targets[f], pole)
        self._last = Pose(pelvis, heading, hips, knees, ankles, targets, self.planted)
        return self._last
