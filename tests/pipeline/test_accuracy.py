"""The accuracy metrics of issue 19 on constructed cases, the alphabet's letter frames and the goals table."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.pipeline.bench import accuracy
from colorglove.runtime.hand import (
    FINGER_SLICE,
    Finger,
    FingerDof,
    Keypoint,
    default_skeleton,
    dof_index,
    forward_kinematics,
)


def _poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 26))
    q[:, 0:3] = rng.normal([0, 0, 600], 50, size=(n, 3))
    q[:, 3:6] = rng.normal(0, 0.5, size=(n, 3))
    q[:, FINGER_SLICE] = rng.uniform(0, 0.6, size=(n, 20))
    return q


def test_a_pose_against_itself_has_no_error():
    q = _poses(5)
    kp = forward_kinematics(q, default_skeleton())
    m = accuracy.accuracy_metrics(np.ones(5, bool), kp, q, kp, q)
    assert m["fingertip_mm"] == pytest.approx(0.0, abs=1e-9)
    assert m["joint_angle_deg"] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(m["per_joint_mm"], 0.0, atol=1e-9) and len(m["per_joint_mm"]) == 21


def test_one_joint_turned_by_a_known_angle_gives_that_angle():
    q = _poses(4, seed=1)
    p = q.copy()
    k = dof_index(Finger.INDEX, FingerDof.FLEX2)
    p[:, k] += np.deg2rad(12.0)
    err = accuracy.joint_angle_errors(p, q)
    assert err.shape == (4, 20)
    assert np.allclose(err[:, k - FINGER_SLICE.start], 12.0)
    assert np.allclose(np.delete(err, k - FINGER_SLICE.start, axis=1), 0.0)
    kp = forward_kinematics(q, default_skeleton())
    m = accuracy.accuracy_metrics(np.ones(4, bool), kp, p, kp, q)
    assert m["joint_angle_deg"] == pytest.approx(12.0 / 20)  # one DOF of the twenty
    # the global DOFs do not count, and a full turn is no error
    p2 = q.copy()
    p2[:, 0:6] += 1.0
    p2[:, 10] += 2 * np.pi
    assert np.allclose(accuracy.joint_angle_errors(p2, q), 0.0)


def test_fingertips_offset_by_a_known_vector_give_its_length():
    q = _poses(3, seed=2)
    true = forward_kinematics(q, default_skeleton())
    pred = true.copy()
    pred[:, list(accuracy.FINGERTIPS)] += np.array([3.0, 4.0, 0.0])  # 5 mm
    tips = accuracy.fingertip_errors(pred, true)
    assert tips.shape == (3, 5) and np.allclose(tips, 5.0)
    m = accuracy.accuracy_metrics(np.ones(3, bool), pred, None, true, q)
    assert m["fingertip_mm"] == pytest.approx(5.0)
    assert np.isnan(m["joint_angle_deg"])  # no predicted poses: no angle error
    per = np.array(m["per_joint_mm"])
    assert np.allclose(per[list(accuracy.FINGERTIPS)], 5.0)
    assert np.allclose(np.delete(per, list(accuracy.FINGERTIPS)), 0.0)
    # root-relative: moving the whole hand changes nothing
    shifted = true + np.array([10.0, -20.0, 30.0])
    assert np.allclose(accuracy.fingertip_errors(shifted, true), 0.0)


def test_frames_not_found_are_left_out_and_none_found_is_nan():
    q = _poses(2, seed=3)
    true = forward_kinematics(q, default_skeleton())
    pred = true.copy()
    pred[1] = np.nan
    m = accuracy.accuracy_metrics(np.array([True, False]), pred, q, true, q)
    assert m["fingertip_mm"] == pytest.approx(0.0, abs=1e-9)
    none = accuracy.accuracy_metrics(np.zeros(2, bool), pred, q, true, q)
    assert np.isnan(none["fingertip_mm"]) and np.isnan(none["joint_angle_deg"])


def test_per_letter_errors_average_each_letters_held_frames():
    q = _poses(4, seed=4)
    true = forward_kinematics(q, default_skeleton())
    pred = true.copy()
    pred[2:, Keypoint.INDEX_TIP] += np.array([0.0, 0.0, 21.0])  # frames of B: 21 mm on one of 21 joints
    out = accuracy.per_letter_errors(np.array([True, True, True, False]), pred, true, ["A", None, "B", "C"])
    assert out["A"] == pytest.approx(0.0, abs=1e-9)
    assert out["B"] == pytest.approx(1.0)
    assert np.isnan(out["C"])  # held only in a frame where the hand was not found


def test_alphabet_letter_frames_follow_the_motions_slots():
    n = 26 * 10
    letters = accuracy.alphabet_letter_frames(n)
    assert len(letters) == n and letters[0] == "A" and letters[-1] == "Z"
    held = [x for x in letters if x is not None]
    assert sorted(set(held)) == [chr(ord("A") + i) for i in range(26)]
    assert letters.count("A") == 7 and letters[7] is None  # 60% of a 10-frame slot held, frames 0..6
    assert len(accuracy.alphabet_letter_frames(10)) == 10


def test_angle_dofs_name_the_twenty_finger_dofs_in_pose_order():
    assert len(accuracy.ANGLE_DOFS) == 20
    assert [dof_index(f, d) for f in Finger for d in FingerDof] == list(range(6, 26))
    assert accuracy.ANGLE_DOFS[0] == "thumb_flex1" and accuracy.ANGLE_DOFS[-1] == "little_flex3"


def test_goals_mark_met_unmet_and_unmeasured():
    def m(mpjpe, tip=5.0, angle=5.0, depth=5.0):
        return {"ik_smooth": {"mpjpe_mm": mpjpe, "fingertip_mm": tip, "joint_angle_deg": angle, "depth_mm": depth}}

    tracking = {"medley": m(7.0), "rigid": m(12.0, tip=11.0), "stb": None, "stb-real": m(9.0),
                "medley-hand90": m(30.0, depth=60.0), "medley-hand90-told": m(9.0, depth=10.0)}
    rows = {g["goal"]: g for g in accuracy.goals(tracking)}
    every = rows["every clip: root-relative MPJPE < 10 mm (worst clip)"]
    assert every["clip"] == "rigid" and every["measured"] == 12.0 and every["met"] is False  # hand-size clips left out
    assert rows["medley: MPJPE < 8 mm"]["met"] is True
    assert rows["STB real motion (stb-real): MPJPE < 10 mm"]["met"] is True
    assert rows["STB real motion (stb-real-cluttered): MPJPE < 10 mm"]["met"] is None
    assert rows["fingertip error < 10 mm (worst clip)"]["met"] is False
    assert rows["hand 90% of the model, size not told: depth error < 15 mm"]["met"] is False
    assert rows["hand 90% of the model, size told: depth error < 15 mm"]["met"] is True
    assert rows["hand 110% of the model, size told: depth error < 15 mm"]["met"] is None
    md = "\n".join(accuracy.markdown({"tracking": tracking, "accuracy": {"goals": list(rows.values())}}))
    assert "**not met**" in md and "not measured" in md


def test_goals_and_the_refinement_summary_read_the_variant_asked_for():
    def m(plain, refined, ms=1.0):
        return {"ik_smooth": {"mpjpe_mm": plain, "depth_mm": 5.0},
                "refined": {"mpjpe_mm": refined, "depth_mm": 7.0, "refine_ms": ms}}

    tracking = {"medley": m(12.0, 7.0, 1.0), "rigid": m(9.0, 9.5, 3.0), "stb": None,
                "medley-hand90": m(30.0, 20.0, 50.0)}
    plain = {g["goal"]: g for g in accuracy.goals(tracking)}
    refined = {g["goal"]: g for g in accuracy.goals(tracking, "refined")}
    assert plain["medley: MPJPE < 8 mm"]["met"] is False and refined["medley: MPJPE < 8 mm"]["met"] is True
    assert refined["every clip: root-relative MPJPE < 10 mm (worst clip)"]["clip"] == "rigid"
    s = accuracy.refinement_summary(tracking)
    assert s["clips"] == ["medley", "rigid"]  # hand-size clips left out, as in the goals
    assert s["mpjpe_mm"] == {"ik_smooth": 10.5, "refined": 8.25}
    assert s["depth_mm"] == {"ik_smooth": 5.0, "refined": 7.0}
    assert s["clips_mpjpe_lower"] == ["medley"] and s["refine_ms_median"] == 2.0
    assert accuracy.refinement_summary({"medley": {"ik_smooth": {"mpjpe_mm": 1.0}}}) == {}
    md = "\n".join(accuracy.markdown({"tracking": tracking, "accuracy": {
        "goals": list(plain.values()), "goals_refined": list(refined.values()), "refinement": s}}))
    assert "MPJPE (mm) 10.5 -> 8.2" in md and "lower on 1 of 2 clips" in md


def test_stb_real_motion_keeps_the_global_motion():
    q = _poses(6, seed=5)
    out = accuracy.stb_real_motion(q, 4)
    assert out.shape == (4, 26)
    assert np.allclose(out[:, 0:3], q[:4, 0:3])
    from colorglove.runtime.rotations import rotvec_to_matrix

    assert np.allclose(rotvec_to_matrix(out[:, 3:6]), rotvec_to_matrix(q[:4, 3:6]))


def test_alphabet_letter_frames_are_the_frames_of_the_alphabet_motion_that_hold_each_letter():
    """Checked against the motion itself (``make_motion``), not a copy of its arithmetic."""
    from colorglove.pipeline.authoring import pose_library as lib
    from colorglove.pipeline.authoring.motions import make_motion

    sk = default_skeleton()
    for n in (10, 90, 300):
        poses = make_motion("alphabet", n, 30.0, np.random.default_rng(0), sk.rest_keypoints)
        letters = accuracy.alphabet_letter_frames(n)
        for i, letter in enumerate(letters):
            if letter is not None:
                assert np.allclose(poses[i, FINGER_SLICE], lib.clip_fingers(lib.ASL_LETTERS[letter])), (n, i, letter)
        if n >= 90:
            assert letters.count(None) > 0.3 * n  # the transitions are left out
