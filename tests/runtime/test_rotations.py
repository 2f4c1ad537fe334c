import numpy as np

from colorglove.runtime import rotations as r


def test_round_trips():
    rng = np.random.default_rng(0)
    q = r.random_quaternions(200, rng)
    m = r.quat_to_matrix(q)
    np.testing.assert_allclose(m @ np.swapaxes(m, 1, 2), np.broadcast_to(np.eye(3), m.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-12)
    rv = r.matrix_to_rotvec(m)
    np.testing.assert_allclose(r.rotvec_to_matrix(rv), m, atol=1e-9)
    q2 = r.matrix_to_quat(m)
    np.testing.assert_allclose(np.abs(np.sum(q2 * q, axis=1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(r.quat_to_matrix(r.rotvec_to_quat(rv)), m, atol=1e-9)


def test_rotvec_matches_rodrigues_about_z():
    m = r.rotvec_to_matrix(np.array([0, 0, np.pi / 2]))
    np.testing.assert_allclose(m @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(r.rotvec_to_matrix(np.zeros(3)), np.eye(3))


def test_quat_multiply_composes_like_matrices():
    rng = np.random.default_rng(1)
    a, b = r.random_quaternions(50, rng), r.random_quaternions(50, rng)
    np.testing.assert_allclose(r.quat_to_matrix(r.quat_multiply(a, b)), r.quat_to_matrix(a) @ r.quat_to_matrix(b), atol=1e-12)


def test_bounded_random_rotations_and_average():
    rng = np.random.default_rng(2)
    q = r.random_quaternions(500, rng, max_angle=0.2)
    angles = 2 * np.arccos(np.clip(np.abs(q[:, 0]), 0, 1))
    assert angles.max() <= 0.2 + 1e-9
    base = r.rotvec_to_quat(np.array([0.3, -1.0, 0.5]))
    around = r.quat_multiply(q, np.broadcast_to(base, q.shape))
    around[::2] *= -1  # the sign of a quaternion must not matter
    avg = r.average_quaternions(around, np.ones(len(around)))
    assert 2 * np.arccos(min(1.0, abs(avg @ base))) < 0.02
