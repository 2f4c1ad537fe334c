"""The applications' bench helpers: finger steps counted from the truth, step matching, grasp
event scoring, and hybrid inputs that carry exactly one part of the tracking error."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.apps.hand_input import HandFrame
from colorglove.apps.hybrids import KINDS, hybrid
from colorglove.apps.walk.bench import count_finger_steps, match_steps
from colorglove.pipeline.authoring.app_motions import finger_walk, gait
from colorglove.runtime.hand import Keypoint, default_skeleton, forward_kinematics, hand_frames


def test_finger_steps_are_the_swings_of_the_script():
    sk = default_skeleton()
    fps, n = 30.0, 150
    rng = np.random.default_rng(1)
    kps = forward_kinematics(finger_walk(n, fps, rng, sk.rest_keypoints), sk)
    # the script's own swings: phases crossing into u >= 0.5 (per finger) that complete
    rng = np.random.default_rng(1)
    from colorglove.pipeline.authoring.app_motions import WALK_PACE_HZ, _smooth

    pace = np.clip(WALK_PACE_HZ[0] + WALK_PACE_HZ[1] * _smooth(n, fps, rng), 0.2, None)
    phase = np.concatenate([[0.0], np.cumsum(pace[1:] / fps)]) + rng.uniform(0, 1)
    swings = 0
    for shift in (0.0, 0.5):
        u = phase + shift
        # a swing counts once it has landed (u crosses an integer after being past .5)
        swings += int(np.floor(u[-1]) - np.floor(u[0])) - (1 if np.mod(u[0], 1) >= 0.5 else 0)
    assert abs(count_finger_steps(kps) - swings) <= 1
    assert count_finger_steps(np.repeat(kps[:1], 60, axis=0)) == 0


def test_gait_stance_slides_back_at_constant_depth():
    u = np.linspace(0, 0.49, 20)
    fwd, dn = gait(u, 20.0, 5.0, 60.0, 15.0)
    assert np.all(np.diff(fwd) < 0) and np.allclose(dn, 60.0)
    fwd, dn = gait(u + 0.5, 20.0, 5.0, 60.0, 15.0)
    assert np.all(dn <= 60.0) and dn.min() < 46.0


def test_match_steps_pairs_one_to_one_within_the_window():
    assert match_steps([10, 30, 31, 80], [11, 29, 60]) == 2
    assert match_steps([], [1, 2]) == 0 and match_steps([5], []) == 0


def test_score_events_against_the_script():
    from colorglove.apps.blocks.app import Event
    from colorglove.apps.blocks.bench import score_events

    good = [Event(k, b, i) for i, (k, b) in enumerate([("start", 0), ("end", 0), ("start", 1), ("end", 1),
                                                       ("start", 2), ("end", 2)])]
    assert score_events(good) == {"spurious_starts": 0, "spurious_ends": 0, "missed": 0}
    noisy = [good[0], Event("end", 0, 3), Event("start", 0, 4), *good[1:3]]
    assert score_events(noisy) == {"spurious_starts": 1, "spurious_ends": 1, "missed": 3}


def _hand(z_mm: float, curl: float = 0.0) -> np.ndarray:
    sk = default_skeleton()
    q = np.zeros(26)
    q[2] = z_mm
    q[3:6] = [np.pi, 0.0, 0.0]
    q[6:26] = curl
    return forward_kinematics(q, sk)


def test_each_hybrid_carries_only_its_part_of_the_error():
    truth = [HandFrame(0, 0.0, True, _hand(600.0))]
    tracked = [HandFrame(0, 0.0, True, _hand(650.0, curl=0.3) + np.array([10.0, 0.0, 0.0]))]
    t, r = truth[0].keypoints_mm, tracked[0].keypoints_mm
    depth = hybrid("depth", truth, tracked)[0].keypoints_mm
    assert depth[:, 2].mean() == pytest.approx(r[:, 2].mean())
    assert np.allclose(depth[:, :2] / depth[:, 2:], t[:, :2] / t[:, 2:])  # same projection
    thumb = hybrid("thumb", truth, tracked)[0].keypoints_mm
    assert np.allclose(thumb[5:], t[5:]) and not np.allclose(thumb[1:5], t[1:5])
    glob = hybrid("global", truth, tracked)[0].keypoints_mm
    Tg, Tr = hand_frames(np.stack([glob, r]))
    assert np.allclose(Tg, Tr)  # the tracked hand frame ...
    assert np.allclose(np.linalg.norm(glob - glob[0], axis=1), np.linalg.norm(t - t[0], axis=1))  # ... true shape
    art = hybrid("articulation", truth, tracked)[0].keypoints_mm
    assert np.allclose(hand_frames(art[None])[0], hand_frames(t[None])[0])
    assert np.linalg.norm(art[Keypoint.INDEX_TIP] - t[Keypoint.INDEX_TIP]) > 5
    lost = [HandFrame(0, 0.0, False, None)]
    assert not hybrid("dropouts", truth, lost)[0].found and hybrid("depth", truth, lost)[0].found
    assert set(KINDS) >= {"depth", "thumb", "fingers", "articulation", "global", "dropouts"}
    with pytest.raises(ValueError, match="unknown hybrid"):
        hybrid("latency", truth, tracked)


def test_score_events_against_a_reference_run_counts_early_releases():
    from colorglove.apps.blocks.app import Event
    from colorglove.apps.blocks.bench import score_events

    ref = [Event("start", 0, 30), Event("end", 0, 76)]
    assert score_events([Event("start", 0, 33), Event("end", 0, 70)], ref) == \
        {"spurious_starts": 0, "spurious_ends": 0, "missed": 0}
    early = [Event("start", 0, 31), Event("end", 0, 40)]  # dropped half way
    assert score_events(early, ref) == {"spurious_starts": 0, "spurious_ends": 1, "missed": 1}
    assert score_events([Event("start", 4, 30)], ref) == {"spurious_starts": 1, "spurious_ends": 0, "missed": 2}


def test_the_tracked_cache_lives_beside_the_clip_and_follows_its_stamp(tmp_path):
    # Inside the clip's folder it stopped synth from re-rendering a stale clip ("holds files synth
    # did not write"), and it was never invalidated when the clip changed.
    from colorglove.apps.hand_input import drop_legacy_cache, tracked_cache

    clip = tmp_path / "clips" / "finger-walk"
    clip.mkdir(parents=True)
    (clip / "stamp.json").write_text('{"code": "a"}')
    first = tracked_cache(clip)
    assert first.parent == clip.parent and first.name.startswith("finger-walk.tracked-")
    assert tracked_cache(clip) == first
    (clip / "stamp.json").write_text('{"code": "b"}')
    assert tracked_cache(clip) != first
    (clip / "tracked.jsonl").write_text("{}\n")
    drop_legacy_cache(clip)
    assert sorted(p.name for p in clip.iterdir()) == ["stamp.json"]
