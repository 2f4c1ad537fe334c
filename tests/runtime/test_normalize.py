"""colorglove.runtime.normalize: colour table, mean-shift crop, tiny images, patch blobs."""

import cv2
import numpy as np
import pytest

from colorglove.runtime.colorspace import bgr_to_chong
from colorglove.runtime.normalize import (
    N_COLORS,
    N_LABELS,
    PIXEL_CENTRE_OFFSET,
    Blob,
    ColorTable,
    Crop,
    NormalizeError,
    _cell_values,
    bilateral,
    color_blobs,
    frame_to_tiny,
    mean_shift_crop,
    normalize_labels,
    tiny_image,
)

# ---------------------------------------------------------------------------
# Synthetic hands: palm (4 patches), four two-patch fingers, a thumb, a cuff.
# Hand units: palm 1.0 wide; fingers point to -y before rotation.
# ---------------------------------------------------------------------------


def _hand_polygons(rng):
    polys = []
    half_w, half_h = 0.5, 0.55
    xs, ys = [-half_w, 0.0, half_w], [-half_h, 0.0, half_h]
    for i in range(2):
        for j in range(2):
            quad = [[xs[j], ys[i]], [xs[j + 1], ys[i]], [xs[j + 1], ys[i + 1]], [xs[j], ys[i + 1]]]
            polys.append((1 + 2 * i + j, np.array(quad)))
    flex = rng.uniform(0, 1, 5)
    colours = [(5, 6), (7, 8), (9, 10), (1, 5), (2, 6)]

    def segment(label_pair, base, direction, length, width):
        normal = np.array([-direction[1], direction[0]])
        for k, (a, b) in enumerate([(0.0, 0.5), (0.5, 1.0)]):
            p0, p1 = base + direction * length * a, base + direction * length * b
            quad = [p0 - normal * width / 2, p0 + normal * width / 2, p1 + normal * width / 2, p1 - normal * width / 2]
            polys.append((label_pair[k], np.array(quad)))

    for f, (centre, length) in enumerate(zip([-0.375, -0.125, 0.125, 0.375], [0.85, 0.95, 0.9, 0.7], strict=True)):
        spread = rng.uniform(-0.15, 0.15)
        direction = np.array([np.sin(spread), -np.cos(spread)])
        segment(colours[f], np.array([centre, -half_h]), direction, length * (1 - 0.75 * flex[f]), 0.22)
    angle = np.deg2rad(rng.uniform(30, 70))
    segment(
        colours[4], np.array([-0.45, 0.2]), np.array([-np.sin(angle), -np.cos(angle)]), 0.8 * (1 - 0.6 * flex[4]), 0.26
    )
    polys.append((3, np.array([[-0.4, half_h], [0.4, half_h], [0.4, half_h + 0.25], [-0.4, half_h + 0.25]])))
    return polys


def _draw(shape, polys, scale, centre, angle_deg):
    """Rasterize polygons (hand units) at ``scale`` px/unit around ``centre`` (continuous px)."""
    image = np.zeros(shape, np.uint8)
    a = np.deg2rad(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    for label, poly in polys:
        points = (poly @ rot.T) * scale + np.asarray(centre) - PIXEL_CENTRE_OFFSET  # OpenCV centres
        cv2.fillPoly(image, [np.round(points * 16).astype(np.int32)], int(label), lineType=cv2.LINE_8, shift=4)
    return image


def _ellipse(shape, centre, axes, angle, label=1):
    image = np.zeros(shape, np.uint8)
    c = (int(round((centre[0] - 0.5) * 16)), int(round((centre[1] - 0.5) * 16)))
    cv2.ellipse(image, c, (int(axes[0] * 16), int(axes[1] * 16)), angle, 0, 360, label, -1, cv2.LINE_8, 4)
    return image


# ---------------------------------------------------------------------------
# Colour table
# ---------------------------------------------------------------------------


def _linear_scorer(seed):
    weights = np.random.default_rng(seed).normal(size=(3, N_LABELS))

    def score(chong):
        return chong @ weights

    return score


@pytest.mark.parametrize("bins", [64, 16])
def test_table_equals_scorer_on_cell_values(bins):
    score = _linear_scorer(1)
    table = ColorTable.from_scorer(score, bins=bins)
    assert table.table.shape == (bins,) * 3
    rng = np.random.default_rng(2)
    values = _cell_values(bins)
    image = values[rng.integers(0, bins, (48, 64, 3))]
    direct = np.argmax(score(bgr_to_chong(image).reshape(-1, 3)), axis=1).reshape(48, 64)
    got = table.classify(image)
    assert got.dtype == np.uint8 and got.shape == (48, 64)
    assert len(np.unique(direct)) > 3  # the scorer is not trivially constant
    np.testing.assert_array_equal(got, direct)


def test_table_quantizes_every_code_to_its_cell():
    rng = np.random.default_rng(3)
    table = ColorTable(rng.integers(0, N_LABELS, (64, 64, 64), dtype=np.uint8))
    image = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)  # odd sizes, all codes
    expected = table.table[image[..., 0] // 4, image[..., 1] // 4, image[..., 2] // 4]
    np.testing.assert_array_equal(table.classify(image), expected)
    # Non-contiguous input (a view) gives the same answer.
    big = np.zeros((37, 106, 3), np.uint8)
    big[:, ::2] = image
    np.testing.assert_array_equal(table.classify(big[:, ::2]), expected)


def test_table_validates():
    with pytest.raises(NormalizeError, match=r"got shape \(64, 64, 32\)"):
        ColorTable(np.zeros((64, 64, 32), np.uint8))
    with pytest.raises(NormalizeError, match="found 11"):
        ColorTable(np.full((16, 16, 16), 11, np.uint8))
    with pytest.raises(NormalizeError, match="bins must be one of"):
        ColorTable.from_scorer(_linear_scorer(0), bins=50)
    with pytest.raises(NormalizeError, match=r"\(1, 11\)|shape"):
        ColorTable.from_scorer(lambda c: np.zeros((len(c), 3)), bins=8)
    table = ColorTable(np.zeros((16, 16, 16), np.uint8))
    with pytest.raises(NormalizeError, match=r"expected an HxWx3 uint8 BGR image, got shape \(480, 640\)"):
        table.classify(np.zeros((480, 640), np.uint8))


# ---------------------------------------------------------------------------
# Bilateral filter
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("half", [False, True])
def test_bilateral_smooths_noise_and_keeps_size(half):
    rng = np.random.default_rng(4)
    frame = np.full((60, 80, 3), 120, np.int16)
    frame[:, 40:] = 200
    noisy = np.clip(frame + rng.normal(0, 6, frame.shape), 0, 255).astype(np.uint8)
    out = bilateral(noisy, half_resolution=half)
    assert out.shape == noisy.shape and out.dtype == np.uint8
    flat_region = (slice(5, 55), slice(5, 30))
    assert out[flat_region].std() < 0.7 * noisy[flat_region].std()
    # The edge survives: columns either side stay far apart.
    assert abs(float(out[:, 45].mean()) - float(out[:, 34].mean())) > 70


# ---------------------------------------------------------------------------
# Mean-shift crop
# ---------------------------------------------------------------------------


def test_mean_shift_finds_blob_centre():
    labels = _ellipse((480, 640), (410.3, 170.7), (50, 30), 25, label=3)
    crop = mean_shift_crop(labels)
    assert crop is not None
    assert abs(crop.cx - 410.3) < 1.0 and abs(crop.cy - 170.7) < 1.0
    # The window hugs the blob: all of it inside, side well under the image.
    rows, cols = np.nonzero(labels)
    assert np.all(np.abs(cols + 0.5 - crop.cx) <= crop.half_size)
    assert np.all(np.abs(rows + 0.5 - crop.cy) <= crop.half_size)
    assert crop.half_size < 80


def test_mean_shift_ignores_small_distant_distractors():
    labels = _ellipse((480, 640), (200.0, 300.0), (60, 35), -40, label=2)
    clean = mean_shift_crop(labels)
    labels[20:24, 600:604] = 5  # a saturated distractor far away
    labels[450:452, 10:13] = 7
    labels[np.random.default_rng(5).integers(0, 480, 30), np.random.default_rng(6).integers(0, 640, 30)] = 1
    crop = mean_shift_crop(labels)
    assert crop is not None
    assert abs(crop.cx - 200.0) < 1.5 and abs(crop.cy - 300.0) < 1.5
    assert abs(crop.half_size - clean.half_size) < 0.05 * clean.half_size
    assert abs(600 - crop.cx) > crop.half_size  # the distractor is outside the window


def test_mean_shift_no_hand():
    assert mean_shift_crop(np.zeros((480, 640), np.uint8)) is None
    few = np.zeros((480, 640), np.uint8)
    few[100:105, 100:105] = 4  # 25 pixels < default min_pixels
    assert mean_shift_crop(few) is None
    assert mean_shift_crop(few, min_pixels=10) is not None
    assert normalize_labels(np.zeros((128, 128), np.uint8)) is None
    with pytest.raises(NormalizeError, match=r"got shape \(4, 4, 3\)"):
        mean_shift_crop(np.zeros((4, 4, 3), np.uint8))


def test_mean_shift_keeps_the_hand_inside_the_crop():
    rng = np.random.default_rng(7)
    for _ in range(20):
        labels = _draw(
            (480, 640),
            _hand_polygons(rng),
            rng.uniform(60, 100),
            (rng.uniform(260, 380), rng.uniform(200, 280)),
            rng.uniform(0, 360),
        )
        crop = mean_shift_crop(labels)
        rows, cols = np.nonzero(labels)
        inside = (np.abs(cols + 0.5 - crop.cx) <= crop.half_size) & (np.abs(rows + 0.5 - crop.cy) <= crop.half_size)
        assert inside.mean() > 0.995


# ---------------------------------------------------------------------------
# Crop mapping and tiny images
# ---------------------------------------------------------------------------


def test_crop_round_trip_and_storage():
    crop = Crop(cx=321.25, cy=200.5, half_size=87.5, size=40)
    corners = np.array([[321.25 - 87.5, 200.5 - 87.5], [321.25 + 87.5, 200.5 + 87.5]])
    np.testing.assert_allclose(crop.to_tiny(corners), [[0, 0], [40, 40]])
    np.testing.assert_allclose(crop.to_tiny([321.25, 200.5]), [20, 20])
    points = np.random.default_rng(8).uniform(0, 640, (50, 2))
    np.testing.assert_allclose(crop.to_image(crop.to_tiny(points)), points, atol=1e-9)
    again = Crop.from_array(crop.as_array())
    assert again == crop
    assert crop.as_array().shape == (4,)
    with pytest.raises(NormalizeError, match="half_size"):
        Crop(0.0, 0.0, 0.0)
    with pytest.raises(NormalizeError, match=r"got shape \(3,\)"):
        Crop.from_array(np.zeros(3))


def test_tiny_image_exact_cases():
    labels = np.zeros((10, 10), np.uint8)
    labels[:5, :5], labels[:5, 5:], labels[5:, :5], labels[5:, 5:] = 1, 2, 3, 4
    # Crop = the whole image: each quadrant maps onto a 20x20 quadrant (upsampling).
    tiny = tiny_image(labels, Crop(5.0, 5.0, 5.0, 40))
    assert tiny.shape == (40, 40)
    assert (tiny[:20, :20] == 1).all() and (tiny[:20, 20:] == 2).all()
    assert (tiny[20:, :20] == 3).all() and (tiny[20:, 20:] == 4).all()
    # Area outside the image is background: crop centred on the corner pixel.
    tiny = tiny_image(labels, Crop(10.0, 10.0, 5.0, 10))
    assert (tiny[:5, :5] == 4).all() and (tiny[5:] == 0).all() and (tiny[:, 5:] == 0).all()
    # Downsampling: a cell is the majority of its 4x4 source block.
    big = np.zeros((40, 40), np.uint8)
    big[:, :30] = 6  # columns 0..29 -> cells 0..7 full, cell 7 = cols 28..31: 2 of 4 -> tie -> background
    tiny = tiny_image(big, Crop(20.0, 20.0, 20.0, 10))
    assert (tiny[:, :7] == 6).all() and (tiny[:, 7:] == 0).all()
    big[:, 30] = 6  # now 3 of 4
    assert (tiny_image(big, Crop(20.0, 20.0, 20.0, 10))[:, 7] == 6).all()


def test_tiny_images_agree_across_scales():
    """The same hand at 120 px and 480 px tall, in different places, gives the same tiny image."""
    rng = np.random.default_rng(9)
    agreement, glove_agreement = [], []
    for _ in range(8):
        polys, angle = _hand_polygons(rng), rng.uniform(0, 360)
        small = _draw((160, 160), polys, 41.0, (80 + rng.uniform(-8, 8), 80 + rng.uniform(-8, 8)), angle)
        large = _draw((720, 960), polys, 164.0, (rng.uniform(380, 580), rng.uniform(300, 420)), angle)
        a, b = normalize_labels(small), normalize_labels(large)
        same = a.tiny == b.tiny
        agreement.append(same.mean())
        glove_agreement.append(same[(a.tiny > 0) | (b.tiny > 0)].mean())
        # The crops differ by the scale factor, the tiny images do not.
        assert b.crop.half_size / a.crop.half_size == pytest.approx(4.0, rel=0.03)
    assert min(agreement) >= 0.95
    assert np.mean(glove_agreement) >= 0.9


# ---------------------------------------------------------------------------
# Blobs
# ---------------------------------------------------------------------------


def test_color_blobs_split_same_colour_patches():
    labels = np.zeros((100, 120), np.uint8)
    labels[10:20, 10:30] = 4  # 200 px, centroid (20, 15) continuous
    labels[60:70, 80:90] = 4  # 100 px, centroid (85, 65)
    labels[40:44, 50:54] = 4  # 16 px: third patch, beyond max_per_color
    labels[90, 5] = 4  # a stray pixel
    labels[50:60, 100:110] = 9
    blobs = color_blobs(labels)
    fours = [b for b in blobs if b.color == 4]
    assert [b.pixels for b in fours] == [200, 100]
    np.testing.assert_allclose(fours[0].centroid, (20.0, 15.0))
    np.testing.assert_allclose(fours[1].centroid, (85.0, 65.0))
    assert [b.color for b in blobs] == [4, 4, 9]
    assert blobs[2] == Blob(color=9, centroid=(105.0, 55.0), pixels=100)
    assert len([b for b in color_blobs(labels, max_per_color=5) if b.color == 4]) == 3  # stray pixel dropped
    assert color_blobs(np.zeros((5, 5), np.uint8)) == []


def test_blob_centroids_map_into_the_tiny_image():
    labels = np.zeros((480, 640), np.uint8)
    labels[200:260, 300:340] = 2
    labels[200:260, 340:380] = 7
    normalized = normalize_labels(labels)
    camera = {b.color: b.centroid for b in color_blobs(labels)}
    tiny = {b.color: b.centroid for b in color_blobs(normalized.tiny)}
    for color in (2, 7):
        np.testing.assert_allclose(normalized.crop.to_tiny(camera[color]), tiny[color], atol=0.5)


# ---------------------------------------------------------------------------
# Camera frame -> tiny image
# ---------------------------------------------------------------------------

_PALETTE_BGR = cv2.cvtColor(
    np.stack([np.arange(N_COLORS) * 18, np.full(N_COLORS, 255), np.full(N_COLORS, 255)], axis=1)[None].astype(np.uint8),
    cv2.COLOR_HSV2BGR,
)[0]


def _nearest_palette_scorer():
    centres = bgr_to_chong(np.concatenate([[[128, 128, 128]], _PALETTE_BGR]).astype(np.uint8))
    spread = np.array([40.0] + [15.0] * N_COLORS)  # background is broad

    def score(chong):
        d2 = ((chong[:, None, :] - centres[None]) ** 2).sum(axis=2)
        return -d2 / spread[None] ** 2

    return score


@pytest.mark.parametrize("half", [False, True])
def test_frame_to_tiny_matches_true_labels(half):
    rng = np.random.default_rng(10)
    truth = _draw((480, 640), _hand_polygons(rng), 80.0, (330.0, 250.0), 20.0)
    frame = np.where(truth[..., None] > 0, _PALETTE_BGR[np.maximum(truth, 1) - 1], np.uint8(128)).astype(np.int16)
    frame = np.clip(frame + rng.normal(0, 5, frame.shape), 0, 255).astype(np.uint8)
    table = ColorTable.from_scorer(_nearest_palette_scorer(), bins=32)
    normalized, labels = frame_to_tiny(frame, table, half_resolution=half)
    assert labels.shape == (480, 640) and labels.dtype == np.uint8
    assert (labels == truth).mean() > 0.98
    # the same (robust) crop of the true labels: this checks filtering and classification
    expected = normalize_labels(truth, robust=True)
    assert (normalized.tiny == expected.tiny).mean() > 0.95
    assert abs(normalized.crop.cx - expected.crop.cx) < 2.0
    none, labels = frame_to_tiny(np.full((480, 640, 3), 128, np.uint8), table)
    assert none is None and not labels.any()


def _patch_hand(labels: np.ndarray, rng: np.random.Generator, x0: int = 140, y0: int = 180) -> None:
    """A 120 px square 'hand' of 20 px patches in random glove colours, top-left at (x0, y0)."""
    for y in range(y0, y0 + 120, 20):
        for x in range(x0, x0 + 120, 20):
            labels[y : y + 20, x : x + 20] = rng.integers(1, 11)


def _crops_with_clutter(seed: int, add_clutter) -> tuple:
    """(robust crop with ``add_clutter(labels)`` drawn, plain crop of the hand alone) for a patch hand."""
    from colorglove.runtime.normalize import mean_shift_crop, robust_crop

    labels = np.zeros((480, 640), np.uint8)
    _patch_hand(labels, np.random.default_rng(seed))  # centre (200, 240)
    hand_only = mean_shift_crop(labels)
    add_clutter(labels)
    return robust_crop(labels), hand_only


def test_robust_crop_ignores_a_large_one_coloured_distractor():
    """A many-coloured 'hand' beside a big single-colour poster: the robust crop stays on the hand."""
    from colorglove.runtime.normalize import mean_shift_crop, robust_crop

    labels = np.zeros((480, 640), np.uint8)
    _patch_hand(labels, np.random.default_rng(0))  # centre (200, 240)
    labels[60:260, 420:620] = 10  # a pink poster, larger than the hand
    naive = mean_shift_crop(labels)
    robust = robust_crop(labels)
    assert abs(robust.cx - 200) < 10 and abs(robust.cy - 240) < 10
    assert robust.half_size < 130
    assert abs(naive.cx - 200) > 40  # the plain mean-shift is dragged towards the poster
    # on a clean image both agree
    clean = labels.copy()
    clean[60:260, 420:620] = 0
    a, b = mean_shift_crop(clean), robust_crop(clean)
    assert abs(a.cx - b.cx) < 0.5 and abs(a.cy - b.cy) < 0.5 and abs(a.half_size - b.half_size) < 0.5


def test_robust_crop_ignores_a_poster_the_hand_touches():
    """A one-coloured poster larger than any patch, touching the hand's edge, is dropped whole."""

    def poster(labels):
        labels[120:360, 260:460] = np.where(labels[120:360, 260:460] == 0, 3, labels[120:360, 260:460])

    crop, hand_only = _crops_with_clutter(1, poster)
    assert abs(crop.cx - hand_only.cx) < 8 and abs(crop.cy - hand_only.cy) < 8
    assert abs(crop.half_size / hand_only.half_size - 1) < 0.1


def test_robust_crop_picks_the_hand_over_smaller_many_coloured_clutter():
    """Stripes of three glove colours far from the hand (a printed poster) are another region: ignored."""

    def stripes(labels):
        for i, y in enumerate(range(60, 120, 6)):
            labels[y : y + 6, 480:560] = (4, 7, 9)[i % 3]

    crop, hand_only = _crops_with_clutter(2, stripes)
    assert abs(crop.cx - hand_only.cx) < 3 and abs(crop.cy - hand_only.cy) < 3
    assert abs(crop.half_size / hand_only.half_size - 1) < 0.05


def test_robust_crop_keeps_a_one_coloured_fingertip():
    """A finger of one colour sticking 30 px out of the hand is the hand's: the crop matches the plain one."""
    from colorglove.runtime.normalize import mean_shift_crop, robust_crop

    labels = np.zeros((480, 640), np.uint8)
    _patch_hand(labels, np.random.default_rng(3))
    labels[150:180, 190:205] = 6
    plain, robust = mean_shift_crop(labels), robust_crop(labels)
    assert abs(plain.cy - robust.cy) < 1.0 and abs(plain.half_size - robust.half_size) < 1.0
