"""Kinematics, skinning, pose distance and calibration of colorglove.runtime.hand."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime.hand import (
    FINGER_SLICE,
    LOWER_LIMITS,
    N_DOF,
    N_PARTS,
    UPPER_LIMITS,
    Finger,
    FingerDof,
    HandMesh,
    Keypoint,
    Part,
    Skeleton,
    bone_transforms,
    calibrate_bone_lengths,
    calibrate_scale,
    default_skeleton,
    dof_index,
    finger_keypoints,
    forward_kinematics,
    matrix_to_rotvec,
    pose_distance,
    rms_vertex_distance,
    rotvec_to_matrix,
    select_vertex_subset,
    skin,
    skinned_finger_vertices,
)


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    q = np.zeros((n, N_DOF))
    q[:, :3] = rng.uniform(-100, 100, (n, 3)) + [0, 0, 600]
    q[:, 3:6] = rng.normal(size=(n, 3))
    q[:, FINGER_SLICE] = rng.uniform(LOWER_LIMITS[FINGER_SLICE], UPPER_LIMITS[FINGER_SLICE], (n, 20))
    return q


def toy_mesh(sk: Skeleton, rng: np.random.Generator, per_part: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Vertices scattered around each part's bone, rigidly weighted with a little blending."""
    kp = sk.rest_keypoints
    verts, weights = [], []
    for p in Part:
        if p == Part.PALM:
            centre = kp[[0, 5, 9, 13, 17]].mean(0)
        else:
            f, s = divmod(p - 1, 3)
            a, b = finger_keypoints(Finger(f))[s : s + 2]
            centre = 0.5 * (kp[a] + kp[b])
        v = centre + rng.normal(scale=5.0, size=(per_part, 3))
        w = np.zeros((per_part, N_PARTS))
        w[:, p] = 0.7
        w[:, 0] += 0.3
        verts.append(v)
        weights.append(w)
    return np.concatenate(verts), np.concatenate(weights)


def test_default_skeleton_proportions():
    sk = default_skeleton()
    assert sk.rest_keypoints[Keypoint.WRIST].tolist() == [0.0, 0.0, 0.0]
    assert np.linalg.norm(sk.rest_keypoints[Keypoint.MIDDLE_TIP]) == pytest.approx(190.0, abs=1.0)
    mcp = sk.rest_keypoints[Keypoint.MIDDLE_MCP]
    assert mcp[0] == pytest.approx(0.0) and mcp[2] == pytest.approx(0.0) and mcp[1] > 0
    assert sk.rest_keypoints[Keypoint.THUMB_TIP, 0] > sk.rest_keypoints[Keypoint.INDEX_TIP, 0]  # thumb on +x
    d_index = sk.rest_keypoints[Keypoint.INDEX_PIP] - sk.rest_keypoints[Keypoint.INDEX_MCP]
    d_thumb = sk.rest_keypoints[Keypoint.THUMB_MCP] - sk.rest_keypoints[Keypoint.THUMB_CMC]
    angle = np.degrees(np.arccos(d_index @ d_thumb / np.linalg.norm(d_index) / np.linalg.norm(d_thumb)))
    assert 35 < angle < 55
    assert default_skeleton(1.2).bone_lengths() == pytest.approx(1.2 * sk.bone_lengths())


def test_bone_length_round_trip():
    sk = default_skeleton()
    lengths = sk.bone_lengths() * np.linspace(0.8, 1.2, 20)
    sk2 = Skeleton.from_bone_lengths(lengths)
    np.testing.assert_allclose(sk2.bone_lengths(), lengths, rtol=1e-12)
    np.testing.assert_allclose(sk.with_bone_lengths(sk.bone_lengths()).rest_keypoints, sk.rest_keypoints, atol=1e-9)
    with pytest.raises(ValueError, match="positive"):
        sk.with_bone_lengths(-np.ones(20))


def test_fk_zero_pose_is_rest():
    sk = default_skeleton()
    np.testing.assert_allclose(forward_kinematics(np.zeros(N_DOF), sk), sk.rest_keypoints, atol=1e-12)


def test_fk_batched_shapes_and_errors():
    sk = default_skeleton()
    q = random_poses(np.random.default_rng(1), 5)
    out = forward_kinematics(q, sk)
    assert out.shape == (5, 21, 3)
    np.testing.assert_allclose(out[2], forward_kinematics(q[2], sk))
    with pytest.raises(ValueError, match=r"\(7,\)"):
        forward_kinematics(np.zeros(7), sk)


@pytest.mark.parametrize("which", ["lower", "upper", "random"])
def test_fk_preserves_bone_lengths(which):
    sk = default_skeleton()
    if which == "random":
        q = random_poses(np.random.default_rng(2), 50)
    else:
        q = random_poses(np.random.default_rng(3), 3)
        q[:, FINGER_SLICE] = (LOWER_LIMITS if which == "lower" else UPPER_LIMITS)[FINGER_SLICE]
    kp = forward_kinematics(q, sk)
    child = np.arange(1, 21)
    parent = np.array([0 if (c - 1) % 4 == 0 else c - 1 for c in child])
    lengths = np.linalg.norm(kp[:, child] - kp[:, parent], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(sk.bone_lengths(), lengths.shape), atol=1e-9)


@pytest.mark.parametrize("finger", [Finger.INDEX, Finger.MIDDLE, Finger.RING, Finger.LITTLE])
def test_flexion_moves_tip_into_the_palm(finger):
    sk = default_skeleton()
    tip = finger_keypoints(finger)[3]
    for dof in (FingerDof.FLEX1, FingerDof.FLEX2, FingerDof.FLEX3):
        q = np.zeros(N_DOF)
        q[dof_index(finger, dof)] = UPPER_LIMITS[dof_index(finger, dof)]
        assert forward_kinematics(q, sk)[tip, 2] > sk.rest_keypoints[tip, 2] + 5.0
    q = np.zeros(N_DOF)
    q[dof_index(finger, FingerDof.ABDUCT)] = 0.2
    assert forward_kinematics(q, sk)[tip, 0] > sk.rest_keypoints[tip, 0] + 5.0  # towards the thumb


def test_thumb_axes():
    sk = default_skeleton()
    tip = Keypoint.THUMB_TIP
    q = np.zeros(N_DOF)
    q[dof_index(Finger.THUMB, FingerDof.FLEX1)] = np.radians(50)  # across, towards the little finger
    assert forward_kinematics(q, sk)[tip, 0] < sk.rest_keypoints[tip, 0] - 20
    q = np.zeros(N_DOF)
    q[dof_index(Finger.THUMB, FingerDof.ABDUCT)] = np.radians(50)  # out of the palm plane
    assert forward_kinematics(q, sk)[tip, 2] > 40
    for dof in (FingerDof.FLEX2, FingerDof.FLEX3):
        q = np.zeros(N_DOF)
        q[dof_index(Finger.THUMB, dof)] = np.radians(60)
        moved = forward_kinematics(q, sk)[tip] - sk.rest_keypoints[tip]
        assert moved[0] < 0 and moved[2] > 0


def test_bone_transforms_map_rest_keypoints():
    sk = default_skeleton()
    q = random_poses(np.random.default_rng(4), 4)
    T = bone_transforms(q, sk)
    kp = forward_kinematics(q, sk)
    assert T.shape == (4, 16, 4, 4)
    rest_h = np.c_[sk.rest_keypoints, np.ones(21)]
    for f in Finger:
        chain = finger_keypoints(f)
        for s in range(3):
            part = 1 + 3 * f + s
            for k in chain[s : s + 2]:  # both ends of the segment ride on its transform
                np.testing.assert_allclose((T[:, part] @ rest_h[k])[:, :3], kp[:, k], atol=1e-9)
    np.testing.assert_allclose((T[:, Part.PALM] @ rest_h[Keypoint.INDEX_MCP])[:, :3], kp[:, Keypoint.INDEX_MCP],
                               atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(T[..., :3, :3]), 1.0, atol=1e-9)


def test_rotvec_round_trip_including_pi():
    rng = np.random.default_rng(5)
    rv = rng.normal(size=(200, 3))
    rv = rv / np.linalg.norm(rv, axis=1, keepdims=True) * rng.uniform(0, np.pi, (200, 1))
    rv[0] = [np.pi, 0, 0]
    R = rotvec_to_matrix(rv)
    np.testing.assert_allclose(rotvec_to_matrix(matrix_to_rotvec(R)), R, atol=1e-9)


def test_skin_rest_pose_reproduces_rest_vertices():
    sk = default_skeleton()
    v, w = toy_mesh(sk, np.random.default_rng(6))
    T = bone_transforms(np.zeros(N_DOF), sk)
    np.testing.assert_allclose(skin(v, w, T), v, atol=1e-4)
    with pytest.raises(ValueError, match="weights"):
        skin(v, w[:, :5], T)


def test_skin_rigid_part_follows_its_bone():
    sk = default_skeleton()
    q = random_poses(np.random.default_rng(7), 3)
    T = bone_transforms(q, sk)
    v = sk.rest_keypoints[[Keypoint.INDEX_DIP]]
    w = np.zeros((1, N_PARTS))
    w[0, Part.INDEX_MIDDLE] = 1.0
    np.testing.assert_allclose(skin(v, w, T)[:, 0], forward_kinematics(q, sk)[:, Keypoint.INDEX_DIP], atol=1e-3)


def test_pose_distance_properties():
    sk = default_skeleton()
    rng = np.random.default_rng(8)
    v, w = toy_mesh(sk, rng)
    qa, qb = random_poses(rng, 6), random_poses(rng, 4)
    D = pose_distance(qa, qb, v, w, sk, paired=False)
    assert D.shape == (6, 4)
    loop = np.array([[pose_distance(qa[i : i + 1], qb[j : j + 1], v, w, sk)[0] for j in range(4)] for i in range(6)])
    np.testing.assert_allclose(D, loop, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(pose_distance(qa[:4], qb, v, w, sk), np.diag(D[:4]), rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(pose_distance(qa, qa, v, w, sk), 0.0, atol=1e-4)
    np.testing.assert_allclose(pose_distance(qb, qa, v, w, sk, paired=False), D.T, rtol=1e-4, atol=1e-3)
    assert D.min() > 1.0
    # Global pose ignored; 20-vectors accepted.
    moved = qa.copy()
    moved[:, :6] = rng.normal(size=(6, 6)) * 50
    np.testing.assert_allclose(pose_distance(qa, moved, v, w, sk), 0.0, atol=1e-4)
    np.testing.assert_allclose(pose_distance(qa[:, FINGER_SLICE], qb[:1], v, w, sk), D[:, 0], rtol=1e-4, atol=1e-3)


def test_precomputed_vertices_and_subset():
    sk = default_skeleton()
    rng = np.random.default_rng(9)
    v, w = toy_mesh(sk, rng)
    q = random_poses(rng, 5)
    idx = select_vertex_subset(v, 20)
    assert len(set(idx.tolist())) == 20
    np.testing.assert_array_equal(idx, select_vertex_subset(v, 20))
    va = skinned_finger_vertices(q, v, w, sk, vertex_subset=idx)
    assert va.shape == (5, 20, 3) and va.dtype == np.float32
    d_one = rms_vertex_distance(va, va[2])
    np.testing.assert_allclose(d_one, pose_distance(q, q[2:3], v, w, sk, vertex_subset=idx)[:], rtol=1e-5,
                               atol=1e-4)
    assert d_one[2] == pytest.approx(0.0, abs=1e-6)


def test_calibrate_scale_recovers_scale():
    sk = default_skeleton()
    kp = forward_kinematics(random_poses(np.random.default_rng(10), 8), sk.scaled(0.87))
    assert calibrate_scale(kp, sk) == pytest.approx(0.87, rel=1e-9)


def test_calibrate_bone_lengths_recovers_skeleton():
    rng = np.random.default_rng(11)
    truth = Skeleton.from_bone_lengths(default_skeleton().bone_lengths() * rng.uniform(0.85, 1.1, 20))
    q = random_poses(rng, 30)
    q[:, FINGER_SLICE] *= 0.3  # keep fingers near the palm plane often enough to see their directions
    kp = forward_kinematics(q, truth)
    kp[3, 7] = np.nan  # a missing keypoint is tolerated
    sk = calibrate_bone_lengths(kp)
    np.testing.assert_allclose(sk.bone_lengths(), truth.bone_lengths(), atol=1e-6)
    palm = [0, 1, 5, 9, 13, 17]
    np.testing.assert_allclose(sk.rest_keypoints[palm], truth.rest_keypoints[palm], atol=1e-6)


def test_hand_mesh_validates():
    v = np.zeros((4, 3))
    f = np.array([[0, 1, 2], [0, 2, 3]])
    w = np.zeros((4, N_PARTS))
    w[:, 0] = 1
    HandMesh(v, f, w, v)
    with pytest.raises(ValueError, match="sum"):
        HandMesh(v, f, w * 2, v)
    with pytest.raises(ValueError, match="faces"):
        HandMesh(v, f + 3, w, v)
