"""Webcam colour conditions (camera_effects.WEBCAM_CONDITIONS, ``synth --webcam``; issue 15, item 5)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colorglove.pipeline.rendering import camera_effects as fx
from colorglove.pipeline.rendering.camera_effects import WEBCAM_CONDITIONS, WebcamModel, apply_webcam


def _scene(seed: int = 0) -> np.ndarray:
    return fx.make_background("cluttered", np.random.default_rng(seed), 160, 120)


def test_the_named_conditions_are_there():
    assert {"warm", "cool", "dim", "matrix", "compressed", "h264"} <= set(WEBCAM_CONDITIONS)
    assert WEBCAM_CONDITIONS["warm"].white_balance_k == 2800.0 and WEBCAM_CONDITIONS["cool"].white_balance_k == 7500.0
    with pytest.raises(fx.EffectInputError, match="unknown webcam condition 'sepia'; known: warm, cool"):
        fx.webcam_condition("sepia")


def test_a_model_with_every_knob_at_its_default_changes_nothing():
    img = _scene()
    assert np.array_equal(apply_webcam(img, WebcamModel("none"), np.random.default_rng(0)), img)


def test_white_balance_casts_warm_and_cool():
    grey = np.full((40, 40, 3), 128, np.uint8)
    rng = np.random.default_rng(0)
    warm = apply_webcam(grey, WebcamModel("w", white_balance_k=2800.0), rng).mean(axis=(0, 1))
    cool = apply_webcam(grey, WebcamModel("c", white_balance_k=7500.0), rng).mean(axis=(0, 1))
    # BGR: warm is red over blue, cool blue over red
    assert warm[2] > warm[0] * 1.5
    assert cool[0] > cool[2] * 1.05


def test_the_other_matrix_keeps_white_and_changes_colours():
    img = np.zeros((2, 2, 3), np.uint8)
    img[0, 0] = 255  # white
    img[0, 1] = (40, 200, 60)  # a green
    out = apply_webcam(img, WebcamModel("m", color_matrix=fx.OTHER_COLOR_MATRIX), np.random.default_rng(0))
    assert np.abs(out[0, 0].astype(int) - 255).max() <= 1
    assert np.abs(out[0, 1].astype(int) - img[0, 1]).max() > 15
    # gamma 1.8 instead of sRGB: mid greys come out darker
    grey = np.full((4, 4, 3), 128, np.uint8)
    assert apply_webcam(grey, WebcamModel("g", gamma=1.8), np.random.default_rng(0)).mean() < 120


def test_gain_noise_multiplies_the_noise():
    flat = np.full((200, 200, 3), 100, np.uint8)
    base = fx.add_sensor_noise(flat, np.random.default_rng(1))
    noisy = apply_webcam(base, WebcamModel("n", gain_noise=3.0), np.random.default_rng(2))
    ratio = noisy.astype(float).std() / base.astype(float).std()
    assert ratio == pytest.approx(3.0, rel=0.15)


def test_dim_is_darker_and_noisier():
    img = fx.add_sensor_noise(np.full((100, 100, 3), 150, np.uint8), np.random.default_rng(1))
    dim = apply_webcam(img, WEBCAM_CONDITIONS["dim"], np.random.default_rng(2))
    assert dim.mean() < img.mean() * 0.75
    assert dim.astype(float).std() / dim.mean() > 2 * img.astype(float).std() / img.mean()


def test_auto_exposure_hunts_over_time():
    grey = np.full((8, 8, 3), 100, np.uint8)
    m = WebcamModel("e", auto_exposure_ev=0.5, auto_exposure_period_s=4.0)
    levels = [apply_webcam(grey, m, np.random.default_rng(0), t).mean() for t in (0.0, 1.0, 3.0)]
    assert levels[0] == pytest.approx(100, abs=1) and levels[1] > 115 and levels[2] < 88


def test_chroma_subsampling_bleeds_colour_across_a_thin_stripe():
    img = np.full((16, 16, 3), 128, np.uint8)
    img[:, 7] = (0, 0, 255)  # a one-pixel red column
    out = fx.chroma_subsample(img)
    assert out[:, 7, 2].mean() < 230  # the stripe loses chroma ...
    assert abs(int(out[:, 6, 2].mean()) - 128) > 10  # ... to its neighbours


def test_heavy_jpeg_is_worse_than_light():
    img = _scene(3)
    err = {q: np.abs(fx.jpeg_roundtrip(img, q).astype(int) - img).mean() for q in (12, 85)}
    assert err[12] > 2 * err[85] > 0
    out = apply_webcam(img, WEBCAM_CONDITIONS["compressed"], np.random.default_rng(0))
    assert out.shape == img.shape and out.dtype == np.uint8


def _moving(n: int = 12) -> list[np.ndarray]:
    """A textured scene panning 3 px a frame: what motion prediction has to follow."""
    big = _scene(5)
    big = np.concatenate([big, big[:, ::-1]], axis=1)
    return [np.ascontiguousarray(big[:, 3 * i:3 * i + 64]) for i in range(n)]


def test_h264_gives_one_frame_per_frame_in_order_and_the_same_bytes_twice():
    frames = _moving()
    out = list(fx.h264_roundtrip(frames, 35))
    again = list(fx.h264_roundtrip(frames, 35))
    assert len(out) == len(frames) and all(o.shape == f.shape and o.dtype == np.uint8 for o, f in zip(out, frames, strict=True))
    assert all(np.array_equal(a, b) for a, b in zip(out, again, strict=True))
    err = [np.abs(o.astype(int) - f).mean() for o, f in zip(out, frames, strict=True)]
    # lossy but the same picture, frame for frame (a shifted frame is far further than the loss)
    assert all(0.5 < e < 20.0 for e in err), err
    assert np.abs(out[5].astype(int) - frames[6]).mean() > max(err)
    fine = list(fx.h264_roundtrip(frames, 18))
    assert np.mean([np.abs(o.astype(int) - f).mean() for o, f in zip(fine, frames, strict=True)]) < np.mean(err)
    with pytest.raises(fx.EffectInputError, match="even frame size"):
        list(fx.h264_roundtrip([np.zeros((5, 8, 3), np.uint8)], 35))


def test_bad_parameters_are_input_errors():
    with pytest.raises(fx.EffectInputError, match="white_balance_k"):
        WebcamModel("x", white_balance_k=100.0)
    with pytest.raises(fx.EffectInputError, match="gain_noise must be >= 1"):
        WebcamModel("x", gain_noise=0.5)
    with pytest.raises(fx.EffectInputError, match="jpeg_quality"):
        WebcamModel("x", jpeg_quality=0)
    with pytest.raises(fx.EffectInputError, match="h264_crf"):
        WebcamModel("x", h264_crf=60)
    with pytest.raises(fx.EffectInputError, match="HxWx3 uint8"):
        apply_webcam(np.zeros((4, 4), np.uint8), WEBCAM_CONDITIONS["warm"], np.random.default_rng(0))


def test_synth_webcam_is_the_same_clip_through_another_camera(tiny_artifacts, tiny_config, tmp_path):
    """Same seed, motion, light and truth; another video; the webcam named in meta.json; the default
    clip's stamp and meta do not mention a webcam (training clips stay current)."""
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.errors import InputError
    from colorglove.runtime.video import read_video

    plain = synth.run(tiny_config, tiny_artifacts, tmp_path / "plain", motion="medley", seconds=0.2)
    warm = synth.run(tiny_config, tiny_artifacts, tmp_path / "warm", motion="medley", seconds=0.2, webcam="warm")
    assert [r["pose"] for r in synth.read_truth(plain)] == [r["pose"] for r in synth.read_truth(warm)]
    assert json.loads((warm / "meta.json").read_text())["webcam"] == "warm"
    assert "webcam" not in json.loads((plain / "meta.json").read_text())
    assert "webcam" not in (plain / "stamp.json").read_text()
    a, b = read_video(plain / "video.avi")[0], read_video(warm / "video.avi")[0]
    assert b[..., 2].mean() - b[..., 0].mean() > a[..., 2].mean() - a[..., 0].mean() + 20  # redder
    # H.264 over the clip: every frame there, the same picture, another encoding
    h264 = synth.run(tiny_config, tiny_artifacts, tmp_path / "h264", motion="medley", seconds=0.2, webcam="h264")
    c = read_video(h264 / "video.avi")
    assert len(c) == len(read_video(plain / "video.avi")) and json.loads((h264 / "meta.json").read_text())["webcam"] == "h264"
    assert 0.5 < np.abs(c[0].astype(int) - a).mean() < 15.0
    with pytest.raises(InputError, match="unknown webcam condition"):
        synth.run(tiny_config, tiny_artifacts, tmp_path / "x", webcam="sepia")
    assert not (tmp_path / "x").exists()
