"""The blocks application: grasp springs, release, and the stack motion stacking (issue 17)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from colorglove.apps.blocks import scene as sc  # noqa: E402
from colorglove.apps.blocks.app import run_blocks  # noqa: E402
from colorglove.apps.hand_input import HandFrame  # noqa: E402
from colorglove.pipeline.authoring import app_motions as am  # noqa: E402
from colorglove.runtime.hand import LOWER_LIMITS, UPPER_LIMITS, Keypoint, default_skeleton, forward_kinematics  # noqa: E402

FPS = 30.0
N = 270  # the stack script in 9 s


@pytest.fixture(scope="module")
def stack_clip():
    """(poses (N, 26), keypoints (N, 21, 3) mm) of one ``stack`` clip (ground truth, no rendering)."""
    sk = default_skeleton()
    q = am.stack(N, FPS, np.random.default_rng(5), sk.rest_keypoints)
    return q, forward_kinematics(q, sk)


def _frames(kps, found=None):
    return [HandFrame(i, i / FPS, True if found is None else bool(found[i]), k) for i, k in enumerate(kps)]


def test_the_scene_and_the_stack_motion_share_one_layout():
    assert sc.TABLE_Y_MM == am.STACK_TABLE_Y_MM and sc.BLOCK_MM == am.STACK_BLOCK_MM
    assert sc.BLOCKS_MM == am.STACK_BLOCKS_MM and sc.PLACE_MM == am.STACK_PLACE_MM
    assert sc.BLOCK_YAW_DEG == am.STACK_BLOCK_YAW_DEG
    w = sc.block_start_world()
    assert np.allclose(w[:, 2], sc.BLOCK_MM / 2000.0)  # standing on the table top, z = 0
    assert np.allclose(sc.camera_to_world(np.array([0.0, sc.TABLE_Y_MM, sc.DEPTH_ORIGIN_MM])), 0.0)


def test_stack_motion_stays_within_limits_and_reaches_the_blocks(stack_clip):
    q, kps = stack_clip
    assert ((q >= LOWER_LIMITS - 1e-9) & (q <= UPPER_LIMITS + 1e-9)).all()
    grip = 0.5 * (kps[:, Keypoint.THUMB_TIP] + kps[:, Keypoint.INDEX_TIP])
    for b in range(3):  # the grip passes through each stacked block's centre
        assert np.linalg.norm(grip - np.asarray(am.STACK_BLOCKS_MM[b]), axis=1).min() < 6.0


def test_ground_truth_stacks_the_three_blocks(stack_clip):
    _, kps = stack_clip
    run = run_blocks(_frames(kps))
    s = run.summary()
    assert s["stacked"], s
    assert [(e.kind, e.block) for e in run.events] == [("start", 0), ("end", 0), ("start", 1), ("end", 1),
                                                        ("start", 2), ("end", 2)]
    # the other blocks were not disturbed
    assert np.allclose(run.final_pos[3:], sc.block_start_world()[3:], atol=2e-3)


def test_a_grasped_block_is_lifted_with_the_hand_and_falls_when_released(stack_clip):
    q, kps = stack_clip
    sk = default_skeleton()
    # The first carry up to the top of the lift over block 0's start, then the hand opens
    # where it is, in the air.
    grip = 0.5 * (kps[:, Keypoint.THUMB_TIP] + kps[:, Keypoint.INDEX_TIP])
    over = np.linalg.norm((grip - np.asarray(am.STACK_BLOCKS_MM[0]))[:, [0, 2]], axis=1) < 5.0
    first_carry = np.arange(N) < N // 3
    top = int(np.flatnonzero(over & first_carry)[np.argmin(grip[over & first_carry, 1])])
    opening = np.repeat(q[top:top + 1], 30, axis=0)
    opening[:, 6:26] = np.linspace(q[top, 6:26], q[0, 6:26], 30)
    seq = np.concatenate([q[:top + 1], opening, np.repeat(opening[-1:], 30, axis=0)])
    kp = forward_kinematics(seq, sk)
    z, grips = [], []

    def watch(sim):
        pos, _ = sim.blocks()
        z.append(pos[0, 2])
        grips.append(sim.grasp is not None)

    run = run_blocks(_frames(kp), on_frame=watch)
    z = np.array(z)
    held = np.flatnonzero(grips)
    assert run.events[0].kind == "start" and run.events[0].block == 0
    assert run.events[1].kind == "end" and run.events[1].frame > top
    # lifted with the hand: at the top of the lift it is where the grip carried it
    grip_z = sc.camera_to_world(0.5 * (kp[top, Keypoint.THUMB_TIP] + kp[top, Keypoint.INDEX_TIP]))[2]
    assert z[top] > 0.08 and abs(z[top] - grip_z) < 0.02
    assert held.max() < len(z) - 30
    # released: it falls back onto the table and stays there
    assert z[-1] == pytest.approx(sc.BLOCK_MM / 2000.0, abs=3e-3)


def test_a_hand_closing_in_the_air_grasps_nothing(stack_clip):
    _, kps = stack_clip
    # the first carry, everything 15 cm higher: the hand closes with no block within reach
    lifted = kps[:N // 3] + np.array([0.0, -150.0, 0.0])
    run = run_blocks(_frames(lifted))
    assert run.events == []
    assert np.allclose(run.final_pos, sc.block_start_world(), atol=2e-3)


def test_a_lost_hand_releases_its_block(stack_clip):
    _, kps = stack_clip
    first = next(i for i in range(N) if np.linalg.norm(kps[i, 4] - kps[i, 8]) < 63)  # closed on block 0
    n = N // 3  # the first carry
    found = np.ones(n, bool)
    found[first + 15:first + 35] = False  # lost for 20 frames while carrying (the block lifted, far from the stack)
    run = run_blocks(_frames(kps[:n], found))
    ends = [e for e in run.events if e.kind == "end"]
    assert ends and ends[0].block == 0 and first + 15 < ends[0].frame <= first + 15 + 5
    assert not run.summary()["stacked_levels"][0]
    assert [e.kind for e in run.events] == ["start", "end"]  # not grasped again when the hand comes back


@pytest.mark.slow
def test_blocks_render_with_shadows_into_a_video(tmp_path, stack_clip):
    import cv2

    _, kps = stack_clip
    run = run_blocks(_frames(kps[:15]), video=tmp_path / "b.avi", last_frame=tmp_path / "last.png")
    img = cv2.imread(str(tmp_path / "last.png"))
    assert img is not None and img.std() > 10
    assert run.render_ms and len(run.sim_ms) == 15


def _degrade(kps, noise_mm, depth_mm, seed=2):
    """The truth with a constant depth error (the hand scaled about the camera, as one camera
    cannot see) and iid keypoint noise, mm: the two errors the tracker has most of."""
    rng = np.random.default_rng(seed)
    return kps * (1 + depth_mm / kps[:, :, 2:].mean(1, keepdims=True)) + rng.normal(0, noise_mm, kps.shape)


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
@pytest.mark.parametrize(("noise_mm", "depth_mm"), [(3.0, 0.0), (0.0, 25.0)])
def test_the_robust_grasp_rules_stack_through_noise_and_depth_error(stack_clip, noise_mm, depth_mm):
    from colorglove.apps.blocks import grasp as gr
    from colorglove.apps.blocks.bench import score_events

    _, kps = stack_clip
    frames = _frames(_degrade(kps, noise_mm, depth_mm))
    robust = run_blocks(frames, rules=gr.ROBUST)
    assert robust.summary()["stacked"], robust.summary()
    assert score_events(robust.events) == {"spurious_starts": 0, "spurious_ends": 0, "missed": 0}
    literal = run_blocks(frames, rules=None)  # the first version's exact-contact rules do not
    assert not literal.summary()["stacked"]


def test_the_hand_closes_relative_to_its_own_open_aperture():
    from colorglove.apps.blocks import grasp as gr

    # open 100 mm, a pinch to 55 mm with +-8 mm wobble on it, open again
    rng = np.random.default_rng(4)
    ap = np.r_[np.full(60, 0.100), np.linspace(0.100, 0.055, 10), 0.055 + rng.uniform(-0.008, 0.008, 60),
               np.linspace(0.055, 0.100, 10), np.full(30, 0.100)]

    def states(scale):
        c = gr.HandCloser(gr.ROBUST)
        return np.array([c.update(scale * a, i / FPS, holding=c.closed) for i, a in enumerate(ap)])

    s = states(1.0)
    assert not s[:62].any() and s[72:130].all() and not s[-20:].any()
    assert np.count_nonzero(np.diff(s.astype(int))) == 2  # one close, one open: the wobble toggles nothing
    # a hand tracked 30 % small (aperture biased low throughout) closes and opens alike
    assert (states(0.7) == s).all()


def test_the_capture_region_is_longer_along_the_line_of_sight():
    from colorglove.apps.blocks import grasp as gr

    eye = np.array([0.0, -0.64, 0.15])
    centre = np.array([0.0, 0.0, 0.025])
    ray = (centre - eye) / np.linalg.norm(centre - eye)
    across = np.cross(ray, [1.0, 0.0, 0.0])
    r = gr.ROBUST
    assert gr.capture_distance(centre + 0.05 * ray, centre, eye, r) < 1.0  # 5 cm off in depth: inside
    assert gr.capture_distance(centre + 0.05 * across, centre, eye, r) > 1.0  # 5 cm off sideways: outside
    assert gr.capture_distance(centre, centre, eye, r) == 0.0
