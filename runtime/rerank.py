"""The re-rank's store: every database entry's glove pixels as row runs (``rerank.h5``).

The exact re-rank (``colorglove.runtime.distance``, docs/method.md section 4) needs, for a
candidate ``b`` of the Hamming shortlist, two sums over glove pixels:

* ``b -> query``: the query's exact squared DT at every glove pixel of ``b``.  Only ``b``'s
  pixels and labels are needed.
* ``query -> b``: ``b``'s stored DT at every glove pixel of the query.  The stored value is
  ``quantize_dt`` of the exact squared distance from the pixel to the nearest pixel of the
  same colour in ``b`` (clipped at ``MISSING_SQ``; a missing colour costs ``MISSING_SQ``).
  That nearest pixel can be found from ``b``'s pixels directly, and the stored code is a
  function of the integer squared distance alone (``_STORED_SQ``), so no DT is needed.

So the store holds, per entry and colour, the horizontal runs of glove pixels (row ``y``,
columns ``x0..x1`` inclusive, tiny-image pixels): a pixel's squared distance to a run is
``(y - ry)^2 + max(0, rx0 - x, x - rx1)^2``, and the ``b -> query`` sum over a run is a
difference of the query DT's row prefix sums.  About 3 bytes per run, some 30 MB at 100,000
entries, against the 1.6 GB of ``features.h5`` that the runtime no longer reads.

Exactness: every term of both sums is the same float32 value the DT-store kernel
(``distance._distance_kernel``) adds, and the sums are exact in float64 whatever their
order (terms are multiples of 2^-29 below 1600, at most 1600 of them: under 2^51), so
every distance is bit-identical to ``distances_to`` against ``quantize_dt`` DTs (or, with
``stored="exact"``, against uint16 squared DTs).
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from colorglove.runtime import artifacts as art
from colorglove.runtime.distance import (
    DEQUANT_LUT,
    MISSING_SQ,
    N_COLORS,
    TINY_SIZE,
    TinyImageError,
    check_dt,
    check_tiny,
    quantize_dt,
)

#: integer squared distance d2 (0..MISSING_SQ) -> the squared distance the ``features`` stage's
#: uint8 code of it stands for (float32, pixels^2): ``DEQUANT_LUT[quantize_dt(d2)]``.
_STORED_SQ = DEQUANT_LUT[quantize_dt(np.arange(MISSING_SQ + 1, dtype=np.uint16))]
_STORED_SQ.setflags(write=False)
#: the same for uint16 exact squared DTs (the form ``squared_distance_transforms`` returns).
_EXACT_SQ = np.arange(MISSING_SQ + 1, dtype=np.float32)
_EXACT_SQ.setflags(write=False)
STORED_FORMS = {"quantized": _STORED_SQ, "exact": _EXACT_SQ}
#: the query's pixels of one colour are padded to a multiple of this many (one 256-bit vector of
#: float32), so that the compiled inner loop has no scalar remainder
_LANES = 8
#: row of the padding pixels: (100 - 39)^2 > MISSING_SQ
_PAD_ROW = 100


#: the artifact schema of the store's file
SCHEMA = "colorglove.rerank"


class RerankStoreError(TinyImageError):
    """Run arrays that are not a valid re-rank store."""


# --------------------------------------------------------------------------- building


@numba.njit(cache=True)
def _count_runs(tiny, counts):
    """counts[i, c - 1] = number of horizontal runs of colour c in tiny[i] ((N, 40, 40) uint8)."""
    n, s = tiny.shape[0], tiny.shape[1]
    for i in range(n):
        for y in range(s):
            prev = 0
            for x in range(s):
                lab = tiny[i, y, x]
                if lab != 0 and lab != prev:
                    counts[i, lab - 1] += 1
                prev = lab


@numba.njit(cache=True)
def _fill_runs(tiny, offsets, runs):
    """Write every run (y, x0, x1) at its entry's and colour's slot, rows in order."""
    n, s = tiny.shape[0], tiny.shape[1]
    cursor = np.empty(N_COLORS, np.int64)
    for i in range(n):
        for c in range(N_COLORS):
            cursor[c] = offsets[i * N_COLORS + c]
        for y in range(s):
            x = 0
            while x < s:
                lab = tiny[i, y, x]
                if lab == 0:
                    x += 1
                    continue
                x0 = x
                while x + 1 < s and tiny[i, y, x + 1] == lab:
                    x += 1
                k = cursor[lab - 1]
                runs[k, 0] = y
                runs[k, 1] = x0
                runs[k, 2] = x
                cursor[lab - 1] = k + 1
                x += 1


def runs_from_tiny(tiny: np.ndarray, chunk: int = 8192) -> tuple[np.ndarray, np.ndarray]:
    """Tiny images ``(N, 40, 40)`` uint8 -> (offsets ``(N * 10 + 1,)`` int32, runs ``(R, 3)`` uint8).

    Entry ``i``'s runs of colour ``c`` are ``runs[offsets[i * 10 + c - 1] : offsets[i * 10 + c]]``,
    each ``(y, x0, x1)`` in tiny pixels (row, first and last column, inclusive), rows ascending.
    About 1 s per 100,000 entries (two compiled passes).
    """
    tiny = check_tiny(tiny, name="tiny", batched=True)
    n = tiny.shape[0]
    counts = np.zeros((n, N_COLORS), np.int64)
    for start in range(0, n, chunk):
        _count_runs(tiny[start : start + chunk], counts[start : start + chunk])
    total = int(counts.sum())
    if total >= 2**31:
        raise RerankStoreError(f"{total} runs do not fit the store's int32 offsets")
    offsets = np.zeros(n * N_COLORS + 1, np.int32)
    np.cumsum(counts.ravel(), out=offsets[1:])
    runs = np.empty((int(offsets[-1]), 3), np.uint8)
    _fill_runs(tiny, offsets, runs)
    return offsets, runs


# --------------------------------------------------------------------------- the distance


#: fastmath flags of the re-rank kernels: they license vectorizing the float32 minimum and the float64
#: sums, and change no result (see ``_rerank_kernel``).  Deliberately absent: "arcp" and "afn", which
#: would approximate the division and the square root.
_EXACT_FASTMATH = {"nnan", "ninf", "nsz", "reassoc", "contract"}


@numba.njit(cache=True, fastmath=_EXACT_FASTMATH)
def _backward(prefix, offsets, runs, base, rows):
    """Candidate -> query over one candidate's runs: (sum of the query's DT at its glove pixels, their
    count), both int64; rows[c] is set to the bit mask of the tiny rows holding colour c + 1."""
    s_bwd = 0
    n_bwd = 0
    for c in range(N_COLORS):
        mask = 0
        for r in range(offsets[base + c], offsets[base + c + 1]):
            ry = runs[r, 0]
            x0 = runs[r, 1]
            x1 = runs[r, 2]
            s_bwd += prefix[c, ry, x1 + 1] - prefix[c, ry, x0]
            n_bwd += np.int64(x1) - np.int64(x0) + 1
            mask |= np.int64(1) << np.int64(ry)
        rows[c] = mask
    return s_bwd, n_bwd


@numba.njit(cache=True, fastmath=_EXACT_FASTMATH)
def _forward(q_y, q_x, q_n, q_real, table, offsets, runs, base, best):
    """Query -> candidate over one candidate's runs: the sum over the query's real glove pixels of
    the stored value of their squared distance to the candidate's nearest pixel of the same colour
    (``MISSING_SQ`` when it has none).  best: (10, L) float32 scratch."""
    width = q_y.shape[1]
    flat_best = best.reshape(N_COLORS * width)
    best[:, :] = MISSING_SQ
    for c in range(N_COLORS):
        n = q_n[c]
        for r in range(offsets[base + c], offsets[base + c + 1]):
            # squared distance of each query pixel of colour c to the run, kept if nearer (a
            # branch-free loop over the pixels, which the compiler vectorizes)
            fy = np.float32(runs[r, 0])
            f0 = np.float32(runs[r, 1])
            f1 = np.float32(runs[r, 2])
            for j in range(n):
                dy = q_y[c, j] - fy
                dx = max(max(f0 - q_x[c, j], q_x[c, j] - f1), np.float32(0.0))
                best[c, j] = min(best[c, j], dy * dy + dx * dx)
    s_fwd = 0.0
    for j in range(q_real.shape[0]):
        s_fwd += table[np.int64(flat_best[q_real[j]])]
    return s_fwd


@numba.njit(cache=True, fastmath=_EXACT_FASTMATH)
def _combine_directed(s_fwd, nq, s_bwd, n_bwd):
    """Both directed sums -> the image distance (the empty-image rules of ``distance._combine``)."""
    root_missing = np.sqrt(np.float64(MISSING_SQ))
    if nq > 0:
        fwd = np.sqrt(s_fwd / nq)
    else:
        fwd = root_missing if n_bwd > 0 else 0.0
    if n_bwd > 0:
        bwd = np.sqrt(np.float64(s_bwd) / n_bwd)
    else:
        bwd = root_missing if nq > 0 else 0.0
    return fwd, bwd


@numba.njit(cache=True, fastmath=_EXACT_FASTMATH)
def _rerank_kernel(q_y, q_x, q_n, q_real, prefix, table, offsets, runs, cand, out):
    """d(query, db[cand[m]]) for every m from the runs; see ``RerankStore.distances``.

    q_y, q_x: (10, L) float32 query glove pixels (row, column), colour c's in row c - 1, each
    row's first q_n[c - 1] used: its real pixels, then far-away pads up to a multiple of
    ``_LANES``.  q_real: (nq,) int64 flat positions (c - 1) * L + j of the real pixels (the pads
    are left out of the sum).  prefix: (10, 40, 41) int64 row prefix sums of the query's exact
    squared DT.  table: (MISSING_SQ + 1,) float32, squared distance -> stored value.  offsets,
    runs: the store.  out: (M,) float64.

    The fastmath flags (``_EXACT_FASTMATH``) change no result: every value is finite and
    non-negative; each float32 operand is an integer below 2^24, so every float32 operation is
    exact (fused or not); the float64 sum is exact in any order (module docstring).
    """
    nq = q_real.shape[0]
    best = np.empty((N_COLORS, q_y.shape[1]), np.float32)
    rows = np.empty(N_COLORS, np.int64)
    for m in range(cand.shape[0]):
        base = cand[m] * N_COLORS
        s_bwd, n_bwd = _backward(prefix, offsets, runs, base, rows)
        s_fwd = _forward(q_y, q_x, q_n, q_real, table, offsets, runs, base, best)
        fwd, bwd = _combine_directed(s_fwd, nq, s_bwd, n_bwd)
        out[m] = fwd + bwd


def _bit_scan(name):
    """An intrinsic: LLVM's ``name`` ("cttz" / "ctlz") of an int64, 64 for 0 (one TZCNT / LZCNT)."""

    @intrinsic
    def scan(typingctx, x):
        if not isinstance(x, types.Integer) or x.bitwidth != 64:
            return None

        def codegen(context, builder, signature, args):
            fn = builder.module.declare_intrinsic(f"llvm.{name}", [ir.IntType(64), ir.IntType(1)])
            return builder.call(fn, [args[0], ir.Constant(ir.IntType(1), 0)])

        return types.int64(x), codegen

    return scan


_cttz64 = _bit_scan("cttz")
_ctlz64 = _bit_scan("ctlz")


@numba.njit(cache=True)
def _nearest_row_sq(mask, y):
    """Squared distance from row y (0..39) to the nearest row set in the 40-bit ``mask`` (> 0)."""
    d = TINY_SIZE
    below = mask >> y  # bit 0: row y itself
    if below != 0:
        d = _cttz64(below)
    above = mask & ((np.int64(1) << y) - 1)  # rows 0..y-1
    if above != 0:
        d = min(d, y - (63 - _ctlz64(above)))
    return min(d * d, MISSING_SQ)


@numba.njit(cache=True, fastmath=_EXACT_FASTMATH)
def _row_bound(q_rows, q_row_count, rows, table):
    """A lower bound of ``_forward``'s sum: each query pixel's squared distance to the candidate's
    nearest pixel of its colour is at least the squared distance between their rows, so the stored
    value of (row distance)^2 (the table rises with the distance), summed, is at most the true sum.

    q_rows: (10, 40, 2) int64, (row, pixels in it) of the rows holding query pixels of each colour,
    first q_row_count[c] used; q_row_count: (10,); rows: (10,) the candidate's row masks (``_backward``).  The terms are
    the very table values the true sum adds, so this sum is exact too and the comparison sound.
    """
    s_low = 0.0
    for c in range(N_COLORS):
        mask = rows[c]
        for i in range(q_row_count[c]):
            d2 = _nearest_row_sq(mask, q_rows[c, i, 0]) if mask != 0 else MISSING_SQ
            s_low += q_rows[c, i, 1] * np.float64(table[d2])
    return s_low


@numba.njit(cache=True)
def _touch(offsets, runs, cand):
    """Read every cache line of the candidates' offsets and runs once, in two passes of independent
    loads: the store is 29 MB, so at 100,000 entries these are mostly cache misses, which the CPU
    overlaps when nothing depends on them (inside the distance loop each waited on its own).
    Returns a checksum so that the reads are not optimized away."""
    acc = 0
    for m in range(cand.shape[0]):
        acc += offsets[cand[m] * N_COLORS] + offsets[cand[m] * N_COLORS + N_COLORS]
    flat = runs.reshape(runs.shape[0] * 3)
    for m in range(cand.shape[0]):
        r0 = offsets[cand[m] * N_COLORS] * 3
        r1 = offsets[cand[m] * N_COLORS + N_COLORS] * 3
        for b in range(r0, r1, 64):
            acc += flat[b]
    return acc


@numba.njit(cache=True, fastmath=_EXACT_FASTMATH)
def _nearest_kernel(q_y, q_x, q_n, q_real, prefix, q_rows, q_row_count, table, offsets, runs, cand, k, top_d,
                    top_i):
    """The k nearest candidates by ``_rerank_kernel``'s distance, sorted by (distance, index), by branch
    and bound; returns how many there are (min(k, M)).

    Candidates are taken in the given order (the Hamming shortlist's, nearest codes first, so the
    k-th distance falls fast).  Once k distances are known, a candidate whose lower bound,
    ``fwd_low + bwd`` (``_row_bound`` for the query -> candidate half, the exact candidate -> query
    half), exceeds the k-th smallest known distance is skipped: its distance is larger still, so
    it cannot be among the k nearest whatever the tie-break.  Every other candidate's distance is
    computed exactly as ``_rerank_kernel`` does and kept in top_d, top_i ((k,) float64 and int64,
    written), ordered by (distance, index) as ``np.lexsort((cand, d))`` orders them.
    """
    nq = q_real.shape[0]
    best = np.empty((N_COLORS, q_y.shape[1]), np.float32)
    rows = np.empty(N_COLORS, np.int64)
    if _touch(offsets, runs, cand) < 0:  # never (offsets and runs are non-negative); keeps the reads
        return -1
    filled = 0
    for m in range(cand.shape[0]):
        base = cand[m] * N_COLORS
        s_bwd, n_bwd = _backward(prefix, offsets, runs, base, rows)
        if filled >= k and nq > 0:
            _, bwd = _combine_directed(0.0, nq, s_bwd, n_bwd)
            if bwd > top_d[k - 1]:  # the candidate -> query half alone is too far (the other is >= 0)
                continue
            low_fwd, bwd = _combine_directed(_row_bound(q_rows, q_row_count, rows, table), nq, s_bwd, n_bwd)
            if low_fwd + bwd > top_d[k - 1]:
                continue
        s_fwd = _forward(q_y, q_x, q_n, q_real, table, offsets, runs, base, best)
        fwd, bwd = _combine_directed(s_fwd, nq, s_bwd, n_bwd)
        d = fwd + bwd
        c = cand[m]
        if filled < k:
            i = filled
            filled += 1
        elif d < top_d[k - 1] or (d == top_d[k - 1] and c < top_i[k - 1]):
            i = k - 1
        else:
            continue
        while i > 0 and (top_d[i - 1] > d or (top_d[i - 1] == d and top_i[i - 1] > c)):
            top_d[i] = top_d[i - 1]
            top_i[i] = top_i[i - 1]
            i -= 1
        top_d[i] = d
        top_i[i] = c
    return filled


@numba.njit(cache=True)
def _paint(offsets, runs, i, out):
    """Entry i's tiny image from its runs into out ((40, 40) uint8, zeroed by the caller)."""
    for c in range(N_COLORS):
        for r in range(offsets[i * N_COLORS + c], offsets[i * N_COLORS + c + 1]):
            for x in range(runs[r, 1], runs[r, 2] + 1):
                out[runs[r, 0], x] = c + 1


@numba.njit(cache=True)
def _query_arrays(query_tiny, query_dt):
    """The query's side of ``_rerank_kernel``: (q_y, q_x, q_n, q_real, prefix).

    query_tiny: (40, 40) uint8.  query_dt: (10, 40, 40) exact squared DT (integers).
    """
    counts = np.zeros(N_COLORS, np.int64)
    for y in range(TINY_SIZE):
        for x in range(TINY_SIZE):
            lab = query_tiny[y, x]
            if lab != 0:
                counts[lab - 1] += 1
    q_n = (counts + (_LANES - 1)) // _LANES * _LANES
    width = max(q_n.max(), _LANES)
    # Pads sit _PAD_ROW rows below the image: farther than MISSING_SQ from every run, so they never
    # lower anything that is summed.
    q_y = np.full((N_COLORS, width), np.float32(_PAD_ROW), np.float32)
    q_x = np.zeros((N_COLORS, width), np.float32)
    q_real = np.empty(counts.sum(), np.int64)
    fill = np.zeros(N_COLORS, np.int64)
    k = 0
    for y in range(TINY_SIZE):
        for x in range(TINY_SIZE):
            lab = query_tiny[y, x]
            if lab != 0:
                c = lab - 1
                q_y[c, fill[c]] = y
                q_x[c, fill[c]] = x
                q_real[k] = c * width + fill[c]
                fill[c] += 1
                k += 1
    # the query's DT is exact (integers <= MISSING_SQ), so integer prefix sums are exact too
    prefix = np.zeros((N_COLORS, TINY_SIZE, TINY_SIZE + 1), np.int64)
    for c in range(N_COLORS):
        for y in range(TINY_SIZE):
            acc = 0
            for x in range(TINY_SIZE):
                acc += min(np.int64(query_dt[c, y, x]), MISSING_SQ)
                prefix[c, y, x + 1] = acc
    return q_y, q_x, q_n, q_real, prefix


@numba.njit(cache=True)
def _query_rows(query_tiny):
    """(q_rows (10, 40, 2) int64, q_row_count (10,) int64): per colour, the rows holding query pixels
    of it and how many, for ``_row_bound``."""
    per_row = np.zeros((N_COLORS, TINY_SIZE), np.int64)
    for y in range(TINY_SIZE):
        for x in range(TINY_SIZE):
            lab = query_tiny[y, x]
            if lab != 0:
                per_row[lab - 1, y] += 1
    q_rows = np.zeros((N_COLORS, TINY_SIZE, 2), np.int64)
    q_row_count = np.zeros(N_COLORS, np.int64)
    for c in range(N_COLORS):
        for y in range(TINY_SIZE):
            if per_row[c, y]:
                q_rows[c, q_row_count[c], 0] = y
                q_rows[c, q_row_count[c], 1] = per_row[c, y]
                q_row_count[c] += 1
    return q_rows, q_row_count


class TinyImages:
    """The database's tiny images, painted from the store on demand (the runtime keeps no copy).

    ``images[i]`` -> ``(40, 40)`` uint8; ``images[idx]`` for an index array -> ``(M, 40, 40)``;
    ``len(images)``, ``images.shape`` and ``np.asarray(images)`` (all of them, 1.6 KB each)
    behave as for the array.
    """

    dtype = np.dtype(np.uint8)

    def __init__(self, store: RerankStore):
        self._store = store

    def __len__(self) -> int:
        return len(self._store)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self), TINY_SIZE, TINY_SIZE)

    @property
    def ndim(self) -> int:
        return 3

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)):
            return self._store.tiny(int(key))
        idx = np.arange(len(self))[key]
        if np.ndim(idx) == 0:
            return self._store.tiny(int(idx))
        return np.stack([self._store.tiny(int(i)) for i in np.ravel(idx)]).reshape(
            *np.shape(idx), TINY_SIZE, TINY_SIZE)

    def __array__(self, dtype=None, copy=None):
        out = self[np.arange(len(self))] if len(self) else np.zeros((0, TINY_SIZE, TINY_SIZE), np.uint8)
        return out if dtype is None else out.astype(dtype)


class RerankStore:
    """Every database entry's glove pixels as row runs, and the exact re-rank against them.

    offsets: ``(N * 10 + 1,)`` int32 (other integers are converted), non-decreasing from 0 to R.  runs: ``(R, 3)`` uint8
    ``(y, x0, x1)`` tiny pixels (see ``runs_from_tiny``).  stored: which DT store the
    distances reproduce: "quantized" (``quantize_dt``, what ``features.h5`` holds and the
    tracker has always re-ranked against) or "exact" (uint16 squared DTs).
    """

    def __init__(self, offsets: np.ndarray, runs: np.ndarray, *, stored: str = "quantized"):
        offsets = np.ascontiguousarray(offsets)
        runs = np.ascontiguousarray(runs)
        if stored not in STORED_FORMS:
            raise RerankStoreError(f"stored must be one of {sorted(STORED_FORMS)}, got {stored!r}")
        if offsets.ndim != 1 or offsets.size < 1 or (offsets.size - 1) % N_COLORS or \
                not np.issubdtype(offsets.dtype, np.integer):
            raise RerankStoreError(f"offsets: expected (N * 10 + 1,) integers, got {offsets.shape} {offsets.dtype}")
        if runs.ndim != 2 or runs.shape[1] != 3 or runs.dtype != np.uint8:
            raise RerankStoreError(f"runs: expected (R, 3) uint8, got {runs.shape} {runs.dtype}")
        if offsets[-1] >= 2**31:
            raise RerankStoreError(f"{offsets[-1]} runs do not fit int32 offsets")
        offsets = offsets.astype(np.int32, copy=False)
        if offsets[0] != 0 or offsets[-1] != runs.shape[0] or np.any(np.diff(offsets) < 0):
            raise RerankStoreError(f"offsets must rise from 0 to the number of runs ({runs.shape[0]})")
        if runs.size and (runs.max(axis=0) >= TINY_SIZE).any() or np.any(runs[:, 1] > runs[:, 2]):
            raise RerankStoreError("runs: every (y, x0, x1) must lie in the 40x40 image with x0 <= x1")
        self.offsets = offsets
        self.runs = runs
        self.stored = stored
        self._table = STORED_FORMS[stored]

    @classmethod
    def load(cls, path: Path | str) -> RerankStore:
        """Read ``rerank.h5`` (schema ``colorglove.rerank``; typed errors name the file and
        ``colorglove rerank-store``, which rebuilds it, when it is missing, wrong or stale)."""
        with art.open_artifact(path, SCHEMA) as a:
            stored = str(a.attrs.get("stored", "quantized"))
            try:
                return cls(a["offsets"], a["runs"], stored=stored)
            except RerankStoreError as exc:
                raise art.ArtifactError(path, f"is not a valid re-rank store ({exc})",
                                        art.SCHEMAS[SCHEMA].command) from None

    def to_datasets(self) -> dict[str, np.ndarray]:
        """What ``rerank.h5`` holds (``load`` reads it back)."""
        return {"offsets": self.offsets, "runs": self.runs}

    @classmethod
    def from_tiny(cls, tiny: np.ndarray, *, stored: str = "quantized") -> RerankStore:
        """The store of tiny images ``(N, 40, 40)`` uint8."""
        return cls(*runs_from_tiny(tiny), stored=stored)

    def __len__(self) -> int:
        return (self.offsets.size - 1) // N_COLORS

    @property
    def nbytes(self) -> int:
        return int(self.offsets.nbytes + self.runs.nbytes)

    def tiny(self, i: int) -> np.ndarray:
        """Entry ``i``'s tiny image, ``(40, 40)`` uint8 (identical to the database's)."""
        if not 0 <= i < len(self):
            raise RerankStoreError(f"entry {i} is not in [0, {len(self)})")
        out = np.zeros((TINY_SIZE, TINY_SIZE), np.uint8)
        _paint(self.offsets, self.runs, int(i), out)
        return out

    def tiny_images(self) -> TinyImages:
        """All tiny images as a lazy array-like (``TinyImages``)."""
        return TinyImages(self)

    def distances(
        self, query_tiny: np.ndarray, query_dt: np.ndarray, candidates: np.ndarray | None = None
    ) -> np.ndarray:
        """Image distance from one query to database entries (the re-rank), pixels.

        query_tiny: ``(40, 40)`` uint8.  query_dt: its exact squared DT ``(10, 40, 40)``
        (``squared_distance_transforms``; integers).  candidates: ``(M,)`` indices, all entries
        if None.  Returns ``(M,)`` float64, bit-identical to ``distances_to`` against the
        stored DTs of form ``self.stored``.
        """
        query_tiny = check_tiny(query_tiny, name="query_tiny", batched=False)
        query_dt = check_dt(query_dt, name="query_dt", batched=False)
        if query_dt.dtype == np.uint8 or not np.issubdtype(query_dt.dtype, np.integer):
            raise RerankStoreError(f"query_dt must be the exact squared DT (integers, e.g. uint16 from "
                                   f"squared_distance_transforms), got dtype {query_dt.dtype}")
        n = len(self)
        cand = np.arange(n, dtype=np.int64) if candidates is None else np.asarray(candidates, np.int64)
        if cand.size and (cand.min() < 0 or cand.max() >= n):
            raise RerankStoreError(f"candidate indices must be in [0, {n}), got [{cand.min()}, {cand.max()}]")
        q_y, q_x, q_n, q_real, prefix = _query_arrays(query_tiny, query_dt)
        out = np.empty(cand.shape[0], np.float64)
        _rerank_kernel(q_y, q_x, q_n, q_real, prefix, self._table, self.offsets, self.runs, cand, out)
        return out

    def nearest(
        self, query_tiny: np.ndarray, query_dt: np.ndarray, candidates: np.ndarray, k: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest of ``candidates`` (M,) to the query: ``(indices (k,) int64, distances (k,)
        float64)`` sorted by (distance, index), fewer only when M < k.

        The same as ``distances`` followed by that sort (the search's re-rank), without computing
        the distances of candidates that provably cannot be among the k (``_nearest_kernel``; about
        two thirds of a 300-entry shortlist at 100,000 entries).  Give the candidates nearest-first
        (the Hamming order) for the most skipped.  The distances returned are bit-identical.
        """
        query_tiny = check_tiny(query_tiny, name="query_tiny", batched=False)
        query_dt = check_dt(query_dt, name="query_dt", batched=False)
        if query_dt.dtype == np.uint8 or not np.issubdtype(query_dt.dtype, np.integer):
            raise RerankStoreError(f"query_dt must be the exact squared DT (integers, e.g. uint16 from "
                                   f"squared_distance_transforms), got dtype {query_dt.dtype}")
        if int(k) < 1:
            raise RerankStoreError(f"k must be >= 1, got {k}")
        n = len(self)
        cand = np.ascontiguousarray(candidates, dtype=np.int64).reshape(-1)
        if cand.size and (cand.min() < 0 or cand.max() >= n):
            raise RerankStoreError(f"candidate indices must be in [0, {n}), got [{cand.min()}, {cand.max()}]")
        return self._nearest(query_tiny, query_dt, cand, k)

    def _nearest(self, query_tiny: np.ndarray, query_dt: np.ndarray, cand: np.ndarray, k: int):
        """``nearest`` of arguments already checked: query_tiny (40, 40) uint8, its exact squared DT,
        cand (M,) int64 in range, k >= 1 (``FastSearcher.search``, which made all of them)."""
        q_y, q_x, q_n, q_real, prefix = _query_arrays(query_tiny, query_dt)
        q_rows, q_row_count = _query_rows(query_tiny)
        k = int(k)
        top_d = np.empty(k, np.float64)
        top_i = np.empty(k, np.int64)
        n = _nearest_kernel(q_y, q_x, q_n, q_real, prefix, q_rows, q_row_count, self._table, self.offsets,
                            self.runs, cand, k, top_d, top_i)
        return top_i[:n], top_d[:n]


__all__ = ["SCHEMA", "STORED_FORMS", "RerankStore", "RerankStoreError", "TinyImages", "runs_from_tiny"]
