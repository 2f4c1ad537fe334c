"""Compiled kernels behind ``colorglove.runtime.normalize`` (issue 18: the exact fast path).

Each kernel does one job of the numpy/OpenCV implementation it replaced and
gives the *same* result, bit for bit: integer work is done in integers (any
order gives the same sums), and every floating-point value the output depends
on is computed with the same operations in the same order as before (the
docstrings say which).  tests/runtime/test_normalize_exact.py checks each one
against the old implementation, kept in tests/runtime/reference_normalize.py.

Kernels are compiled by numba on first use and cached beside this file
(``cache=True``); ``warm_up()`` compiles or loads them all with tiny inputs so
that cost stays out of the first tracked frame.  Coordinates: (row, col)
integer pixel indices of the array given, unless a docstring says otherwise.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Side of the tiles ``cv2.moments`` sums in integers before adding them up in
#: doubles (modules/imgproc/src/moments.cpp); emulated by ``mean_shift_window``.
_MOMENTS_TILE = 32
#: Labels including background (colorglove.runtime.normalize.N_LABELS; repeated
#: here so this module imports nothing of ours).
_N_LABELS = 11


# ---------------------------------------------------------------------------
# Colour table
# ---------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def classify_pixels(frame: np.ndarray, flat: np.ndarray, k: int, out: np.ndarray) -> int:
    """Label every pixel by table lookup: ``out[r, c] = flat[(b >> s) << 2k | (g >> s) << k | r >> s]``.

    frame: (H, W, 3) uint8 BGR; flat: (bins**3,) uint8, the table raveled in
    ``[b, g, r]`` order; k: bits kept per channel (bins = 2**k), s = 8 - k;
    out: (H, W) uint8, written.  The same index the old whole-array packing
    computed, one pixel at a time (no temporaries, no gather over the image).  Returns how many
    pixels got a non-zero label (``np.count_nonzero(out)``, counted on the way).
    """
    height, width = out.shape
    return classify_window(frame, 0, 0, flat, k, out, 0, height, 0, width)


@numba.njit(cache=True, nogil=True)
def classify_window(frame: np.ndarray, top: int, left: int, flat: np.ndarray, k: int, out: np.ndarray,
                    row0: int, row1: int, col0: int, col1: int) -> int:
    """``classify_pixels`` of one rectangle: out[row0:row1, col0:col1] = the labels of
    frame[top:top + row1 - row0, left:left + col1 - col0] (the same lookup); returns its glove count."""
    s = 8 - k
    glove = 0
    for row in range(row0, row1):
        fr = top + row - row0
        for col in range(col0, col1):
            fc = left + col - col0
            b = np.int64(frame[fr, fc, 0]) >> s
            g = np.int64(frame[fr, fc, 1]) >> s
            r = np.int64(frame[fr, fc, 2]) >> s
            label = flat[(b << (2 * k)) | (g << k) | r]
            out[row, col] = label
            glove += label != 0
    return glove


#: ``undecided_blocks`` counts glove cells in a box of the colour table modulo 2**16 (the prefix
#: counts are uint16: half the memory of int32, 0.55 MB at 64 bins); a count below the box's
#: volume is exact when the volume is below this, and larger boxes are simply kept (none of the
#: bench clips' background blocks has one: their boxes hold at most 4,096 cells).
_PREFIX_MODULUS = 1 << 16


def glove_cell_prefix(table: np.ndarray) -> np.ndarray:
    """(bins + 1,) * 3 uint16 prefix counts, modulo 2**16, of the table's glove (non-zero) cells:
    ``prefix[b, g, r]`` = how many cells ``[< b, < g, < r]`` are glove (``undecided_blocks``'s box test)."""
    bins = table.shape[0]
    prefix = np.zeros((bins + 1,) * 3, np.uint16)
    prefix[1:, 1:, 1:] = table > 0
    # Summed in uint16 itself, which wraps modulo 2**16 as the counts should (int64 temporaries of
    # 2.2 MB each stayed resident in the heap: +2 MB after 1,000 frames at 100k).
    for axis in range(3):
        np.cumsum(prefix, axis=axis, dtype=np.uint16, out=prefix)
    return prefix


#: Pixels along a row over which ``undecided_blocks`` takes each block's extremes: a block of
#: FILTER_WINDOW - 2 reach pixels grown by the filter's reach each side (8 + 2 + 2 for the 5-pixel
#: bilateral).  Fixed, so that the shifts of ``_extremes_of_12`` are constants (its step is inlined
#: with literal shifts): with a shift known only at run time the compiler leaves those loops scalar
#: (measured 12x slower).
FILTER_WINDOW = 12


@numba.njit(cache=True, nogil=True, inline="always")
def _extremes_step(low: np.ndarray, high: np.ndarray, low_out: np.ndarray, high_out: np.ndarray, shift: int) -> None:
    """low_out[j] = min(low[j], low[j + shift]), high_out[j] = max(high[j], high[j + shift]) for every j
    that fits.  Inlined (numba IR), so that a literal ``shift`` is a constant the compiler vectorizes with."""
    for j in range(low.shape[0] - shift):
        x, y = low[j], low[j + shift]
        low_out[j] = x if x < y else y
        x, y = high[j], high[j + shift]
        high_out[j] = x if x > y else y


@numba.njit(cache=True, nogil=True)
def _extremes_of_12(low: np.ndarray, high: np.ndarray, low_2: np.ndarray, high_2: np.ndarray) -> None:
    """In place: low[j] = min(low[j], low[j + 3], ..., low[j + 33]), the minimum of a channel over 12
    pixels of interleaved BGR bytes starting at byte j, and high[j] the maximum, for every j whose
    12 pixels fit.  By doubling (2, 4, 8 pixels, then two windows of 8 four pixels apart), each pass
    a straight loop between two buffers (low_2, high_2: scratch of the same length)."""
    _extremes_step(low, high, low_2, high_2, 3)
    _extremes_step(low_2, high_2, low, high, 6)
    _extremes_step(low, high, low_2, high_2, 12)
    _extremes_step(low_2, high_2, low, high, 12)


@numba.njit(cache=True, nogil=True)
def undecided_blocks(frame: np.ndarray, prefix: np.ndarray, k: int, reach: int, out: np.ndarray) -> int:
    """Mark the blocks of ``frame`` whose filtered pixels may be glove: out[i, j] = 0 where every pixel
    of block (i, j) (block = FILTER_WINDOW - 2 reach pixels square: rows i * block .. + block, columns
    alike) is background after any filter that makes each output channel a weighted mean of the
    input within ``reach`` pixels, else 1.

    frame: (H, W, 3) uint8 BGR; prefix: ``glove_cell_prefix`` of the colour table (2**k bins); out:
    (ceil(H / block), ceil(W / block)) uint8, written.  Returns how many blocks are marked.

    Why 0 is exact: a weighted mean with positive weights (OpenCV's bilateral filter: the centre
    weighs 1, every weight is > 0, the result is rounded to the nearest integer) lies within the
    per-channel min and max of the pixels it weighs, all within the block grown by ``reach`` and
    clipped to the image (the border OpenCV reflects repeats those pixels); so the filtered colour
    of every pixel of the block lies in that box, and the table's lookup of it is one of the cells
    of the quantized box.  When the prefix counts no glove cell there, each pixel's label is 0.
    Boxes of _PREFIX_MODULUS cells or more are kept without counting.
    """
    height, width, _ = frame.shape
    block = FILTER_WINDOW - 2 * reach
    s = 8 - k
    n_rows, n_cols = out.shape
    padded = (n_cols * block + 2 * reach) * 3  # a neutral border of ``reach`` pixels each side
    low = np.empty(padded, np.uint8)
    high = np.empty(padded, np.uint8)
    low_2 = np.empty(padded, np.uint8)
    high_2 = np.empty(padded, np.uint8)
    rows = frame.reshape(height, width * 3)
    n = width * 3
    low_row = low[reach * 3 : reach * 3 + n]
    high_row = high[reach * 3 : reach * 3 + n]
    marked = 0
    for i in range(n_rows):
        # The block row's column extremes over its rows grown by reach (vectorized along the row)...
        low[:] = 255
        high[:] = 0
        for row in range(max(i * block - reach, 0), min((i + 1) * block + reach, height)):
            line = rows[row]
            for j in range(n):
                v = line[j]
                low_row[j] = min(v, low_row[j])
                high_row[j] = max(v, high_row[j])
        # ...then along the row over each block's columns grown by reach.
        _extremes_of_12(low, high, low_2, high_2)
        for j in range(n_cols):
            p = j * block * 3  # block j's window starts reach pixels left of it: padded pixel j * block
            b0, b1 = np.int64(low[p]) >> s, (np.int64(high[p]) >> s) + 1
            g0, g1 = np.int64(low[p + 1]) >> s, (np.int64(high[p + 1]) >> s) + 1
            r0, r1 = np.int64(low[p + 2]) >> s, (np.int64(high[p + 2]) >> s) + 1
            keep = (b1 - b0) * (g1 - g0) * (r1 - r0) >= _PREFIX_MODULUS  # the count below may wrap
            if not keep:
                glove = (np.int64(prefix[b1, g1, r1]) - np.int64(prefix[b0, g1, r1]) - np.int64(prefix[b1, g0, r1])
                         - np.int64(prefix[b1, g1, r0]) + np.int64(prefix[b0, g0, r1]) + np.int64(prefix[b0, g1, r0])
                         + np.int64(prefix[b1, g0, r0]) - np.int64(prefix[b0, g0, r0]))
                keep = glove % _PREFIX_MODULUS > 0  # exact: the true count is below the modulus
            out[i, j] = 1 if keep else 0
            marked += keep
    return marked


@numba.njit(cache=True, nogil=True)
def undecided_rectangles(undecided: np.ndarray, block: int, band: int, gap: int, height: int, width: int):
    """Disjoint pixel rectangles covering every marked block of ``undecided`` (``undecided_blocks``):
    (n, 4) int64 rows (row0, row1, col0, col1), end exclusive, clipped to height x width.

    Bands of ``band`` block rows; in each, the runs of block columns holding a marked block, two
    runs closer than ``gap`` unmarked columns joined (each rectangle costs a call and a border).
    """
    n_rows, n_cols = undecided.shape
    out = np.empty((n_rows * n_cols, 4), np.int64)
    n = 0
    any_col = np.zeros(n_cols, np.bool_)
    for i0 in range(0, n_rows, band):
        i1 = min(i0 + band, n_rows)
        any_col[:] = False
        for i in range(i0, i1):
            for j in range(n_cols):
                if undecided[i, j]:
                    any_col[j] = True
        j = 0
        while j < n_cols:
            if not any_col[j]:
                j += 1
                continue
            j0 = j
            last = j
            while j < n_cols and j - last <= gap + 1:
                if any_col[j]:
                    last = j
                j += 1
            out[n, 0] = i0 * block
            out[n, 1] = min(i1 * block, height)
            out[n, 2] = j0 * block
            out[n, 3] = min((last + 1) * block, width)
            n += 1
            j = last + 1
    return out[:n]


# ---------------------------------------------------------------------------
# Tiny image
# ---------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def tiny_majority(labels: np.ndarray, row0: int, row1: int, col0: int, col1: int, xs: np.ndarray, ys: np.ndarray,
                  cell_area: float, out: np.ndarray) -> int:
    """Per-cell majority label by exact covered area (the body of ``normalize.tiny_image``).

    labels: (H, W) uint8; region = labels[row0:row1, col0:col1] (R, C) is the source window the
    crop touches (read in place).  Returns -1, or the first label above N_COLORS met, in which
    case ``out`` is not written (the caller raises).
    xs, ys: (size + 1,) float64 cell edges in region pixels, clipped to 0..C and 0..R.
    cell_area: area of one cell, source pixels squared (``(2 * half_size / size) ** 2``).
    out: (size, size) uint8, written: the label covering most of each cell, ties to the lower label.

    Why it equals the old version: that one built, per colour present, the
    integral image of a 0/255 mask (``cv2.integral``), interpolated it
    bilinearly at the cell corners, divided by 255, took corner differences,
    set background = cell_area - the colours' sum, rounded to 9 decimals and
    took the argmax.  The integral image is only ever read at the rows
    ``y0, y0 + 1`` and columns ``x0, x0 + 1`` around each corner, so this kernel
    counts each colour's pixels into the bands between those rows and columns
    (one increment per pixel) and cumulates the bands: the same integers at
    the same places.  The floating-point steps after it are the old ones, in
    the old order (``np.round(x, 9)`` is ``rint(x * 1e9) / 1e9``; numpy sums
    the colour axis one colour after the other).
    """
    region = labels[row0:row1, col0:col1]
    rows, cols = region.shape
    n = xs.shape[0]
    size = n - 1
    # Integral-image positions read at each corner, as in the old _interp_integrals (tests/runtime/reference_normalize.py).
    y0 = np.empty(n, np.int64)
    y1 = np.empty(n, np.int64)
    x0 = np.empty(n, np.int64)
    x1 = np.empty(n, np.int64)
    fy = np.empty(n)
    fx = np.empty(n)
    for i in range(n):
        y0[i] = min(int(math.floor(ys[i])), max(rows - 1, 0))
        y1[i] = min(y0[i] + 1, rows)
        fy[i] = ys[i] - y0[i]
        x0[i] = min(int(math.floor(xs[i])), max(cols - 1, 0))
        x1[i] = min(x0[i] + 1, cols)
        fx[i] = xs[i] - x0[i]
    # Bands: row_band[r] = how many needed integral rows are <= r, so pixel row r
    # counts towards integral row Y (pixels above Y) iff band(r) < index of Y.
    need_r = np.zeros(rows + 1, np.bool_)
    need_c = np.zeros(cols + 1, np.bool_)
    for i in range(n):
        need_r[y0[i]] = True
        need_r[y1[i]] = True
        need_c[x0[i]] = True
        need_c[x1[i]] = True
    row_index = np.empty(rows + 1, np.int64)  # integral row -> its band index
    row_band = np.empty(rows, np.int64)  # pixel row -> first band it counts in
    n_rb = 0
    for r in range(rows + 1):
        if need_r[r]:
            row_index[r] = n_rb
            n_rb += 1
        if r < rows:
            row_band[r] = n_rb
    col_index = np.empty(cols + 1, np.int64)
    col_band = np.empty(cols, np.int64)
    n_cb = 0
    for c in range(cols + 1):
        if need_c[c]:
            col_index[c] = n_cb
            n_cb += 1
        if c < cols:
            col_band[c] = n_cb
    # counts[label, i, j]: pixels of that label counting towards needed row i and column j.
    # int32: a count is at most the window's pixels; half the memory to clear and cumulate.
    counts = np.zeros((_N_LABELS, n_rb + 1, n_cb + 1), np.int32)
    present = np.zeros(_N_LABELS, np.bool_)
    for r in range(rows):
        rb = row_band[r]
        for c in range(cols):
            label = region[r, c]
            if label >= _N_LABELS:
                return label
            present[label] = True
            counts[label, rb, col_band[c]] += 1
    for label in range(1, _N_LABELS):
        if not present[label]:
            continue
        for i in range(n_rb + 1):
            for j in range(1, n_cb + 1):
                counts[label, i, j] += counts[label, i, j - 1]
        for i in range(1, n_rb + 1):
            for j in range(n_cb + 1):
                counts[label, i, j] += counts[label, i - 1, j]
    corners = np.zeros((n, n))
    mass = np.zeros((_N_LABELS, size, size))
    for label in range(1, _N_LABELS):
        if not present[label]:
            continue  # the old version left absent colours at exactly 0
        for i in range(n):
            ra, rb = row_index[y0[i]], row_index[y1[i]]
            wa, wb = 1.0 - fy[i], fy[i]
            for j in range(n):
                ca, cb = col_index[x0[j]], col_index[x1[j]]
                # 255 * count: the old integral was of a 0/255 mask (int32, exact).
                a0 = np.float64(255 * np.int64(counts[label, ra, ca])) * wa + np.float64(255 * np.int64(counts[label, rb, ca])) * wb
                a1 = np.float64(255 * np.int64(counts[label, ra, cb])) * wa + np.float64(255 * np.int64(counts[label, rb, cb])) * wb
                corners[i, j] = (a0 * (1.0 - fx[j]) + a1 * fx[j]) / 255.0
        for i in range(size):
            for j in range(size):
                mass[label, i, j] = corners[i + 1, j + 1] - corners[i, j + 1] - corners[i + 1, j] + corners[i, j]
    for i in range(size):
        for j in range(size):
            total = 0.0
            for label in range(1, _N_LABELS):
                total += mass[label, i, j]
            mass[0, i, j] = cell_area - total
            best, best_value = 0, np.rint(mass[0, i, j] * 1e9) / 1e9
            for label in range(1, _N_LABELS):
                value = np.rint(mass[label, i, j] * 1e9) / 1e9
                if value > best_value:
                    best, best_value = label, value
            out[i, j] = best
    return -1


# ---------------------------------------------------------------------------
# Patch blobs
# ---------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def _find_root(parent: np.ndarray, p: int) -> int:
    """Root of pixel ``p``'s set, halving the path on the way (union-find)."""
    while parent[p] != p:
        parent[p] = parent[parent[p]]
        p = parent[p]
    return p


@numba.njit(cache=True, nogil=True)
def _union_8_connected(region: np.ndarray, max_label: int, parent: np.ndarray) -> None:
    """Union-find forest of the 8-connected one-label components of ``region``'s pixels labelled 1..max_label.

    region: (R, C) uint8; parent: (R * C,) int64, written (pixel r * C + c).  Each such pixel is
    joined to its earlier neighbours W, NW, N, NE of the same label, the smaller root kept; other
    pixels stay their own roots.  The one labelling loop of ``label_components`` and
    ``large_regions`` (read roots with ``_find_root``).
    """
    rows, cols = region.shape
    for r in range(rows):
        for c in range(cols):
            p = r * cols + c
            parent[p] = p
            label = region[r, c]
            if label == 0 or label > max_label:
                continue
            if c > 0 and region[r, c - 1] == label:
                a, b = _find_root(parent, p), _find_root(parent, p - 1)
                if a != b:
                    parent[max(a, b)] = min(a, b)
            if r > 0:
                for dc in (-1, 0, 1):
                    cc = c + dc
                    if 0 <= cc < cols and region[r - 1, cc] == label:
                        a, b = _find_root(parent, p), _find_root(parent, p - cols + dc)
                        if a != b:
                            parent[max(a, b)] = min(a, b)


@numba.njit(cache=True, nogil=True)
def label_components(region: np.ndarray, min_pixels: int):
    """8-connected components of every glove colour at once, with their statistics.

    region: (R, C) uint8 labels; a component is a maximal 8-connected set of
        pixels of one non-zero label.
    min_pixels: components with fewer pixels are not returned.
    Returns (color, area, sum_col, sum_row, order), each (n,) int64: per
        component its label, pixel count, sums of the column and row indices
        (region pixels, integers, exact), and the key OpenCV numbers it by.

    Equal to one ``cv2.connectedComponentsWithStats(region == colour,
    connectivity=8)`` per colour: the same pixel sets (a union-find over the
    four earlier neighbours W, NW, N, NE of the same label); OpenCV's centroid
    is exactly ``double(sum) / double(area)`` of these sums; and its label
    numbers follow the first 2x2 block of each component in block-raster
    order (its default algorithm, Spaghetti, labels 2x2 blocks; checked on
    random masks in tests/runtime/test_normalize_exact.py), which is the order
    ``order`` encodes, so ties in area break as they did.
    """
    rows, cols = region.shape
    n = rows * cols
    parent = np.empty(n, np.int64)
    _union_8_connected(region, 255, parent)
    index = np.full(n, -1, np.int64)  # root pixel -> component number
    color = np.empty(n, np.int64)
    area = np.empty(n, np.int64)
    sum_col = np.empty(n, np.int64)
    sum_row = np.empty(n, np.int64)
    order = np.empty(n, np.int64)
    block_cols = (cols + 1) // 2
    count = 0
    for r in range(rows):
        for c in range(cols):
            if region[r, c] == 0:
                continue
            root = _find_root(parent, r * cols + c)
            k = index[root]
            if k < 0:
                k = count
                index[root] = k
                count += 1
                color[k] = region[r, c]
                area[k] = 0
                sum_col[k] = 0
                sum_row[k] = 0
                order[k] = (r // 2) * block_cols + c // 2
            area[k] += 1
            sum_col[k] += c
            sum_row[k] += r
            key = (r // 2) * block_cols + c // 2
            if key < order[k]:
                order[k] = key
    keep = area[:count] >= min_pixels
    return color[:count][keep], area[:count][keep], sum_col[:count][keep], sum_row[:count][keep], order[:count][keep]


@numba.njit(cache=True, nogil=True)
def _runs(region: np.ndarray):
    """The horizontal runs of ``region`` (maximal stretches of one non-zero label in a row), in raster
    order: (run_row, run_x0, run_x1, run_label, row_start), each run's row, first and last column
    and label, and row_start (rows + 1,), where row r's runs begin.

    One pass into arrays of a usual size (8 runs a row); an image with more (adjacent pixels of two
    colours are two runs: up to one run per pixel) is passed again with room for one per pixel.
    (Growing the arrays inside the pass instead made every pixel's step 10x slower.)"""
    rows, cols = region.shape
    row_start = np.empty(rows + 1, np.int64)
    capacity = 8 * rows + 64
    while True:
        run_row = np.empty(capacity, np.int64)
        run_x0 = np.empty(capacity, np.int64)
        run_x1 = np.empty(capacity, np.int64)
        run_label = np.empty(capacity, np.int64)
        n = _fill_runs(region, run_row, run_x0, run_x1, run_label, row_start)
        if n >= 0:
            return run_row[:n], run_x0[:n], run_x1[:n], run_label[:n], row_start
        capacity = rows * cols


@numba.njit(cache=True, nogil=True)
def _fill_runs(region, run_row, run_x0, run_x1, run_label, row_start) -> int:
    """``_runs``'s pass: writes the runs and row_start, returns how many, or -1 when they do not fit."""
    rows, cols = region.shape
    capacity = run_row.shape[0]
    n = 0
    for r in range(rows):
        row_start[r] = n
        c = 0
        while c < cols:
            label = region[r, c]
            if label == 0:
                c += 1
                continue
            x0 = c
            while c + 1 < cols and region[r, c + 1] == label:
                c += 1
            if n == capacity:
                return -1
            run_row[n] = r
            run_x0[n] = x0
            run_x1[n] = c
            run_label[n] = label
            n += 1
            c += 1
    row_start[rows] = n
    return n


@numba.njit(cache=True, nogil=True)
def _run_components(run_row, run_x0, run_x1, run_label, row_start, row0: int, col0: int, block_cols: int,
                    min_pixels: int):
    """``label_runs``'s components of the runs ``_runs`` found, with rows, columns and 2x2-block keys
    counted from (row0, col0) (the corner of the box they are reported in; ``block_cols`` blocks a row)."""
    n = run_row.shape[0]
    rows = row_start.shape[0] - 1
    parent = np.empty(n, np.int64)
    for i in range(n):
        parent[i] = i
    for r in range(1, rows):
        j0 = row_start[r - 1]
        j1 = row_start[r]
        for i in range(row_start[r], row_start[r + 1]):
            a0 = run_x0[i] - 1
            a1 = run_x1[i] + 1
            while j0 < j1 and run_x1[j0] < a0:  # runs above ending left of this one's reach
                j0 += 1
            j = j0
            while j < j1 and run_x0[j] <= a1:
                if run_label[j] == run_label[i]:
                    a, b = _find_root(parent, i), _find_root(parent, j)
                    if a != b:
                        parent[max(a, b)] = min(a, b)
                j += 1
    index = np.full(n, -1, np.int64)
    count = 0
    for i in range(n):
        if _find_root(parent, i) == i:
            index[i] = count
            count += 1
    color = np.empty(count, np.int64)
    area = np.zeros(count, np.int64)
    sum_col = np.zeros(count, np.int64)
    sum_row = np.zeros(count, np.int64)
    order = np.full(count, np.iinfo(np.int64).max, np.int64)
    for i in range(n):
        k = index[_find_root(parent, i)]
        length = run_x1[i] - run_x0[i] + 1
        x0, x1, row = run_x0[i] - col0, run_x1[i] - col0, run_row[i] - row0
        color[k] = run_label[i]
        area[k] += length
        sum_col[k] += (x0 + x1) * length // 2
        sum_row[k] += row * length
        key = (row // 2) * block_cols + x0 // 2
        if key < order[k]:
            order[k] = key
    keep = area >= min_pixels
    return color[keep], area[keep], sum_col[keep], sum_row[keep], order[keep]


@numba.njit(cache=True, nogil=True)
def label_runs(region: np.ndarray, min_pixels: int):
    """``label_components`` by horizontal runs: the same components with the same statistics (and the
    same ``order`` keys), in another sequence (``color_blobs`` sorts them by key anyway).

    A component is a set of runs (maximal horizontal stretches of one label in a row); two runs of
    one label in consecutive rows are 8-connected when their column ranges overlap once widened by
    one.  Union-find over runs instead of pixels (a tenth as many nodes on glove images), with each
    run's area, column sum (an arithmetic series), row sum and smallest 2x2-block key (its first
    pixel's) accumulated per component: integers, so equal to the pixel sums.
    """
    run_row, run_x0, run_x1, run_label, row_start = _runs(region)
    return _run_components(run_row, run_x0, run_x1, run_label, row_start, 0, 0, (region.shape[1] + 1) // 2,
                           min_pixels)


@numba.njit(cache=True, nogil=True)
def glove_box_runs(labels: np.ndarray, min_pixels: int):
    """``label_runs`` of the bounding box of ``labels``'s non-zero pixels: (row0, col0, color, area,
    sum_col, sum_row, order), the box's top-left corner first (-1, -1 and empty arrays when every
    pixel is 0); sums and keys in box coordinates, as when the box is cut out and labelled.

    The runs of the whole of ``labels`` are the box's (no non-zero pixel lies outside it), found in
    one pass; the box is read off them, and the statistics counted from its corner."""
    run_row, run_x0, run_x1, run_label, row_start = _runs(labels)
    if run_row.shape[0] == 0:
        empty = np.zeros(0, np.int64)
        return -1, -1, empty, empty, empty, empty, empty
    row0 = run_row[0]
    col0, col1 = run_x0.min(), run_x1.max()
    color, area, sum_col, sum_row, order = _run_components(run_row, run_x0, run_x1, run_label, row_start, row0, col0,
                                                           (col1 - col0 + 2) // 2, min_pixels)
    return row0, col0, color, area, sum_col, sum_row, order


# ---------------------------------------------------------------------------
# Mean-shift crop
# ---------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def _rect_sum(integral: np.ndarray, top: int, left: int, r0: int, r1: int, c0: int, c1: int) -> int:
    """Sum over rows r0..r1-1, columns c0..c1-1 (image pixels) of the image ``integral`` integrates.

    integral: (h + 1, w + 1) int64 integral image of the rectangle whose
    top-left pixel is (top, left); outside it the image is zero.
    """
    h, w = integral.shape[0] - 1, integral.shape[1] - 1
    r0, r1 = max(r0 - top, 0), min(r1 - top, h)
    c0, c1 = max(c0 - left, 0), min(c1 - left, w)
    if r1 <= r0 or c1 <= c0:
        return 0
    return integral[r1, c1] - integral[r0, c1] - integral[r1, c0] + integral[r0, c0]


@numba.njit(cache=True, nogil=True)
def _glove_integrals(labels: np.ndarray, mask: np.ndarray, use_mask: bool, scale: int):
    """Integral images of the glove pixels' powers of x and y over the box that can hold them.

    A pixel counts when ``labels[row, col] > 0`` and (with ``use_mask``)
    ``mask[row // scale, col // scale] > 0``: the old ``labels * mask`` with
    the small mask replicated to full size, never built.  Returns (top, left,
    s0, s_x, s_xx, s_y, s_yy): the box's top-left pixel and five (h+1, w+1)
    int64 integral images of 1, col, col**2, row, row**2 (image indices).
    """
    height, width = labels.shape
    top, bottom, left, right = 0, height, 0, width
    if use_mask:  # the box of the mask's blocks (the old masked image is zero elsewhere)
        top, bottom, left, right = height, 0, width, 0
        for i in range(mask.shape[0]):
            for j in range(mask.shape[1]):
                if mask[i, j]:
                    top = min(top, i * scale)
                    bottom = max(bottom, min((i + 1) * scale, height))
                    left = min(left, j * scale)
                    right = max(right, min((j + 1) * scale, width))
        if bottom <= top:
            top, bottom, left, right = 0, 0, 0, 0
    h, w = bottom - top, right - left
    s0 = np.empty((h + 1, w + 1), np.int64)
    s_x = np.empty((h + 1, w + 1), np.int64)
    s_xx = np.empty((h + 1, w + 1), np.int64)
    s_y = np.empty((h + 1, w + 1), np.int64)
    s_yy = np.empty((h + 1, w + 1), np.int64)
    s0[0, :] = 0
    s_x[0, :] = 0
    s_xx[0, :] = 0
    s_y[0, :] = 0
    s_yy[0, :] = 0
    # Per row: the mask's blocks spread over the columns once per block row (no division per
    # pixel), the three row prefix sums in one serial pass, then the five integral rows added to
    # the row above in straight loops the compiler vectorizes.  The same integers as summing pixel
    # by pixel (integer sums in any order).
    selected = np.ones(w, np.int64)
    c0 = np.empty(w, np.int64)
    c_x = np.empty(w, np.int64)
    c_xx = np.empty(w, np.int64)
    mask_row = -1
    for i in range(h):
        row = top + i
        if use_mask and row // scale != mask_row:
            mask_row = row // scale
            for j in range(w):
                selected[j] = 1 if mask[mask_row, (left + j) // scale] > 0 else 0
        a0 = a_x = a_xx = 0
        for j in range(w):
            col = np.int64(left + j)
            g = selected[j] if labels[row, left + j] > 0 else 0
            a0 += g
            a_x += g * col
            a_xx += g * (col * col)
            c0[j] = a0
            c_x[j] = a_x
            c_xx[j] = a_xx
        s0[i + 1, 0] = 0
        s_x[i + 1, 0] = 0
        s_xx[i + 1, 0] = 0
        s_y[i + 1, 0] = 0
        s_yy[i + 1, 0] = 0
        r1 = np.int64(row)
        r2 = r1 * r1
        for j in range(w):
            s0[i + 1, j + 1] = s0[i, j + 1] + c0[j]
            s_x[i + 1, j + 1] = s_x[i, j + 1] + c_x[j]
            s_xx[i + 1, j + 1] = s_xx[i, j + 1] + c_xx[j]
            s_y[i + 1, j + 1] = s_y[i, j + 1] + c0[j] * r1
            s_yy[i + 1, j + 1] = s_yy[i, j + 1] + c0[j] * r2
    return top, left, s0, s_x, s_xx, s_y, s_yy


@numba.njit(cache=True, nogil=True)
def _window_moments(top, left, s0, s_x, s_xx, s_y, s_yy, row0, row1, col0, col1):
    """``cv2.moments(window, binaryImage=True)``'s m00, m10, m01, mu20, mu02, reproduced bit for bit.

    The window is rows row0..row1-1, columns col0..col1-1 of the glove image
    the integrals describe.  OpenCV sums each 32x32 tile of the window (from
    its top-left corner) in integers, of 0/255 pixels, scales the tile's sums
    by 1/255 in doubles and adds the tiles up in raster order with moments
    shifted by the tile's offset (modules/imgproc/src/moments.cpp, ``moments``
    and ``completeMomentState``).  This does exactly that, with each tile's
    integer sums from the integral images instead of a pass over its pixels
    (tiles without glove pixels add exact zeros, so they are skipped).
    """
    s = 1.0 / 255
    m00 = m10 = m01 = m20 = m02 = 0.0
    for ty in range(row0, row1, _MOMENTS_TILE):
        ty1 = min(ty + _MOMENTS_TILE, row1)
        for tx in range(col0, col1, _MOMENTS_TILE):
            tx1 = min(tx + _MOMENTS_TILE, col1)
            n = _rect_sum(s0, top, left, ty, ty1, tx, tx1)
            if n == 0:
                continue
            sx = _rect_sum(s_x, top, left, ty, ty1, tx, tx1)
            sxx = _rect_sum(s_xx, top, left, ty, ty1, tx, tx1)
            sy = _rect_sum(s_y, top, left, ty, ty1, tx, tx1)
            syy = _rect_sum(s_yy, top, left, ty, ty1, tx, tx1)
            # The tile's own moments (coordinates from its corner), as OpenCV's tile function returns them.
            mom0 = np.float64(255 * n) * s
            mom1 = np.float64(255 * (sx - tx * n)) * s
            mom2 = np.float64(255 * (sy - ty * n)) * s
            mom3 = np.float64(255 * (sxx - 2 * tx * sx + tx * tx * n)) * s
            mom5 = np.float64(255 * (syy - 2 * ty * sy + ty * ty * n)) * s
            x = np.float64(tx - col0)
            y = np.float64(ty - row0)
            xm = x * mom0
            ym = y * mom0
            m00 += mom0
            m10 += mom1 + xm
            m01 += mom2 + ym
            m20 += mom3 + x * (mom1 * 2 + xm)
            m02 += mom5 + y * (mom2 * 2 + ym)
    cx = cy = 0.0
    if abs(m00) > 2.220446049250313e-16:  # DBL_EPSILON
        inv_m00 = 1.0 / m00
        cx = m10 * inv_m00
        cy = m01 * inv_m00
    return m00, m10, m01, m20 - m10 * cx, m02 - m01 * cy


@numba.njit(cache=True, nogil=True)
def mean_shift(labels, mask, use_mask, scale, cx, cy, half, min_pixels, bandwidth_factor, max_iter, tol,
               max_half, use_max_half, min_half):
    """The loop of ``normalize.mean_shift_crop``, on the glove pixels ``_glove_integrals`` selects.

    labels: (H, W) uint8; mask: (ceil(H/scale), ceil(W/scale)) uint8, used
    when ``use_mask``; cx, cy, half: the start window (continuous pixels);
    the other arguments as ``mean_shift_crop``'s (``use_max_half`` says
    whether ``max_half`` applies).  Returns (found, cx, cy, half).

    The iteration is the old one line by line (window bounds, the tests that
    give "no hand", the new centre ``m10 / m00 + col0 + 0.5``, the half side
    ``bandwidth_factor * sqrt(max(mu20, mu02) / m00)``, convergence), with
    ``cv2.moments`` replaced by ``_window_moments``, which gives its values.
    """
    height, width = labels.shape
    top, left, s0, s_x, s_xx, s_y, s_yy = _glove_integrals(labels, mask, use_mask, scale)
    total = s0[-1, -1]
    need = max(1, min_pixels)
    if total < need:
        return False, cx, cy, half
    for _ in range(max_iter):
        col0 = max(0, int(math.ceil(cx - half - 0.5)))
        col1 = min(width, int(math.floor(cx + half - 0.5)) + 1)
        row0 = max(0, int(math.ceil(cy - half - 0.5)))
        row1 = min(height, int(math.floor(cy + half - 0.5)) + 1)
        if col1 <= col0 or row1 <= row0:
            return False, cx, cy, half
        count, m10, m01, mu20, mu02 = _window_moments(top, left, s0, s_x, s_xx, s_y, s_yy, row0, row1, col0, col1)
        if count < need:
            return False, cx, cy, half
        new_cx = m10 / count + col0 + 0.5
        new_cy = m01 / count + row0 + 0.5
        spread = np.sqrt((mu02 if mu02 > mu20 else mu20) / count)
        new_half = bandwidth_factor * spread
        if use_max_half and max_half < new_half:
            new_half = max_half
        if not new_half >= min_half:
            return False, cx, cy, half
        moved = max(abs(new_cx - cx), abs(new_cy - cy), abs(new_half - half))
        cx, cy, half = new_cx, new_cy, new_half
        if moved < tol:
            break
    return True, cx, cy, half


# ---------------------------------------------------------------------------
# Clutter rejection (robust crop)
# ---------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def many_coloured(small: np.ndarray, window: int, min_colors: int, out: np.ndarray) -> None:
    """Mark glove pixels with at least ``min_colors`` glove colours within a ``window`` square around them.

    small: (h, w) uint8 labels; window: odd side, pixels; out: (h, w) uint8, written 0/1.
    Equal to the old per-colour ``cv2.boxFilter(small == c, (window, window),
    normalize=False) > 0`` count: a colour is "near" when any pixel of it lies
    in the window clipped to the image (OpenCV's reflected border only
    repeats pixels that are in the clipped window already).  The set of colours in each
    window is the OR of one bit per colour (labels above N_COLORS were never counted), taken
    along the rows and then along the columns (an OR over a rectangle is separable) over
    zero-padded copies, so that every pass is a straight loop the compiler vectorizes; the count
    is read only at glove pixels, the only ones the result keeps.
    """
    h, w = small.shape
    r = window // 2
    bits = np.zeros((h, w + 2 * r), np.uint16)  # one bit per colour, r zero columns each side
    for y in range(h):
        for x in range(w):
            v = small[y, x]
            bits[y, x + r] = (np.uint16(1) << np.uint16(v)) if 1 <= v < _N_LABELS else np.uint16(0)
    across = np.zeros((h + 2 * r, w), np.uint16)  # the rows' window ORs, r zero rows above and below
    for y in range(h):
        for d in range(2 * r + 1):
            for x in range(w):
                across[y + r, x] |= bits[y, x + d]
    near = np.zeros(w, np.uint16)
    for y in range(h):
        near[:] = 0
        for d in range(2 * r + 1):
            for x in range(w):
                near[x] |= across[y + d, x]
        for x in range(w):
            out[y, x] = 0
            if small[y, x] == 0:
                continue
            b = np.int64(near[x]) >> 1  # bit 0 is never set: background is not a colour
            c = 0
            while b:
                c += b & 1
                b >>= 1
            out[y, x] = 1 if c >= min_colors else 0


@numba.njit(cache=True, nogil=True)
def large_regions(small: np.ndarray, max_area: float, out: np.ndarray) -> None:
    """out[y, x] = 1 where the pixel's one-coloured 8-connected region (labels 1..N_COLORS) has more
    than ``max_area`` pixels, else 0 (the body of ``normalize._large_one_coloured``).

    small: (h, w) uint8 labels; out: (h, w) uint8, written.  The same pixel sets as one
    ``cv2.connectedComponentsWithStats(small == c, connectivity=8)`` per colour (a union-find
    over the earlier neighbours W, NW, N, NE of the same label, as ``label_components``); only
    areas are compared, so the components' numbering plays no part.
    """
    rows, cols = small.shape
    n = rows * cols
    parent = np.empty(n, np.int64)
    _union_8_connected(small, _N_LABELS - 1, parent)
    area = np.zeros(n, np.int64)
    for r in range(rows):
        for c in range(cols):
            label = small[r, c]
            if label != 0 and label < _N_LABELS:
                area[_find_root(parent, r * cols + c)] += 1
    for r in range(rows):
        for c in range(cols):
            label = small[r, c]
            big = label != 0 and label < _N_LABELS and area[_find_root(parent, r * cols + c)] > max_area
            out[r, c] = 1 if big else 0


@numba.njit(cache=True, nogil=True)
def hand_region(regions: np.ndarray, n_regions: int, multi: np.ndarray, small: np.ndarray, core: np.ndarray):
    """The hand's region of ``normalize.robust_crop`` and its many-coloured core, in one pass.

    regions: (h, w) int32 labels of ``cv2.connectedComponents`` (n_regions of them, 0 the
    background); multi, small: (h, w) uint8.  Returns (hand, glove pixels of small in it): hand
    is the region holding the most pixels with multi > 0, ties to the lowest label (as
    ``np.argmax`` of the old ``np.bincount`` votes), or -1 when there is none (no region, or no
    votes).  core: (h, w) uint8, written (multi > 0 inside the hand) when hand >= 0.
    """
    h, w = regions.shape
    votes = np.zeros(max(n_regions, 1), np.int64)
    for y in range(h):
        for x in range(w):
            if multi[y, x] > 0:
                votes[regions[y, x]] += 1
    votes[0] = 0
    hand = 0
    for r in range(1, n_regions):
        if votes[r] > votes[hand]:
            hand = r
    if n_regions <= 1 or votes[hand] == 0:
        return -1, 0, 0, 0, 0, 0
    glove = 0
    row0, row1, col0, col1 = h, 0, w, 0
    for y in range(h):
        for x in range(w):
            inside = regions[y, x] == hand
            is_core = inside and multi[y, x] > 0
            core[y, x] = 1 if is_core else 0
            if is_core:
                row0 = min(row0, y)
                row1 = max(row1, y + 1)
                col0 = min(col0, x)
                col1 = max(col1, x + 1)
            if inside and small[y, x] > 0:
                glove += 1
    return hand, glove, row0, row1, col0, col1


@numba.njit(cache=True, nogil=True)
def keep_mask(regions: np.ndarray, hand: int, near: np.ndarray, large: np.ndarray, out: np.ndarray) -> None:
    """out = 1 where the pixel is in region ``hand``, ``near`` and not ``large`` (all (h, w)), else 0:
    ``robust_crop``'s pixels for the final mean-shift."""
    h, w = regions.shape
    for y in range(h):
        for x in range(w):
            out[y, x] = 1 if regions[y, x] == hand and near[y, x] and not large[y, x] else 0


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel a frame uses, with tiny inputs: call once at
    start-up.  ``label_components`` and ``label_runs``, which only the tests use (as references), are
    left to load when called: each kernel loaded costs resident memory (issue 18's 300 MB).

    ``colorglove.runtime.normalize`` passes C-contiguous arrays and the same
    scalar types every time, so each kernel has the one signature compiled here.
    """
    labels = np.zeros((8, 8), np.uint8)
    labels[2:6, 2:6] = 1
    classify_pixels(np.zeros((2, 2, 3), np.uint8), np.zeros(8, np.uint8), 1, np.empty((2, 2), np.uint8))
    classify_window(np.zeros((2, 2, 3), np.uint8), 0, 0, np.zeros(8, np.uint8), 1, np.empty((2, 2), np.uint8), 0, 2, 0, 2)
    blocks = np.empty((1, 1), np.uint8)
    undecided_blocks(np.zeros((2, 2, 3), np.uint8), np.zeros((3, 3, 3), np.uint16), 1, 2, blocks)
    undecided_rectangles(blocks, 8, 4, 1, 2, 2)
    tiny_majority(labels, 0, 8, 0, 8, np.linspace(0.0, 8.0, 3), np.linspace(0.0, 8.0, 3), 16.0, np.empty((2, 2), np.uint8))
    glove_box_runs(labels, 1)
    mask = np.ones((2, 2), np.uint8)
    mean_shift(labels, mask, True, 4, 4.0, 4.0, 4.0, 1, 2.75, 5, 1e-3, 10.0, True, 1.0)
    many_coloured(labels, 3, 1, np.empty((8, 8), np.uint8))
    large_regions(labels, 3.0, np.empty((8, 8), np.uint8))
    regions = np.zeros((8, 8), np.int32)
    hand_region(regions, 1, labels, labels, np.empty((8, 8), np.uint8))
    keep_mask(regions, 0, np.zeros((8, 8), np.bool_), np.zeros((8, 8), np.uint8), np.empty((8, 8), np.uint8))
