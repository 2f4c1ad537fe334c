"""The search's second fast path (issue 18, speed18c) against the paths it replaced, bit for bit.

- ``ColumnCodes.top`` (word-major vectorized scan, scratch kept between queries) against
  ``hamming_top`` (the row-major scan, kept as the reference), with many exact ties;
- ``ColumnCodes.encode`` against ``pack_words(BitEncoder.encode(...))``;
- ``RerankStore.nearest`` (branch and bound, the k nearest kept sorted in the kernel) against
  ``RerankStore.distances`` of every candidate followed by the search's lexsort, with exact ties;
- the lower bound it prunes with never exceeds the true query -> candidate sum.
The whole searcher against faiss and the DT store is tests/runtime/test_fast_search.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime import distance as D
from colorglove.runtime import rerank as R
from colorglove.runtime.hamming import ColumnCodes, hamming_top, pack_words
from colorglove.runtime.rerank import RerankStore, RerankStoreError
from colorglove.runtime.search import BitEncoder
from tests.runtime.test_fast_search import _blob_tiny, _random_tiny


@pytest.mark.parametrize("n_bits, n, dup", [(8, 400, 0.6), (64, 2000, 0.2), (72, 700, 0.3), (192, 5000, 0.1),
                                            (256, 900, 0.0)])
def test_column_scan_equals_the_row_major_scan(n_bits, n, dup):
    rng = np.random.default_rng(n_bits + n)
    codes = rng.integers(0, 256, (n, n_bits // 8), dtype=np.uint8)
    codes[rng.random(n) < dup] = codes[1]  # many entries at the same distance: ties to the lower index
    cols = ColumnCodes(codes)
    words = pack_words(codes)
    np.testing.assert_array_equal(cols.codes, codes)
    assert len(cols) == n
    for qi in range(10):
        q = codes[rng.integers(0, n)] if qi % 2 else rng.integers(0, 256, n_bits // 8, dtype=np.uint8)
        qw = pack_words(q[None])[0]
        for m in (1, 7, 300, n, n + 5):
            idx, d = cols.top(qw, m)
            ref_idx, ref_d = hamming_top(words, qw, m)
            np.testing.assert_array_equal(idx, ref_idx)
            np.testing.assert_array_equal(d, ref_d)
            assert idx.dtype == ref_idx.dtype and d.dtype == ref_d.dtype


@pytest.mark.parametrize("n_bits", [8, 64, 192])
def test_encode_straight_into_words_equals_packing(n_bits):
    rng = np.random.default_rng(n_bits)
    dt = D.squared_distance_transforms(_blob_tiny(rng, 30))
    enc = BitEncoder.from_arrays(rng.integers(0, D.N_FEATURES, n_bits), rng.uniform(0, 400, n_bits))
    enc.thresholds_[:4] = np.float32(dt.reshape(30, -1)[0, enc.feature_index_[:4]])  # equal: not above
    cols = ColumnCodes(enc.encode(dt))
    for i in range(len(dt)):
        want = pack_words(enc.encode(dt[i : i + 1]))[0]
        np.testing.assert_array_equal(cols.encode(dt[i].reshape(-1), enc.feature_index_, enc.thresholds_), want)


@pytest.fixture(scope="module")
def store_and_queries():
    rng = np.random.default_rng(3)
    db = np.concatenate([_blob_tiny(rng, 400), _blob_tiny(rng, 40, n_blobs=2), _random_tiny(rng, 20, 0.05),
                         np.zeros((3, 40, 40), np.uint8)])
    db[450:460] = db[0]  # exact duplicates: equal distances, ties broken by index
    queries = np.concatenate([db[[0, 5, 401, 445, 461]], np.roll(db[10:16], 2, axis=2), _blob_tiny(rng, 8),
                              _random_tiny(rng, 2, 0.02), np.zeros((1, 40, 40), np.uint8)])
    return RerankStore.from_tiny(db), queries


@pytest.mark.parametrize("stored", ["quantized", "exact"])
def test_nearest_equals_all_distances_then_the_sort(store_and_queries, stored):
    store, queries = store_and_queries
    store = RerankStore(store.offsets, store.runs, stored=stored)
    rng = np.random.default_rng(8)
    n = len(store)
    pruned_some = False
    for q in queries:
        dt = D.squared_distance_transforms(q)
        d_all = store.distances(q, dt)
        nearest_first = np.lexsort((np.arange(n), d_all))  # the bound bites hardest in this order
        for cand in (np.arange(n), rng.permutation(n)[:300], nearest_first[:300], nearest_first[::-1][:50],
                     np.array([450, 0, 455, 3]), np.array([7])):
            d = store.distances(q, dt, cand)
            for k in (1, 3, 10, len(cand) + 4):
                want = np.lexsort((cand, d))[:k]
                idx, dist = store.nearest(q, dt, cand, k)
                np.testing.assert_array_equal(idx, cand[want])
                np.testing.assert_array_equal(dist, d[want])  # bit for bit
        q_y, q_x, q_n, q_real, prefix = R._query_arrays(q, dt)
        q_rows, q_count = R._query_rows(q)
        top_d, top_i = np.empty(10), np.empty(10, np.int64)
        # fewer full distances than candidates: the bound skipped some (checked on at least one query)
        computed = _computed(store, q_y, q_x, q_n, q_real, prefix, q_rows, q_count, nearest_first[:300])
        pruned_some |= computed < 300
        assert R._nearest_kernel(q_y, q_x, q_n, q_real, prefix, q_rows, q_count, store._table, store.offsets,
                                 store.runs, nearest_first[:300], 10, top_d, top_i) == 10
    assert pruned_some


def _computed(store, q_y, q_x, q_n, q_real, prefix, q_rows, q_count, cand):
    """How many candidates the branch and bound computes in full (replaying its tests in Python)."""
    rows = np.empty(D.N_COLORS, np.int64)
    best = np.empty((D.N_COLORS, q_y.shape[1]), np.float32)
    nq = q_real.shape[0]
    known = []
    for c in cand:
        s_bwd, n_bwd = R._backward(prefix, store.offsets, store.runs, c * D.N_COLORS, rows)
        if len(known) >= 10 and nq > 0:
            low, bwd = R._combine_directed(R._row_bound(q_rows, q_count, rows, store._table), nq, s_bwd, n_bwd)
            if low + bwd > sorted(known)[9]:
                continue
        fwd, bwd = R._combine_directed(R._forward(q_y, q_x, q_n, q_real, store._table, store.offsets, store.runs,
                                                  c * D.N_COLORS, best), nq, s_bwd, n_bwd)
        known.append(fwd + bwd)
    return len(known)


def test_row_bound_never_exceeds_the_forward_sum(store_and_queries):
    store, queries = store_and_queries
    rows = np.empty(D.N_COLORS, np.int64)
    for q in queries:
        dt = D.squared_distance_transforms(q)
        q_y, q_x, q_n, q_real, prefix = R._query_arrays(q, dt)
        q_rows, q_count = R._query_rows(q)
        best = np.empty((D.N_COLORS, q_y.shape[1]), np.float32)
        for c in range(len(store)):
            R._backward(prefix, store.offsets, store.runs, c * D.N_COLORS, rows)
            low = R._row_bound(q_rows, q_count, rows, store._table)
            assert low <= R._forward(q_y, q_x, q_n, q_real, store._table, store.offsets, store.runs, c * D.N_COLORS,
                                     best)


def test_nearest_rows_of_a_mask():
    rng = np.random.default_rng(2)
    for _ in range(300):
        present = rng.random(40) < rng.uniform(0.02, 0.5)
        if not present.any():
            continue
        mask = int(sum(1 << int(r) for r in np.flatnonzero(present)))
        for y in range(40):
            want = min(int(np.min(np.abs(np.flatnonzero(present) - y))) ** 2, D.MISSING_SQ)
            assert R._nearest_row_sq(np.int64(mask), y) == want


def test_nearest_arguments(store_and_queries):
    store, queries = store_and_queries
    q = queries[0]
    dt = D.squared_distance_transforms(q)
    with pytest.raises(RerankStoreError, match="k must be"):
        store.nearest(q, dt, np.arange(5), 0)
    with pytest.raises(RerankStoreError, match="candidate indices"):
        store.nearest(q, dt, np.array([len(store)]), 3)
    with pytest.raises(RerankStoreError, match="exact squared DT"):
        store.nearest(q, D.quantize_dt(dt), np.arange(5), 3)
    idx, dist = store.nearest(q, dt, np.zeros(0, np.int64), 3)
    assert idx.shape == (0,) and dist.shape == (0,)
