"""The compiled pose half against the references it replaced (issue 18: identical poses).

Each fast function is compared with the numpy / scipy version kept beside it, on seeded random
inputs: ``Database.poses_for_query`` with ``poses_for_query_reference`` (random poses, crops
and cameras), ``blend_poses_fast`` with ``blend_poses``, ``forward_kinematics_fast`` with
``forward_kinematics``, ``project_points_fast`` with ``Camera.project`` and
``match_patches_fast`` / ``Tracker.correspondences`` with ``match_patches`` /
``correspondences_reference``.  Agreement is asked to 1e-9 (mm, radians, pixels); the
rotation parts are compared as matrices where the axis-angle vector is ambiguous (a half turn).
The slow test runs the tracker over a built clip and redoes every frame's pose half with the
references.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from colorglove.runtime.camera import Camera
from colorglove.runtime.database import Database, _palm_centre_of
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import LOWER_LIMITS, N_DOF, UPPER_LIMITS, default_skeleton, forward_kinematics
from colorglove.runtime.ik_fast import forward_kinematics_fast, project_points_fast
from colorglove.runtime.normalize import Crop
from colorglove.runtime.pose_fast import blend_poses_fast
from colorglove.runtime.rotations import quat_to_rotvec, random_quaternions, rotvec_to_matrix
from colorglove.runtime.tracker import Tracker, blend_poses, match_patches, match_patches_fast

TOL = 1e-9
N_ENTRIES = 200
N_PATCHES = 20


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 26) poses: uniform rotations, fingers anywhere within the joint limits, a hand ~0.5 m away."""
    q = np.empty((n, N_DOF))
    q[:, 0:3] = rng.normal(0.0, 50.0, (n, 3)) + [0.0, 0.0, 500.0]
    q[:, 3:6] = quat_to_rotvec(random_quaternions(n, rng))
    q[:, 6:] = rng.uniform(LOWER_LIMITS[6:], UPPER_LIMITS[6:], (n, N_DOF - 6))
    return q


@pytest.fixture(scope="module")
def database() -> Database:
    """A random database laid out as the renderer lays it out: every palm centre at (0, 0, 550) mm."""
    rng = np.random.default_rng(18)
    pc = np.array([3.0, 52.0, -4.0])
    poses = _random_poses(rng, N_ENTRIES)
    r = rotvec_to_matrix(poses[:, 3:6])
    poses[:, 0:3] = np.array([0.0, 0.0, 550.0]) - r @ pc
    crop = np.column_stack([rng.uniform(40, 88, N_ENTRIES), rng.uniform(40, 88, N_ENTRIES),
                            rng.uniform(15, 60, N_ENTRIES), np.full(N_ENTRIES, 40.0)])
    db = Database(
        tiny=np.zeros((N_ENTRIES, 40, 40), np.uint8), poses=poses, crop=crop,
        patch_centroid=rng.uniform(0, 40, (N_ENTRIES, N_PATCHES, 2)).astype(np.float32),
        patch_visible=rng.random((N_ENTRIES, N_PATCHES)) < 0.7,
        patch_vertex=rng.integers(0, 5000, (N_ENTRIES, N_PATCHES)).astype(np.int32),
        render_focal_px=200.0, render_centre_px=63.5, distance_mm=550.0, palm_centre=pc,
    )
    np.testing.assert_allclose(_palm_centre_of(poses[0], 550.0), pc, atol=1e-9)
    return db


def _random_camera(rng: np.random.Generator) -> Camera:
    w, h = (640, 480) if rng.random() < 0.5 else (1280, 720)
    return Camera(w, h, rng.uniform(300, 1200), rng.uniform(300, 1200), rng.uniform(0.3, 0.7) * w,
                  rng.uniform(0.3, 0.7) * h)


def _random_crop(rng: np.random.Generator, camera: Camera) -> Crop:
    return Crop(rng.uniform(0, camera.width), rng.uniform(0, camera.height), rng.uniform(10, 300))


def test_carrying_poses_agrees_with_the_reference(database):
    rng = np.random.default_rng(1)
    for _ in range(300):
        camera = _random_camera(rng)
        crop = _random_crop(rng, camera)
        idx = rng.integers(0, N_ENTRIES, int(rng.integers(1, 12)))
        fast = database.poses_for_query(idx, crop, camera)
        ref = database.poses_for_query_reference(idx, crop, camera)
        assert fast.shape == ref.shape == (len(idx), N_DOF)
        np.testing.assert_array_equal(fast[:, 6:], ref[:, 6:])  # the fingers are copied
        np.testing.assert_allclose(fast[:, 0:3], ref[:, 0:3], rtol=0, atol=TOL)
        # as rotations (an axis-angle vector of a half turn may come out either way round) ...
        np.testing.assert_allclose(rotvec_to_matrix(fast[:, 3:6]), rotvec_to_matrix(ref[:, 3:6]), rtol=0, atol=TOL)
        # ... and as vectors wherever the angle leaves no doubt
        clear = np.linalg.norm(ref[:, 3:6], axis=1) < np.pi - 1e-6
        np.testing.assert_allclose(fast[clear, 3:6], ref[clear, 3:6], rtol=0, atol=TOL)
    np.testing.assert_allclose(database.pose_for_query(7, crop, camera),
                               database.poses_for_query_reference(np.array([7]), crop, camera)[0], rtol=0, atol=TOL)


def test_carrying_an_entry_that_does_not_exist_is_an_input_error(database):
    camera = Camera.default()
    with pytest.raises(InputError, match=f"entry {N_ENTRIES} does not exist"):
        database.poses_for_query(np.array([0, N_ENTRIES]), Crop(320.0, 240.0, 80.0), camera)
    with pytest.raises(InputError, match="entry -1 does not exist"):
        database.poses_for_query(np.array([-1]), Crop(320.0, 240.0, 80.0), camera)
    assert database.poses_for_query(np.zeros(0, np.int64), Crop(320.0, 240.0, 80.0), camera).shape == (0, N_DOF)


def test_blending_agrees_with_the_reference():
    rng = np.random.default_rng(2)
    for trial in range(500):
        k = int(rng.integers(1, 12))
        poses = _random_poses(rng, k)
        if trial % 2:  # neighbours of one query: rotations close together (the tracker's case)
            poses[:, 3:6] = poses[0, 3:6] + rng.normal(0, 0.2, (k, 3))
        d = rng.uniform(1.0, 20.0, k)
        if trial % 5 == 0:
            d[:] = d[0]  # equally near neighbours
        fast, ref = blend_poses_fast(poses, d), blend_poses(poses, d)
        np.testing.assert_allclose(fast[[0, 1, 2, *range(6, N_DOF)]], ref[[0, 1, 2, *range(6, N_DOF)]],
                                   rtol=0, atol=TOL)
        np.testing.assert_allclose(rotvec_to_matrix(fast[3:6]), rotvec_to_matrix(ref[3:6]), rtol=0, atol=TOL)
        if np.linalg.norm(ref[3:6]) < np.pi - 1e-6:
            np.testing.assert_allclose(fast[3:6], ref[3:6], rtol=0, atol=TOL)


def test_blending_nothing_is_an_input_error():
    with pytest.raises(InputError, match="k >= 1"):
        blend_poses_fast(np.zeros((0, N_DOF)), np.zeros(0))
    with pytest.raises(InputError, match="distances"):
        blend_poses_fast(np.zeros((3, N_DOF)), np.ones(2))


@pytest.mark.parametrize("scale", [0.8, 1.0, 1.17])
def test_forward_kinematics_agrees_with_the_reference(scale):
    rng = np.random.default_rng(3)
    sk = default_skeleton(scale)
    q = _random_poses(rng, 400)
    q[:50, 6:] = rng.normal(0.0, 2.0, (50, N_DOF - 6))  # far outside the limits too: the chain is the same
    fast, ref = forward_kinematics_fast(q, sk), forward_kinematics(q, sk)
    assert fast.shape == ref.shape == (400, 21, 3)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(forward_kinematics_fast(q[5], sk), ref[5], rtol=0, atol=TOL)
    with pytest.raises(InputError, match="q must be"):
        forward_kinematics_fast(np.zeros((2, 20)), sk)


@pytest.mark.parametrize("distortion", [np.zeros(5), np.array([-0.3, 0.12, 0.001, -0.002, -0.02])])
def test_projection_agrees_with_the_camera(distortion):
    rng = np.random.default_rng(4)
    cam = Camera(640, 480, 533.0, 540.0, 319.5, 241.0, distortion)
    pts = rng.normal(0.0, 120.0, (300, 3)) + [0.0, 0.0, 550.0]
    np.testing.assert_allclose(project_points_fast(pts, cam), cam.project(pts), rtol=0, atol=TOL)
    with pytest.raises(InputError, match="points must be"):
        project_points_fast(np.zeros((4, 2)), cam)


def _random_blobs(rng: np.random.Generator, colors: np.ndarray, centroid: np.ndarray) -> list:
    """Query blobs near some of the patches (jittered, some far away), a few colours twice."""
    blobs = []
    for p in rng.permutation(len(colors))[: int(rng.integers(0, len(colors)))]:
        offset = rng.normal(0.0, 3.0 if rng.random() < 0.8 else 12.0, 2)
        blobs.append((int(colors[p]), centroid[p].astype(np.float64) + offset))
    return blobs


def test_patch_matching_agrees_with_the_reference():
    rng = np.random.default_rng(5)
    n_pairs = 0
    for _ in range(2000):
        colors = rng.integers(1, 11, N_PATCHES)
        centroid = rng.uniform(0, 40, (N_PATCHES, 2)).astype(np.float32)
        visible = rng.random(N_PATCHES) < 0.75
        blobs = _random_blobs(rng, colors, centroid)
        ref = match_patches(blobs, colors, centroid, visible)
        fast = match_patches_fast([(c, tuple(xy.tolist())) for c, xy in blobs], colors.tolist(),
                                  centroid.tolist(), visible.tolist())
        assert fast == ref
        n_pairs += len(ref)
    assert n_pairs > 5000  # the draws exercised the matching, not only empty cases


def test_correspondences_agree_with_the_reference(database):
    rng = np.random.default_rng(6)
    glove = SimpleNamespace(patch_color=rng.integers(1, 11, N_PATCHES).astype(np.uint8))
    tracker = SimpleNamespace(database=database, glove=glove, _patch_colors=None)  # what correspondences reads
    n_pairs = 0
    for _ in range(500):
        entry = int(rng.integers(0, N_ENTRIES))
        crop = Crop(rng.uniform(100, 500), rng.uniform(100, 400), rng.uniform(20, 150))
        tiny = database.patch_centroid[entry]
        blobs = [(c, crop.to_image(xy)) for c, xy in _random_blobs(rng, glove.patch_color, tiny)]
        v_fast, t_fast = Tracker.correspondences(tracker, blobs, crop, entry)
        v_ref, t_ref = Tracker.correspondences_reference(tracker, blobs, crop, entry)
        np.testing.assert_array_equal(v_fast, v_ref)
        assert v_fast.dtype == v_ref.dtype and t_fast.shape == t_ref.shape
        np.testing.assert_array_equal(t_fast, t_ref)
        n_pairs += len(v_ref)
    assert n_pairs > 1000


def test_the_tracker_poses_equal_the_reference_pose_half(tiny_artifacts):
    """Every frame of a built clip: the tracker's pose half (compiled) against the same frame's
    search result carried, blended, matched and fitted with the references; keypoints within 1e-6 mm."""
    from colorglove.runtime.ik_fast import solve_fast
    from colorglove.runtime.video import read_video

    tracker = Tracker.from_artifacts(tiny_artifacts)
    clip = sorted((tiny_artifacts / "training").glob("*/video.avi"))[0]
    previous = None
    n_found = 0
    for frame in read_video(clip):
        prep = tracker.prepare(frame)
        res = tracker.estimate(prep)
        if prep.tiny is None:
            previous = None
            continue
        idx, dist = tracker.searcher.search(prep.tiny, k=tracker.k, shortlist=tracker.shortlist)
        camera = tracker.camera_for(*prep.size)
        carried = tracker.database.poses_for_query_reference(idx, prep.crop, camera)
        pose_nn = blend_poses(carried, dist)
        vids, targets = tracker.correspondences_reference(prep.blobs, prep.crop, int(idx[0]))
        fit = solve_fast(pose_nn, vids, targets, rest_vertices=tracker.glove.rest_vertices,
                         weights=tracker.glove.weights, skeleton=tracker._skeleton, camera=camera,
                         priors=tracker.priors, q_prior=pose_nn, q_previous=previous if tracker.smooth else None,
                         iterations=tracker.ik_iterations)
        kp = forward_kinematics(fit.pose, tracker._skeleton)
        if res.keypoints_mm is not None:
            n_found += 1
            np.testing.assert_allclose(res.keypoints_mm, kp, rtol=0, atol=1e-6)
            np.testing.assert_allclose(res.keypoints_px, camera.project(kp), rtol=0, atol=1e-6)
            np.testing.assert_allclose(res.pose_nn, pose_nn, rtol=0, atol=1e-9)
        previous = res.pose if res.found else None
    assert n_found > 0
