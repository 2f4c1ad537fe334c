"""Hamming top-``m`` over packed binary codes: a compiled popcount scan and a histogram select.

The exact replacement of faiss ``IndexBinaryFlat`` (one thread) in the tracker's search.  Codes
are ``colorglove.runtime.search``'s packed rows, ``(N, B // 8)`` uint8; they are copied once
into ``(N, W)`` uint64 words (zero-padded to whole words, which adds nothing to a distance).

Which entries: the ``m`` smallest by (Hamming distance, index), i.e. ties at the last
distance taken go to the lower index, which is also what faiss's heap keeps (checked against
faiss in tests/runtime/test_fast_search.py).  Returned sorted by (distance, index).  The scan costs
one XOR and one POPCNT per word per entry, vectorized over entries in the word-major layout of
``ColumnCodes`` (the tracker's; about 0.1 ms for 100,000 192-bit codes); the select reads the
histogram of the distances, so no sort of the whole database is needed.  ``hamming_top`` over
row-major words is the earlier scan, kept as the reference.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from colorglove.runtime.errors import InputError


@intrinsic
def _popcount64(typingctx, x):
    """Number of set bits of a uint64 (LLVM's ctpop: one POPCNT instruction on x86-64)."""
    if not isinstance(x, types.Integer) or x.bitwidth != 64:
        return None
    sig = types.uint64(x)

    def codegen(context, builder, signature, args):
        fn = builder.module.declare_intrinsic("llvm.ctpop", [ir.IntType(64)])
        return builder.call(fn, [args[0]])

    return sig, codegen


@numba.njit(cache=True)
def _hamming_top(words, query, m, dist, out_idx, out_d):
    """The m nearest rows of words (N, W) uint64 to query (W,) uint64; see the module docstring.

    The row-major reference of ``_top_of_columns`` (kept for tests/runtime/test_fast_search.py).
    dist: (N,) int32 scratch.  out_idx: (m,) int64, out_d: (m,) int32, written sorted by
    (distance, index).
    """
    n, w = words.shape
    n_bits = 64 * w
    flat = words.reshape(n * w)
    for i in range(n):  # the scan alone: no store to the histogram in this loop, which keeps it tight
        s = 0
        base = i * w
        for k in range(w):
            s += _popcount64(flat[base + k] ^ query[k])
        dist[i] = s
    hist = np.zeros(n_bits + 2, np.int64)
    for i in range(n):
        hist[dist[i]] += 1
    # threshold t: every entry nearer than t is taken, and the first (by index) `left` at t
    taken = 0
    t = 0
    while taken + hist[t] < m:
        taken += hist[t]
        t += 1
    left = m - taken
    # slot of the next entry at each distance (a counting sort of what is taken)
    slot = np.zeros(n_bits + 2, np.int64)
    acc = 0
    for d in range(t + 1):
        slot[d] = acc
        acc += hist[d]
    for i in range(n):
        d = dist[i]
        if d < t or (d == t and left > 0):
            if d == t:
                left -= 1
            k = slot[d]
            out_idx[k] = i
            out_d[k] = d
            slot[d] = k + 1


@numba.njit(cache=True)
def _scan_columns(columns, query, dist):
    """dist[i] = Hamming distance of entry i ((W, N) uint64 ``columns``) to query (W,) uint64.

    One pass per word: each is a straight loop over contiguous words, which the compiler turns into
    vector XORs and popcounts (AVX-512 VPOPCNTQ where the CPU has it); the row-major layout of
    ``pack_words`` allowed neither.  W = 3 (the tracker's 192-bit codes) is one fused pass.
    """
    w, n = columns.shape
    if w == 3:
        c0, c1, c2 = columns[0], columns[1], columns[2]
        q0, q1, q2 = query[0], query[1], query[2]
        for i in range(n):
            dist[i] = np.uint16(_popcount64(c0[i] ^ q0) + _popcount64(c1[i] ^ q1) + _popcount64(c2[i] ^ q2))
        return
    c0, q0 = columns[0], query[0]
    for i in range(n):
        dist[i] = np.uint16(_popcount64(c0[i] ^ q0))
    for k in range(1, w):
        ck, qk = columns[k], query[k]
        for i in range(n):
            dist[i] += np.uint16(_popcount64(ck[i] ^ qk))


@numba.njit(cache=True)
def _top_of_columns(columns, query, m, dist, hist, out_idx, out_d):
    """``_hamming_top`` over the column layout, with the caller's scratch (no allocation per query).

    dist: (N,) uint16 scratch; hist: (64 W + 1,) int64 scratch.  out_idx: (m,) int64, out_d: (m,)
    int32, written sorted by (distance, index): the same entries in the same order as
    ``_hamming_top`` (the same threshold and counting sort, over the same distances).
    """
    n = columns.shape[1]
    _scan_columns(columns, query, dist)
    hist[:] = 0
    for i in range(n):
        hist[dist[i]] += 1
    taken = 0
    t = 0
    while taken + hist[t] < m:
        taken += hist[t]
        t += 1
    left = m - taken
    acc = 0
    for d in range(t + 1):  # hist becomes the slot of the next entry at each distance
        h = hist[d]
        hist[d] = acc
        acc += h
    for i in range(n):
        d = dist[i]
        if d <= t:
            if d == t:
                if left == 0:
                    continue
                left -= 1
            k = hist[d]
            out_idx[k] = i
            out_d[k] = d
            hist[d] = k + 1


def pack_words(codes: np.ndarray) -> np.ndarray:
    """Packed codes ``(N, B // 8)`` uint8 -> ``(N, ceil(B / 64))`` uint64, zero-padded (same distances)."""
    codes = np.asarray(codes, np.uint8)
    n, nbytes = codes.shape
    w = -(-nbytes // 8)
    padded = np.zeros((n, 8 * w), np.uint8)
    padded[:, :nbytes] = codes
    return padded.view(np.uint64)


def hamming_top(words: np.ndarray, query_words: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``m`` nearest entries (``min(m, N)``) to one query, both from ``pack_words``.

    Returns ``(idx (m,) int64, hamming (m,) int32)`` sorted by (distance, index).
    """
    n = words.shape[0]
    m = min(int(m), n)
    out_idx = np.empty(m, np.int64)
    out_d = np.empty(m, np.int32)
    if m > 0:
        _hamming_top(words, np.ascontiguousarray(query_words).reshape(-1), m, np.empty(n, np.int32), out_idx, out_d)
    return out_idx, out_d


@numba.njit(cache=True)
def _encode_words(features, feature_index, thresholds, out):
    """Bit n = features[feature_index[n]] > thresholds[n], packed as ``BitEncoder.encode`` packs it
    (bit n is bit n % 8 of byte n // 8) into out, the (8 W,) uint8 bytes of the query's words
    (zeroed here; the padding stays 0).  features: (F,) uint16 squared DTs; thresholds: float32,
    compared in float32 as numpy compares uint16 with float32 (every uint16 is exact in float32)."""
    out[:] = 0
    for n in range(feature_index.shape[0]):
        if np.float32(features[feature_index[n]]) > thresholds[n]:
            out[n >> 3] |= np.uint8(1 << (n & 7))


class ColumnCodes:
    """Packed codes held word-major for the scan: ``columns`` (W, N) uint64, word k of every entry
    contiguous (the same 8 bytes per word as ``pack_words``, so the same distances).

    ``top(query_words, m)`` is ``hamming_top`` of the same codes: the same indices and distances.
    Scratch for the distances and the histogram is kept between queries; the kernel that uses it
    holds the GIL (it is not ``nogil``), so threads sharing a searcher still take turns.
    """

    def __init__(self, codes: np.ndarray):
        words = pack_words(codes)
        self.n_bytes = int(np.asarray(codes).shape[1])
        self.columns = np.ascontiguousarray(words.T)
        n, w = words.shape
        if 64 * w > np.iinfo(np.uint16).max:
            raise InputError(f"{64 * w}-bit codes do not fit the scan's uint16 distances")
        self._dist = np.empty(n, np.uint16)
        self._hist = np.zeros(64 * w + 1, np.int64)

    def __len__(self) -> int:
        return int(self.columns.shape[1])

    @property
    def codes(self) -> np.ndarray:
        """The packed codes ``(N, B // 8)`` uint8 (a new array, rebuilt from the columns)."""
        return np.ascontiguousarray(self.columns.T).view(np.uint8)[:, : self.n_bytes]

    def encode(self, features: np.ndarray, feature_index: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
        """The query's words (W,) uint64 straight from its features (F,) uint16 (the squared DT,
        flattened) and a ``BitEncoder``'s ``feature_index_`` (B,) int64 and ``thresholds_`` (B,)
        float32: ``pack_words(encoder.encode(features[None]))[0]``, without the bool and byte copies."""
        out = np.empty(8 * self.columns.shape[0], np.uint8)
        _encode_words(features, feature_index, thresholds, out)
        return out.view(np.uint64)

    def top(self, query_words: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``m`` nearest entries (``min(m, N)``) to one query (``pack_words`` of its code, (W,)):
        ``(idx (m,) int64, hamming (m,) int32)`` sorted by (distance, index)."""
        n = len(self)
        m = min(int(m), n)
        out_idx = np.empty(m, np.int64)
        out_d = np.empty(m, np.int32)
        if m > 0:
            _top_of_columns(self.columns, query_words, m, self._dist, self._hist, out_idx, out_d)
        return out_idx, out_d


__all__ = ["ColumnCodes", "hamming_top", "pack_words"]
