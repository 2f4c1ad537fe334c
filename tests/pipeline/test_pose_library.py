"""Tests of the natural hand-pose library (letters, gestures, jiggling, self-intersection, collection)."""

from __future__ import annotations

import string

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from colorglove.pipeline.authoring import pose_library as pl
from colorglove.pipeline.authoring.intersection import fk_keypoints
from colorglove.runtime.hand import Finger, FingerDof, default_skeleton


@pytest.fixture(scope="module")
def skeleton():
    return default_skeleton(1.0)


def _library():
    return {**{f"asl:{k}": v for k, v in pl.ASL_LETTERS.items()}, **{f"gesture:{k}": v for k, v in pl.GESTURES.items()}}


def test_all_letters_present_and_motion_marked():
    assert sorted(pl.ASL_LETTERS) == list(string.ascii_uppercase)
    assert pl.MOTION_LETTERS == {"J", "Z"}
    assert set(pl.ASL_ORIENTATION) == set(pl.ASL_LETTERS)
    for letter, rotvec in pl.ASL_ORIENTATION.items():
        assert rotvec.shape == (3,), letter
    # letters that differ mainly by orientation have one, palm-forward letters none
    for letter in "GHPQ":
        assert np.linalg.norm(pl.ASL_ORIENTATION[letter]) > 0.5, letter
    assert np.allclose(pl.ASL_ORIENTATION["A"], 0.0)


def test_same_shape_letters_share_fingers():
    # J starts as I, P is K turned, Q is G turned
    for a, b in (("J", "I"), ("P", "K"), ("Q", "G")):
        np.testing.assert_allclose(pl.ASL_LETTERS[a], pl.ASL_LETTERS[b])


def test_orientation_of_g_points_fingers_sideways():
    r = Rotation.from_rotvec(pl.asl_global_rotation("G")).as_matrix()
    fingers_cam = r @ np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(fingers_cam, [1.0, 0.0, 0.0], atol=1e-9)
    r0 = Rotation.from_rotvec(pl.asl_global_rotation("A")).as_matrix()
    np.testing.assert_allclose(r0 @ np.array([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0], atol=1e-9)  # palm to camera


def test_gestures_cover_the_list():
    names = set(pl.GESTURES)
    for n in ("fist", "flat", "spread", "point", "pinch", "ok", "thumbs_up", "victory", "call", "rock", "claw", "rest"):
        assert n in names
    assert sum(n.startswith("cylinder_") for n in names) >= 3
    assert sum(n.startswith("sphere_") for n in names) >= 3
    assert {f"count_{i}" for i in range(1, 6)} <= names


@pytest.mark.parametrize("name", sorted(_library()))
def test_library_pose_within_limits(name):
    pose = _library()[name]
    assert pose.shape == (20,)
    assert np.all(np.isfinite(pose))
    assert pl.within_limits(pose)[0], np.rad2deg(pose).round(1)


def test_letters_are_distinct():
    letters = {k: v for k, v in pl.ASL_LETTERS.items() if k not in "JPQ"}  # same shapes by design
    arr = np.stack(list(letters.values()))
    d = np.linalg.norm(arr[:, None] - arr[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d.min() > np.deg2rad(5.0)


def test_thumb_placement_separates_the_fist_letters(skeleton):
    # A: thumb tip on the radial side of the index; S, T, N, M: further across, in that order
    kp = fk_keypoints(np.stack([pl.ASL_LETTERS[k] for k in "ASTNM"]), skeleton)
    tip_x = kp[:, 4, 0]
    index_mcp_x = kp[0, 5, 0]
    assert tip_x[0] > index_mcp_x  # A: outside the index
    assert tip_x[4] < tip_x[3] < tip_x[0]  # M beyond N, both inside A


def test_jiggle_within_limits_and_smooth():
    rng = np.random.default_rng(3)
    n, n_traj = 3000, 5
    j = pl.jiggle_trajectories(n, rng, n_trajectories=n_traj)
    assert j.shape == (n, 20)
    assert pl.within_limits(j).all()
    starts = pl.trajectory_boundaries(n, n_traj)
    step = np.abs(np.diff(j, axis=0))
    inside = np.ones(n - 1, dtype=bool)
    inside[starts[1:] - 1] = False  # jumps between trajectories are allowed
    assert np.rad2deg(step[inside].max()) < 12.0  # at 30 fps: < 360 deg/s
    assert np.rad2deg(np.percentile(step[inside], 99)) < 6.0
    # it moves: every angle sweeps a good part of its range
    span = j.max(axis=0) - j.min(axis=0)
    assert np.all(span > 0.3 * (pl.FINGER_UPPER - pl.FINGER_LOWER))


def test_jiggle_coupling():
    j = pl.jiggle_trajectories(6000, np.random.default_rng(4))
    for finger in (Finger.INDEX, Finger.MIDDLE, Finger.RING, Finger.LITTLE):
        pip = j[:, pl.finger_slot(finger, FingerDof.FLEX2)]
        dip = j[:, pl.finger_slot(finger, FingerDof.FLEX3)]
        assert np.corrcoef(pip, dip)[0, 1] > 0.8
        mcp = j[:, pl.finger_slot(finger, FingerDof.FLEX1)]
        abd = np.abs(j[:, pl.finger_slot(finger, FingerDof.ABDUCT)])
        assert np.corrcoef(mcp, abd)[0, 1] < -0.3  # abduction narrows with flexion
    for a, b in ((Finger.INDEX, Finger.MIDDLE), (Finger.MIDDLE, Finger.RING), (Finger.RING, Finger.LITTLE)):
        fa = j[:, pl.finger_slot(a, FingerDof.FLEX2)]
        fb = j[:, pl.finger_slot(b, FingerDof.FLEX2)]
        assert np.corrcoef(fa, fb)[0, 1] > 0.25  # neighbours flex together


def test_jiggle_deterministic_and_validates():
    a = pl.jiggle_trajectories(200, np.random.default_rng(5))
    b = pl.jiggle_trajectories(200, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(pl.PoseLibraryError, match="n_samples"):
        pl.jiggle_trajectories(-1, np.random.default_rng(0))
    with pytest.raises(pl.PoseLibraryError, match="Generator"):
        pl.jiggle_trajectories(10, 0)


def test_variations_near_base():
    base = pl.ASL_LETTERS["V"]
    v = pl.variations(base, 400, np.random.default_rng(6), sigma_deg=5.0)
    assert v.shape == (400, 20)
    assert pl.within_limits(v).all()
    dev = np.rad2deg(np.abs(v - base))
    assert dev.mean() < 6.0
    assert dev.max() < 40.0
    assert dev.std() > 0.5  # not the base copied
    # a finger's curl offsets are shared by its joints
    i = pl.finger_slot(Finger.RING, FingerDof.FLEX1)
    d = v - base
    assert np.corrcoef(d[:, i], d[:, i + 2])[0, 1] > 0.4
    with pytest.raises(pl.PoseLibraryError, match="shape"):
        pl.variations(np.zeros(19), 3, np.random.default_rng(0))


def test_segment_distances_known_cases():
    p0 = np.array([0.0, 0.0, 0.0])
    p1 = np.array([10.0, 0.0, 0.0])
    # crossing segments 3 apart in z
    assert pl.segment_distances(p0, p1, np.array([5.0, -5.0, 3.0]), np.array([5.0, 5.0, 3.0])) == pytest.approx(3.0)
    # parallel, offset 4
    assert pl.segment_distances(p0, p1, np.array([0.0, 4.0, 0.0]), np.array([10.0, 4.0, 0.0])) == pytest.approx(4.0)
    # end to end beyond the tip
    assert pl.segment_distances(p0, p1, np.array([13.0, 4.0, 0.0]), np.array([20.0, 4.0, 0.0])) == pytest.approx(5.0)
    # degenerate point segment
    assert pl.segment_distances(p0, p1, np.array([5.0, 2.0, 0.0]), np.array([5.0, 2.0, 0.0])) == pytest.approx(2.0)


def test_self_intersects_none_of_the_library(skeleton):
    lib = _library()
    flags = pl.self_intersects(np.stack(list(lib.values())), skeleton)
    assert not flags.any(), [n for n, f in zip(lib, flags, strict=True) if f]


def test_self_intersects_flags_crossing_and_palm(skeleton):
    flat = pl.GESTURES["flat"].copy()
    crossed = flat.copy()
    crossed[pl.finger_slot(Finger.INDEX, FingerDof.ABDUCT)] = pl.FINGER_LOWER[pl.finger_slot(Finger.INDEX, FingerDof.ABDUCT)]
    crossed[pl.finger_slot(Finger.MIDDLE, FingerDof.ABDUCT)] = pl.FINGER_UPPER[pl.finger_slot(Finger.MIDDLE, FingerDof.ABDUCT)]
    # thumb swung across the palm and flat into it, fingers open
    thumb_in = flat.copy()
    thumb_in[:4] = np.deg2rad([60.0, -10.0, 70.0, 85.0])
    flags = pl.self_intersects(np.stack([flat, crossed]), skeleton)
    assert flags.tolist() == [False, True]
    cap, palm = pl.intersection_margins(thumb_in, skeleton)
    assert palm[0] < np.inf  # the thumb tip is over the palm
    # a scaled skeleton gives the same verdicts (radii scale with the hand)
    big = skeleton.scaled(1.3)
    assert pl.self_intersects(np.stack([flat, crossed]), big).tolist() == [False, True]


@pytest.mark.slow  # seconds of computation: left out of make test-fast
def test_self_intersects_is_fast_enough_in_bulk(skeleton):
    j = pl.jiggle_trajectories(20000, np.random.default_rng(7))
    flags = pl.self_intersects(j, skeleton)
    assert flags.shape == (20000,)
    assert flags.dtype == bool
    assert 0 < flags.mean() < 0.5  # some jiggle poses collide, most do not


def test_collect_deterministic_and_complete(skeleton):
    extra = {"seq": pl.jiggle_trajectories(60, np.random.default_rng(9))}
    extra["seq"][5, 3] = np.nan  # a bad real frame
    extra["seq"][6, 4] = 3.0  # far out of limits
    a = pl.collect(np.random.default_rng(0), n_total=900, extra_sequences=extra, skeleton=skeleton)
    b = pl.collect(np.random.default_rng(0), n_total=900, extra_sequences=extra, skeleton=skeleton)
    np.testing.assert_array_equal(a.finger_configs, b.finger_configs)
    np.testing.assert_array_equal(a.source, b.source)
    assert a.finger_configs.dtype == np.float32
    assert a.finger_configs.shape[1] == 20
    assert len(a.source) == len(a.finger_configs)
    comp = a.composition()
    assert sum(v for k, v in comp.items() if k != "real") >= 900
    assert {"asl", "gesture", "jiggle", "transition", "real"} <= set(comp)
    assert comp["real"] <= 58
    assert a.rejected[pl.REJECT_NON_FINITE] == 1
    assert a.rejected[pl.REJECT_OUT_OF_LIMITS] >= 1
    assert set(a.rejected) == set(pl.REJECT_REASONS)
    assert sum(a.rejected_by_source.values()) == sum(a.rejected.values())
    assert pl.within_limits(a.finger_configs.astype(np.float64), tolerance=1e-6).all()
    assert not pl.self_intersects(a.finger_configs, skeleton).any()
    for letter in pl.ASL_LETTERS:
        assert f"asl:{letter}" in set(a.source.tolist())
    # proportions follow COLLECT_FRACTIONS
    assert abs(comp["jiggle"] / 900 - pl.COLLECT_FRACTIONS["jiggle"]) < 0.02


def test_collect_rejects_bad_extra_shape(skeleton):
    with pytest.raises(pl.PoseLibraryError, match="extra_sequences"):
        pl.collect(np.random.default_rng(0), n_total=10, extra_sequences={"x": np.zeros((4, 19))}, skeleton=skeleton)


@pytest.mark.slow  # seconds of computation: left out of make test-fast
def test_sheets_written(tmp_path, skeleton):
    p = pl.letter_sheet(tmp_path / "letters.png", skeleton, mesh=False)
    g = pl.gesture_sheet(tmp_path / "gestures.png", skeleton, mesh=False)
    for path in (p, g):
        assert path.exists()
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 10_000
