"""Hamming top-``m`` over packed binary codes: a compiled popcount scan and a histogram select.

The exact replacement of faiss ``IndexBinaryFlat`` (one thread) in the tracker's search.  Codes
are ``colorglove.runtime.search``'s packed rows, ``(N, B // 8)`` uint8; they are copied once
into ``(N, W)`` uint64 words (zero-padded to whole words, which adds nothing to a distance).

Which entries: the ``m`` smallest by (Hamming distance, index), i.e. ties at the last
distance taken go to the lower index, which is also what faiss's heap keeps (checked against
faiss in tests/runtime/test_fast_search.py).  Returned sorted by (distance, index).  The scan costs
one XOR and one POPCNT per word per entry (about 0.2 ms for 100,000 192-bit codes); the select
reads the histogram of the distances, so no sort of the whole database is needed.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic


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


__all__ = ["hamming_top", "pack_words"]
