"""The Hamming shortlist's index, chosen by database size: the exact flat scan or an inverted file.

The tracker's shortlist is the ``m`` (300) database codes nearest in Hamming distance to the
query's code (``colorglove.runtime.search``).  Two ways to find them, both without faiss:

* ``flat`` (the default, and what every database up to ``index.flat_max_entries`` entries
  uses): the compiled scan of ``colorglove.runtime.hamming``, exact, ~0.2 ms per 100,000
  192-bit codes on one core, so linear in N (about 2 ms at 1,000,000).
* ``ivf``: an inverted file over binary k-means cells (the structure of faiss's
  ``IndexBinaryIVF``).  The codes are grouped by their nearest of ``nlist`` centroids (each a
  code, the bitwise majority of its cell); a query scans only the cells of its ``nprobe``
  nearest centroids (and more, in order, until they hold at least ``m`` codes) and takes the
  top ``m`` of those by (Hamming distance, index).  Approximate: a near code in an unprobed
  cell is missed.  The build measures the recall of the exact top ``m`` on perturbed database
  entries and stores it with the index (``colorglove index-codes``, ``search_index.h5``).

Codes are ``pack_words`` rows, ``(N, W)`` uint64.  Distances are integers (bits).
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.hamming import _popcount64, hamming_top

#: index kinds the runtime can search
KINDS = ("flat", "ivf")
#: the artifact schema of the stored choice (search_index.h5, stage `index-codes`)
SCHEMA = "colorglove.search_index"


class CodeIndexError(InputError):
    """Index arrays that do not fit the codes, or a bad index parameter."""


# --------------------------------------------------------------------------- training (binary k-means)


@numba.njit(cache=True)
def _assign(words, centroids, out_cell, out_d):
    """out_cell[i] = the nearest centroid to words[i] (ties: the lower centroid), out_d its distance."""
    n, w = words.shape
    n_cells = centroids.shape[0]
    for i in range(n):
        best = 1 << 30
        arg = 0
        for c in range(n_cells):
            s = 0
            for k in range(w):
                s += _popcount64(words[i, k] ^ centroids[c, k])
            if s < best:
                best = s
                arg = c
        out_cell[i] = arg
        out_d[i] = best


@numba.njit(cache=True)
def _majority(words, cell, n_cells, n_bits):
    """(n_cells, W) uint64: each cell's bitwise majority (ties: 0), and (n_cells,) cell sizes."""
    n, w = words.shape
    ones = np.zeros((n_cells, n_bits), np.int64)
    size = np.zeros(n_cells, np.int64)
    for i in range(n):
        c = cell[i]
        size[c] += 1
        for b in range(n_bits):
            ones[c, b] += (words[i, b >> 6] >> np.uint64(b & 63)) & np.uint64(1)
    out = np.zeros((n_cells, w), np.uint64)
    for c in range(n_cells):
        for b in range(n_bits):
            if 2 * ones[c, b] > size[c]:
                out[c, b >> 6] |= np.uint64(1) << np.uint64(b & 63)
    return out, size


def train_centroids(words: np.ndarray, n_cells: int, rng: np.random.Generator, *, n_iter: int = 10,
                    sample: int | None = None) -> np.ndarray:
    """Binary k-means (Hamming assignment, bitwise-majority update) -> ``(n_cells, W)`` uint64 centroids.

    words: ``(N, W)`` uint64 (``pack_words``).  Trained on a seeded sample of ``sample`` codes
    (default ``64 * n_cells``, all if fewer); starts from distinct sampled codes; a cell left
    empty takes the sampled code farthest from its centroid (so no centroid is wasted).
    """
    n = len(words)
    if not 1 <= n_cells <= n:
        raise CodeIndexError(f"nlist must be in [1, {n}] for {n} codes, got {n_cells}")
    size = min(n, sample or 64 * n_cells)
    pick = np.sort(rng.choice(n, size=size, replace=False))
    train = np.ascontiguousarray(words[pick])
    _, first = np.unique(train, axis=0, return_index=True)
    if len(first) < n_cells:
        raise CodeIndexError(f"only {len(first)} distinct codes in the training sample for {n_cells} cells")
    centroids = train[np.sort(rng.choice(np.sort(first), size=n_cells, replace=False))].copy()
    cell = np.empty(size, np.int64)
    dist = np.empty(size, np.int64)
    n_bits = 64 * words.shape[1]
    for _ in range(n_iter):
        _assign(train, centroids, cell, dist)
        centroids, counts = _majority(train, cell, n_cells, n_bits)
        empty = np.flatnonzero(counts == 0)
        if len(empty):
            far = np.argsort(-dist, kind="stable")[: len(empty)]
            centroids[empty] = train[far]
    return centroids


def build_lists(words: np.ndarray, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Assign every code to its nearest centroid: (list_offsets ``(nlist + 1,)`` int64, list_ids ``(N,)`` int64).

    Cell ``c``'s codes are ``list_ids[list_offsets[c] : list_offsets[c + 1]]``, ascending.
    """
    cell = np.empty(len(words), np.int64)
    dist = np.empty(len(words), np.int64)
    _assign(np.ascontiguousarray(words), np.ascontiguousarray(centroids), cell, dist)
    ids = np.argsort(cell, kind="stable").astype(np.int64)
    offsets = np.zeros(len(centroids) + 1, np.int64)
    np.cumsum(np.bincount(cell, minlength=len(centroids)), out=offsets[1:])
    return offsets, ids


# --------------------------------------------------------------------------- search


@numba.njit(cache=True)
def _ivf_top(words_by_cell, ids_by_cell, offsets, centroids, query, nprobe, m, cdist, out_idx, out_d):
    """Top m of the probed cells by (distance, index); returns how many were written (<= m)."""
    n_cells, w = centroids.shape
    for c in range(n_cells):
        s = 0
        for k in range(w):
            s += _popcount64(centroids[c, k] ^ query[k])
        cdist[c] = s
    order = np.argsort(cdist, kind="mergesort")  # stable: ties go to the lower cell
    # probe nprobe cells, then more (nearest first) until they hold m codes
    total = 0
    n_probe = 0
    while n_probe < n_cells and (n_probe < nprobe or total < m):
        c = order[n_probe]
        total += offsets[c + 1] - offsets[c]
        n_probe += 1
    d = np.empty(total, np.int64)
    gid = np.empty(total, np.int64)
    j = 0
    for p in range(n_probe):
        c = order[p]
        for r in range(offsets[c], offsets[c + 1]):
            s = 0
            for k in range(w):
                s += _popcount64(words_by_cell[r, k] ^ query[k])
            d[j] = s
            gid[j] = ids_by_cell[r]
            j += 1
    # the threshold distance from the histogram (as hamming_top), then a sort of only the codes at or
    # below it by (distance, index): the faiss order within the probed codes
    hist = np.zeros(64 * w + 2, np.int64)
    for i in range(total):
        hist[d[i]] += 1
    k_out = min(m, total)
    taken = 0
    t = 0
    while taken + hist[t] < k_out:
        taken += hist[t]
        t += 1
    keys = np.empty(taken + hist[t], np.int64)
    j = 0
    for i in range(total):
        if d[i] <= t:
            keys[j] = (d[i] << 40) | gid[i]
            j += 1
    keys.sort()
    for i in range(k_out):
        out_idx[i] = keys[i] & ((1 << 40) - 1)
        out_d[i] = keys[i] >> 40
    return k_out


class CodeIndex:
    """The Hamming top-``m`` over one database's codes, flat or inverted-file (module docstring).

    words: ``(N, W)`` uint64 codes (``pack_words``).  kind: "flat" or "ivf"; for "ivf",
    centroids ``(nlist, W)`` uint64, list_offsets ``(nlist + 1,)`` and list_ids ``(N,)``
    (``build_lists``), nprobe >= 1.  ``search`` returns ``(idx (m,) int64, hamming (m,) int32)``
    sorted by (distance, index), the same form as ``hamming.hamming_top``.
    """

    def __init__(self, words: np.ndarray, kind: str = "flat", *, centroids=None, list_offsets=None,
                 list_ids=None, nprobe: int = 1):
        if kind not in KINDS:
            raise CodeIndexError(f"index kind must be one of {KINDS}, got {kind!r}")
        self.words = words
        self.kind = kind
        self.nprobe = int(nprobe)
        if kind == "ivf":
            n = len(words)
            centroids = np.ascontiguousarray(centroids, np.uint64)
            offsets = np.ascontiguousarray(list_offsets, np.int64)
            ids = np.ascontiguousarray(list_ids, np.int64)
            if centroids.ndim != 2 or centroids.shape[1] != words.shape[1] or len(centroids) == 0:
                raise CodeIndexError(f"centroids: expected (nlist, {words.shape[1]}) words, got {centroids.shape}")
            if offsets.shape != (len(centroids) + 1,) or offsets[0] != 0 or offsets[-1] != n \
                    or np.any(np.diff(offsets) < 0):
                raise CodeIndexError(f"list_offsets must rise from 0 to {n} over {len(centroids)} cells")
            if ids.shape != (n,) or not np.array_equal(np.sort(ids), np.arange(n)):
                raise CodeIndexError(f"list_ids must be a permutation of the {n} entries")
            if self.nprobe < 1:
                raise CodeIndexError(f"nprobe must be >= 1, got {nprobe}")
            if n >= 1 << 40:
                raise CodeIndexError(f"{n} entries do not fit the index's 40-bit entry numbers")
            self.centroids = centroids
            self.list_offsets = offsets
            self.list_ids = ids
            # the codes in cell order, so that a probed cell is one contiguous read
            self.words_by_cell = np.ascontiguousarray(words[ids])
            self._cdist = np.empty(len(centroids), np.int64)

    @property
    def nlist(self) -> int:
        return len(self.centroids) if self.kind == "ivf" else 0

    @property
    def nbytes(self) -> int:
        """Bytes the index adds to the codes' words (0 for flat)."""
        if self.kind == "flat":
            return 0
        return int(self.centroids.nbytes + self.list_offsets.nbytes + self.list_ids.nbytes
                   + self.words_by_cell.nbytes + self._cdist.nbytes)

    def search(self, query_words: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``m`` nearest codes found (``min(m, N)``; flat: exact), sorted by (distance, index)."""
        if self.kind == "flat":
            return hamming_top(self.words, query_words, m)
        m = min(int(m), len(self.words))
        out_idx = np.empty(m, np.int64)
        out_d64 = np.empty(m, np.int64)
        q = np.ascontiguousarray(query_words).reshape(-1)
        k = _ivf_top(self.words_by_cell, self.list_ids, self.list_offsets, self.centroids, q, self.nprobe, m,
                     self._cdist, out_idx, out_d64)
        return out_idx[:k], out_d64[:k].astype(np.int32)


def load_index(path: Path | str, words: np.ndarray) -> CodeIndex:
    """The ``CodeIndex`` stored in ``search_index.h5`` over ``words`` (``pack_words`` of the codes it was
    built from; a stale or foreign file is a typed ``ArtifactError`` naming `colorglove index-codes`)."""
    from colorglove.runtime import artifacts as art

    with art.open_artifact(path, SCHEMA) as a:
        kind = str(a.attrs["kind"])
        if kind == "flat":
            return CodeIndex(words, "flat")
        try:
            return CodeIndex(words, kind, centroids=a["centroids"], list_offsets=a["list_offsets"],
                             list_ids=a["list_ids"], nprobe=int(a.attrs["nprobe"]))
        except CodeIndexError as exc:
            raise art.ArtifactError(path, f"does not fit the codes ({exc})", art.SCHEMAS[SCHEMA].command) from None


def distance_recall(found_d: np.ndarray, exact_d: np.ndarray) -> float:
    """Recall of the exact top-m by distance: the share of the exact top ``m`` that ``found`` matches.

    found_d, exact_d: the Hamming distances of an index's shortlist and of the exact one (both
    sorted).  Entries tied at the exact shortlist's last distance are interchangeable, so a
    found entry counts if its distance is below that last distance, and entries at it count up
    to as many as the exact shortlist has there.
    """
    exact_d = np.asarray(exact_d)
    found_d = np.asarray(found_d)
    if exact_d.size == 0:
        return 1.0
    t = exact_d[-1]
    below = int((found_d < t).sum())
    at = min(int((found_d == t).sum()), int((exact_d == t).sum()))
    return (below + at) / exact_d.size


__all__ = ["KINDS", "SCHEMA", "CodeIndex", "CodeIndexError", "build_lists", "distance_recall", "load_index",
           "train_centroids"]
