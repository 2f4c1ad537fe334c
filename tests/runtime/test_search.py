"""Binary encoding and the shortlist + re-rank search (runtime/search.py)."""

import faiss
import numpy as np
import pytest

from colorglove.runtime import distance as D
from colorglove.runtime.search import (
    BitEncoder,
    NotFittedError,
    Searcher,
    SearchError,
    hamming_distances,
    unpack_codes,
)


def _layouts(rng, n_layouts, n_blobs=10):
    """Random blob layouts: (n_layouts, n_blobs, 4) rows of (cy, cx, radius, colour)."""
    return np.stack(
        [
            np.column_stack(
                [
                    rng.uniform(8, 32, n_blobs),
                    rng.uniform(8, 32, n_blobs),
                    rng.uniform(2.5, 6, n_blobs),
                    rng.integers(1, D.N_COLORS + 1, n_blobs),
                ]
            )
            for _ in range(n_layouts)
        ]
    )


def _render(layouts, which, rng, jitter):
    """Structured tiny images: layout ``which[i]`` with every blob moved by N(0, jitter) pixels."""
    yy, xx = np.mgrid[:40, :40]
    out = np.zeros((len(which), 40, 40), np.uint8)
    for i, w in enumerate(which):
        for cy, cx, r, c in layouts[w]:
            cy, cx = cy + rng.normal(0, jitter), cx + rng.normal(0, jitter)
            out[i][(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = int(c)
    return out


def _random_encoder(rng, n_bits):
    return BitEncoder.from_arrays(rng.integers(0, D.N_FEATURES, n_bits), rng.uniform(0, 300, n_bits))


@pytest.fixture(scope="module")
def database():
    rng = np.random.default_rng(0)
    layouts = _layouts(rng, 30)
    db = _render(layouts, np.repeat(np.arange(30), 20), rng, jitter=1.5)  # N = 600
    dt = D.squared_distance_transforms(db)
    queries = _render(layouts, rng.integers(0, 30, 40), rng, jitter=1.5)
    return db, dt, queries


def test_packing_matches_faiss_hamming():
    rng = np.random.default_rng(1)
    feats = rng.integers(0, D.MISSING_SQ + 1, (50, D.N_FEATURES)).astype(np.uint16)
    enc = _random_encoder(rng, 64)
    bits = enc.bits(feats)
    codes = enc.encode(feats)
    assert codes.shape == (50, 8) and codes.dtype == np.uint8
    # faiss's own packing of the same bits, and the documented bit order
    np.testing.assert_array_equal(codes, faiss.pack_bitstrings(bits.astype(np.int32), 1))
    n = 13
    np.testing.assert_array_equal((codes[:, n // 8] >> (n % 8)) & 1, bits[:, n])
    np.testing.assert_array_equal(unpack_codes(codes, 64), bits)
    faiss.omp_set_num_threads(1)
    index = faiss.IndexBinaryFlat(64)
    index.add(codes)
    fd, fi = index.search(codes[:5], 50)
    for q in range(5):
        ref = np.count_nonzero(bits[q] != bits, axis=1)
        np.testing.assert_array_equal(fd[q], ref[fi[q]])
        np.testing.assert_array_equal(hamming_distances(codes[q], codes), ref)


def test_bit_definition_is_strict_greater_than():
    enc = BitEncoder.from_arrays([0, 1, 2, 3, 4, 5, 6, 7], [5.0] * 8)
    feats = np.zeros((1, D.N_FEATURES), np.uint16)
    feats[0, :8] = [4, 5, 6, 5, 100, 0, 5, 6]
    np.testing.assert_array_equal(enc.bits(feats)[0], [0, 0, 1, 0, 1, 0, 0, 1])
    assert enc.encode(feats)[0, 0] == 0b10010100


def test_encoder_validation():
    with pytest.raises(SearchError, match="multiple of 8"):
        BitEncoder.from_arrays(np.arange(12), np.zeros(12))
    with pytest.raises(SearchError, match=r"\[0, 16000\)"):
        BitEncoder.from_arrays(np.full(8, 16000), np.zeros(8))
    with pytest.raises(NotFittedError, match="no bits"):
        BitEncoder().encode(np.zeros((1, D.N_FEATURES)))
    with pytest.raises(SearchError, match=r"\(N, 16000\)"):
        BitEncoder.from_arrays(np.arange(8), np.zeros(8)).encode(np.zeros((2, 99)))


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
@pytest.mark.parametrize("stored", ["uint8", "uint16"])
def test_full_shortlist_equals_bruteforce(database, stored):
    db, dt, queries = database
    dts = D.quantize_dt(dt) if stored == "uint8" else dt
    enc = _random_encoder(np.random.default_rng(2), 64)
    s = Searcher(enc.encode(dt), db, dts, enc)
    for q in queries[:15]:
        idx, dist = s.search(q, k=5, shortlist=len(db))
        bidx, bdist = s.search_bruteforce(q, k=5)
        np.testing.assert_array_equal(idx, bidx)
        np.testing.assert_allclose(dist, bdist, rtol=1e-12)
        assert np.all(np.diff(dist) >= 0)


def test_partial_shortlist_finds_most_true_neighbours(database):
    db, dt, queries = database
    enc = _random_encoder(np.random.default_rng(3), 128)
    s = Searcher(enc.encode(dt), db, D.quantize_dt(dt), enc)
    hits = [
        s.search(q, k=1, shortlist=len(db) // 4)[0][0] == s.search_bruteforce(q, k=1)[0][0] for q in queries
    ]
    assert np.mean(hits) >= 0.95


def test_search_results_are_consistent(database):
    db, dt, queries = database
    enc = _random_encoder(np.random.default_rng(4), 64)
    dts = D.quantize_dt(dt)
    s = Searcher(enc.encode(dt), db, dts, enc)
    idx, dist = s.search(queries[0], k=10, shortlist=50)
    assert idx.shape == (10,) and dist.shape == (10,) and len(set(idx.tolist())) == 10
    qdt = D.squared_distance_transforms(queries[0])
    np.testing.assert_allclose(dist, D.image_distance(queries[0], qdt, db[idx], dts[idx]), rtol=1e-9)
    idx2, dist2 = s.search(queries[0], k=10, shortlist=50)
    np.testing.assert_array_equal(idx, idx2)
    # the query's own entry is found at distance 0
    own, d0 = s.search(db[17], k=1)
    assert own[0] == 17 and d0[0] == 0.0


def test_small_database_and_bad_arguments(database):
    db, dt, _ = database
    enc = _random_encoder(np.random.default_rng(5), 32)
    s = Searcher(enc.encode(dt[:4]), db[:4], dt[:4], enc)
    idx, _ = s.search(db[0], k=10, shortlist=300)
    assert sorted(idx.tolist()) == [0, 1, 2, 3]
    with pytest.raises(SearchError, match="shortlist"):
        s.search(db[0], k=10, shortlist=5)
    with pytest.raises(SearchError, match="k must be"):
        s.search(db[0], k=0)
    with pytest.raises(SearchError, match="codes"):
        Searcher(enc.encode(dt[:3]), db[:4], dt[:4], enc)
    with pytest.raises(SearchError, match="dts"):
        Searcher(enc.encode(dt[:4]), db[:4], dt[:4].astype(np.float32), enc)
    with pytest.raises(D.TinyImageError, match="expected \\(40, 40\\)"):
        s.search(db[:2])
