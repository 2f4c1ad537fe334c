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


def test_conversions_are_scipys_with_scalar_first_quaternions():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    q = r.random_quaternions(100, rng)
    sp = Rotation.from_quat(q[:, [1, 2, 3, 0]])  # scipy's own order is (x, y, z, w)
    np.testing.assert_array_equal(r.quat_to_matrix(q), sp.as_matrix())
    np.testing.assert_array_equal(r.quat_to_rotvec(q), sp.as_rotvec())
    rv = sp.as_rotvec().reshape(10, 10, 3)  # leading dimensions are kept
    assert r.rotvec_to_matrix(rv).shape == (10, 10, 3, 3)
    assert r.matrix_to_rotvec(r.rotvec_to_matrix(rv)).shape == (10, 10, 3)
    w = r.matrix_to_quat(sp.as_matrix())
    assert np.all(w[:, 0] >= 0)


def test_frozen_database_conversions_agree_with_scipy():
    """The closed forms sample-poses keeps (bit-for-bit the database's) and FK's Rodrigues agree with
    scipy to 1e-12: freezing them changes no figure, only the last bits."""
    from colorglove.pipeline.geometry import database_rotations as frozen
    from colorglove.runtime.kinematics import global_rotation_matrix

    rng = np.random.default_rng(4)
    q = r.random_quaternions(500, rng)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    m = r.quat_to_matrix(q)
    rv = r.quat_to_rotvec(q)
    np.testing.assert_allclose(frozen.quat_to_matrix(q), m, atol=1e-12)
    np.testing.assert_allclose(frozen.matrix_to_rotvec(m), r.matrix_to_rotvec(m), atol=1e-12)
    np.testing.assert_allclose(frozen.rotvec_to_quat(rv), r.rotvec_to_quat(rv), atol=1e-12)
    np.testing.assert_allclose(global_rotation_matrix(rv), r.rotvec_to_matrix(rv), atol=1e-12)
    np.testing.assert_allclose(global_rotation_matrix(np.zeros(3)), np.eye(3), atol=0)
    a, b = q[:250], q[250:]
    np.testing.assert_allclose(np.abs(np.sum(frozen.quat_multiply(a, b) * r.quat_multiply(a, b), axis=1)), 1.0,
                               atol=1e-12)
    seeded = [frozen.random_quaternions(50, np.random.default_rng(9), max_angle=0.3),
              r.random_quaternions(50, np.random.default_rng(9), max_angle=0.3)]
    np.testing.assert_allclose(*seeded, atol=1e-12)


def test_numba_rodrigues_kernel_matches_scipy():
    from scipy.spatial.transform import Rotation

    from colorglove.runtime.ik_fast import _rot_about

    rng = np.random.default_rng(5)
    out = np.empty((3, 3))
    for _ in range(50):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(-np.pi, np.pi)
        _rot_about(axis[0], axis[1], axis[2], angle, out)
        np.testing.assert_allclose(out, Rotation.from_rotvec(axis * angle).as_matrix(), atol=1e-12)


def test_rotvec_to_matrix_is_scipys_bit_for_bit():
    """The numpy rotvec_to_matrix (which spares the tracker scipy's import) repeats scipy's
    arithmetic exactly: databases load to the same floats as with scipy, to the last bit."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(7)
    rv = rng.normal(size=(20000, 3)) * rng.uniform(0.0, np.pi, size=(20000, 1))
    rv[:200] *= 1e-4  # angles under 1e-3: scipy's series branch
    rv[200] = 0.0
    assert np.array_equal(r.rotvec_to_matrix(rv), Rotation.from_rotvec(rv).as_matrix())
    assert r.rotvec_to_matrix(rv[:6].reshape(2, 3, 3)).shape == (2, 3, 3, 3)
