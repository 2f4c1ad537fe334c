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
def classify_pixels(frame: np.ndarray, flat: np.ndarray, k: int, out: np.ndarray) -> None:
    """Label every pixel by table lookup: ``out[r, c] = flat[(b >> s) << 2k | (g >> s) << k | r >> s]``.

    frame: (H, W, 3) uint8 BGR; flat: (bins**3,) uint8, the table raveled in
    ``[b, g, r]`` order; k: bits kept per channel (bins = 2**k), s = 8 - k;
    out: (H, W) uint8, written.  The same index the old whole-array packing
    computed, one pixel at a time (no temporaries, no gather over the image).
    """
    s = 8 - k
    height, width = out.shape
    for row in range(height):
        for col in range(width):
            b = np.int64(frame[row, col, 0]) >> s
            g = np.int64(frame[row, col, 1]) >> s
            r = np.int64(frame[row, col, 2]) >> s
            out[row, col] = flat[(b << (2 * k)) | (g << k) | r]
