"""Image normalization: camera frame or render -> colour labels -> tiny image.

docs/method.md section 3.  The same two functions turn both kinds of input into the
query/database representation:

- camera frames (640x480 BGR uint8): ``bilateral`` -> ``ColorTable.classify``
  -> ``normalize_labels``  (chained by ``frame_to_tiny``);
- database renders (exact label images, e.g. 128x128): ``normalize_labels``.

``normalize_labels`` is ``mean_shift_crop`` followed by ``tiny_image``.  Both
are equivariant to translation and scale of the hand in the source image:
the crop follows the glove pixels' mean and spread, and each tiny-image cell
takes the majority label of the exact source *area* it covers (fractional
pixel overlaps included), so a hand covering 20,000 camera pixels and the
same hand covering 2,000 render pixels give nearly the same tiny image.

Label images
------------
``(H, W) uint8``: ``BACKGROUND`` (0) or a glove colour ``1..N_COLORS``.

Pixel coordinates (read this before mixing with OpenCV or a camera model)
--------------------------------------------------------------------------
Every point this module takes or returns, in source images and in tiny
images alike, is in *continuous* pixel coordinates: pixel ``(col, row)``
covers ``[col, col+1) x [row, row+1)``, so its centre is
``(col + 0.5, row + 0.5)``; x goes right, y goes down; units are pixels of
that image.  ``Blob.centroid`` and ``Crop.cx, cy`` follow it too.  OpenCV
and the usual pinhole intrinsics put pixel centres at integers: subtract
``PIXEL_CENTRE_OFFSET`` (0.5) to convert a point from here to there.

numpy, OpenCV and numba (runtime floor).  The per-pixel work runs in compiled
kernels (``colorglove.runtime.normalize_kernels``) that give the numpy/OpenCV
versions' results bit for bit; those versions are kept as the reference in
tests/runtime/reference_normalize.py (tests/runtime/test_normalize_exact.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from colorglove.runtime import normalize_kernels as _kernels
from colorglove.runtime.colorspace import bgr_to_chong
from colorglove.runtime.errors import InputError

# ---------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------

#: Label of non-glove pixels.
BACKGROUND = 0
#: Number of distinct glove colours (labels 1..N_COLORS).
N_COLORS = 10
#: Number of labels including background.
N_LABELS = N_COLORS + 1

#: Side of the tiny image, pixels (docs/method.md: 40 x 40).
TINY_SIZE = 40

#: Offset from this module's pixel coordinates to OpenCV's (pixels):
#: ``x_opencv = x_here - PIXEL_CENTRE_OFFSET``.
PIXEL_CENTRE_OFFSET = 0.5

#: Bilateral filter defaults.  Diameter 5 px costs ~6 ms at 640x480 (d=9:
#: 23 ms, docs/speed-notes.md).  Sigma colour is in 8-bit BGR code units: 30
#: smooths sensor noise and cloth texture (a few codes to ~15) while keeping
#: edges between glove colours (differences of 100+).  Sigma space in pixels;
#: 3 px is about the diameter-5 neighbourhood's radius.
BILATERAL_DIAMETER = 5  # pixels
BILATERAL_SIGMA_COLOR = 30.0  # 8-bit code units
BILATERAL_SIGMA_SPACE = 3.0  # pixels

#: ``bilateral_classify``: the frame is cut into FILTER_BLOCK-pixel square blocks (8: the kernel's
#: fixed window less the filter's reach each side), and only blocks
#: whose filtered pixels can be glove are filtered, in bands of FILTER_BAND block rows, runs of such
#: blocks closer than FILTER_GAP blocks joined (each piece costs a call of ~5 us and a border of
#: the filter's reach).  Above FILTER_WHOLE_FRACTION of the frame to filter, one whole-frame call is
#: cheaper.  Speed only: the labels are the whole-frame filter's whatever these are.
FILTER_BLOCK = _kernels.FILTER_WINDOW - 2 * (BILATERAL_DIAMETER // 2)  # pixels
FILTER_BAND = 8  # block rows
FILTER_GAP = 2  # blocks
FILTER_WHOLE_FRACTION = 0.6

#: Default number of quantization levels per BGR channel of ``ColorTable``.
TABLE_BINS = 64
#: Supported table sizes: powers of two (quantization is a bit shift).
_TABLE_BINS_ALLOWED = (8, 16, 32, 64, 128, 256)

#: Mean-shift crop defaults.
#: Half side of the square crop = BANDWIDTH_FACTOR x (larger per-axis standard
#: deviation of the glove pixels in the window), dimensionless.  Measured on
#: 300 synthetic hands (palm + five two-patch fingers, random flexion, thumb
#: angle, rotation and scale) and 100 open hands: below ~1.8 the window
#: collapses onto the palm (the fixed point shrinks each iteration); 2.5 still
#: clips fingertips of 6% of hands (up to 0.8% of their pixels); 2.75 clipped
#: none, with the farthest glove pixel at a median 0.82 (max 0.92) of the half
#: side, so the hand fills the tiny image with a small margin.
BANDWIDTH_FACTOR = 2.75
#: Fewest glove pixels for a crop; fewer means "no hand" (pixels).
MIN_GLOVE_PIXELS = 64
#: Mean-shift iteration cap; it normally converges in 5-15 iterations.
MEAN_SHIFT_MAX_ITER = 50
#: Convergence: centre and bandwidth both move less than this (pixels).
MEAN_SHIFT_TOL = 1e-3
#: Smallest crop half side accepted (pixels); below it the crop is degenerate.
MIN_HALF_SIZE = 1.0

#: ``color_blobs`` default: connected components smaller than this are
#: dropped (pixels of the image given; right for 40x40 tiny images, raise it
#: for camera frames, e.g. ~0.5% of the crop area).
BLOB_MIN_PIXELS = 4
#: Patches per colour on the glove (20 patches, 10 colours).
PATCHES_PER_COLOR = 2


class NormalizeError(InputError):
    """Bad input to a normalization function (the message names the value)."""


def _check_frame(frame_bgr: np.ndarray) -> None:
    if (
        not isinstance(frame_bgr, np.ndarray)
        or frame_bgr.dtype != np.uint8
        or frame_bgr.ndim != 3
        or frame_bgr.shape[2] != 3
    ):
        shape = getattr(frame_bgr, "shape", None)
        dtype = getattr(frame_bgr, "dtype", type(frame_bgr).__name__)
        raise NormalizeError(f"expected an HxWx3 uint8 BGR image, got shape {shape} dtype {dtype}")


def _check_labels(labels: np.ndarray) -> None:
    if not isinstance(labels, np.ndarray) or labels.dtype != np.uint8 or labels.ndim != 2:
        shape = getattr(labels, "shape", None)
        dtype = getattr(labels, "dtype", type(labels).__name__)
        raise NormalizeError(f"expected an HxW uint8 label image, got shape {shape} dtype {dtype}")
    if labels.size == 0:
        raise NormalizeError(f"expected a non-empty label image, got shape {labels.shape}")


# ---------------------------------------------------------------------------
# 1. Bilateral filter
# ---------------------------------------------------------------------------


def bilateral(
    frame_bgr: np.ndarray,
    *,
    diameter: int = BILATERAL_DIAMETER,
    sigma_color: float = BILATERAL_SIGMA_COLOR,
    sigma_space: float = BILATERAL_SIGMA_SPACE,
    half_resolution: bool = False,
) -> np.ndarray:
    """Edge-preserving smoothing of sensor noise and cloth texture.

    frame_bgr: (H, W, 3) uint8 BGR.
    diameter: filter neighbourhood diameter, pixels (of the filtered image).
    sigma_color: range sigma, 8-bit code units.
    sigma_space: spatial sigma, pixels.
    half_resolution: filter a 2x area-downsampled copy (about 4x cheaper) and
        upsample it back; the result is blurrier at edges by about one pixel.
    Returns: (H, W, 3) uint8 BGR, same size as the input.
    """
    _check_frame(frame_bgr)
    if diameter < 1:
        raise NormalizeError(f"diameter must be >= 1 pixel, got {diameter}")
    if not half_resolution:
        return cv2.bilateralFilter(frame_bgr, diameter, sigma_color, sigma_space)
    height, width = frame_bgr.shape[:2]
    small = cv2.resize(frame_bgr, (max(1, width // 2), max(1, height // 2)), interpolation=cv2.INTER_AREA)
    small = cv2.bilateralFilter(small, diameter, sigma_color, sigma_space / 2.0)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)


# ---------------------------------------------------------------------------
# 2. Colour lookup table
# ---------------------------------------------------------------------------


ScoreFn = Callable[[np.ndarray], np.ndarray]


def _cell_values(bins: int) -> np.ndarray:
    """8-bit value representing each of ``bins`` quantization cells, (bins,) uint8.

    Cell ``i`` holds codes ``i*step .. (i+1)*step - 1`` (``step = 256 // bins``);
    its representative is the integer ``i*step + step//2`` (the centre rounded
    up), so a pixel whose channels are all representatives is classified by
    the table exactly as the scorer would classify it.
    """
    step = 256 // bins
    return (np.arange(bins) * step + step // 2).astype(np.uint8)


class ColorTable:
    """Baked per-pixel colour classifier: a lookup table over quantized BGR.

    table: (bins, bins, bins) uint8, indexed ``[b >> s, g >> s, r >> s]`` with
        ``s = 8 - log2(bins)``; values are labels 0..N_COLORS.
    """

    def __init__(self, table: np.ndarray) -> None:
        table = np.asarray(table)
        if table.ndim != 3 or len(set(table.shape)) != 1 or table.shape[0] not in _TABLE_BINS_ALLOWED:
            raise NormalizeError(
                f"expected a cubic (bins, bins, bins) table with bins in {_TABLE_BINS_ALLOWED}, got shape {table.shape}"
            )
        if table.dtype != np.uint8:
            raise NormalizeError(f"expected a uint8 table, got dtype {table.dtype}")
        if table.size and int(table.max()) > N_COLORS:
            raise NormalizeError(f"table labels must be 0..{N_COLORS}, found {int(table.max())}")
        self.table = np.ascontiguousarray(table)
        self.bins = int(table.shape[0])
        self._flat = self.table.ravel()
        self._k = int(self.bins).bit_length() - 1  # bits per channel kept
        self._glove_prefix: np.ndarray | None = None

    @property
    def glove_prefix(self) -> np.ndarray:
        """Prefix counts of the table's glove cells (``normalize_kernels.glove_cell_prefix``; made on
        first use: 0.55 MB at 64 bins), for ``bilateral_classify``'s test of a box of colours."""
        if self._glove_prefix is None:
            self._glove_prefix = _kernels.glove_cell_prefix(self.table)
        return self._glove_prefix

    def __repr__(self) -> str:
        return f"ColorTable(bins={self.bins})"

    @classmethod
    def from_scorer(cls, score_fn: ScoreFn, bins: int = TABLE_BINS, *, chunk: int = 1 << 16) -> ColorTable:
        """Bake any classifier into a table by evaluating it at each cell's value.

        score_fn: ``chong (M, 3) float32 -> (M, N_LABELS)`` log-likelihoods (or
            any scores; the largest wins, ties go to the lower label, i.e.
            background first); column 0 is background.
        bins: levels per channel, one of 8, 16, 32, 64, 128, 256.
        chunk: points per ``score_fn`` call (bounds memory).
        """
        if bins not in _TABLE_BINS_ALLOWED:
            raise NormalizeError(f"bins must be one of {_TABLE_BINS_ALLOWED}, got {bins}")
        values = _cell_values(bins)
        b, g, r = np.meshgrid(values, values, values, indexing="ij")
        points_bgr = np.stack([b.ravel(), g.ravel(), r.ravel()], axis=1)  # table order
        chong = bgr_to_chong(points_bgr)
        labels = np.empty(len(chong), dtype=np.uint8)
        for start in range(0, len(chong), chunk):
            scores = np.asarray(score_fn(chong[start : start + chunk]))
            expected = (min(chunk, len(chong) - start), N_LABELS)
            if scores.shape != expected:
                raise NormalizeError(f"score_fn must return shape {expected}, got {scores.shape}")
            if np.isnan(scores).any():
                raise NormalizeError("score_fn returned NaN scores")
            labels[start : start + chunk] = np.argmax(scores, axis=1)
        return cls(labels.reshape(bins, bins, bins))

    def classify(self, frame_bgr: np.ndarray) -> np.ndarray:
        """Label every pixel.

        frame_bgr: (H, W, 3) uint8 BGR.
        Returns: (H, W) uint8 labels 0..N_COLORS.
        """
        return self.classify_counting(frame_bgr)[0]

    def classify_counting(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, int]:
        """``classify`` and how many pixels it called glove (``np.count_nonzero`` of the labels,
        counted in the same pass): ((H, W) uint8 labels, count)."""
        _check_frame(frame_bgr)
        labels = np.empty(frame_bgr.shape[:2], dtype=np.uint8)
        # One compiled pass (4-5x the old packed whole-array version, which
        # needed a BGRA copy and an np.take over the image; docs/speed-notes.md).
        # Contiguous input keeps to the one compiled signature (a view is copied).
        glove = _kernels.classify_pixels(np.ascontiguousarray(frame_bgr), self._flat, self._k, labels)
        return labels, int(glove)


def bilateral_classify(frame_bgr: np.ndarray, table: ColorTable) -> tuple[np.ndarray, int]:
    """``table.classify_counting(bilateral(frame_bgr))`` (the default filter), bit for bit, filtering
    only the blocks of the frame whose pixels can come out glove.

    A block is left out when the colour table holds no glove cell in the box of the per-channel
    minima and maxima of the pixels the filter reads for it (``normalize_kernels.undecided_blocks``
    says why its pixels are then background); the rest are filtered by OpenCV in rectangles grown by
    the filter's reach (each pixel's output depends only on the pixels within it, and at the image's
    edges the rectangle has the image's border), and classified.  On a plain background 5-10% of
    the frame is filtered; with glove-coloured clutter about 40%.
    Returns: ((H, W) uint8 labels, how many are glove).
    """
    _check_frame(frame_bgr)
    frame = np.ascontiguousarray(frame_bgr)
    height, width = frame.shape[:2]
    reach = BILATERAL_DIAMETER // 2
    undecided = np.empty((-(-height // FILTER_BLOCK), -(-width // FILTER_BLOCK)), np.uint8)
    _kernels.undecided_blocks(frame, table.glove_prefix, table._k, reach, undecided)
    rects = _kernels.undecided_rectangles(undecided, FILTER_BLOCK, FILTER_BAND, FILTER_GAP, height, width).tolist()
    if sum((r1 - r0) * (c1 - c0) for r0, r1, c0, c1 in rects) > FILTER_WHOLE_FRACTION * height * width:
        return table.classify_counting(
            cv2.bilateralFilter(frame, BILATERAL_DIAMETER, BILATERAL_SIGMA_COLOR, BILATERAL_SIGMA_SPACE))
    labels = np.zeros((height, width), np.uint8)
    glove = 0
    for r0, r1, c0, c1 in rects:
        top, left = max(r0 - reach, 0), max(c0 - reach, 0)
        filtered = cv2.bilateralFilter(frame[top : min(r1 + reach, height), left : min(c1 + reach, width)],
                                       BILATERAL_DIAMETER, BILATERAL_SIGMA_COLOR, BILATERAL_SIGMA_SPACE)
        glove += _kernels.classify_window(filtered, r0 - top, c0 - left, table._flat, table._k, labels, r0, r1, c0, c1)
    return labels, int(glove)


# ---------------------------------------------------------------------------
# 3. Mean-shift crop
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Crop:
    """A square crop of a source image and its map to a tiny image.

    cx, cy: crop centre, source pixels (continuous coordinates, see module doc).
    half_size: half the side of the square, source pixels (> 0).
    size: side of the tiny image the crop maps onto, tiny pixels.

    The square ``[cx - half_size, cx + half_size] x [cy - half_size, cy + half_size]``
    maps onto ``[0, size] x [0, size]``; tiny pixel ``(u, v)`` covers
    ``[u, u+1) x [v, v+1)`` and its centre is ``(u + 0.5, v + 0.5)``.
    """

    cx: float
    cy: float
    half_size: float
    size: int = TINY_SIZE

    def __post_init__(self) -> None:
        if not (np.isfinite(self.half_size) and self.half_size > 0):
            raise NormalizeError(f"half_size must be finite and > 0, got {self.half_size}")
        if not (np.isfinite(self.cx) and np.isfinite(self.cy)):
            raise NormalizeError(f"crop centre must be finite, got ({self.cx}, {self.cy})")
        if int(self.size) != self.size or self.size < 1:
            raise NormalizeError(f"size must be a positive integer, got {self.size}")

    @property
    def scale(self) -> float:
        """Tiny pixels per source pixel."""
        return self.size / (2.0 * self.half_size)

    def to_tiny(self, points_xy: np.ndarray) -> np.ndarray:
        """Source -> tiny coordinates.

        points_xy: (..., 2) float, source pixels (x, y), continuous coordinates.
        Returns: (..., 2) float64, tiny-image pixels, continuous coordinates.
        """
        points = np.asarray(points_xy, dtype=np.float64)
        origin = np.array([self.cx - self.half_size, self.cy - self.half_size])
        return (points - origin) * self.scale

    def to_image(self, points_tiny: np.ndarray) -> np.ndarray:
        """Tiny -> source coordinates (inverse of ``to_tiny``).

        points_tiny: (..., 2) float, tiny-image pixels (u, v), continuous coordinates.
        Returns: (..., 2) float64, source pixels.
        """
        points = np.asarray(points_tiny, dtype=np.float64)
        origin = np.array([self.cx - self.half_size, self.cy - self.half_size])
        return points / self.scale + origin

    def as_array(self) -> np.ndarray:
        """(4,) float64 ``[cx, cy, half_size, size]`` for storage."""
        return np.array([self.cx, self.cy, self.half_size, self.size], dtype=np.float64)

    @classmethod
    def from_array(cls, values: np.ndarray) -> Crop:
        """Inverse of ``as_array``; values: (4,) float ``[cx, cy, half_size, size]``."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (4,):
            raise NormalizeError(f"expected (4,) [cx, cy, half_size, size], got shape {values.shape}")
        return cls(float(values[0]), float(values[1]), float(values[2]), int(round(values[3])))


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
    return _mean_shift(labels, None, min_pixels=min_pixels, bandwidth_factor=bandwidth_factor, max_iter=max_iter,
                       tol=tol, size=size, start=start, max_half=max_half)


def _mean_shift(
    labels: np.ndarray,
    mask_small: np.ndarray | None,
    *,
    min_pixels: int = MIN_GLOVE_PIXELS,
    bandwidth_factor: float = BANDWIDTH_FACTOR,
    max_iter: int = MEAN_SHIFT_MAX_ITER,
    tol: float = MEAN_SHIFT_TOL,
    size: int = TINY_SIZE,
    start: Crop | None = None,
    max_half: float | None = None,
) -> Crop | None:
    """``mean_shift_crop`` of ``labels`` restricted to a 1/CLUTTER_SCALE mask (None: no mask).

    mask_small: (ceil(H / CLUTTER_SCALE), ceil(W / CLUTTER_SCALE)) uint8; a
    pixel counts when its label is > 0 and its block of the mask is > 0, as
    the old ``labels * mask`` with the mask replicated to full size would give,
    without building it.
    Window statistics are ``cv2.moments``'s, reproduced bit for bit from
    integral images of the counted pixels (runtime/normalize_kernels.py,
    ``mean_shift``): one pass over the hand's box instead of a moments pass
    and a full-size masked frame per iteration.  Pixel (col, row) has centre
    (col + 0.5, row + 0.5) and is inside when |col + 0.5 - cx| <= h and
    |row + 0.5 - cy| <= h.
    """
    if not bandwidth_factor > 0:
        raise NormalizeError(f"bandwidth_factor must be > 0, got {bandwidth_factor}")
    if max_iter < 1:
        raise NormalizeError(f"max_iter must be >= 1, got {max_iter}")
    height, width = labels.shape
    cx, cy = width / 2.0, height / 2.0
    half = max(width, height) / 2.0  # the first window spans the whole image
    if start is not None:
        cx, cy, half = start.cx, start.cy, start.half_size
    use_mask = mask_small is not None
    mask = mask_small if use_mask else np.zeros((1, 1), np.uint8)
    found, cx, cy, half = _kernels.mean_shift(
        np.ascontiguousarray(labels), np.ascontiguousarray(mask), use_mask, CLUTTER_SCALE, float(cx), float(cy), float(half), int(min_pixels),
        float(bandwidth_factor), int(max_iter), float(tol), float(max_half or 0.0), max_half is not None,
        float(MIN_HALF_SIZE))
    return Crop(float(cx), float(cy), float(half), size) if found else None


# ---------------------------------------------------------------------------
# 4. Tiny image
# ---------------------------------------------------------------------------


#: Clutter rejection (``robust_crop``): a glove pixel counts towards locating the hand
#: only if at least CLUTTER_MIN_COLORS glove colours occur within CLUTTER_WINDOW_PX of it
#: (the glove's patches are small and many-coloured; a poster or a mug of one glove-like
#: colour is not), computed at 1/CLUTTER_SCALE resolution; the final window may then grow
#: to CLUTTER_MAX_GROWTH times the located hand's.
CLUTTER_MIN_COLORS = 3
CLUTTER_WINDOW_PX = 36
CLUTTER_SCALE = 4
CLUTTER_MAX_GROWTH = 1.5
#: Glove pixels further than CLUTTER_REACH * h (h: the located window's half side) from
#: the hand's many-coloured pixels are not the hand's.  A one-coloured fingertip lies
#: within it; most of a glove-coloured poster the hand is held against does not.
CLUTTER_REACH = 0.35
#: A one-coloured connected region holding more than CLUTTER_MAX_PATCH of the hand
#: region's glove pixels is clutter: in the true labels of the finger-spelling training
#: clips and the medley clip, no glove patch holds more than 26% of its hand's pixels.
#: Both values were chosen on those training clips (``letter-library``), never on the
#: benchmark's words.
CLUTTER_MAX_PATCH = 0.3

_BRIDGE = np.ones((3, 3), np.uint8)


def _multicolour_small(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(labels at 1/CLUTTER_SCALE, uint8 mask of its many-coloured glove pixels), both (h, w)."""
    small = np.ascontiguousarray(labels[::CLUTTER_SCALE, ::CLUTTER_SCALE])
    k = max(1, CLUTTER_WINDOW_PX // CLUTTER_SCALE) | 1
    multi = np.empty(small.shape, np.uint8)
    # Compiled, and only at glove pixels (was: a box filter per colour over the whole small image).
    _kernels.many_coloured(small, k, CLUTTER_MIN_COLORS, multi)
    return small, multi


def _large_one_coloured(small: np.ndarray, max_area: float) -> np.ndarray:
    """(h, w) bool: one-coloured 8-connected regions of ``small`` with more than max_area pixels."""
    out = np.empty(small.shape, np.uint8)
    # Compiled, every colour in one labelling pass (was: a cv2.connectedComponentsWithStats per
    # colour with enough pixels; the same regions).
    _kernels.large_regions(np.ascontiguousarray(small), float(max_area), out)
    return out.view(bool)


#: ``cv2.getStructuringElement`` ellipses by reach (``_dilate_near``): made once per reach.
_DISCS: dict[int, np.ndarray] = {}


def _dilate_near(core: np.ndarray, reach: int, box: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """(h, w) bool: within the (2 reach + 1) ellipse of a ``core`` pixel (``cv2.dilate`` of ``core``).

    Dilates only the box of ``core``'s pixels grown by ``reach``: nothing
    outside it is that close to a core pixel, and inside it every core pixel
    is present, so the result equals the whole-image dilation.  box: (row0,
    row1, col0, col1) of the core's pixels when the caller knows it (end
    exclusive; ``normalize_kernels.hand_region`` gives it), else it is found here.
    """
    near = np.zeros(core.shape, bool)
    if box is None:
        rows, cols = np.flatnonzero(core.any(axis=1)), np.flatnonzero(core.any(axis=0))
        if len(rows) == 0:
            return near
        box = (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)
    if box[1] <= box[0]:
        return near
    r0, r1 = max(box[0] - reach, 0), min(box[1] + reach, core.shape[0])
    c0, c1 = max(box[2] - reach, 0), min(box[3] + reach, core.shape[1])
    disc = _DISCS.get(reach)
    if disc is None:
        disc = _DISCS[reach] = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
    near[r0:r1, c0:c1] = cv2.dilate(np.ascontiguousarray(core[r0:r1, c0:c1]), disc) > 0
    return near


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
    reach excludes.  Both mean-shifts read the full-resolution labels through
    the small masks (``_mean_shift``): no full-size mask is built.
    """
    _check_labels(labels)
    small, multi = _multicolour_small(labels)
    glove = (small > 0).astype(np.uint8)
    n_regions, regions = cv2.connectedComponents(cv2.dilate(glove, _BRIDGE), connectivity=8)
    # Compiled: the votes, the hand's region (ties to the lowest label, as np.argmax), its core and
    # glove count in one pass (was seven whole-image numpy steps).
    core = np.empty(small.shape, np.uint8)
    hand, hand_glove, *core_box = _kernels.hand_region(regions, int(n_regions), multi, small, core)
    if hand < 0:
        return None
    # Dilating by one small pixel keeps the full-resolution edge pixels a
    # replicated 1/4-scale mask would cut off.
    located = _mean_shift(labels, cv2.dilate(core, _BRIDGE), min_pixels=min_pixels,
                          bandwidth_factor=bandwidth_factor, size=size)
    if located is None:
        return None
    reach = max(1, int(round(CLUTTER_REACH * located.half_size / CLUTTER_SCALE)))
    near = _dilate_near(core, reach, tuple(core_box))
    patch_limit = CLUTTER_MAX_PATCH * hand_glove
    keep = np.empty(small.shape, np.uint8)
    _kernels.keep_mask(regions, hand, near, _large_one_coloured(small, patch_limit), keep)
    return _mean_shift(labels, cv2.dilate(keep, _BRIDGE), min_pixels=min_pixels, bandwidth_factor=bandwidth_factor,
                       size=size, start=located, max_half=CLUTTER_MAX_GROWTH * located.half_size)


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
    # Source window holding every pixel the crop touches, clipped to the image (on Python
    # numbers: the same integers as np.clip of np.floor / np.ceil, without their per-call cost).
    col0 = min(max(math.floor(x_edges[0]), 0), width)
    col1 = min(max(math.ceil(x_edges[-1]), 0), width)
    row0 = min(max(math.floor(y_edges[0]), 0), height)
    row1 = min(max(math.ceil(y_edges[-1]), 0), height)
    tiny = np.zeros((size, size), dtype=np.uint8)
    if col1 <= col0 or row1 <= row0:
        return tiny
    # Cell edges in window coordinates, clipped: area outside the image holds
    # no colour mass, so it ends up as background.
    xs = np.clip(x_edges - col0, 0, col1 - col0)
    ys = np.clip(y_edges - row0, 0, row1 - row0)
    cell_area = (2.0 * crop.half_size / size) ** 2
    # Compiled: the integral images are read only around the cell corners, so
    # the kernel counts pixels into the bands between those rows and columns
    # (5-9x; the same integers, then the same float steps, see the kernel).  It reads
    # the window in place and stops at a label above N_COLORS (its counts are indexed by label).
    bad = _kernels.tiny_majority(np.ascontiguousarray(labels), row0, row1, col0, col1, xs, ys, cell_area, tiny)
    if bad >= 0:
        raise NormalizeError(f"labels must be 0..{N_COLORS}, found {bad}")
    return tiny


@dataclass(frozen=True)
class NormalizedImage:
    """A tiny label image and the crop it came from.

    tiny: (size, size) uint8 labels.
    crop: the source-image square it was resampled from.
    """

    tiny: np.ndarray
    crop: Crop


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


# ---------------------------------------------------------------------------
# 5. Patch blobs
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Blob:
    """One connected patch of a glove colour.

    color: glove colour label, 1..N_COLORS.
    centroid: (x, y) float, pixels of the image it was found in, continuous
        coordinates (pixel centres at +0.5).
    pixels: area, pixel count.
    """

    color: int
    centroid: tuple[float, float]
    pixels: int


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
    # Work inside the bounding box of all glove pixels (found by the kernel; row0 < 0: none):
    # positions and OpenCV's numbering are the box's, as when the box was cut out first.
    # One compiled labelling pass over every colour at once, by runs (the ten
    # cv2.connectedComponentsWithStats calls it replaced, with their areas, centroids
    # and numbering: see label_components, the pixel version, and label_runs).
    row0, col0, color, area, sum_col, sum_row, order = _kernels.glove_box_runs(np.ascontiguousarray(labels),
                                                                               int(min_pixels))
    if row0 < 0:
        return []
    # By colour, then largest first; equal areas in OpenCV's numbering order (the
    # old stable argsort over its labels; a colour's order keys are distinct, so
    # sorting by the key tuple gives the same sequence).  On Python numbers: the
    # sums are integers below 2**53, so int / int is OpenCV's double(sum) / area.
    color_l, area_l, sum_col_l, sum_row_l, order_l = (a.tolist() for a in (color, area, sum_col, sum_row, order))
    blobs: list[Blob] = []
    kept = [0] * (n_colors + 1)
    for k in sorted(range(len(color_l)), key=lambda i: (color_l[i], -area_l[i], order_l[i])):
        c = color_l[k]
        if c > n_colors or kept[c] >= max_per_color:
            continue
        kept[c] += 1
        # OpenCV's centroid is double(sum) / double(area); then the old offsets, in the old order.
        cx, cy = sum_col_l[k] / area_l[k], sum_row_l[k] / area_l[k]
        blobs.append(Blob(color=c, centroid=(cx + col0 + PIXEL_CENTRE_OFFSET, cy + row0 + PIXEL_CENTRE_OFFSET),
                          pixels=area_l[k]))
    return blobs


# ---------------------------------------------------------------------------
# 6. Camera frame -> tiny image
# ---------------------------------------------------------------------------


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
    normalized, labels, _ = frame_to_tiny_counted(frame_bgr, table, filter=filter, half_resolution=half_resolution,
                                                  size=size, min_pixels=min_pixels, bandwidth_factor=bandwidth_factor)
    return normalized, labels


def frame_to_tiny_counted(
    frame_bgr: np.ndarray,
    table: ColorTable,
    *,
    filter: bool = True,  # noqa: A002 - the agreed API name
    half_resolution: bool = False,
    size: int = TINY_SIZE,
    min_pixels: int = MIN_GLOVE_PIXELS,
    bandwidth_factor: float = BANDWIDTH_FACTOR,
) -> tuple[NormalizedImage | None, np.ndarray, int]:
    """``frame_to_tiny`` and the number of glove (non-zero) labels, counted while classifying (the
    tracker's whole-frame glove share, ``MAX_GLOVE_FRACTION``, without another pass)."""
    _check_frame(frame_bgr)
    height, width = frame_bgr.shape[:2]
    work = frame_bgr
    if half_resolution:
        work = cv2.resize(frame_bgr, (max(1, width // 2), max(1, height // 2)), interpolation=cv2.INTER_AREA)
    if filter and not half_resolution:
        labels, glove = bilateral_classify(frame_bgr, table)  # the whole-frame filter's labels, filtering less
    else:
        if filter:
            work = cv2.bilateralFilter(work, BILATERAL_DIAMETER, BILATERAL_SIGMA_COLOR, BILATERAL_SIGMA_SPACE / 2.0)
        labels, glove = table.classify_counting(work)
    if half_resolution:
        labels = cv2.resize(labels, (width, height), interpolation=cv2.INTER_NEAREST)
        glove = int(np.count_nonzero(labels))
    normalized = normalize_labels(labels, size, min_pixels=min_pixels, bandwidth_factor=bandwidth_factor,
                                  robust=True)
    return normalized, labels, glove
