import numpy as np

from pipeline.sample_poses import (
    UPRIGHT_PALM_TO_CAMERA,
    _yaw_roll_pitch,
    farthest_point_selection,
    orientation_candidates,
    quaternion_fps,
)
from runtime.rotations import quat_to_matrix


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
