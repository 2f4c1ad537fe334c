import numpy as np
import pytest

from colorglove.pipeline.authoring import pose_library as lib
from colorglove.pipeline.stages.sample_poses import (
    UPRIGHT_PALM_TO_CAMERA,
    _yaw_roll_pitch,
    anchor_configs,
    anchor_orientations,
    farthest_point_selection,
    orientation_candidates,
    quaternion_fps,
)
from colorglove.runtime.errors import InputError
from colorglove.runtime.rotations import quat_to_matrix, rotvec_to_quat


def _brute_force_fps(points, k):
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    chosen = [0]
    disp = []
    for _ in range(k):
        nearest = d[:, chosen].min(axis=1)
        nxt = int(np.argmax(nearest))
        disp.append(nearest[nxt])
        chosen.append(nxt)
    return np.array(chosen[:k]), np.array(disp)


def test_greedy_selection_matches_brute_force_and_dispersion_never_increases():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(300, 6)).astype(np.float32)
    idx, disp = farthest_point_selection(pts, 40)
    ref_idx, ref_disp = _brute_force_fps(pts, 40)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_allclose(disp, ref_disp, rtol=1e-4)
    assert np.all(np.diff(disp) <= 1e-6)
    assert len(set(idx.tolist())) == 40


def test_orientations_stay_in_the_desk_range():
    rng = np.random.default_rng(0)
    q = orientation_candidates(2000, rng)
    rel = np.einsum("ij,njk->nik", UPRIGHT_PALM_TO_CAMERA.T, quat_to_matrix(q))
    yaw, roll, pitch = _yaw_roll_pitch(rel)
    assert np.abs(roll).max() <= np.pi / 2 + 1e-9
    assert np.abs(pitch).max() <= np.deg2rad(60) + 1e-9
    # fingers never point down (camera +y) beyond the range: the hand stays roughly upright
    fingers = quat_to_matrix(q)[:, :, 1]
    assert fingers[:, 1].max() < 0.9
    # both palm-facing and back-facing views occur
    palm_normal_z = quat_to_matrix(q)[:, 2, 2]
    assert (palm_normal_z < -0.7).any() and (palm_normal_z > 0.7).any()
    idx, disp = quaternion_fps(q, 50)
    assert np.all(np.diff(disp) <= 1e-9)


def test_seeded_selection_starts_with_the_seeds_then_stays_greedy():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(200, 4)).astype(np.float32)
    seeds = [17, 3, 150]
    idx, disp = farthest_point_selection(pts, 30, seeds=seeds)
    assert idx[:3].tolist() == seeds and len(set(idx.tolist())) == 30
    # every later pick is the point farthest from everything chosen before it
    for step in range(3, 30):
        d = np.linalg.norm(pts[:, None] - pts[idx[:step]][None], axis=-1).min(axis=1)
        assert idx[step] == int(np.argmax(d))
    assert np.all(np.diff(disp) <= 1e-6)
    with pytest.raises(ValueError, match="distinct"):
        farthest_point_selection(pts, 5, seeds=[1, 1])


def test_asl_anchors_find_every_canonical_letter_and_signing_orientation(tiny_artifacts):
    from colorglove.runtime import artifacts as art

    with art.open_artifact(art.default_path(tiny_artifacts, "colorglove.pose_collection"),
                           "colorglove.pose_collection") as a:
        configs, sources = a["finger_configs"].astype(np.float64), a["source"]
    idx = anchor_configs(configs, sources, "asl")
    assert len(idx) == 27 and len(set(idx.tolist())) == 27
    for i, letter in zip(idx[:26], sorted(lib.ASL_LETTERS), strict=True):
        np.testing.assert_allclose(configs[i], lib.ASL_LETTERS[letter], atol=1e-6)
    np.testing.assert_allclose(configs[idx[26]], lib.GESTURES["rest"], atol=1e-6)
    assert len(anchor_configs(configs, sources, "none")) == 0
    # a collection without the canonical shapes: a clear error naming the command that rebuilds it
    with pytest.raises(InputError, match="collect-poses"):
        anchor_configs(configs + 0.01, sources, "asl")
    # the built database holds every anchor and every signing orientation (P and Q hang down,
    # outside the desk range the other orientations are drawn from)
    with art.open_artifact(art.default_path(tiny_artifacts, "colorglove.database_poses"),
                           "colorglove.database_poses") as a:
        chosen, orientations = a["config_index"], a["orientations"]
    assert set(idx.tolist()) <= set(chosen.tolist())
    quats = anchor_orientations("asl")
    assert 4 <= len(quats) <= 26
    for letter in ("A", "C", "G", "P", "Q"):
        q = rotvec_to_quat(lib.asl_global_rotation(letter)[None])[0]
        assert np.abs(orientations @ q).max() > np.cos(np.deg2rad(0.5))
