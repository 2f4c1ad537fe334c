"""Keypoint readers and inverse kinematics on 3-D points."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from colorglove.pipeline.stages.fit_keypoints import (
    Calibration,
    fit_sequence,
    kabsch,
    load_stb,
    read_keypoints_array,
    stb_measured_mask,
)
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import (
    FINGER_SLICE,
    LOWER_LIMITS,
    N_DOF,
    UPPER_LIMITS,
    Keypoint,
    Skeleton,
    default_skeleton,
    forward_kinematics,
)

SHARED = Path(os.environ.get("COLORGLOVE_SHARED", Path(__file__).resolve().parents[2].parent / "shared"))
STB = SHARED / "data" / "stb" / "B1Counting_BB.mat"


def random_pose(rng: np.random.Generator) -> np.ndarray:
    q = np.zeros(N_DOF)
    q[:3] = rng.uniform(-150, 150, 3) + [0, 0, 650]
    q[3:6] = rng.normal(size=3)
    q[FINGER_SLICE] = rng.uniform(LOWER_LIMITS[FINGER_SLICE], UPPER_LIMITS[FINGER_SLICE])
    return q


@pytest.mark.parametrize("seed", range(6))
def test_recovers_known_pose(seed):
    rng = np.random.default_rng(seed)
    sk = default_skeleton(rng.uniform(0.85, 1.1))
    q = random_pose(rng)
    res = fit_sequence(forward_kinematics(q, sk)[None], sk, calibrate=False)
    assert res.residuals_mm.max() < 1.0
    assert np.all(res.poses >= LOWER_LIMITS - 1e-9) and np.all(res.poses <= UPPER_LIMITS + 1e-9)
    np.testing.assert_allclose(forward_kinematics(res.poses[0], sk), forward_kinematics(q, sk), atol=1.0)


def test_sequence_with_calibration_noise_and_missing_points():
    rng = np.random.default_rng(20)
    truth = Skeleton.from_bone_lengths(default_skeleton().bone_lengths() * rng.uniform(0.9, 1.1, 20))
    q0, q1 = random_pose(rng), random_pose(rng)
    q1[:6] = q0[:6]
    t = np.linspace(0, 1, 12)[:, None]
    q = (1 - t) * q0 + t * q1  # a smooth motion
    kp = forward_kinematics(q, truth) + rng.normal(scale=0.5, size=(12, 21, 3))
    kp[4, Keypoint.RING_TIP] = np.nan
    res = fit_sequence(kp, default_skeleton(), calibrate=True)
    assert res.poses.shape == (12, N_DOF) and res.residuals_mm.shape == (12, 21)
    assert np.isnan(res.residuals_mm[4, Keypoint.RING_TIP])
    assert np.nanmedian(res.residuals_mm) < 1.5
    np.testing.assert_allclose(res.skeleton.bone_lengths(), truth.bone_lengths(), atol=1.0)
    res_scale = fit_sequence(kp, default_skeleton(), calibrate=Calibration.SCALE)
    assert np.nanmedian(res_scale.residuals_mm) < 10.0


def test_fit_rejects_bad_shapes():
    with pytest.raises(InputError, match=r"\(T, 21, 3\)"):
        fit_sequence(np.zeros((3, 20, 3)), default_skeleton())


def test_kabsch():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(6, 3))
    from colorglove.runtime.hand import rotvec_to_matrix

    R = rotvec_to_matrix(np.array([0.3, -1.0, 2.0]))
    R2, t2 = kabsch(p, p @ R.T + [1, 2, 3])
    np.testing.assert_allclose(R2, R, atol=1e-10)
    np.testing.assert_allclose(t2, [1, 2, 3], atol=1e-10)


def test_read_keypoints_array(tmp_path):
    kp = np.random.default_rng(0).normal(size=(3, 21, 3))
    np.save(tmp_path / "k.npy", kp)
    np.testing.assert_array_equal(read_keypoints_array(tmp_path / "k.npy"), kp)
    (tmp_path / "k.json").write_text(json.dumps(kp.tolist()))
    np.testing.assert_allclose(read_keypoints_array(tmp_path / "k.json"), kp)
    (tmp_path / "bad.json").write_text(json.dumps([[1, 2, 3]] * 20))
    with pytest.raises(InputError, match=r"\(T, 21, 3\)"):
        read_keypoints_array(tmp_path / "bad.json")
    with pytest.raises(InputError, match="suffix"):
        read_keypoints_array(tmp_path / "k.txt")


def test_stb_reader_on_a_synthetic_file(tmp_path):
    """A right hand written in STB's layout comes back in MediaPipe order, unmirrored."""
    import scipy.io

    sk = default_skeleton()
    rng = np.random.default_rng(1)
    q = np.stack([random_pose(rng) for _ in range(4)])
    q[:, FINGER_SLICE] = np.clip(np.abs(q[:, FINGER_SLICE]), 0.3, None)  # clearly flexed
    kp = forward_kinematics(q, sk)
    palm = 0.5 * (kp[:, Keypoint.WRIST] + kp[:, Keypoint.MIDDLE_MCP])
    stb = np.concatenate([palm[:, None], kp[:, 17:21], kp[:, 13:17], kp[:, 9:13], kp[:, 5:9], kp[:, 1:5]], 1)
    scipy.io.savemat(tmp_path / "s.mat", {"handPara": np.transpose(stb, (2, 1, 0))})
    seq = load_stb(tmp_path / "s.mat")
    assert not seq.mirrored
    np.testing.assert_allclose(seq.keypoints, kp, atol=1e-9)  # wrist recovered from the palm centre
    mirrored = load_stb(tmp_path / "s.mat", mirror=True)
    np.testing.assert_allclose(mirrored.keypoints[..., 0], -kp[..., 0], atol=1e-9)
    with pytest.raises(InputError, match="cannot read"):
        load_stb(tmp_path / "missing.mat")


@pytest.mark.shared
@pytest.mark.skipif(not STB.exists(), reason=f"STB labels not found at {STB} (../shared is absent)")
def test_stb_first_100_frames():
    seq = load_stb(STB)
    assert seq.keypoints.shape == (1500, 21, 3) and seq.mirrored
    res = fit_sequence(seq.keypoints[:100], default_skeleton())
    measured = res.residuals_mm[:, stb_measured_mask()]
    assert np.nanmedian(measured) < 5.0
    assert np.nanpercentile(measured, 95) < 15.0
