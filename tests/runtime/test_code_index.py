"""The shortlist's index (colorglove.runtime.code_index): the flat scan is exact, the inverted file
finds the exact top-m on a clustered million-code set, and the stage's choice by size."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.pipeline.stages.index_codes import choose, default_nlist, measure_recall
from colorglove.runtime.code_index import (
    CodeIndex,
    CodeIndexError,
    build_lists,
    distance_recall,
    train_centroids,
)
from colorglove.runtime.hamming import pack_words


def sparse_bits(shape: tuple[int, int], k: int, rng: np.random.Generator) -> np.ndarray:
    """uint8 bytes whose bits are 1 with probability 2^-k each (the AND of k random bytes)."""
    out = rng.integers(0, 256, size=shape, dtype=np.uint8)
    for _ in range(k - 1):
        out &= rng.integers(0, 256, size=shape, dtype=np.uint8)
    return out


def clustered_codes(n: int, n_centres: int, n_bytes: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """(n, n_bytes) uint8: random centre codes, each code its centre with every bit flipped with probability 2^-k."""
    centres = rng.integers(0, 256, size=(n_centres, n_bytes), dtype=np.uint8)
    return centres[rng.integers(0, n_centres, size=n)] ^ sparse_bits((n, n_bytes), k, rng)


def brute_top(codes: np.ndarray, q: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    d = np.bitwise_count(codes ^ q[None]).sum(axis=1)
    order = np.lexsort((np.arange(len(d)), d))[:m]
    return order, d[order]


def test_the_flat_index_is_the_exact_scan():
    rng = np.random.default_rng(1)
    codes = clustered_codes(20_000, 50, 24, 3, rng)
    index = CodeIndex(pack_words(codes), "flat")
    for q in codes[rng.choice(len(codes), 20, replace=False)] ^ np.uint8(3):
        idx, d = index.search(pack_words(q[None])[0], 300)
        ref_idx, ref_d = brute_top(codes, q, 300)
        np.testing.assert_array_equal(idx, ref_idx)
        np.testing.assert_array_equal(d, ref_d)


def test_the_inverted_file_with_every_cell_probed_is_exact():
    rng = np.random.default_rng(2)
    codes = clustered_codes(5000, 40, 24, 3, rng)
    words = pack_words(codes)
    cent = train_centroids(words, 32, np.random.default_rng(0))
    off, ids = build_lists(words, cent)
    index = CodeIndex(words, "ivf", centroids=cent, list_offsets=off, list_ids=ids, nprobe=32)
    for q in codes[:10] ^ np.uint8(17):
        idx, d = index.search(pack_words(q[None])[0], 300)
        ref_idx, ref_d = brute_top(codes, q, 300)
        np.testing.assert_array_equal(idx, ref_idx)  # (distance, index) order, ties to the lower index
        np.testing.assert_array_equal(d, ref_d)


@pytest.mark.slow  # ~10 s: a million codes and a k-means
def test_a_million_codes_keep_their_exact_shortlist_through_the_inverted_file():
    """Seeded clustered 192-bit codes; the stage's nprobe search for recall 0.95 on perturbed entries,
    then the recall of the exact top 300 on other queries.  A wrong index (lists that do not hold
    each code's own cell) falls far below the bound, as the last assertion shows."""
    rng = np.random.default_rng(3)
    codes = clustered_codes(1_000_000, 3000, 24, 4, rng)
    words = pack_words(codes)

    def queries(k: int) -> np.ndarray:
        q = codes[rng.choice(len(codes), k, replace=False)]
        return pack_words(q ^ sparse_bits(q.shape, 5, rng))

    index, info = choose(words, queries(60), kind="ivf", flat_max_entries=0, nlist=256, target_recall=0.95,
                         shortlist=300, rng=np.random.default_rng(0))
    assert info["kind"] == "ivf" and index.kind == "ivf" and info["recall"] >= 0.95
    assert index.nprobe < index.nlist  # it did not have to scan everything
    held = queries(40)
    assert measure_recall(index, held, 300) >= 0.9
    wrong = CodeIndex(words, "ivf", centroids=index.centroids, list_offsets=index.list_offsets,
                      list_ids=np.random.default_rng(9).permutation(len(words)), nprobe=index.nprobe)
    assert measure_recall(wrong, held, 300) < 0.5


def test_the_choice_by_size_stays_flat_up_to_the_limit():
    rng = np.random.default_rng(4)
    words = pack_words(clustered_codes(3000, 20, 8, 3, rng))
    q = words[:5]
    index, info = choose(words, q, kind="auto", flat_max_entries=3000, nlist=0, target_recall=0.99,
                         shortlist=50, rng=rng)
    assert index.kind == "flat" and info["kind"] == "flat"
    index, info = choose(words, q, kind="auto", flat_max_entries=2999, nlist=0, target_recall=0.99,
                         shortlist=50, rng=rng)
    assert index.kind == "ivf" and info["nlist"] == default_nlist(3000) and info["recall"] >= 0.99
    index, info = choose(words, q, kind="flat", flat_max_entries=0, nlist=0, target_recall=0.99,
                         shortlist=50, rng=rng)
    assert index.kind == "flat"


def test_distance_recall_counts_ties_at_the_last_distance_once():
    assert distance_recall(np.array([1, 2, 3]), np.array([1, 2, 3])) == 1.0
    assert distance_recall(np.array([1, 3, 3]), np.array([1, 2, 3])) == pytest.approx(2 / 3)
    assert distance_recall(np.array([1, 2, 4]), np.array([1, 2, 3])) == pytest.approx(2 / 3)


def test_bad_index_arrays_are_typed_errors():
    words = pack_words(np.zeros((10, 8), np.uint8))
    with pytest.raises(CodeIndexError, match="kind"):
        CodeIndex(words, "hnsw")
    with pytest.raises(CodeIndexError, match="permutation"):
        CodeIndex(words, "ivf", centroids=words[:2], list_offsets=[0, 5, 10], list_ids=np.zeros(10), nprobe=1)
    with pytest.raises(CodeIndexError, match="list_offsets"):
        CodeIndex(words, "ivf", centroids=words[:2], list_offsets=[0, 5, 9], list_ids=np.arange(10), nprobe=1)
    with pytest.raises(CodeIndexError, match="nlist"):
        train_centroids(words, 11, np.random.default_rng(0))
