import numpy as np
import pytest

from colorglove.runtime.camera import Camera
from colorglove.runtime.database import Database, _palm_centre_of
from colorglove.runtime.hand import LOWER_LIMITS, UPPER_LIMITS, default_skeleton
from colorglove.runtime.ik import Priors, solve
from colorglove.runtime.normalize import Crop
from colorglove.runtime.rotations import quat_to_matrix, random_quaternions, rotvec_to_matrix
from colorglove.runtime.tracker import blend_poses, match_patches


def test_blend_weights_favour_the_nearest_and_average_rotations():
    rv = np.array([0.0, 0.0, 0.3])
    poses = np.zeros((3, 26))
    poses[:, 3:6] = rv
    poses[:, 6] = [0.1, 0.5, 0.9]
    out = blend_poses(poses, np.array([1.0, 2.0, 3.0]))
    # s = the nearest distance, 1: weights exp(0), exp(-3), exp(-8): closer neighbours count more
    w = np.exp(-np.array([0, 3, 8]) / 1.0)
    assert out[6] == pytest.approx((w * [0.1, 0.5, 0.9]).sum() / w.sum())
    np.testing.assert_allclose(out[3:6], rv, atol=1e-9)


def test_equally_near_neighbours_share_the_weight_a_clear_winner_takes_most():
    poses = np.zeros((4, 26))
    poses[:, 6] = [0.0, 1.0, 1.0, 1.0]
    # all at the same distance, whatever its size: a plain average
    for d in (0.5, 4.0):
        assert blend_poses(poses, np.full(4, d))[6] == pytest.approx(0.75)
    # the nearest at 2.0, the others at 3.6: the nearest dominates (the paper's mean kernel gave 0.56)
    assert blend_poses(poses, np.array([2.0, 3.6, 3.6, 3.6]))[6] < 0.3


def test_blending_rotations_as_rotations_not_components():
    # two rotations of +-170 degrees about z: their component mean is ~0 (identity), their mean is 180 degrees
    poses = np.zeros((2, 26))
    poses[0, 3:6] = [0, 0, np.deg2rad(170)]
    poses[1, 3:6] = [0, 0, -np.deg2rad(170)]
    out = blend_poses(poses, np.array([1.0, 1.0]))
    m = rotvec_to_matrix(out[3:6])
    assert m[0, 0] < -0.99  # a half turn, not the identity


def test_match_patches_pairs_by_colour_and_position():
    colors = np.array([1, 1, 2, 2])
    centroids = np.array([[5.0, 5.0], [30.0, 30.0], [10.0, 30.0], [30.0, 10.0]])
    visible = np.array([True, True, True, False])
    blobs = [(1, np.array([29.0, 31.0])), (1, np.array([6.0, 4.0])), (2, np.array([11.0, 29.0])), (3, np.array([1.0, 1.0]))]
    pairs = sorted(match_patches(blobs, colors, centroids, visible))
    assert pairs == [(0, 1), (1, 0), (2, 2)]
    # a blob far from every patch of its colour is not matched
    assert match_patches([(2, np.array([39.0, 0.0]))], colors, centroids, visible) == []


def _database_for(pose, crop_arr, focal=200.0, centre=63.5, dist=550.0, pc=None):
    return Database(
        tiny=np.zeros((1, 40, 40), np.uint8), poses=pose[None], crop=crop_arr[None],
        patch_centroid=np.zeros((1, 20, 2)), patch_visible=np.zeros((1, 20), bool),
        patch_vertex=np.zeros((1, 20), np.int32), render_focal_px=focal, render_centre_px=centre,
        distance_mm=dist, palm_centre=pc,
    )


def test_pose_for_query_carries_position_and_scale():
    pc = np.array([0.0, 50.0, 0.0])
    r = quat_to_matrix(random_quaternions(1, np.random.default_rng(0)))[0]
    q = np.zeros(26)
    from colorglove.runtime.rotations import matrix_to_rotvec

    q[3:6] = matrix_to_rotvec(r)
    q[0:3] = np.array([0, 0, 550.0]) - r @ pc
    np.testing.assert_allclose(_palm_centre_of(q, 550.0), pc, atol=1e-9)
    db = _database_for(q, np.array([64.0, 64.0, 40.0, 40.0]), pc=pc)
    cam = Camera.default()
    # same apparent size in the query as in the render => depth = 550 * f_cam / f_render
    f = cam.fx
    query_crop = Crop(cam.cx + 0.5, cam.cy + 0.5, 40.0 * f / 200.0)
    out = db.pose_for_query(0, query_crop, cam)
    centre = rotvec_to_matrix(out[3:6]) @ pc + out[0:3]
    assert centre[2] == pytest.approx(550.0, rel=1e-6)
    np.testing.assert_allclose(centre[:2], 0.0, atol=1e-6)
    # twice as large in the image => half as far
    out2 = db.pose_for_query(0, Crop(cam.cx + 0.5, cam.cy + 0.5, 80.0 * f / 200.0), cam)
    assert (rotvec_to_matrix(out2[3:6]) @ pc + out2[0:3])[2] == pytest.approx(275.0, rel=1e-6)


def test_ik_recovers_a_pose_from_exact_correspondences():
    from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh

    sk = default_skeleton()
    mesh = build_hand_mesh(sk, target_faces=2000)
    cam = Camera.default()
    rng = np.random.default_rng(3)
    truth = np.zeros(26)
    truth[0:3] = [20.0, -30.0, 600.0]
    truth[3:6] = [0.2, np.pi - 0.3, 0.1]
    truth[6:] = rng.uniform(LOWER_LIMITS[6:], UPPER_LIMITS[6:]) * 0.5
    vids = rng.choice(len(mesh.rest_vertices), size=20, replace=False)
    from colorglove.runtime.ik import project_vertices

    targets = project_vertices(truth[None], mesh.rest_vertices[vids], mesh.weights[vids], sk, cam)[0]
    start = truth.copy()
    start[0:3] += [15.0, -10.0, 40.0]
    start[6:] = np.clip(start[6:] + rng.normal(0, 0.1, 20), LOWER_LIMITS[6:], UPPER_LIMITS[6:])
    weak = Priors(1.0, np.full(26, 1e6), np.full(26, 1e6))
    res = solve(start, vids, targets, rest_vertices=mesh.rest_vertices, weights=mesh.weights, skeleton=sk,
                camera=cam, priors=weak, q_prior=start, iterations=30)
    before = np.sqrt(np.mean(np.sum((project_vertices(start[None], mesh.rest_vertices[vids], mesh.weights[vids], sk, cam)[0] - targets) ** 2, 1)))
    assert res.residual_px < 0.1 * before
    assert res.residual_px < 1.0
    assert np.all(res.pose[6:] >= LOWER_LIMITS[6:] - 1e-12) and np.all(res.pose[6:] <= UPPER_LIMITS[6:] + 1e-12)
