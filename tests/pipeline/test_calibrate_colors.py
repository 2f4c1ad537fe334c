"""colorglove.pipeline.stages.calibrate_colors: GMM colour models, baked table, label PNGs."""

import cv2
import numpy as np
import pytest
from PIL import Image

from colorglove.pipeline.stages.calibrate_colors import (
    DEFAULT_LABEL_PALETTE_RGB,
    CalibrationError,
    bake_table,
    evaluate,
    fit_color_models,
    read_label_png,
    write_label_png,
)
from colorglove.runtime.colorspace import srgb_to_linear
from colorglove.runtime.normalize import N_COLORS, bilateral

_GLOVE_BGR = DEFAULT_LABEL_PALETTE_RGB[:, ::-1].astype(np.float64)
# Background clutter: greys, skin tones, browns, desaturated colours (BGR).
_CLUTTER_BGR = np.array(
    [
        [60, 60, 60],
        [128, 128, 128],
        [200, 200, 200],
        [235, 240, 240],
        [140, 170, 220],
        [110, 140, 200],
        [80, 110, 160],
        [60, 85, 125],  # skin tones
        [40, 70, 100],
        [90, 120, 140],  # browns
        [150, 120, 110],
        [110, 140, 120],
        [120, 110, 150],  # desaturated blue, green, red
    ],
    dtype=np.float64,
)


def _encode(linear):
    """Linear 0..1 -> sRGB codes 0..255 (float)."""
    linear = np.clip(linear, 0, 1)
    return 255 * np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)


def _synthetic_image(rng, shape=(144, 192)):
    """A cluttered scene with shaded, noisy glove-coloured shapes; returns (bgr u8, labels u8)."""
    height, width = shape
    linear = np.empty((height, width, 3))
    linear[:] = srgb_to_linear(_CLUTTER_BGR[rng.integers(len(_CLUTTER_BGR))].astype(np.uint8))
    labels = np.zeros(shape, np.uint8)
    for _ in range(12):  # clutter
        colour = srgb_to_linear(_CLUTTER_BGR[rng.integers(len(_CLUTTER_BGR))].astype(np.uint8)) * rng.uniform(0.6, 1.1)
        mask = np.zeros(shape, np.uint8)
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.ellipse(
            mask,
            centre,
            (int(rng.integers(5, 40)), int(rng.integers(5, 40))),
            float(rng.uniform(0, 180)),
            0,
            360,
            1,
            -1,
        )
        linear[mask > 0] = colour
    rows, cols = np.mgrid[0:height, 0:width]
    for label in rng.permutation(N_COLORS)[:7] + 1:  # glove patches
        colour = srgb_to_linear(_GLOVE_BGR[label - 1].astype(np.uint8))
        mask = np.zeros(shape, np.uint8)
        centre = (int(rng.integers(20, width - 20)), int(rng.integers(20, height - 20)))
        cv2.ellipse(
            mask,
            centre,
            (int(rng.integers(12, 26)), int(rng.integers(12, 26))),
            float(rng.uniform(0, 180)),
            0,
            360,
            1,
            -1,
        )
        # Shading: brightness ramps across the patch in a random direction, 0.3..1.0.
        direction = rng.normal(size=2)
        ramp = (cols - centre[0]) * direction[0] + (rows - centre[1]) * direction[1]
        ramp = ramp - ramp[mask > 0].min()
        shade = rng.uniform(0.3, 0.6) + rng.uniform(0.2, 0.4) * ramp / max(ramp[mask > 0].max(), 1e-9)
        linear[mask > 0] = colour * shade[mask > 0][:, None]
        labels[mask > 0] = label
    # Illumination gradient across the frame (shading), then optics blur and sensor noise.
    linear *= np.linspace(0.7, 1.0, width)[None, :, None]
    codes = cv2.GaussianBlur(_encode(linear), (0, 0), 0.7)
    codes += rng.normal(0, 4, codes.shape)
    return np.clip(np.round(codes), 0, 255).astype(np.uint8), labels


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    data = [_synthetic_image(rng) for _ in range(11)]
    train, held_out = data[:8], data[8:]
    models = fit_color_models(
        [d[0] for d in train], [d[1] for d in train], n_background_components=6, max_pixels_per_class=4000
    )
    table = bake_table(models, bins=64)
    return models, table, held_out


def test_table_classifies_held_out_images(fitted):
    models, table, held_out = fitted
    report = evaluate(table, [d[0] for d in held_out], [d[1] for d in held_out])
    assert report["glove_pixel_accuracy"] > 0.9
    assert report["per_pixel_accuracy"] > 0.95
    recalls = report["per_class_recall"]
    assert recalls[0] > 0.98  # skin tones and clutter stay background
    assert np.nanmin([recalls[c] for c in range(1, N_COLORS + 1)]) > 0.7
    assert report["confusion"].sum() == report["n_pixels"] == 3 * 144 * 192
    interior = evaluate(table, [d[0] for d in held_out], [d[1] for d in held_out], ignore_border_px=2)
    assert interior["glove_pixel_accuracy"] >= report["glove_pixel_accuracy"]
    assert interior["n_pixels"] < report["n_pixels"]


def test_table_agrees_with_direct_gmm_scoring(fitted):
    models, table, held_out = fitted
    same = []
    for image, _ in held_out:
        filtered = bilateral(image)
        same.append(table.classify(filtered) == models.classify_bgr(filtered))
    assert np.mean(same) > 0.99


def test_models_have_priors_and_scores(fitted):
    models, _, _ = fitted
    assert len(models.mixtures) == N_COLORS + 1
    assert models.mixtures[0].n_components == 6 and models.mixtures[1].n_components == 3
    np.testing.assert_allclose(np.exp(models.log_priors).sum(), 1.0)
    assert models.log_priors[0] == models.log_priors.max()  # background dominates
    assert models.score(np.zeros((5, 3))).shape == (5, N_COLORS + 1)
    with pytest.raises(CalibrationError, match=r"got shape \(5, 2\)"):
        models.score(np.zeros((5, 2)))


def test_fit_validates_inputs():
    image = np.zeros((20, 20, 3), np.uint8)
    labels = np.zeros((20, 20), np.uint8)
    with pytest.raises(CalibrationError, match="1 images but 2 label masks"):
        fit_color_models([image], [labels, labels])
    with pytest.raises(CalibrationError, match=r"mask 0: expected \(20, 20\)"):
        fit_color_models([image], [np.zeros((10, 10), np.uint8)])
    with pytest.raises(CalibrationError, match="label 1: only 0 training pixels"):
        fit_color_models([image], [labels])


# ---------------------------------------------------------------------------
# Label PNGs
# ---------------------------------------------------------------------------


def _labels():
    labels = np.zeros((30, 40), np.uint8)
    for label in range(1, N_COLORS + 1):
        labels[2 * label : 2 * label + 2, label : label + 20] = label
    return labels


def test_palette_png_round_trip(tmp_path):
    labels = _labels()
    path = write_label_png(tmp_path / "mask.png", labels)
    with Image.open(path) as image:
        assert image.mode == "P"
        shown = np.asarray(image.convert("RGB"))
    np.testing.assert_array_equal(shown[labels == 3][0], DEFAULT_LABEL_PALETTE_RGB[2])
    np.testing.assert_array_equal(shown[labels == 0][0], [0, 0, 0])
    np.testing.assert_array_equal(read_label_png(path), labels)


def test_rgb_and_grayscale_pngs(tmp_path):
    labels = _labels()
    palette = np.random.default_rng(1).integers(30, 255, (N_COLORS, 3)).astype(np.uint8)
    rgb = np.zeros(labels.shape + (3,), np.uint8)
    rgb[labels > 0] = palette[labels[labels > 0] - 1]
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    np.testing.assert_array_equal(read_label_png(tmp_path / "rgb.png", palette), labels)
    # Near-palette colours need a tolerance; a stray colour is an error naming it.
    rgb[0, 0] = palette[4].astype(np.int16) - 3
    Image.fromarray(rgb).save(tmp_path / "near.png")
    with pytest.raises(CalibrationError, match=r"1 pixels match no palette colour"):
        read_label_png(tmp_path / "near.png", palette)
    assert read_label_png(tmp_path / "near.png", palette, tolerance=3)[0, 0] == 5
    # RGBA: transparent pixels are background whatever their colour.
    rgba = np.dstack([rgb, np.full(labels.shape, 255, np.uint8)])
    rgba[0, 0] = [1, 2, 3, 0]
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    np.testing.assert_array_equal(read_label_png(tmp_path / "rgba.png", palette), labels)
    # Grayscale: values are the labels.
    Image.fromarray(labels).save(tmp_path / "gray.png")
    np.testing.assert_array_equal(read_label_png(tmp_path / "gray.png"), labels)
    Image.fromarray(np.full((4, 4), 12, np.uint8)).save(tmp_path / "bad.png")
    with pytest.raises(CalibrationError, match="holds value 12"):
        read_label_png(tmp_path / "bad.png")
    with pytest.raises(CalibrationError, match="not found"):
        read_label_png(tmp_path / "missing.png")
    with pytest.raises(CalibrationError, match="found 11"):
        write_label_png(tmp_path / "x.png", np.full((3, 3), 11, np.uint8))


def test_a_source_reclipped_in_place_is_a_new_source(tmp_path):
    """colors.h5's currency keys on what its sources hold, not only where they are: a clip re-rendered
    in place (new stamp) or an edited image makes the calibration stale."""
    from colorglove.pipeline.stages.calibrate_colors import _source_key

    clip = tmp_path / "clip"
    clip.mkdir()
    (clip / "stamp.json").write_text('{"inputs": {"glove": "aaa"}}')
    image = tmp_path / "frame.png"
    image.write_bytes(b"one")
    before = _source_key(clip), _source_key(image)
    assert before == (_source_key(clip), _source_key(image))  # stable
    (clip / "stamp.json").write_text('{"inputs": {"glove": "bbb"}}')
    image.write_bytes(b"two")
    after = _source_key(clip), _source_key(image)
    assert after[0] != before[0] and after[1] != before[1]
    assert after[0][0] == before[0][0] == str(clip.resolve())
