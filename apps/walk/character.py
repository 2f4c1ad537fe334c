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

Tracked fingertips.  The tracker's fingertips jitter in the hand frame by about as much as
a finger lifts, so the rules above, taken literally (``LITERAL``), step on every wobble.
The default rules (``ROBUST``, ``StepRules``) keep the mechanism and add what a user-facing
app would: a one-euro filter on the targets and the heading, a swing that must first rise
``lift_min`` above the planted foot and land ``step_min`` away from it, and each foot's
depth taken relative to its own recent stance level (a finger the tracker holds a little
more curled is not a foot that never lifts).  None of it reads the truth.  The feet follow
the filtered targets; ``Pose.feet_error`` measures them against the raw ones, so the
filter's lag shows there.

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


@dataclass(frozen=True)
class StepRules:
    """How the walker turns noisy fingertips into steps (leg lengths, Hz).

    filter_hz, filter_beta: the one-euro filter (``colorglove.apps.filters``) on the feet's
    targets and the heading: cutoff at rest (Hz; None: no filter) and its rise per leg
    length per second of target speed.  switch_margin: the swing foot takes over when
    lower than the planted one by this (hysteresis).  lift_min: ... and only after it has
    risen at least this above the planted foot since the last step (a swing, not a wobble
    about the ground).  step_min: ... and lands at least this far, forwards or backwards,
    from the planted foot (a stride, not a shuffle).  baseline_s: each foot's stance
    level is how low it went (80th percentile of its depth) over the last ``baseline_s``
    seconds of walking (None: no baseline), and the feet's depths are compared relative
    to their own stance levels: a tracker that holds one finger a little more curled than the other (a bias,
    not jitter) then does not keep that foot planted.
    """

    filter_hz: float | None = None
    filter_beta: float = 0.0
    switch_margin: float = SWITCH_MARGIN
    lift_min: float = 0.0
    step_min: float = 0.0
    baseline_s: float | None = None


#: The first version's rules: every crossing of the two feet by the margin is a step.
#: Exact on the ground truth; the tracker's fingertip jitter (about 12 mm in the hand
#: frame against a 19 mm lift) makes it step on every wobble.
LITERAL = StepRules()
#: Tuned on the bench's ``finger-walk`` clip (seed name ``synth:finger-walk:plain``), tracked
#: with the 100k database; checked on two other seeds (docs/apps.md).  A true swing lifts a
#: foot about 0.2 leg lengths and lands it about 0.5 ahead of the planted one.
ROBUST = StepRules(filter_hz=2.0, filter_beta=2.0, switch_margin=0.03, lift_min=0.03, step_min=0.15, baseline_s=3.0)


@dataclass
class Pose:
    """The character in one frame, world frame, metres.

    pelvis: (3,).  heading: radians about +z.  hips, knees, ankles, targets: (2, 3)
    (left, right); ``targets`` are the filtered ones the legs reach for, ``raw_targets``
    where the fingertips put them this frame (the same without a filter).
    planted: the planted foot (LEFT or RIGHT).
    """

    pelvis: np.ndarray
    heading: float
    hips: np.ndarray
    knees: np.ndarray
    ankles: np.ndarray
    targets: np.ndarray
    planted: int
    raw_targets: np.ndarray | None = None

    def feet_error(self) -> np.ndarray:
        """(2,) distance of each ankle to where its fingertip puts it this frame (the raw
        target: filter lag and reach both count), leg lengths."""
        t = self.targets if self.raw_targets is None else self.raw_targets
        return np.linalg.norm(self.ankles - t, axis=1) / LEG_M


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_HIPS_LOCAL = np.array([[0.0, HIP_HALF_WIDTH_M, 0.0], [0.0, -HIP_HALF_WIDTH_M, 0.0]])


@dataclass
class Walker:
    """The stepping state machine (see the module notes); ``update`` once per frame.

    rules: ``StepRules`` (default ``ROBUST``; ``LITERAL`` for the unfiltered first version).
    fps: frame rate assumed when ``update`` is given no time stamp, Hz.
    """

    rules: StepRules = ROBUST
    fps: float = 30.0
    pelvis_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    heading: float = 0.0
    planted: int | None = None
    anchor: np.ndarray = field(default_factory=lambda: np.zeros(2))
    steps: int = 0
    step_frames: list[int] = field(default_factory=list)
    step_times: list[float] = field(default_factory=list)
    distance_m: float = 0.0
    frames: int = 0
    _heading0: float | None = None
    _last: Pose | None = None
    _lifted: bool = False
    _filters: tuple | None = None
    _depths: list = field(default_factory=list)

    @property
    def last(self) -> Pose | None:
        """The character's latest pose (None before any hand)."""
        return self._last

    def _filtered(self, local: np.ndarray, heading: float, t_s: float) -> tuple[np.ndarray, float]:
        if self.rules.filter_hz is None:
            return local, heading
        if self._filters is None:
            from colorglove.apps.filters import OneEuro

            self._filters = (OneEuro(self.rules.filter_hz, self.rules.filter_beta),
                             OneEuro(self.rules.filter_hz, self.rules.filter_beta))
        # the heading is filtered as a unit vector: no jump at +-pi
        c = self._filters[1](np.array([np.cos(heading), np.sin(heading)]), t_s)
        return self._filters[0](local, t_s), float(np.arctan2(c[1], c[0]))

    def update(self, kp: np.ndarray | None, t_s: float | None = None) -> Pose | None:
        """Advance one frame with keypoints (21, 3) mm camera frame, or None (no hand:
        the character stands as it was), taken at ``t_s`` seconds (default: frame count / fps).
        Returns the character's pose (None before any hand)."""
        self.frames += 1
        if kp is None:
            return self._last
        t_s = (self.frames - 1) / self.fps if t_s is None else float(t_s)
        raw_local, raw_heading = foot_targets_local(np.asarray(kp, dtype=np.float64))
        local, hand_heading = self._filtered(raw_local, raw_heading, t_s)
        if self._heading0 is None:
            self._heading0 = hand_heading
        # the character starts facing +x; it turns as the hand turns
        heading = float(np.angle(np.exp(1j * (hand_heading - self._heading0))))
        rot = _rot_z(heading)
        rel = _HIPS_LOCAL + local * LEG_M  # ankles' targets relative to the pelvis, character axes
        depth = -rel[:, 2]
        rules = self.rules
        if rules.baseline_s is not None:
            # each foot's stance level: the 80th percentile of its depth (how low it goes)
            # over the last baseline_s seconds of walking; samples are taken only within
            # baseline_s of a step, so standing still, on one foot or two, levels nothing
            if self.step_times and t_s - self.step_times[-1] <= rules.baseline_s:
                self._depths.append((t_s, depth.copy()))
            while self._depths and self._depths[0][0] < t_s - rules.baseline_s:
                del self._depths[0]
            if self._depths:
                level = np.percentile(np.array([d for _, d in self._depths]), 80.0, axis=0)
                # trusted in proportion to the history behind it: over the first frames each
                # foot's percentile is just its own depth, which would erase the difference
                # between the feet that says which one stands
                trust = min(1.0, (t_s - self._depths[0][0]) / rules.baseline_s)
                depth = depth - trust * (level - level.mean())
                rel = rel.copy()
                rel[:, 2] = -depth
        lower = int(np.argmax(depth))
        if self.planted is None:
            self.planted = lower
            self.anchor = self.pelvis_xy + (rot @ rel[lower])[:2]
        else:
            swing = 1 - self.planted
            # a swing must first leave the ground: risen lift_min above the planted foot
            if rules.lift_min <= 0 or depth[self.planted] - depth[swing] >= rules.lift_min * LEG_M:
                self._lifted = True
            stride = abs(rel[swing, 0] - rel[self.planted, 0])
            if (lower == swing and depth[swing] > depth[self.planted] + rules.switch_margin * LEG_M
                    and self._lifted and stride >= rules.step_min * LEG_M):
                # touchdown of the other foot: it becomes the anchor where its target is now
                self.planted = swing
                self.anchor = self.pelvis_xy + (rot @ rel[swing])[:2]
                self.steps += 1
                self.step_frames.append(self.frames - 1)
                self.step_times.append(t_s)
                self._lifted = False
        new_xy = self.anchor - (rot @ rel[self.planted])[:2]
        self.distance_m += float(np.linalg.norm(new_xy - self.pelvis_xy))
        self.pelvis_xy = new_xy
        self.heading = heading
        pelvis = np.array([new_xy[0], new_xy[1], float(depth.max()) + ANKLE_HEIGHT_M])
        targets = pelvis + rel @ rot.T
        raw_targets = targets
        if rules.filter_hz is not None:
            # where this frame's fingertips put the feet, with the raw heading, about the same pelvis
            raw_rot = _rot_z(float(np.angle(np.exp(1j * (raw_heading - self._heading0)))))
            raw_targets = pelvis + (_HIPS_LOCAL + raw_local * LEG_M) @ raw_rot.T
        hips = pelvis + _HIPS_LOCAL @ rot.T
        pole = rot @ np.array([1.0, 0.0, 0.0])
        knees, ankles = np.zeros((2, 3)), np.zeros((2, 3))
        for f in (LEFT, RIGHT):
            knees[f], ankles[f] = two_bone_ik(hips[f], targets[f], pole)
        self._last = Pose(pelvis, heading, hips, knees, ankles, targets, self.planted, raw_targets)
        return self._last
