"""Today's normalization (before the compiled fast path), kept verbatim as the reference.

Issue 18 asks for a fast path with identical output and a reference to check it against:
these are the numpy/OpenCV implementations of ``colorglove.runtime.normalize`` as they
were on ``main`` at 42d3370 (``ColorTable.classify`` became the function ``classify``),
only the function bodies; the dataclasses, constants and input checks are the package's.
tests/runtime/test_normalize_exact.py runs both on synthetic frames and asserts identical
labels, crops, tiny images and blobs.  Do not "improve" this file: its only job is to be
the old behaviour.
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from colorglove.runtime.normalize import (
    BACKGROUND,
    BANDWIDTH_FACTOR,
    BILATERAL_DIAMETER,
    BILATERAL_SIGMA_COLOR,
    BILATERAL_SIGMA_SPACE,
    BLOB_MIN_PIXELS,
    CLUTTER_MAX_GROWTH,
    CLUTTER_MAX_PATCH,
    CLUTTER_MIN_COLORS,
    CLUTTER_REACH,
    CLUTTER_SCALE,
    CLUTTER_WINDOW_PX,
    MEAN_SHIFT_MAX_ITER,
    MEAN_SHIFT_TOL,
    MIN_GLOVE_PIXELS,
    MIN_HALF_SIZE,
    N_COLORS,
    N_LABELS,
    PATCHES_PER_COLOR,
    PIXEL_CENTRE_OFFSET,
    TINY_SIZE,
    Blob,
    ColorTable,
    Crop,
    NormalizedImage,
    NormalizeError,
    _check_frame,
    _check_labels,
)

_BRIDGE = np.ones((3, 3), np.uint8)


def classify(table: ColorTable, frame_bgr: np.ndarray) -> np.ndarray:
    """Label every pixel.

    frame_bgr: (H, W, 3) uint8 BGR.
    Returns: (H, W) uint8 labels 0..N_COLORS.
    """
    _check_frame(frame_bgr)
    k, s = table._k, 8 - table._k  # (ColorTable._shift, gone from the package)
    if sys.byteorder != "little":  # pragma: no cover - the packed path assumes little-endian
        q = (frame_bgr >> s).astype(np.int32)
        return table._flat[(q[..., 0] << (2 * k)) | (q[..., 1] << k) | q[..., 2]]
    # Pack each pixel into one uint32 (b | g<<8 | r<<16 | a<<24) and pull the
    # kept bits of each channel into place with shifts and masks: a handful
    # of whole-array integer ops instead of three gathers (~1.3 ms at 640x480).
    packed = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2BGRA).view(np.uint32)[..., 0]
    mask = np.uint32(table.bins - 1)
    index = packed & np.uint32(mask << s)
    index <<= np.uint32(3 * k - 8)  # b: bits s..7 -> 2k..3k-1 (3k-8 >= 1 for k >= 3)
    part = packed >> np.uint32(8 + s - k)  # g: bits 8+s..15 -> k..2k-1
    part &= np.uint32(mask << k)
    index |= part
    packed >>= np.uint32(16 + s)  # r: bits 16+s..23 -> 0..k-1
    packed &= mask
    index |= packed
    return np.take(table._flat, index)


def mean_shift_crop(
    labels: np.ndarray,
    *,
    min_pixels: int = MIN_GLOVE_PIXELS,
    bandwidth_factor: float = BANDWIDTH_FACTOR,
    max_iter: int = MEAN_SHIFT_MAX_ITER,
    tol: float = MEAN_SHIFT_TOL,
    size: int = TINY_SIZE,
    start: Crop | None = None,
    max_half: float | None = None,
) -> Crop | None:
    """Find the glove by mean-shift with a uniform, variable-bandwidth kernel.

    The kernel is the square window ``|x - cx| <= h and |y - cy| <= h``.  It
    starts at the image centre with ``h`` spanning the whole image; each
    iteration moves the centre to the mean of the glove pixels in the window
    and sets ``h = bandwidth_factor * max(std_x, std_y)`` of those pixels,
    until centre and ``h`` move less than ``tol``.  The crop is the final
    mean and ``h``.  Clutter far from the hand only affects the first,
    whole-image iterations: once the window has shrunk onto the hand it
    carries no weight in the fixed point.

    labels: (H, W) uint8, 0 = background, 1..N_COLORS glove.
    min_pixels: fewest glove pixels (in the image and in the final window).
    bandwidth_factor: half side of the crop in standard deviations (> 0).
    max_iter: iteration cap; the last iterate is used if it is reached (the
        window can alternate between two pixel sets differing by a few pixels).
    tol: convergence threshold, source pixels.
    size: tiny-image side the returned crop maps to.
    start: start from this window instead of the whole image (``robust_crop``).
    max_half: cap on the window's half side, pixels (``robust_crop``).
    Returns: the ``Crop``, or None when there is no hand (too few glove pixels)
        or the window degenerates (all pixels on a line or a point).
    """
    _check_labels(labels)
    if not bandwidth_factor > 0:
        raise NormalizeError(f"bandwidth_factor must be > 0, got {bandwidth_factor}")
    if max_iter < 1:
        raise NormalizeError(f"max_iter must be >= 1, got {max_iter}")
    height, width = labels.shape
    # Window statistics come from image moments of the window's pixel
    # rectangle (cv2.moments, binary: any label > 0 counts 1), exact and much
    # cheaper than gathering glove pixel coordinates (np.nonzero alone costs
    # ~1.2 ms at 640x480).  Pixel (col, row) has centre (col + 0.5, row + 0.5)
    # and is inside when |col + 0.5 - cx| <= h and |row + 0.5 - cy| <= h.
    total = cv2.countNonZero(labels)
    if total < max(1, min_pixels):
        return None
    cx, cy = width / 2.0, height / 2.0
    half = max(width, height) / 2.0  # the first window spans the whole image
    if start is not None:
        cx, cy, half = start.cx, start.cy, start.half_size
    for _ in range(max_iter):
        col0 = max(0, int(np.ceil(cx - half - PIXEL_CENTRE_OFFSET)))
        col1 = min(width, int(np.floor(cx + half - PIXEL_CENTRE_OFFSET)) + 1)
        row0 = max(0, int(np.ceil(cy - half - PIXEL_CENTRE_OFFSET)))
        row1 = min(height, int(np.floor(cy + half - PIXEL_CENTRE_OFFSET)) + 1)
        if col1 <= col0 or row1 <= row0:
            return None
        moments = cv2.moments(labels[row0:row1, col0:col1], binaryImage=True)
        count = moments["m00"]
        if count < max(1, min_pixels):
            return None
        new_cx = moments["m10"] / count + col0 + PIXEL_CENTRE_OFFSET
        new_cy = moments["m01"] / count + row0 + PIXEL_CENTRE_OFFSET
        spread = float(np.sqrt(max(moments["mu20"], moments["mu02"]) / count))
        new_half = bandwidth_factor * spread
        if max_half is not None:
            new_half = min(new_half, max_half)
        if not new_half >= MIN_HALF_SIZE:
            return None
        moved = max(abs(new_cx - cx), abs(new_cy - cy), abs(new_half - half))
        cx, cy, half = float(new_cx), float(new_cy), float(new_half)
        if moved < tol:
            break
    return Crop(cx, cy, half, size)


def _interp_integrals(integrals: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a stack of integral images at a grid of points.

    integrals: (n, R+1, C+1) cumulative sums (``cv2.integral``), source pixels.
    ys: (p,) float row positions in 0..R; xs: (q,) float columns in 0..C.
    Returns: (n, p, q) float64.  This gives exact area integrals: the integral
    of a piecewise-constant image is bilinear inside each pixel.
    """
    rows_max, cols_max = integrals.shape[1] - 1, integrals.shape[2] - 1
    y0 = np.minimum(np.floor(ys).astype(np.intp), max(rows_max - 1, 0))
    x0 = np.minimum(np.floor(xs).astype(np.intp), max(cols_max - 1, 0))
    y1 = np.minimum(y0 + 1, rows_max)
    x1 = np.minimum(x0 + 1, cols_max)
    fy = (ys - y0)[None, :, None]
    fx = (xs - x0)[None, None, :]
    along_y = integrals[:, y0, :] * (1.0 - fy) + integrals[:, y1, :] * fy
    return along_y[:, :, x0] * (1.0 - fx) + along_y[:, :, x1] * fx


def _multicolour_small(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(labels at 1/CLUTTER_SCALE, uint8 mask of its many-coloured glove pixels), both (h, w)."""
    small = labels[::CLUTTER_SCALE, ::CLUTTER_SCALE]
    k = max(1, CLUTTER_WINDOW_PX // CLUTTER_SCALE) | 1
    count = np.zeros(small.shape, np.uint8)
    present = np.bincount(small.ravel(), minlength=N_LABELS)
    for c in range(1, N_LABELS):
        if present[c]:
            near = cv2.boxFilter((small == c).astype(np.uint8), -1, (k, k), normalize=False)
            count += (near > 0).astype(np.uint8)
    return small, ((count >= CLUTTER_MIN_COLORS) & (small > 0)).astype(np.uint8)


def _full_size(mask_small: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A 1/CLUTTER_SCALE mask replicated back to ``shape`` (uint8 0/1)."""
    full = np.repeat(np.repeat(mask_small, CLUTTER_SCALE, axis=0), CLUTTER_SCALE, axis=1)
    return full[: shape[0], : shape[1]]


def _large_one_coloured(small: np.ndarray, max_area: float) -> np.ndarray:
    """(h, w) bool: one-coloured 8-connected regions of ``small`` with more than max_area pixels."""
    large = np.zeros(small.shape, bool)
    for c in range(1, N_LABELS):
        mask = (small == c).astype(np.uint8)
        if cv2.countNonZero(mask) <= max_area:
            continue
        n, regions, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        ids = np.nonzero(stats[1:, cv2.CC_STAT_AREA] > max_area)[0] + 1
        if ids.size:
            large |= np.isin(regions, ids)
    return large


def robust_crop(labels: np.ndarray, *, min_pixels: int = MIN_GLOVE_PIXELS,
                bandwidth_factor: float = BANDWIDTH_FACTOR, size: int = TINY_SIZE) -> Crop | None:
    """``mean_shift_crop`` that ignores glove-coloured clutter (camera frames).

    All at 1/CLUTTER_SCALE resolution:
    1. The hand is the connected glove region (gaps of one pixel bridged)
       holding the most many-coloured pixels (``_multicolour_small``); other
       regions, however many-coloured, are clutter elsewhere in the scene.
    2. It is located by mean-shift over that region's many-coloured pixels.
    3. The final mean-shift, over the region's glove pixels, starts from that
       window with its half side capped at CLUTTER_MAX_GROWTH times it, and
       drops pixels further than CLUTTER_REACH * h from the many-coloured
       core and one-coloured regions larger than any glove patch
       (CLUTTER_MAX_PATCH).  So fingertips, often one colour, are kept, while
       a poster touching the hand, or one beside it, cannot pull the window
       open.
    On a clean image it gives ``mean_shift_crop``'s crop, up to pixels the
    reach excludes.
    """
    _check_labels(labels)
    small, multi = _multicolour_small(labels)
    glove = (small > 0).astype(np.uint8)
    n_regions, regions = cv2.connectedComponents(cv2.dilate(glove, _BRIDGE), connectivity=8)
    votes = np.bincount(regions[multi > 0], minlength=n_regions)
    votes[0] = 0
    if n_regions <= 1 or votes.max() == 0:
        return None
    hand = regions == int(np.argmax(votes))
    core = ((multi > 0) & hand).astype(np.uint8)
    # Dilating by one small pixel before upsampling keeps the full-resolution edge
    # pixels a replicated 1/4-scale mask would cut off.
    located = mean_shift_crop(labels * _full_size(cv2.dilate(core, _BRIDGE), labels.shape),
                              min_pixels=min_pixels, bandwidth_factor=bandwidth_factor, size=size)
    if located is None:
        return None
    reach = max(1, int(round(CLUTTER_REACH * located.half_size / CLUTTER_SCALE)))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
    near = cv2.dilate(core, disc) > 0
    patch_limit = CLUTTER_MAX_PATCH * np.count_nonzero(hand & (glove > 0))
    keep = (hand & near & ~_large_one_coloured(small, patch_limit)).astype(np.uint8)
    keep = _full_size(cv2.dilate(keep, _BRIDGE), labels.shape)
    return mean_shift_crop(labels * keep, min_pixels=min_pixels, bandwidth_factor=bandwidth_factor, size=size,
                           start=located, max_half=CLUTTER_MAX_GROWTH * located.half_size)


def tiny_image(labels: np.ndarray, crop: Crop, size: int | None = None) -> np.ndarray:
    """Resample the crop of a label image by per-cell majority of covered area.

    Each tiny cell covers a square of source area (``2 * half_size / size``
    pixels on a side, generally not pixel-aligned); its label is the one
    covering the most of that area, fractional pixel overlaps counted
    exactly.  Area outside the source image counts as background.  Ties go
    to the lower label (background first).

    labels: (H, W) uint8 label image.
    crop: the square to resample (source pixels).
    size: tiny side in pixels; default ``crop.size`` (keep them equal if you
        later map points with ``crop.to_tiny``).
    Returns: (size, size) uint8 labels.
    """
    _check_labels(labels)
    size = crop.size if size is None else int(size)
    if size < 1:
        raise NormalizeError(f"size must be >= 1, got {size}")
    height, width = labels.shape
    x_edges = crop.cx - crop.half_size + (2.0 * crop.half_size / size) * np.arange(size + 1)
    y_edges = crop.cy - crop.half_size + (2.0 * crop.half_size / size) * np.arange(size + 1)
    # Source window holding every pixel the crop touches, clipped to the image.
    col0 = int(np.clip(np.floor(x_edges[0]), 0, width))
    col1 = int(np.clip(np.ceil(x_edges[-1]), 0, width))
    row0 = int(np.clip(np.floor(y_edges[0]), 0, height))
    row1 = int(np.clip(np.ceil(y_edges[-1]), 0, height))
    tiny = np.zeros((size, size), dtype=np.uint8)
    if col1 <= col0 or row1 <= row0:
        return tiny
    region = np.ascontiguousarray(labels[row0:row1, col0:col1])
    # Cell edges in region coordinates, clipped: area outside the image holds
    # no colour mass, so it ends up as background.
    xs = np.clip(x_edges - col0, 0, col1 - col0)
    ys = np.clip(y_edges - row0, 0, row1 - row0)
    cell_area = (2.0 * crop.half_size / size) ** 2
    present = np.flatnonzero(np.bincount(region.ravel(), minlength=N_LABELS)[1:]) + 1
    mass = np.zeros((N_LABELS, size, size), dtype=np.float64)
    if len(present):
        integrals = np.empty((len(present), region.shape[0] + 1, region.shape[1] + 1), dtype=np.int32)
        for i, color in enumerate(present):
            # CMP_EQ writes 255 for a match; divided out below.
            integrals[i] = cv2.integral(cv2.compare(region, int(color), cv2.CMP_EQ), sdepth=cv2.CV_32S)
        corners = _interp_integrals(integrals, ys, xs) / 255.0
        mass[present] = corners[:, 1:, 1:] - corners[:, :-1, 1:] - corners[:, 1:, :-1] + corners[:, :-1, :-1]
    mass[BACKGROUND] = cell_area - mass[1:].sum(axis=0)
    # Guard against round-off flipping exact ties (e.g. half-and-half cells).
    np.round(mass, 9, out=mass)
    tiny[:] = np.argmax(mass, axis=0)
    return tiny


def normalize_labels(
    labels: np.ndarray,
    size: int = TINY_SIZE,
    *,
    min_pixels: int = MIN_GLOVE_PIXELS,
    bandwidth_factor: float = BANDWIDTH_FACTOR,
    robust: bool = False,
) -> NormalizedImage | None:
    """Label image -> tiny image: ``mean_shift_crop`` then ``tiny_image``.

    The one normalization used for database renders and camera frames alike.

    labels: (H, W) uint8 label image.
    size: tiny side, pixels.
    robust: locate the hand with ``robust_crop`` first (camera frames, where
        glove-coloured clutter can occur; renders have none).
    Returns: ``NormalizedImage`` or None when no hand is found.
    """
    crop_fn = robust_crop if robust else mean_shift_crop
    crop = crop_fn(labels, min_pixels=min_pixels, bandwidth_factor=bandwidth_factor, size=size)
    if crop is None:
        return None
    return NormalizedImage(tiny=tiny_image(labels, crop), crop=crop)


def color_blobs(
    labels: np.ndarray,
    n_colors: int = N_COLORS,
    max_per_color: int = PATCHES_PER_COLOR,
    min_pixels: int = BLOB_MIN_PIXELS,
) -> list[Blob]:
    """Split each colour's pixels into patches (8-connected components).

    Keeps, per colour, the ``max_per_color`` largest components with at least
    ``min_pixels`` pixels.  Two patches share each colour on the glove, so the
    default keeps two.

    labels: (H, W) uint8 label image.
    Returns: blobs ordered by colour, then by size (largest first).
    """
    _check_labels(labels)
    if max_per_color < 1:
        raise NormalizeError(f"max_per_color must be >= 1, got {max_per_color}")
    # Work inside the bounding box of all glove pixels: on a camera frame the
    # hand is a small part of it and each colour costs one labelling pass.
    rows_any = np.flatnonzero(labels.any(axis=1))
    if len(rows_any) == 0:
        return []
    cols_any = np.flatnonzero(labels.any(axis=0))
    row0, col0 = int(rows_any[0]), int(cols_any[0])
    region = labels[row0 : int(rows_any[-1]) + 1, col0 : int(cols_any[-1]) + 1]
    present = np.bincount(region.ravel(), minlength=n_colors + 1)
    blobs: list[Blob] = []
    for color in range(1, n_colors + 1):
        if present[color] < min_pixels:
            continue
        mask = cv2.compare(region, color, cv2.CMP_EQ)
        count, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        areas = stats[1:count, cv2.CC_STAT_AREA]
        order = np.argsort(-areas, kind="stable")[:max_per_color]
        for index in order:
            if areas[index] < min_pixels:
                break
            cx, cy = centroids[index + 1]
            blobs.append(
                Blob(
                    color=color,
                    centroid=(float(cx) + col0 + PIXEL_CENTRE_OFFSET, float(cy) + row0 + PIXEL_CENTRE_OFFSET),
                    pixels=int(areas[index]),
                )
            )
    return blobs


def frame_to_tiny(
    frame_bgr: np.ndarray,
    table: ColorTable,
    *,
    filter: bool = True,  # noqa: A002 - the agreed API name
    half_resolution: bool = False,
    size: int = TINY_SIZE,
    min_pixels: int = MIN_GLOVE_PIXELS,
    bandwidth_factor: float = BANDWIDTH_FACTOR,
) -> tuple[NormalizedImage | None, np.ndarray]:
    """Camera frame -> (tiny image or None, full-size labels).

    bilateral (if ``filter``) -> ``table.classify`` -> ``normalize_labels``.

    frame_bgr: (H, W, 3) uint8 BGR camera frame.
    table: the baked colour classifier.
    filter: apply the bilateral filter first.
    half_resolution: filter and classify a 2x area-downsampled frame, then
        upsample the labels by pixel replication (exact 2x when H and W are
        even), so crops and labels stay in full-frame pixels.
    Returns: (``NormalizedImage`` or None, (H, W) uint8 labels).
    """
    _check_frame(frame_bgr)
    height, width = frame_bgr.shape[:2]
    work = frame_bgr
    if half_resolution:
        work = cv2.resize(frame_bgr, (max(1, width // 2), max(1, height // 2)), interpolation=cv2.INTER_AREA)
    if filter:
        sigma_space = BILATERAL_SIGMA_SPACE / 2.0 if half_resolution else BILATERAL_SIGMA_SPACE
        work = cv2.bilateralFilter(work, BILATERAL_DIAMETER, BILATERAL_SIGMA_COLOR, sigma_space)
    labels = classify(table, work)
    if half_resolution:
        labels = cv2.resize(labels, (width, height), interpolation=cv2.INTER_NEAREST)
    normalized = normalize_labels(labels, size, min_pixels=min_pixels, bandwidth_factor=bandwidth_factor,
                                  robust=True)
    return normalized, labels
