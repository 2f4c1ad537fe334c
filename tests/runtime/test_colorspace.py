"""colorglove.runtime.colorspace: sRGB decoding, XYZ, and the Chong transform."""

import numpy as np
import pytest

from colorglove.runtime.colorspace import (
    CHONG_A,
    CHONG_B,
    CHONG_EPS,
    bgr_to_chong,
    linear_rgb_to_xyz,
    srgb_to_linear,
    xyz_to_chong,
)


def _chong_by_hand(x):
    """c = A @ ln(max(B @ x, eps)), written out element by element in float64."""
    sensor = [sum(CHONG_B[i, j] * x[j] for j in range(3)) for i in range(3)]
    logs = [np.log(max(s, CHONG_EPS)) for s in sensor]
    return np.array([sum(CHONG_A[i, j] * logs[j] for j in range(3)) for i in range(3)])


def test_srgb_to_linear_known_values_and_u8_float_agree():
    codes = np.arange(256, dtype=np.uint8)
    from_u8 = srgb_to_linear(codes)
    from_float = srgb_to_linear(codes.astype(np.float64) / 255.0)
    assert from_u8.dtype == np.float32
    np.testing.assert_allclose(from_u8, from_float, rtol=1e-6, atol=1e-7)
    assert from_u8[0] == 0.0
    assert from_u8[255] == pytest.approx(1.0, abs=1e-6)
    assert from_u8[128] == pytest.approx(0.2158605, abs=1e-6)  # standard sRGB table value
    assert from_u8[10] == pytest.approx(10 / 255 / 12.92, rel=1e-5)  # linear toe


def test_srgb_to_linear_rejects_integer_non_u8():
    with pytest.raises(TypeError, match="int64"):
        srgb_to_linear(np.array([1, 2, 3], dtype=np.int64))


def test_white_maps_to_d65():
    np.testing.assert_allclose(linear_rgb_to_xyz(np.ones(3)), [0.95047, 1.0, 1.08883], atol=2e-4)


@pytest.mark.parametrize(
    "xyz",
    [
        [0.95047, 1.0, 1.08883],  # D65 white
        [0.4124564, 0.2126729, 0.0193339],  # sRGB red
        [0.1804375, 0.0721750, 0.9503041],  # sRGB blue
        [0.2, 0.3, 0.1],
        [0.01, 0.02, 0.005],
    ],
)
def test_xyz_to_chong_matches_matrix_expression(xyz):
    got = xyz_to_chong(np.array(xyz))
    np.testing.assert_allclose(got, _chong_by_hand(xyz), rtol=1e-4, atol=1e-3)


def test_xyz_to_chong_clamps_before_log():
    # Black: every sensor response is clamped to eps.
    np.testing.assert_allclose(xyz_to_chong(np.zeros(3)), CHONG_A @ np.full(3, np.log(CHONG_EPS)), rtol=1e-5)
    # A negative response (outside the gamut) is clamped too, not NaN.
    x = np.array([0.0, 0.0, 1.0])  # B @ x has a negative first entry
    assert (CHONG_B @ x)[0] < 0
    got = xyz_to_chong(x)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, _chong_by_hand(x), rtol=1e-4, atol=1e-3)
    # A larger eps changes the clamped result.
    assert not np.allclose(xyz_to_chong(np.zeros(3), eps=1e-2), got)
    with pytest.raises(ValueError, match="eps"):
        xyz_to_chong(x, eps=0.0)


def test_bgr_to_chong_is_the_chain_in_rgb_order():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (4, 5, 3), dtype=np.uint8)
    got = bgr_to_chong(image)
    assert got.shape == (4, 5, 3) and got.dtype == np.float32
    expected = xyz_to_chong(linear_rgb_to_xyz(srgb_to_linear(image[..., ::-1])))
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    # Channel order matters: swapping B and R changes the answer.
    assert not np.allclose(bgr_to_chong(image[..., ::-1].copy()), got)
    # (M, 3) pixel lists work too.
    np.testing.assert_allclose(bgr_to_chong(image.reshape(-1, 3)), got.reshape(-1, 3), rtol=1e-6)


def test_bgr_to_chong_validates():
    with pytest.raises(ValueError, match=r"got shape \(4, 5\) dtype uint8"):
        bgr_to_chong(np.zeros((4, 5), dtype=np.uint8))
    with pytest.raises(ValueError, match="float32"):
        bgr_to_chong(np.zeros((4, 5, 3), dtype=np.float32))
