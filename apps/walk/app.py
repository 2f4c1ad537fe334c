"""``colorglove app walk``: the character of ``colorglove.apps.walk.character`` driven by a hand
source, rendered by MuJoCo offscreen (cast shadows on a checkered ground) into a video, and
live with ``--show``.

The character's segments are mocap bodies of a MuJoCo model used only as a renderer
(no physics is stepped): each frame sets their positions and orientations from the IK.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from colorglove.apps.hand_input import HandFrame, hand_frames
from colorglove.apps.mjview import quat_z_to
from colorglove.apps.walk.character import (
    ANKLE_HEIGHT_M,
    FOOT_LENGTH_M,
    LEFT,
    RIGHT,
    ROBUST,
    SHIN_M,
    THIGH_M,
    TORSO_M,
    Pose,
    StepRules,
    Walker,
)

log = logging.getLogger("colorglove")

#: Footprints left on the ground (the latest planted places), drawn as flat marks.
N_FOOTPRINTS = 24
_BODIES = ("pelvis", "torso", "head", "thigh_l", "thigh_r", "shin_l", "shin_r", "foot_l", "foot_r",
           "target_l", "target_r")


def scene_xml() -> str:
    """The MuJoCo model of the character (mocap bodies) on a checkered ground."""
    caps = {"thigh": (0.055, THIGH_M / 2), "shin": (0.045, SHIN_M / 2)}
    legs = ""
    for side, rgba in (("l", "0.25 0.45 0.85 1"), ("r", "0.85 0.45 0.25 1")):
        for seg, (r, hl) in caps.items():
            legs += (f'<body name="{seg}_{side}" mocap="true"><geom type="capsule" size="{r} {hl}" '
                     f'rgba="{rgba}" contype="0" conaffinity="0"/></body>\n')
        legs += (f'<body name="foot_{side}" mocap="true"><geom type="box" size="{FOOT_LENGTH_M / 2} 0.045 '
                 f'{ANKLE_HEIGHT_M / 2 - 0.005}" pos="{FOOT_LENGTH_M / 2 - 0.05} 0 0" rgba="{rgba}" '
                 f'contype="0" conaffinity="0"/></body>\n')
        legs += (f'<body name="target_{side}" mocap="true"><geom type="sphere" size="0.03" '
                 f'rgba="1 0.1 0.1 0.5" contype="0" conaffinity="0"/></body>\n')
    prints = "".join(f'<body name="print{i}" mocap="true" pos="0 0 -5"><geom type="box" size="0.09 0.04 0.002" '
                     f'rgba="0.25 0.25 0.3 0.55" contype="0" conaffinity="0"/></body>\n' for i in range(N_FOOTPRINTS))
    # statistic: the scene's scale, which sets the shadow map's depth range (the 80 m ground
    # would otherwise spread it so thin that the shadows speckle)
    return f"""<mujoco model="walk">
  <statistic extent="3" center="0 0 0.5"/>
  <visual><quality shadowsize="2048"/><global offwidth="1280" offheight="960"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.3 0.3 0.3"/></visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.62 0.74 0.88" rgb2="0.95 0.96 0.98"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.80" rgb2="0.62 0.64 0.66"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="40 40"/>
  </asset>
  <worldbody>
    <geom name="ground" type="plane" size="40 40 0.1" material="grid" contype="0" conaffinity="0"/>
    <body name="pelvis" mocap="true">
      <geom type="box" size="0.08 0.15 0.07" rgba="0.3 0.3 0.35 1" contype="0" conaffinity="0"/>
      <light pos="0.6 0.4 4.0" dir="-0.15 -0.1 -1" directional="false" castshadow="true"
             diffuse="0.7 0.7 0.7" cutoff="35" exponent="1"/>
    </body>
    <body name="torso" mocap="true"><geom type="capsule" size="0.12 {TORSO_M / 2 - 0.1}"
          rgba="0.35 0.6 0.4 1" contype="0" conaffinity="0"/></body>
    <body name="head" mocap="true"><geom type="sphere" size="0.11" rgba="0.9 0.75 0.6 1"
          contype="0" conaffinity="0"/></body>
    {legs}
    {prints}
  </worldbody>
</mujoco>"""


def _quat_yaw(a: float) -> np.ndarray:
    return np.array([np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)])


class CharacterView:
    """The character's MuJoCo scene and an offscreen renderer following it."""

    def __init__(self, size: tuple[int, int] | None = None):
        from colorglove.apps.mjview import FRAME_SIZE, Renderer, load_mujoco

        mj = load_mujoco()
        self._mj = mj
        self.model = mj.MjModel.from_xml_string(scene_xml())
        self.data = mj.MjData(self.model)
        self._mocap = {n: int(self.model.body(n).mocapid[0]) for n in _BODIES}
        self._prints = [int(self.model.body(f"print{i}").mocapid[0]) for i in range(N_FOOTPRINTS)]
        self._n_prints = 0
        self._planted: int | None = None
        self.renderer = Renderer(self.model, size or FRAME_SIZE)

    def footprint(self, p: Pose) -> None:
        """Leave a footprint where a foot has just been planted (call once per frame)."""
        if self._planted is None or p.planted != self._planted:
            m = self._prints[self._n_prints % N_FOOTPRINTS]
            self.data.mocap_pos[m] = (p.ankles[p.planted, 0] + 0.06 * np.cos(p.heading),
                                      p.ankles[p.planted, 1] + 0.06 * np.sin(p.heading), 0.002)
            self.data.mocap_quat[m] = _quat_yaw(p.heading)
            self._n_prints += 1
        self._planted = p.planted

    def set_pose(self, p: Pose) -> None:
        d, m = self.data, self._mocap

        def put(name, pos, quat):
            d.mocap_pos[m[name]] = pos
            d.mocap_quat[m[name]] = quat

        yaw = _quat_yaw(p.heading)
        put("pelvis", p.pelvis, yaw)
        put("torso", p.pelvis + [0, 0, TORSO_M / 2 + 0.05], yaw)
        put("head", p.pelvis + [0, 0, TORSO_M + 0.2], yaw)
        for f, s in ((LEFT, "l"), (RIGHT, "r")):
            put(f"thigh_{s}", 0.5 * (p.hips[f] + p.knees[f]), quat_z_to(p.hips[f] - p.knees[f]))
            put(f"shin_{s}", 0.5 * (p.knees[f] + p.ankles[f]), quat_z_to(p.knees[f] - p.ankles[f]))
            put(f"foot_{s}", p.ankles[f] - [0, 0, ANKLE_HEIGHT_M / 2], yaw)
            put(f"target_{s}", p.targets[f], np.array([1.0, 0, 0, 0]))
        self._mj.mj_forward(self.model, d)

    def render(self, p: Pose) -> np.ndarray:
        self.set_pose(p)
        self.renderer.look(p.pelvis - [0, 0, 0.3], distance=3.6, azimuth=125.0, elevation=-18.0)
        return self.renderer.render(self.data)

    def close(self) -> None:
        self.renderer.close()


@dataclass
class WalkRun:
    """What a walk run gave: per frame the character (None before the first hand) and the totals."""

    poses: list[Pose | None] = field(default_factory=list)
    steps: int = 0
    step_frames: list[int] = field(default_factory=list)
    distance_m: float = 0.0
    frames: int = 0
    found: int = 0

    def feet_error(self) -> float:
        """Mean over frames and feet of the ankle-to-target distance, leg lengths (nan: no hand)."""
        e = [p.feet_error() for p in self.poses if p is not None]
        return float(np.mean(e)) if e else float("nan")

    def net_m(self) -> float:
        """Straight-line distance from the first pose to the last, m."""
        p = [x for x in self.poses if x is not None]
        return float(np.linalg.norm(p[-1].pelvis[:2] - p[0].pelvis[:2])) if p else 0.0

    def summary(self) -> dict:
        fe = self.feet_error()
        return {"frames": self.frames, "hand_found": self.found, "steps": self.steps,
                "distance_m": round(self.distance_m, 4), "distance_leg_lengths": round(self.distance_m / (THIGH_M + SHIN_M), 3),
                "net_leg_lengths": round(self.net_m() / (THIGH_M + SHIN_M), 3),
                "feet_to_target_leg_lengths": None if not np.isfinite(fe) else round(fe, 5)}


def _overlay(img: np.ndarray, frame: HandFrame, walker: Walker) -> np.ndarray:
    from colorglove.apps.mjview import caption

    text = f"steps {walker.steps}  walked {walker.distance_m:.2f} m" + ("" if frame.found else "  (no hand)")
    return caption(img, text, frame.image)


def run_walk(frames, *, video: Path | str | None = None, show: bool = False, last_frame: Path | str | None = None,
             fps: float = 30.0, rules: StepRules = ROBUST) -> WalkRun:
    """Walk the character through ``frames`` (an iterable of ``HandFrame``); render into
    ``video`` and/or a window when asked, the last rendered frame into ``last_frame`` (PNG).
    ``rules``: how fingertips become steps (``colorglove.apps.walk.character.StepRules``)."""
    from colorglove.apps.mjview import SceneOutputs

    walker, run = Walker(rules=rules, fps=fps), WalkRun()
    with SceneOutputs(video=video, show=show, last_frame=last_frame, fps=fps) as outputs:
        view = CharacterView() if outputs.wanted else None
        try:
            for fr in frames:
                pose = walker.update(fr.keypoints_mm if fr.found else None, fr.time_s)
                run.poses.append(pose)
                run.frames += 1
                run.found += int(fr.found)
                if view is not None and pose is not None:
                    view.footprint(pose)
                if outputs.every and pose is not None and not outputs.emit(_overlay(view.render(pose), fr, walker)):
                    break
            if view is not None and not outputs.every and walker.last is not None:
                outputs.keep(_overlay(view.render(walker.last), fr, walker))  # rendered once, at the end
        finally:
            if view is not None:
                view.close()
    run.steps, run.distance_m, run.step_frames = walker.steps, walker.distance_m, list(walker.step_frames)
    return run


def walk_source(source: str, *, artifacts: Path | str | None, out: Path | str | None, show: bool = False,
                truth: bool = True, max_frames: int | None = None, last_frame: Path | str | None = None) -> dict:
    """The ``app walk`` command: a source (see ``colorglove.apps.hand_input``) walked, summary returned."""
    run = run_walk(hand_frames(source, artifacts, truth=truth, max_frames=max_frames), video=out, show=show,
                   last_frame=last_frame)
    return run.summary()
