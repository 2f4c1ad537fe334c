"""The normalization kernels of the second fast path (issue 18, speed18c) against what they replaced.

Each kernel on random label images (many colours, labels above N_COLORS, empty images, odd sizes)
against the reference it must equal exactly: OpenCV / numpy (tests/runtime/reference_normalize.py)
or the previous kernel.  The whole normalization against the old implementation, on synthetic
camera frames, is tests/runtime/test_normalize_exact.py.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from colorglove.runtime import normalize as fast
from colorglove.runtime import normalize_kernels as K
from colorglove.runtime.normalize import CLUTTER_MIN_COLORS, CLUTTER_SCALE, N_COLORS
from tests.runtime import reference_normalize as ref


def _labels(rng, shape, density, blobs=0, high=N_COLORS):
    """Random labels: scattered pixels plus ``blobs`` filled rectangles, values 1..high."""
    out = np.zeros(shape, np.uint8)
    mask = rng.random(shape) < density
    out[mask] = rng.integers(1, high + 1, int(mask.sum()))
    for _ in range(blobs):
        y, x = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        out[y : y + rng.integers(1, 30), x : x + rng.integers(1, 30)] = rng.integers(1, high + 1)
    return out


def _cases(seed, n=40):
    rng = np.random.default_rng(seed)
    for i in range(n):
        shape = (int(rng.integers(1, 140)), int(rng.integers(1, 170)))
        yield _labels(rng, shape, rng.uniform(0.0, 0.5), blobs=int(rng.integers(0, 12)),
                      high=N_COLORS + (3 if i % 5 == 0 else 0))


def test_many_coloured_equals_the_box_filters():
    for labels in _cases(1):
        small, want = ref._multicolour_small(labels)
        got = np.empty(small.shape, np.uint8)
        K.many_coloured(np.ascontiguousarray(small), 9, CLUTTER_MIN_COLORS, got)
        np.testing.assert_array_equal(got, want)
        for window, colours in ((1, 1), (3, 2), (5, 4)):
            got = np.empty(small.shape, np.uint8)
            K.many_coloured(np.ascontiguousarray(small), window, colours, got)
            count = sum((cv2.boxFilter((small == c).astype(np.uint8), -1, (window, window), normalize=False) > 0)
                        .astype(int) for c in range(1, N_COLORS + 1))
            np.testing.assert_array_equal(got, ((count >= colours) & (small > 0)).astype(np.uint8))


def test_large_regions_equal_opencv_components():
    for labels in _cases(2):
        for max_area in (0.0, 3.0, 40.5, 1e9):
            np.testing.assert_array_equal(fast._large_one_coloured(labels, max_area),
                                          ref._large_one_coloured(labels, max_area))


def test_runs_give_the_pixel_components():
    for labels in _cases(3):
        for min_pixels in (1, 4, 30):
            want = K.label_components(np.ascontiguousarray(labels), min_pixels)
            got = K.label_runs(np.ascontiguousarray(labels), min_pixels)
            key_w, key_g = np.lexsort((want[4], want[0])), np.lexsort((got[4], got[0]))
            for a, b in zip(want, got, strict=True):
                np.testing.assert_array_equal(a[key_w], b[key_g])


def test_runs_of_alternating_colours():
    """Every pixel its own run (two colours alternating, no background): the run buffers must hold them."""
    labels = np.where((np.arange(64)[None, :] + np.arange(48)[:, None]) % 2 == 0, 3, 5).astype(np.uint8)
    labels[::7, ::3] = 8
    want = K.label_components(labels, 1)
    got = K.label_runs(labels, 1)
    key_w, key_g = np.lexsort((want[4], want[0])), np.lexsort((got[4], got[0]))
    for a, b in zip(want, got, strict=True):
        np.testing.assert_array_equal(a[key_w], b[key_g])
    assert [(b.color, b.centroid, b.pixels) for b in fast.color_blobs(labels)] == \
        [(b.color, b.centroid, b.pixels) for b in ref.color_blobs(labels)]


def test_glove_box_runs_equal_the_cut_out_box():
    for labels in _cases(4):
        row0, col0, *got = K.glove_box_runs(np.ascontiguousarray(labels), 1)
        if not labels.any():
            assert row0 == -1 and all(a.size == 0 for a in got)
            continue
        rows, cols = np.flatnonzero(labels.any(axis=1)), np.flatnonzero(labels.any(axis=0))
        assert (row0, col0) == (rows[0], cols[0])
        box = np.ascontiguousarray(labels[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1])
        for a, b in zip(K.label_runs(box, 1), got, strict=True):
            np.testing.assert_array_equal(a, b)


def test_color_blobs_equal_the_reference():
    for labels in _cases(5):
        for min_pixels in (1, 4, 25):
            got = fast.color_blobs(labels, min_pixels=min_pixels)
            want = ref.color_blobs(labels, min_pixels=min_pixels)
            assert [(b.color, b.centroid, b.pixels) for b in got] == [(b.color, b.centroid, b.pixels) for b in want]


def _integrals_reference(labels, mask, use_mask, scale):
    """The five integral images by numpy cumulative sums over the mask's box (or the whole image)."""
    h, w = labels.shape
    sel = labels > 0
    if use_mask:
        full = np.repeat(np.repeat(mask > 0, scale, axis=0), scale, axis=1)[:h, :w]
        sel &= full
        rows, cols = np.flatnonzero(full.any(axis=1)), np.flatnonzero(full.any(axis=0))
        if len(rows) == 0:
            return 0, 0, *([np.zeros((1, 1), np.int64)] * 5)
        top, bottom, left, right = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    else:
        top, bottom, left, right = 0, h, 0, w
    yy, xx = np.mgrid[top:bottom, left:right].astype(np.int64)
    g = sel[top:bottom, left:right].astype(np.int64)
    out = []
    for v in (g, g * xx, g * xx * xx, g * yy, g * yy * yy):
        s = np.zeros((bottom - top + 1, right - left + 1), np.int64)
        s[1:, 1:] = v.cumsum(axis=0).cumsum(axis=1)
        out.append(s)
    return top, left, *out


@pytest.mark.parametrize("use_mask", [False, True])
def test_glove_integrals_equal_cumulative_sums(use_mask):
    rng = np.random.default_rng(6)
    for labels in _cases(6, n=25):
        mh, mw = -(-labels.shape[0] // CLUTTER_SCALE), -(-labels.shape[1] // CLUTTER_SCALE)
        mask = (rng.random((mh, mw)) < rng.uniform(0.0, 0.6)).astype(np.uint8)
        got = K._glove_integrals(labels, mask, use_mask, CLUTTER_SCALE)
        want = _integrals_reference(labels, mask, use_mask, CLUTTER_SCALE)
        assert got[:2] == tuple(int(v) for v in want[:2])
        for a, b in zip(got[2:], want[2:], strict=True):
            np.testing.assert_array_equal(a, b)


def test_hand_region_equals_the_numpy_steps():
    rng = np.random.default_rng(7)
    for labels in _cases(7):
        small = np.ascontiguousarray(labels[::2, ::2])
        multi = (rng.random(small.shape) < 0.3).astype(np.uint8) * (small > 0)
        n_regions, regions = cv2.connectedComponents(cv2.dilate((small > 0).astype(np.uint8), np.ones((3, 3), np.uint8)),
                                                     connectivity=8)
        core = np.empty(small.shape, np.uint8)
        hand, glove, r0, r1, c0, c1 = K.hand_region(regions, n_regions, multi, small, core)
        votes = np.bincount(regions[multi > 0], minlength=n_regions)
        votes[0] = 0
        if n_regions <= 1 or votes.max() == 0:
            assert hand == -1
            continue
        assert hand == int(np.argmax(votes))
        inside = regions == hand
        want_core = ((multi > 0) & inside).astype(np.uint8)
        np.testing.assert_array_equal(core, want_core)
        assert glove == np.count_nonzero(inside & (small > 0))
        rows, cols = np.flatnonzero(want_core.any(axis=1)), np.flatnonzero(want_core.any(axis=0))
        assert (r0, r1, c0, c1) == (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1)
        near = rng.random(small.shape) < 0.5
        large = (rng.random(small.shape) < 0.2).astype(np.uint8)
        keep = np.empty(small.shape, np.uint8)
        K.keep_mask(regions, hand, near, large, keep)
        np.testing.assert_array_equal(keep, (inside & near & (large == 0)).astype(np.uint8))


def test_tiny_image_rejects_labels_above_the_colours_anywhere_in_the_window():
    labels = np.zeros((50, 50), np.uint8)
    labels[10:40, 10:40] = 3
    labels[39, 39] = N_COLORS + 1
    with pytest.raises(fast.NormalizeError, match=f"found {N_COLORS + 1}"):
        fast.tiny_image(labels, fast.Crop(25.0, 25.0, 20.0))
    labels[39, 39] = 3
    np.testing.assert_array_equal(fast.tiny_image(labels, fast.Crop(25.0, 25.0, 20.0)),
                                  ref.tiny_image(labels, fast.Crop(25.0, 25.0, 20.0)))


def test_classify_counts_the_glove_pixels_it_labels():
    from tests.runtime.test_normalize_exact import TABLE, _frame

    rng = np.random.default_rng(9)
    frames = [_frame((120, 160), 3), _frame((61, 83), 4, clutter=True),
              rng.integers(0, 256, (50, 70, 3), dtype=np.uint8)]
    for frame in frames:
        labels, glove = TABLE.classify_counting(frame)
        np.testing.assert_array_equal(labels, TABLE.classify(frame))
        assert glove == np.count_nonzero(labels)
        norm, labels2, glove2 = fast.frame_to_tiny_counted(frame, TABLE)
        norm_ref, labels_ref = fast.frame_to_tiny(frame, TABLE)
        np.testing.assert_array_equal(labels2, labels_ref)
        assert glove2 == np.count_nonzero(labels_ref)
        assert (norm is None) == (norm_ref is None)


# ---------------------------------------------------------------------------
# Filtering only the blocks that can hold glove (normalize.bilateral_classify, speed18d)
# ---------------------------------------------------------------------------


def _structured_table(bins=64):
    """A table with glove and background cells in broad regions, as a calibrated one has."""
    values = np.arange(bins) * (256 // bins) + (256 // bins) // 2
    b, g, r = np.meshgrid(values, values, values, indexing="ij")
    table = np.zeros((bins,) * 3, np.uint8)
    table[(r > 150) & (g < 110) & (b < 110)] = 1
    table[(g > 150) & (r < 110)] = 2
    table[(b > 160) & (r < 120) & (g < 160)] = 3
    table[(r > 170) & (g > 170) & (b < 90)] = 4
    return fast.ColorTable(table)


def _camera_frame(rng, shape):
    """A noisy grey-ish background (background cells), a few glove-coloured patches, and a
    textured stripe: blocks far from the patches can be decided, blocks near them cannot."""
    h, w = shape
    frame = np.clip(rng.normal(90, 6, (h, w, 3)), 0, 255).astype(np.uint8)
    colours = ((40, 40, 200), (60, 200, 60), (220, 80, 60), (40, 200, 210), (250, 250, 250), (0, 0, 0))
    for _ in range(int(rng.integers(0, 8))):
        y, x = int(rng.integers(0, h)), int(rng.integers(0, w))
        frame[y : y + int(rng.integers(1, 25)), x : x + int(rng.integers(1, 25))] = colours[rng.integers(len(colours))]
    if rng.random() < 0.5:
        y = int(rng.integers(0, h))
        frame[y : y + 3] = rng.integers(0, 256, frame[y : y + 3].shape)
    return frame


def test_extremes_of_12_equal_numpy_sliding_min_max():
    rng = np.random.default_rng(20)
    for n in (36, 37, 100, 1932):
        low = rng.integers(0, 256, n, dtype=np.uint8)
        high = low.copy()
        want_low = np.array([low[j : j + 34 : 3].min() for j in range(n - 33)])
        want_high = np.array([high[j : j + 34 : 3].max() for j in range(n - 33)])
        K._extremes_of_12(low, high, np.empty_like(low), np.empty_like(high))
        np.testing.assert_array_equal(low[: n - 33], want_low)
        np.testing.assert_array_equal(high[: n - 33], want_high)


def test_undecided_rectangles_are_disjoint_and_cover_every_marked_block():
    rng = np.random.default_rng(21)
    block = fast.FILTER_BLOCK
    for _ in range(60):
        rows, cols = int(rng.integers(1, 40)), int(rng.integers(1, 50))
        marked = (rng.random((rows, cols)) < rng.uniform(0, 0.4)).astype(np.uint8)
        height, width = rows * block - int(rng.integers(0, block)), cols * block - int(rng.integers(0, block))
        for band, gap in ((1, 0), (4, 1), (8, 2)):
            rects = K.undecided_rectangles(marked, block, band, gap, height, width)
            cover = np.zeros((height, width), np.int64)
            for r0, r1, c0, c1 in rects:
                assert 0 <= r0 < r1 <= height and 0 <= c0 < c1 <= width
                cover[r0:r1, c0:c1] += 1
            assert cover.max(initial=0) <= 1  # disjoint: the glove counts add up
            need = np.kron(marked, np.ones((block, block), np.int64))[:height, :width]
            assert not np.any((need > 0) & (cover == 0))


def test_bilateral_classify_equals_the_whole_frame_filter():
    """Labels and glove count identical to classify_counting of the whole-frame bilateral, on frames of
    odd sizes, with the block path taken (not only the whole-frame fallback) and blocks left out."""
    rng = np.random.default_rng(22)
    table = _structured_table()
    partial = 0
    shapes = [(480, 640), (481, 639)] + [(int(rng.integers(1, 90)), int(rng.integers(1, 120))) for _ in range(40)]
    for shape in shapes:
        frame = _camera_frame(rng, shape)
        want_labels, want_glove = table.classify_counting(
            cv2.bilateralFilter(frame, fast.BILATERAL_DIAMETER, fast.BILATERAL_SIGMA_COLOR, fast.BILATERAL_SIGMA_SPACE))
        got_labels, got_glove = fast.bilateral_classify(frame, table)
        np.testing.assert_array_equal(got_labels, want_labels)
        assert got_glove == want_glove
        marked = np.empty((-(-shape[0] // fast.FILTER_BLOCK), -(-shape[1] // fast.FILTER_BLOCK)), np.uint8)
        n = K.undecided_blocks(frame, table.glove_prefix, table._k, fast.BILATERAL_DIAMETER // 2, marked)
        assert n == int(marked.sum())
        # every block holding a glove pixel is marked (the bound the exactness rests on)
        glove_blocks = np.zeros_like(marked)
        ys, xs = np.nonzero(want_labels)
        glove_blocks[ys // fast.FILTER_BLOCK, xs // fast.FILTER_BLOCK] = 1
        assert not np.any(glove_blocks & (marked == 0))
        partial += n < 0.5 * marked.size
    assert partial >= 10  # the block path ran, with most blocks left out, on many frames
    # a view (not contiguous) gives the same labels
    frame = _camera_frame(rng, (300, 400))
    np.testing.assert_array_equal(fast.bilateral_classify(frame[10:250, 7:333], table)[0],
                                  fast.bilateral_classify(np.ascontiguousarray(frame[10:250, 7:333]), table)[0])


def test_glove_cell_prefix_counts_boxes_modulo_two_to_the_16():
    """The uint16 prefix gives every box's glove-cell count modulo 2**16 (so exactly, below that volume)."""
    rng = np.random.default_rng(23)
    table = (rng.random((64, 64, 64)) < 0.8).astype(np.uint8)
    prefix = K.glove_cell_prefix(table).astype(np.int64)
    for _ in range(300):
        (b0, b1), (g0, g1), (r0, r1) = (np.sort(rng.integers(0, 65, 2)) for _ in range(3))
        want = int(table[b0:b1, g0:g1, r0:r1].sum())
        got = (prefix[b1, g1, r1] - prefix[b0, g1, r1] - prefix[b1, g0, r1] - prefix[b1, g1, r0]
               + prefix[b0, g0, r1] + prefix[b0, g1, r0] + prefix[b1, g0, r0] - prefix[b0, g0, r0]) % (1 << 16)
        assert got == want % (1 << 16)
