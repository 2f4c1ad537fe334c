"""The walk application: a character stepped by the index and middle fingertips (issue 17)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colorglove.apps.hand_input import HandFrame, read_track
from colorglove.apps.walk.character import (
    ANKLE_HEIGHT_M,
    LEG_M,
    LITERAL,
    ROBUST,
    SHIN_M,
    THIGH_M,
    StepRules,
    Walker,
    two_bone_ik,
)
from colorglove.pipeline.authoring.app_motions import finger_walk
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import LOWER_LIMITS, UPPER_LIMITS, default_skeleton, forward_kinematics

FPS = 30.0


@pytest.fixture(scope="module")
def walk_keypoints():
    """(T, 21, 3) mm: four seconds of ``finger-walk`` (ground truth, no rendering)."""
    sk = default_skeleton()
    q = finger_walk(int(4 * FPS), FPS, np.random.default_rng(3), sk.rest_keypoints)
    return q, forward_kinematics(q, sk)


def _walk(kps, rules=ROBUST):
    w = Walker(rules=rules)
    poses = [w.update(k) for k in kps]
    return w, poses


def test_finger_walk_stays_within_the_joint_limits(walk_keypoints):
    q, _ = walk_keypoints
    assert ((q >= LOWER_LIMITS - 1e-9) & (q <= UPPER_LIMITS + 1e-9)).all()


@pytest.mark.parametrize("rules", [LITERAL, ROBUST], ids=["literal", "robust"])
def test_the_character_advances_when_the_fingers_step(walk_keypoints, rules):
    _, kps = walk_keypoints
    w, poses = _walk(kps, rules)
    # about 0.75 gait cycles a second, two steps a cycle, strides of about 0.6 leg lengths
    assert 4 <= w.steps <= 9
    assert w.distance_m > 2.0 * LEG_M
    # and forwards: along the character's heading, not back and forth
    along = sum(float(np.dot(b.pelvis[:2] - a.pelvis[:2], [np.cos(a.heading), np.sin(a.heading)]))
                for a, b in zip(poses, poses[1:], strict=False))
    assert along > 0.95 * w.distance_m
    # the legs reach the targets they aim at (the motion stays within reach) ...
    assert max(float(np.linalg.norm(p.ankles - p.targets, axis=1).max()) for p in poses) < 1e-6
    # ... which are where the fingertips put them, up to the filter's lag (none without one)
    lag = float(np.mean([p.feet_error().mean() for p in poses]))
    assert lag < (1e-9 if rules.filter_hz is None else 0.05)
    # a planted foot stays put on the ground (its height within the hysteresis band)
    band = rules.switch_margin + rules.lift_min
    for a, b in zip(poses, poses[1:], strict=False):
        if a.planted == b.planted:
            assert np.linalg.norm(a.ankles[a.planted, :2] - b.ankles[b.planted, :2]) < 1e-6
        assert b.ankles[b.planted, 2] - ANKLE_HEIGHT_M <= band * LEG_M + 1e-9
        assert b.ankles[:, 2].min() == pytest.approx(ANKLE_HEIGHT_M, abs=1e-6)  # never below the ground


def test_jitter_does_not_make_steps_with_the_robust_rules(walk_keypoints):
    """Fingertip jitter of the tracker's size (SPEC 7; 12 mm in the hand frame on the bench's
    clip) on still fingers: the literal rules step on the wobbles, the robust ones do not."""
    _, kps = walk_keypoints
    rng = np.random.default_rng(11)
    still = np.repeat(kps[10:11], 150, axis=0) + rng.normal(0.0, 4.0, (150, 21, 3))
    literal, _ = _walk(still, LITERAL)
    robust, _ = _walk(still, ROBUST)
    assert literal.steps >= 5
    assert robust.steps == 0
    # and on the walking fingers the same jitter leaves the steps of the clean walk
    clean, _ = _walk(kps, ROBUST)
    noisy, _ = _walk(kps + rng.normal(0.0, 4.0, kps.shape), ROBUST)
    assert abs(noisy.steps - clean.steps) <= 1


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_foot_drifting_low_still_steps_with_the_stance_baseline(sign):
    """One finger drifting more (or less) curled than the other, by as much as the lift
    (a tracker's slow bias, not jitter; the bench's tracked clip shows one), must not keep
    one foot planted: each foot's own stance level takes the drift out."""
    from colorglove.runtime.hand import Keypoint, hand_frames

    sk = default_skeleton()
    n = int(8 * FPS)
    kps = forward_kinematics(finger_walk(n, FPS, np.random.default_rng(3), sk.rest_keypoints), sk)
    T = hand_frames(kps)
    drift = np.clip((np.arange(n) - 40) / 100, 0, 1) * 20.0  # mm, after a few steps
    biased = kps.copy()
    biased[:, Keypoint.MIDDLE_TIP] += sign * drift[:, None] * T[:, :3, 2]
    clean, _ = _walk(kps, ROBUST)
    no_baseline, _ = _walk(biased, StepRules(**{**ROBUST.__dict__, "baseline_s": None}))
    with_baseline, _ = _walk(biased, ROBUST)
    assert abs(with_baseline.steps - clean.steps) <= 1
    assert no_baseline.steps < clean.steps - 3


def test_the_character_stands_still_when_the_fingers_do(walk_keypoints):
    _, kps = walk_keypoints
    frozen = np.repeat(kps[10:11], 60, axis=0)
    # the whole hand moving (fingers still) must not walk it either
    frozen = frozen + np.linspace(0, 80, 60)[:, None, None] * np.array([1.0, 0.0, 0.5])
    w, _ = _walk(frozen)
    assert w.steps == 0
    assert w.distance_m < 1e-6


def test_fingers_stepping_backwards_walk_it_backwards(walk_keypoints):
    _, kps = walk_keypoints
    _, poses = _walk(kps[::-1])
    start, end = poses[0], poses[-1]
    heading = np.array([np.cos(start.heading), np.sin(start.heading)])
    assert float(np.dot(end.pelvis[:2] - start.pelvis[:2], heading)) < -1.0 * LEG_M


def test_two_bone_ik_keeps_bone_lengths_and_bends_the_knee_forwards():
    hip = np.array([0.0, 0.0, 0.9])
    for target, reachable in (([0.2, 0.0, 0.2], True), ([1.5, 0.0, 0.9], False)):
        knee, ankle = two_bone_ik(hip, np.array(target), np.array([1.0, 0.0, 0.0]))
        assert np.linalg.norm(knee - hip) == pytest.approx(THIGH_M)
        assert np.linalg.norm(ankle - knee) == pytest.approx(SHIN_M, abs=1e-6)
        assert (np.linalg.norm(ankle - np.array(target)) < 1e-9) == reachable
    knee, _ = two_bone_ik(hip, np.array([0.0, 0.0, 0.3]), np.array([1.0, 0.0, 0.0]))
    assert knee[0] > 0.1


def test_no_hand_leaves_the_character_where_it_was(walk_keypoints):
    _, kps = walk_keypoints
    w = Walker()
    for k in kps[:30]:
        last = w.update(k)
    assert w.update(None) is last
    assert Walker().update(None) is None


def _write_track(path, kps, found=None):
    with path.open("w") as f:
        for i, k in enumerate(kps):
            ok = True if found is None else found[i]
            rec = {"index": i, "timestamp_s": i / FPS, "found": ok}
            if ok:
                rec["keypoints_mm"] = np.round(k, 3).tolist()
            f.write(json.dumps(rec) + "\n")


def test_a_recorded_track_replays_with_its_lost_frames(tmp_path, walk_keypoints):
    _, kps = walk_keypoints
    found = [i % 7 != 3 for i in range(len(kps))]
    _write_track(tmp_path / "t.jsonl", kps, found)
    frames = read_track(tmp_path / "t.jsonl")
    assert len(frames) == len(kps) and sum(f.found for f in frames) == sum(found)
    assert all(isinstance(f, HandFrame) for f in frames)
    (tmp_path / "bad.jsonl").write_text('{"found": true, "keypoints_mm": [[1, 2]]}\n')
    with pytest.raises(InputError, match="21 x 3"):
        read_track(tmp_path / "bad.jsonl")
    (tmp_path / "junk.jsonl").write_text("not json\n")
    with pytest.raises(InputError, match="junk.jsonl:1"):
        read_track(tmp_path / "junk.jsonl")


@pytest.mark.slow  # seconds of computation: left out of make test-fast
def test_cli_walks_a_track_and_reports_errors_in_one_line(tmp_path, walk_keypoints):
    from typer.testing import CliRunner

    from colorglove.cli import app

    _, kps = walk_keypoints
    _write_track(tmp_path / "t.jsonl", kps)
    r = CliRunner().invoke(app, ["app", "walk", str(tmp_path / "t.jsonl")])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output)
    assert summary["frames"] == len(kps) and summary["steps"] >= 4
    assert 0.0 <= summary["feet_to_target_leg_lengths"] < 0.05  # the step filter's lag, no more
    r = CliRunner().invoke(app, ["app", "walk", str(tmp_path / "missing.jsonl")])
    assert r.exit_code == 2 and "does not exist" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["app", "walk", "7"])  # a camera index needs the tracker's artifacts
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1


def test_show_without_a_gui_is_one_line(tmp_path, walk_keypoints):
    import cv2
    from typer.testing import CliRunner

    from colorglove.cli import app

    try:
        cv2.namedWindow("probe")
        cv2.destroyWindow("probe")
        pytest.skip("this OpenCV has a GUI and a display")
    except cv2.error:
        pass
    _, kps = walk_keypoints
    _write_track(tmp_path / "t.jsonl", kps[:5])
    r = CliRunner().invoke(app, ["app", "walk", str(tmp_path / "t.jsonl"), "--show"])
    assert r.exit_code == 2 and "--show needs an OpenCV with a GUI" in r.output
    assert len(r.output.strip().splitlines()) == 1


@pytest.mark.slow
def test_walk_renders_a_video_with_its_last_frame(tmp_path, walk_keypoints):
    pytest.importorskip("mujoco")
    from colorglove.apps.walk.app import run_walk

    _, kps = walk_keypoints
    frames = [HandFrame(i, i / FPS, True, k) for i, k in enumerate(kps[:20])]
    run = run_walk(frames, video=tmp_path / "walk.avi", last_frame=tmp_path / "last.png")
    import cv2

    img = cv2.imread(str(tmp_path / "last.png"))
    assert img is not None and img.std() > 10  # a scene, not a blank frame
    cap = cv2.VideoCapture(str(tmp_path / "walk.avi"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 20
    assert run.frames == 20


@pytest.mark.slow
def test_walk_runs_from_a_synth_clip_truth_and_tracked(tiny_config, tiny_artifacts, tmp_path):
    from colorglove.apps.walk.app import walk_source
    from colorglove.pipeline.stages import synth

    clip = synth.run(tiny_config, tiny_artifacts, tmp_path / "fw", motion="finger-walk", background="plain",
                     seconds=1.0)
    truth = walk_source(str(clip), artifacts=tiny_artifacts, out=None)
    assert truth["frames"] == 30 and truth["hand_found"] == 30 and truth["distance_m"] > 0.3
    tracked = walk_source(str(clip), artifacts=tiny_artifacts, out=None, truth=False)
    assert tracked["frames"] == 30 and tracked["hand_found"] > 0
