"""The compiled normalization equals the old one, bit for bit (issue 18's exactness test).

tests/runtime/reference_normalize.py holds the numpy/OpenCV implementation the
fast path replaced.  Both run here on synthetic camera frames (plain, cluttered,
no glove, the glove cut by the frame edge, odd sizes such as 1280x720 and
333x257) and on random label images, and every output must be identical: the
labels, the crop (the floats themselves, not within a tolerance), the tiny
image and the blobs.
"""

import cv2
import numpy as np
import pytest

from colorglove.runtime import normalize as fast
from colorglove.runtime.colorspace import bgr_to_chong
from colorglove.runtime.normalize import N_COLORS, PIXEL_CENTRE_OFFSET, ColorTable, Crop
from colorglove.runtime.tracker import MIN_BLOB_FRACTION
from tests.runtime import reference_normalize as ref

# Glove colours: ten hues at full saturation; background grey-ish.
_PALETTE = cv2.cvtColor(
    np.stack([np.arange(N_COLORS) * 18, np.full(N_COLORS, 255), np.full(N_COLORS, 230)], axis=1)[None].astype(np.uint8),
    cv2.COLOR_HSV2BGR,
)[0].astype(np.int16)


def _table() -> ColorTable:
    centres = bgr_to_chong(np.concatenate([[[128, 128, 128]], _PALETTE]).astype(np.uint8))
    spread = np.array([40.0] + [15.0] * N_COLORS)

    def score(chong):
        return -((chong[:, None, :] - centres[None]) ** 2).sum(axis=2) / spread[None] ** 2

    return ColorTable.from_scorer(score, bins=64)


TABLE = _table()


def _hand_labels(shape, rng, centre, scale, angle):
    """A glove of 20 quadrilateral patches (palm, fingers, thumb) drawn into an (H, W) label image."""
    labels = np.zeros(shape, np.uint8)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    colours = rng.permutation(np.repeat(np.arange(1, N_COLORS + 1), 2))
    quads = []
    for i in range(2):
        for j in range(2):
            x0, y0 = -0.5 + 0.5 * j, -0.55 + 0.55 * i
            quads.append([[x0, y0], [x0 + 0.5, y0], [x0 + 0.5, y0 + 0.55], [x0, y0 + 0.55]])
    for f, base in enumerate([-0.375, -0.125, 0.125, 0.375, -0.6]):
        length = rng.uniform(0.3, 0.9)
        d = np.array([rng.uniform(-0.3, 0.3), -1.0]) if f < 4 else np.array([-0.8, -0.6])
        d = d / np.linalg.norm(d)
        n = np.array([-d[1], d[0]]) * 0.11
        start = np.array([base, -0.55 if f < 4 else 0.1])
        for k in range(2):
            a, b = start + d * length * k / 2, start + d * length * (k + 1) / 2
            quads.append([a - n, a + n, b + n, b - n])
    quads += [[[-0.4, 0.55], [0.4, 0.55], [0.4, 0.8], [-0.4, 0.8]]] * 2  # cuff: two colours overlap
    for colour, quad in zip(colours, quads, strict=False):
        pts = (np.array(quad) @ rot.T) * scale + np.asarray(centre) - PIXEL_CENTRE_OFFSET
        cv2.fillPoly(labels, [np.round(pts * 16).astype(np.int32)], int(colour), cv2.LINE_8, shift=4)
    return labels


def _frame(shape, seed, *, hand=True, clutter=False, edge=False, noise=6.0):
    """(H, W, 3) uint8 BGR camera-like frame: textured background, a glove, optional glove-coloured clutter."""
    rng = np.random.default_rng(seed)
    height, width = shape
    frame = np.empty((height, width, 3), np.int16)
    frame[:] = rng.integers(90, 170, 3)
    frame += (rng.normal(0, 25, (height // 8 + 1, width // 8 + 1, 3))).astype(np.int16).repeat(8, 0).repeat(8, 1)[
        :height, :width
    ]
    labels = np.zeros(shape, np.uint8)
    if hand:
        scale = rng.uniform(0.15, 0.45) * min(shape)
        centre = (rng.uniform(0.3, 0.7) * width, rng.uniform(0.3, 0.7) * height)
        if edge:  # the glove cut by the frame's left or bottom edge
            centre = (scale * 0.2, centre[1]) if seed % 2 else (centre[0], height - scale * 0.3)
        labels = _hand_labels(shape, rng, centre, scale, rng.uniform(-1.0, 1.0))
    if clutter:
        for _ in range(rng.integers(2, 6)):  # posters and mugs in glove colours, some touching the hand
            x0, y0 = rng.integers(0, width - 20), rng.integers(0, height - 20)
            w, h = rng.integers(10, width // 3), rng.integers(10, height // 3)
            region = labels[y0 : y0 + h, x0 : x0 + w]
            region[region == 0] = rng.integers(1, N_COLORS + 1)
        for _ in range(rng.integers(1, 4)):  # a many-coloured print
            x0, y0 = rng.integers(0, width - 40), rng.integers(0, height - 40)
            for i in range(6):
                labels[y0 + 6 * i : y0 + 6 * i + 6, x0 : x0 + 40] = rng.integers(1, N_COLORS + 1)
        speckle = rng.random(shape) < 0.002
        labels[speckle] = rng.integers(1, N_COLORS + 1, int(speckle.sum()))
    glove = labels > 0
    frame[glove] = _PALETTE[labels[glove] - 1]
    frame += rng.normal(0, noise, frame.shape).astype(np.int16)
    return np.clip(frame, 0, 255).astype(np.uint8)


def _crop_key(crop: Crop | None):
    return None if crop is None else (crop.cx, crop.cy, crop.half_size, crop.size)


def _blob_key(blobs):
    return [(b.color, b.centroid, b.pixels) for b in blobs]


def _find_blobs(module, labels, crop):
    """tracker.find_blobs with either module's ``color_blobs`` (the window and threshold it uses)."""
    x0, y0 = max(int(crop.cx - crop.half_size), 0), max(int(crop.cy - crop.half_size), 0)
    x1 = min(int(np.ceil(crop.cx + crop.half_size)), labels.shape[1])
    y1 = min(int(np.ceil(crop.cy + crop.half_size)), labels.shape[0])
    min_px = max(4, int(MIN_BLOB_FRACTION * (2 * crop.half_size) ** 2))
    return module.color_blobs(labels[y0:y1, x0:x1], min_pixels=min_px)


def _assert_same_frame(frame):
    labels_ref = ref.classify(TABLE, cv2.bilateralFilter(frame, 5, 30.0, 3.0))
    got, labels = fast.frame_to_tiny(frame, TABLE)
    want, labels_want = ref.frame_to_tiny(frame, TABLE)
    np.testing.assert_array_equal(labels, labels_ref)
    np.testing.assert_array_equal(labels, labels_want)
    assert (got is None) == (want is None)
    if want is None:
        return None
    assert _crop_key(got.crop) == _crop_key(want.crop)
    assert got.tiny.dtype == np.uint8
    np.testing.assert_array_equal(got.tiny, want.tiny)
    assert _blob_key(_find_blobs(fast, labels, got.crop)) == _blob_key(_find_blobs(ref, labels, want.crop))
    return want


CASES = [  # (name, frame shape, frames, _frame options)
    ("plain", (480, 640), 5, {}),
    ("cluttered", (480, 640), 5, {"clutter": True}),
    ("edge", (480, 640), 4, {"edge": True}),
    ("edge-cluttered", (480, 640), 4, {"edge": True, "clutter": True}),
    ("hd", (720, 1280), 2, {"clutter": True}),
    ("odd", (257, 333), 5, {"clutter": True}),
    ("tiny-odd", (61, 83), 5, {}),
]


@pytest.mark.parametrize(("name", "shape", "n_frames", "kwargs"), CASES, ids=[c[0] for c in CASES])
def test_frame_to_tiny_identical(name, shape, n_frames, kwargs):
    found = 0
    for seed in range(n_frames):
        found += _assert_same_frame(_frame(shape, 100 * len(name) + seed, **kwargs)) is not None
    assert found >= n_frames // 2  # the frames exercise the crop, tiny image and blobs, not only "no hand"


def test_no_glove_identical():
    for seed in range(3):
        assert _assert_same_frame(_frame((480, 640), seed, hand=False)) is None
    assert _assert_same_frame(np.full((48, 64, 3), 128, np.uint8)) is None


def test_classify_identical_on_every_code():
    rng = np.random.default_rng(5)
    for bins in (8, 32, 64, 256):
        table = ColorTable(rng.integers(0, N_COLORS + 1, (bins,) * 3, dtype=np.uint8))
        image = rng.integers(0, 256, (67, 129, 3), dtype=np.uint8)
        np.testing.assert_array_equal(table.classify(image), ref.classify(table, image))
        np.testing.assert_array_equal(table.classify(image[:, ::2]), ref.classify(table, image[:, ::2]))


def _random_labels(rng, shape, n_blobs):
    labels = np.zeros(shape, np.uint8)
    for _ in range(n_blobs):
        c = (int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0])))
        axes = (int(rng.integers(1, shape[1] // 4 + 2)), int(rng.integers(1, shape[0] // 4 + 2)))
        cv2.ellipse(labels, c, axes, float(rng.uniform(0, 180)), 0, 360, int(rng.integers(1, N_COLORS + 1)), -1)
    noise = rng.random(shape) < 0.01
    labels[noise] = rng.integers(0, N_COLORS + 1, int(noise.sum()))
    return labels


def test_label_functions_identical_on_random_labels():
    """mean_shift_crop, robust_crop, tiny_image and color_blobs on random label images (renders' path too)."""
    rng = np.random.default_rng(7)
    for trial in range(60):
        shape = (int(rng.integers(8, 200)), int(rng.integers(8, 260)))
        labels = _random_labels(rng, shape, int(rng.integers(1, 12)))
        for robust in (False, True):
            got = fast.normalize_labels(labels, robust=robust)
            want = ref.normalize_labels(labels, robust=robust)
            assert (got is None) == (want is None), trial
            if want is not None:
                assert _crop_key(got.crop) == _crop_key(want.crop), trial
                np.testing.assert_array_equal(got.tiny, want.tiny)
        # arbitrary crops, partly outside the image, tiny sizes other than 40
        crop = Crop(float(rng.uniform(-20, shape[1] + 20)), float(rng.uniform(-20, shape[0] + 20)),
                    float(rng.uniform(1, 150)), int(rng.integers(1, 64)))
        np.testing.assert_array_equal(fast.tiny_image(labels, crop), ref.tiny_image(labels, crop))
        for min_pixels in (1, 4, 30):
            assert _blob_key(fast.color_blobs(labels, min_pixels=min_pixels)) == _blob_key(
                ref.color_blobs(labels, min_pixels=min_pixels)
            ), trial


def test_tiny_image_exact_ties():
    """Cells split exactly half and half between two labels: both break the tie the same way."""
    labels = np.zeros((80, 80), np.uint8)
    labels[:, 40:] = 3
    labels[20:60, :] = np.where(labels[20:60, :] == 0, 5, 7)
    for half in (40.0, 20.0, 10.0, 39.5):
        crop = Crop(40.0, 40.0, half, 40)
        np.testing.assert_array_equal(fast.tiny_image(labels, crop), ref.tiny_image(labels, crop))


def test_blobs_equal_areas_keep_opencv_order():
    """Components of one colour with equal areas: the kept two and their order are OpenCV's.

    OpenCV numbers components by their first 2x2 block, not their first pixel:
    here the square starting at row 0 comes third, after two starting at row 1.
    """
    labels = np.zeros((40, 60), np.uint8)
    for x0, y0 in [(30, 0), (0, 1), (20, 1), (35, 25), (2, 30)]:
        labels[y0 : y0 + 3, x0 : x0 + 3] = 4  # five 9-pixel squares
    got = fast.color_blobs(labels)
    assert _blob_key(got) == _blob_key(ref.color_blobs(labels))
    assert [b.centroid for b in got] == [(1.5, 2.5), (21.5, 2.5)]


def test_components_match_opencv_numbering_and_centroids():
    """label_components gives OpenCV's pixel sets, areas, centroids and numbering order on random masks."""
    from colorglove.runtime.normalize_kernels import label_components

    rng = np.random.default_rng(11)
    for _ in range(40):
        shape = (int(rng.integers(2, 90)), int(rng.integers(2, 90)))
        mask = (rng.random(shape) < rng.uniform(0.05, 0.6)).astype(np.uint8)
        n, _, stats, centroids = cv2.connectedComponentsWithStats(mask * 255, connectivity=8)
        color, area, sum_col, sum_row, order = label_components(mask, 1)
        assert (color == 1).all()
        by_number = np.argsort(order)
        np.testing.assert_array_equal(area[by_number], stats[1:n, cv2.CC_STAT_AREA])
        np.testing.assert_array_equal(sum_col[by_number] / area[by_number], centroids[1:n, 0])
        np.testing.assert_array_equal(sum_row[by_number] / area[by_number], centroids[1:n, 1])


def test_labels_above_the_colours():
    """A label above N_COLORS: tiny_image says so (the kernel never reads out of bounds); the crop and
    the blobs treat it as the old code did (glove for the crop, not a colour of its own, no blob)."""
    labels = _random_labels(np.random.default_rng(3), (120, 160), 8)
    labels[40:60, 50:90] = 200
    with pytest.raises(fast.NormalizeError, match="labels must be 0..10, found 200"):
        fast.tiny_image(labels, Crop(80.0, 60.0, 50.0))
    for robust in (False, True):
        crop = (fast.robust_crop if robust else fast.mean_shift_crop)(labels)
        assert _crop_key(crop) == _crop_key((ref.robust_crop if robust else ref.mean_shift_crop)(labels))
    assert _blob_key(fast.color_blobs(labels)) == _blob_key(ref.color_blobs(labels))
