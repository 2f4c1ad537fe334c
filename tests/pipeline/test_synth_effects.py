"""Camera-realism effects: backgrounds, compositing, noise, blur, light colour, video."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from colorglove.pipeline.rendering import camera_effects as se
from colorglove.runtime.video import read_video


@pytest.mark.parametrize("kind", ["plain", "cluttered"])
def test_background_shape_dtype_and_seeding(kind):
    a = se.make_background(kind, np.random.default_rng(0), width=160, height=120)
    b = se.make_background(kind, np.random.default_rng(0), width=160, height=120)
    c = se.make_background(kind, np.random.default_rng(1), width=160, height=120)
    assert a.shape == (120, 160, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_plain_background_is_smooth_and_desaturated():
    rng = np.random.default_rng(2)
    for _ in range(5):
        img = se.make_background("plain", rng).astype(np.float64)
        assert np.abs(np.diff(img, axis=1)).max() <= 2  # a gentle gradient, no edges
        chroma = img.max(2) - img.min(2)
        assert np.median(chroma) < 0.3 * 255


def test_cluttered_background_has_skin_saturated_bits_and_edges():
    rng = np.random.default_rng(3)
    for _ in range(4):
        img = se.make_background("cluttered", rng)
        skin = se.skin_like_mask(img)
        assert skin.mean() > 0.005, skin.mean()  # an arm or a face somewhere
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        saturated = (hsv[..., 1] > 180) & (hsv[..., 2] > 120)
        assert 0 < saturated.mean() < 0.05  # distractors present but small
        assert np.abs(np.diff(img.astype(np.int16), axis=1)).max() > 40  # edges


def test_image_background_covers_and_crops():
    rng = np.random.default_rng(4)
    photo = rng.integers(0, 256, (50, 90, 3), dtype=np.uint8)
    bg = se.make_background("image", rng, width=200, height=100, image=photo)
    assert bg.shape == (100, 200, 3) and bg.dtype == np.uint8
    gray = se.make_background("image", rng, width=64, height=64, image=photo[..., 0])
    assert gray.shape == (64, 64, 3)
    with pytest.raises(se.EffectInputError, match="needs an image"):
        se.make_background("image", rng)
    with pytest.raises(se.EffectInputError, match="unknown background kind 'forest'"):
        se.make_background("forest", rng)


def test_composite_puts_foreground_inside_mask_and_converts_rgb_to_bgr():
    fg = np.zeros((20, 30, 3), np.uint8)
    fg[..., 0] = 255  # pure red, RGB
    mask = np.zeros((20, 30), bool)
    mask[5:15, 10:20] = True
    bg = np.full((20, 30, 3), 40, np.uint8)
    out = se.composite(fg, mask, bg)
    np.testing.assert_array_equal(out[mask], np.tile([0, 0, 255], (mask.sum(), 1)))  # red in BGR
    np.testing.assert_array_equal(out[~mask], bg[~mask])
    soft = se.composite(fg, mask, bg, feather_px=1.0)
    assert 40 < soft[10, 9, 2] < 255  # blended just outside the edge
    with pytest.raises(se.EffectInputError, match="shapes differ"):
        se.composite(fg, mask[:10], bg)


def test_sensor_noise_is_signal_dependent_and_seeded():
    img = np.zeros((200, 200, 3), np.uint8)
    img[:, 100:] = 200
    noisy = se.add_sensor_noise(img, np.random.default_rng(5)).astype(np.float64)
    again = se.add_sensor_noise(img, np.random.default_rng(5))
    np.testing.assert_array_equal(noisy, again)
    dark_sd = (noisy[:, :100] - 0).std()  # clipped at 0, still > 0
    bright_sd = (noisy[:, 100:] - 200).std()
    assert 0 < dark_sd < bright_sd
    assert abs(bright_sd - np.sqrt(se.READ_NOISE_DN**2 + se.SHOT_NOISE_GAIN_DN * 200)) < 0.3
    assert abs(noisy[:, 100:].mean() - 200) < 0.2


def test_motion_blur_spreads_along_the_velocity_only():
    img = np.zeros((41, 41, 3), np.uint8)
    img[20, 20] = 255
    out = se.motion_blur(img, (10.0, 0.0))
    row = out[20, :, 0].astype(int)
    assert (row[15:26] > 0).sum() >= 9 and row.max() < 60  # a horizontal streak
    assert out[:18, :, 0].max() == 0 and out[23:, :, 0].max() == 0  # nothing vertical
    np.testing.assert_array_equal(se.motion_blur(img, (0.2, 0.1)), img)
    total = out.astype(float).sum()
    assert abs(total - 3 * 255) < 3 * 255 * 0.1  # energy preserved up to rounding
    with pytest.raises(se.EffectInputError, match="velocity_px"):
        se.motion_blur(img, (1.0,))


def test_blend_subframes_averages():
    a = np.zeros((4, 4, 3), np.uint8)
    b = np.full((4, 4, 3), 100, np.uint8)
    np.testing.assert_array_equal(se.blend_subframes([a, b]), np.full((4, 4, 3), 50, np.uint8))


def test_color_temperature_rgb():
    np.testing.assert_allclose(se.color_temperature_rgb(6500), [1, 1, 1], atol=1e-6)
    warm, cool = se.color_temperature_rgb(2700), se.color_temperature_rgb(10000)
    assert warm[0] > warm[1] > warm[2] and cool[2] > cool[1] and cool[2] > cool[0]
    for k in (2000, 3000, 5000, 9000):
        assert abs(se.LUMA_REC709 @ se.color_temperature_rgb(k) - 1) < 1e-5
    with pytest.raises(se.EffectInputError, match="kelvin"):
        se.color_temperature_rgb(100)


@pytest.mark.parametrize("suffix", [".avi", ".mp4"])
def test_video_round_trip_preserves_count_and_size(tmp_path, suffix):
    rng = np.random.default_rng(6)
    frames = [se.make_background("plain", rng, width=96, height=64) for _ in range(9)]
    path = se.encode_video(frames, tmp_path / f"clip{suffix}", fps=30)
    assert path.exists() and not list(tmp_path.glob("*.partial*"))
    back = read_video(path)
    assert len(back) == 9
    assert all(f.shape == (64, 96, 3) for f in back)
    assert np.abs(back[4].astype(int) - frames[4]).mean() < 8  # lossy but close


def test_video_errors(tmp_path):
    with pytest.raises(se.EffectInputError, match="suffix"):
        se.encode_video([np.zeros((8, 8, 3), np.uint8)], tmp_path / "x.mkv")
    with pytest.raises(se.EffectInputError, match="frame 1 is 9x8"):
        se.encode_video([np.zeros((8, 8, 3), np.uint8), np.zeros((8, 9, 3), np.uint8)], tmp_path / "x.avi")
    assert not (tmp_path / "x.avi").exists() and not list(tmp_path.iterdir())
