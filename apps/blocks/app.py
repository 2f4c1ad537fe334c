"""``colorglove app blocks``: pick up, carry, stack and release blocks with a tracked hand.

Per camera frame: the hand's 21 keypoints are mapped into the world
(``scene.camera_to_world``), the hand proxy's mocap bodies are set from them, the
grasp rules (``colorglove.apps.blocks.grasp``) start or end a grasp, and the
physics advances one frame period in ``TIMESTEP_S`` steps with the grasp springs
applied as external forces on the held block.  Rendered offscreen with cast shadows
into a video, and live with ``--show``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from colorglove.apps.blocks import grasp as gr
from colorglove.apps.blocks import scene as sc
from colorglove.apps.hand_input import HandFrame, hand_frames
from colorglove.apps.mjview import quat_z_to
from colorglove.runtime.hand import Keypoint, default_skeleton
from colorglove.runtime.hand import hand_frames as palm_frames

log = logging.getLogger("colorglove")

N_BLOCKS = len(sc.BLOCKS_MM)
#: A stacked block must lie within these of its place: horizontally and vertically (m),
#: and tilt (degrees) from standing upright.
STACK_TOL_XY_M = 0.015
STACK_TOL_Z_M = 0.008
STACK_TOL_TILT_DEG = 10.0


def _default_segment_lengths() -> np.ndarray:
    kp = default_skeleton().rest_keypoints / 1000.0
    return np.array([np.linalg.norm(kp[b] - kp[a]) for a, b in sc.SEGMENTS])


def _mat_to_quat(r: np.ndarray) -> np.ndarray:
    from colorglove.runtime.rotations import rotvec_to_quat

    return rotvec_to_quat(gr.rotvec_of(r)[None])[0]


@dataclass
class Event:
    """A grasp starting (``kind`` "start") or ending ("end") on ``block`` at ``frame``."""

    kind: str
    block: int
    frame: int


@dataclass
class BlocksRun:
    """What a run gave: the grasp events, the blocks' final poses and the costs."""

    events: list[Event] = field(default_factory=list)
    final_pos: np.ndarray | None = None
    final_rot: np.ndarray | None = None
    frames: int = 0
    found: int = 0
    sim_ms: list[float] = field(default_factory=list)
    render_ms: list[float] = field(default_factory=list)
    held_lift_m: dict[int, float] = field(default_factory=dict)

    def stacked(self) -> list[bool]:
        """Per level 0..2: is block ``level`` standing in its place on the stack?"""
        out = []
        for level in range(3):
            p, r = self.final_pos[level], self.final_rot[level]
            d = p - sc.place_world(level)
            tilt = np.rad2deg(np.arccos(np.clip(r[2, 2], -1, 1)))
            # a cube may rest on any face: tilt from the nearest face-up orientation
            tilt = min(tilt, *(np.rad2deg(np.arccos(np.clip(abs(r[2, j]), -1, 1))) for j in range(2)))
            out.append(bool(np.hypot(d[0], d[1]) <= STACK_TOL_XY_M and abs(d[2]) <= STACK_TOL_Z_M
                            and tilt <= STACK_TOL_TILT_DEG))
        return out

    def summary(self) -> dict:
        st = self.stacked()
        return {
            "frames": self.frames, "hand_found": self.found, "stacked_levels": st, "stacked": all(st),
            "grasps": sum(e.kind == "start" for e in self.events),
            "events": [[e.kind, e.block, e.frame] for e in self.events],
            "sim_ms_per_frame": round(float(np.mean(self.sim_ms)), 3) if self.sim_ms else None,
            "render_ms_per_frame": round(float(np.mean(self.render_ms)), 3) if self.render_ms else None,
        }


class BlocksSim:
    """The scene's physics, hand proxy and grasp state; ``step(frame)`` once per camera frame."""

    def __init__(self, *, fps: float = 30.0, depth_gain: float = 1.0, rules: gr.GraspRules | None = gr.ROBUST):
        from colorglove.apps.filters import OneEuro
        from colorglove.apps.mjview import load_mujoco

        mj = load_mujoco()
        self._mj = mj
        self.model = mj.MjModel.from_xml_string(sc.scene_xml(_default_segment_lengths()))
        self.data = mj.MjData(self.model)
        mj.mj_forward(self.model, self.data)
        self.fps = fps
        self.depth_gain = depth_gain
        self.n_sub = max(1, int(round(1.0 / fps / self.model.opt.timestep)))
        self.block_body = [self.model.body(f"block{i}").id for i in range(N_BLOCKS)]
        self.seg_mocap = [int(self.model.body(f"seg{j}").mocapid[0]) for j in range(len(sc.SEGMENTS))]
        self.palm_mocap = int(self.model.body("palm").mocapid[0])
        self.mass = float(self.model.body_mass[self.block_body[0]])
        self.inertia = float(self.model.body_inertia[self.block_body[0]][0])
        self.half = sc.BLOCK_MM / 2000.0
        self.grasp: gr.Grasp | None = None
        self.apertures: dict[int, list[float]] = {f: [] for f in gr.OPPOSING_TIPS}
        self.lost = 0
        self.frame = 0
        self.events: list[Event] = []
        self._grip_prev: np.ndarray | None = None
        #: None: the first version's rules (exact contact, closing by 2 mm, release 10 mm past
        #: the tightest), else ``grasp.GraspRules`` for tracked hands.
        self.rules = rules
        self._smooth = (OneEuro(rules.smooth_hz, rules.smooth_beta)
                        if rules is not None and rules.smooth_hz is not None else None)
        self.closer = gr.HandCloser(rules) if rules is not None else None
        self.eye = sc.camera_to_world(np.zeros(3), depth_gain)
        self._settle: tuple[int, int] | None = None  # (block, frames left) after a release
        self.hide_hand()

    # -- state -------------------------------------------------------------
    def blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions (6, 3) m, rotations (6, 3, 3)) of the blocks, world."""
        d = self.data
        return (np.array([d.xpos[b] for b in self.block_body]),
                np.array([d.xmat[b].reshape(3, 3) for b in self.block_body]))

    def hide_hand(self) -> None:
        """Park the hand proxy out of sight (no hand)."""
        for m in self.seg_mocap + [self.palm_mocap]:
            self.data.mocap_pos[m] = (0.0, 0.0, -5.0)

    def _set_hand(self, kp_w: np.ndarray, rot_w: np.ndarray) -> None:
        d = self.data
        for m, (a, b) in zip(self.seg_mocap, sc.SEGMENTS, strict=True):
            d.mocap_pos[m] = 0.5 * (kp_w[a] + kp_w[b])
            d.mocap_quat[m] = quat_z_to(kp_w[b] - kp_w[a])
        palm = kp_w[[Keypoint.WRIST, Keypoint.INDEX_MCP, Keypoint.MIDDLE_MCP, Keypoint.RING_MCP,
                     Keypoint.LITTLE_MCP]].mean(0)
        # the palm box sits a little towards the back of the hand (palm normal is +z of the hand)
        d.mocap_pos[self.palm_mocap] = palm - rot_w[:, 2] * 0.004
        d.mocap_quat[self.palm_mocap] = _mat_to_quat(rot_w)

    # -- one camera frame --------------------------------------------------
    def step(self, kp_mm: np.ndarray | None) -> None:
        """Advance one frame period with the hand's keypoints (21, 3) mm camera frame, or None."""
        grip = grip_rot = None
        if kp_mm is None:
            self.lost += 1
            self.hide_hand()
            for f in gr.OPPOSING_TIPS:
                self.apertures[f].clear()
            if self._smooth is not None:
                self._smooth.reset()  # the hand comes back where it is, not swept from where it was
            if self.closer is not None:
                self.closer.lost()
            if self.grasp is not None and self.lost > gr.LOST_FRAMES:
                self._end()
        else:
            self.lost = 0
            kp_mm = np.asarray(kp_mm, dtype=np.float64)
            if self._smooth is not None:
                kp_mm = self._smooth(kp_mm / 1000.0, self.frame / self.fps) * 1000.0  # filtered in m
            kp_w = sc.camera_to_world(kp_mm, self.depth_gain)
            rot_w = sc.CAM_TO_WORLD @ palm_frames(kp_mm[None])[0][:3, :3]
            self._set_hand(kp_w, rot_w)
            if self.rules is None:
                self._grasp_literal(kp_w, rot_w)
            else:
                self._grasp_robust(kp_w, rot_w)
            if self.grasp is not None:
                g = self.grasp
                grip = 0.5 * (kp_w[Keypoint.THUMB_TIP] + kp_w[g.finger])
                grip_rot = rot_w
        self._physics(grip, grip_rot)

    def _start(self, b: int, finger: int, kp_w: np.ndarray, rot_w: np.ndarray, aperture: float) -> None:
        pos, rot = self.blocks()
        o = 0.5 * (kp_w[Keypoint.THUMB_TIP] + kp_w[finger])
        self.grasp = gr.Grasp(b, finger, rot_w.T @ (pos[b] - o), rot_w.T @ rot[b], aperture, self.frame)
        self.events.append(Event("start", b, self.frame))
        self._grip_prev = None
        self._settle = None

    def _grasp_literal(self, kp_w: np.ndarray, rot_w: np.ndarray) -> None:
        """The first version's rules (``grasp`` module notes): exact on the truth."""
        for f in gr.OPPOSING_TIPS:
            h = self.apertures[f]
            h.append(float(np.linalg.norm(kp_w[f] - kp_w[Keypoint.THUMB_TIP])))
            del h[:-(gr.CLOSING_FRAMES + 1)]
        if self.grasp is None:
            pos, rot = self.blocks()
            hit = gr.find_grasp(kp_w, self.apertures, pos, rot, self.half)
            if hit is not None:
                self._start(hit[0], hit[1], kp_w, rot_w, self.apertures[hit[1]][-1])
        else:
            g = self.grasp
            ap = self.apertures[g.finger][-1]
            g.min_aperture = min(g.min_aperture, ap)
            if ap > g.min_aperture + gr.RELEASE_M:
                self._end()

    def _grasp_robust(self, kp_w: np.ndarray, rot_w: np.ndarray) -> None:
        """``grasp.GraspRules``: relative closing with hysteresis, a capture region (see there)."""
        r = self.rules
        thumb = kp_w[Keypoint.THUMB_TIP]
        aps = {f: float(np.linalg.norm(kp_w[f] - thumb)) for f in gr.OPPOSING_TIPS}
        finger = min(aps, key=aps.get) if self.grasp is None else self.grasp.finger
        # the pinch's aperture: the nearer of the opposing fingers (one signal whichever pinches)
        closed = self.closer.update(min(aps.values()), self.frame / self.fps, self.grasp is not None)
        if self.grasp is None:
            recent = self.events and self.events[-1].kind == "end" and self.frame - self.events[-1].frame < r.regrasp_frames
            if closed and self.closer.closed_for <= r.capture_frames and not recent:
                grip = 0.5 * (thumb + kp_w[finger])
                pos, _ = self.blocks()
                d = [gr.capture_distance(grip, c, self.eye, r) for c in pos]
                b = int(np.argmin(d))
                if d[b] <= 1.0:
                    self._start(b, int(finger), kp_w, rot_w, aps[finger])
        elif not closed:
            self._end()

    def _physics(self, grip: np.ndarray | None, grip_rot: np.ndarray | None) -> None:
        """One frame period of physics, the held block on its springs, a released one settling."""
        mj, d = self._mj, self.data
        target_vel = np.zeros(3)
        if grip is not None:
            target_pos = grip + grip_rot @ self.grasp.rel_pos
            if self._grip_prev is not None:
                target_vel = (target_pos - self._grip_prev) * self.fps
            self._grip_prev = target_pos
            target_rot = grip_rot @ self.grasp.rel_rot
        settle = self._settle
        for _ in range(self.n_sub):
            d.xfrc_applied[:] = 0.0
            if grip is not None:
                b = self.block_body[self.grasp.block]
                f, t = gr.spring_wrench(d.xpos[b], d.xmat[b].reshape(3, 3), self._linvel(b),
                                        self._angvel(b), target_pos, target_rot, target_vel, self.mass, self.inertia)
                d.xfrc_applied[b, :3] = f
                d.xfrc_applied[b, 3:] = t
            elif settle is not None:
                # let go, not thrown: the springs' damping alone (no pull) on the sideways and
                # spinning motion, so the block drops where it was let go
                b = self.block_body[settle[0]]
                w = 2 * np.pi * gr.SPRING_HZ
                v = self._linvel(b)
                d.xfrc_applied[b, :2] = -2 * self.mass * w * v[:2]
                d.xfrc_applied[b, 3:] = -2 * self.inertia * w * self._angvel(b)
            mj.mj_step(self.model, d)
        d.xfrc_applied[:] = 0.0
        if settle is not None:
            self._settle = (settle[0], settle[1] - 1) if settle[1] > 1 else None
        self.frame += 1

    def _linvel(self, body: int) -> np.ndarray:
        v = np.zeros(6)
        self._mj.mj_objectVelocity(self.model, self.data, self._mj.mjtObj.mjOBJ_BODY, body, v, 0)
        return v[3:]

    def _angvel(self, body: int) -> np.ndarray:
        v = np.zeros(6)
        self._mj.mj_objectVelocity(self.model, self.data, self._mj.mjtObj.mjOBJ_BODY, body, v, 0)
        return v[:3]

    def _end(self) -> None:
        self.events.append(Event("end", self.grasp.block, self.frame))
        if self.rules is not None and self.rules.settle_frames > 0:
            self._settle = (self.grasp.block, self.rules.settle_frames)
        self.grasp = None
        self._grip_prev = None


def _overlay(img: np.ndarray, frame: HandFrame, sim: BlocksSim) -> np.ndarray:
    from colorglove.apps.mjview import caption

    held = "-" if sim.grasp is None else f"block {sim.grasp.block}"
    return caption(img, f"holding {held}" + ("" if frame.found else "  (no hand)"), frame.image)


def run_blocks(frames, *, video: Path | str | None = None, show: bool = False,
               last_frame: Path | str | None = None, fps: float = 30.0, depth_gain: float = 1.0,
               on_frame=None, rules: gr.GraspRules | None = gr.ROBUST) -> BlocksRun:
    """Run the scene through ``frames`` (``HandFrame``s); render into ``video`` and/or a
    window when asked, the last frame into ``last_frame`` (PNG).  ``on_frame(sim)`` is
    called after each frame (tests use it to watch a held block).  ``rules``: the grasp
    rules (``grasp.GraspRules``; None: the first version's, exact contact)."""
    from colorglove.apps.mjview import FRAME_SIZE, Renderer, SceneOutputs

    sim = BlocksSim(fps=fps, depth_gain=depth_gain, rules=rules)
    run = BlocksRun()
    with SceneOutputs(video=video, show=show, last_frame=last_frame, fps=fps) as outputs:
        renderer = Renderer(sim.model, FRAME_SIZE) if outputs.wanted else None
        if renderer is not None:
            renderer.look((-0.01, 0.0, 0.07), distance=0.78, azimuth=90.0, elevation=-30.0)

        def render(fr: HandFrame) -> np.ndarray:
            t1 = time.perf_counter()
            img = _overlay(renderer.render(sim.data), fr, sim)
            run.render_ms.append((time.perf_counter() - t1) * 1e3)
            return img

        try:
            for fr in frames:
                t0 = time.perf_counter()
                sim.step(fr.keypoints_mm if fr.found else None)
                run.sim_ms.append((time.perf_counter() - t0) * 1e3)
                run.frames += 1
                run.found += int(fr.found)
                if on_frame is not None:
                    on_frame(sim)
                if outputs.every and not outputs.emit(render(fr)):
                    break
            if renderer is not None and not outputs.every and run.frames:
                outputs.keep(render(fr))  # a last frame alone is rendered once, at the end
        finally:
            if renderer is not None:
                renderer.close()
    run.events = list(sim.events)
    run.final_pos, run.final_rot = sim.blocks()
    return run


def blocks_source(source: str, *, artifacts: Path | str | None, out: Path | str | None, show: bool = False,
                  truth: bool = True, max_frames: int | None = None, last_frame: Path | str | None = None,
                  depth_gain: float = 1.0) -> dict:
    """The ``app blocks`` command: a source (see ``colorglove.apps.hand_input``) run, summary returned."""
    run = run_blocks(hand_frames(source, artifacts, truth=truth, max_frames=max_frames), video=out, show=show,
                     last_frame=last_frame, depth_gain=depth_gain)
    return run.summary()
