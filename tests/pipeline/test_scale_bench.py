"""The bench's ``scale`` section: its synthetic databases, and a run on the tiny preset."""

from __future__ import annotations

import json

import numpy as np

from colorglove.pipeline.bench import scale
from colorglove.pipeline.bench.report import run_bench
from colorglove.runtime.distance import squared_distance_transforms
from colorglove.runtime.hamming import pack_words
from colorglove.runtime.rerank import RerankStore


def random_tiny(n: int, rng: np.random.Generator) -> np.ndarray:
    tiny = np.zeros((n, 40, 40), np.uint8)
    for t in tiny:
        y, x = rng.integers(5, 30, size=2)
        t[y : y + 8, x : x + 6] = rng.integers(1, 11, size=(8, 6))
    return tiny


def test_a_tiled_store_gives_entry_i_the_distances_of_real_entry_i_mod_n():
    rng = np.random.default_rng(0)
    tiny = random_tiny(50, rng)
    store = RerankStore.from_tiny(tiny)
    big = scale.tiled_store(store, 137)
    assert len(big) == 137
    q = tiny[7]
    d_small = store.distances(q, squared_distance_transforms(q))
    d_big = big.distances(q, squared_distance_transforms(q))
    np.testing.assert_array_equal(d_big, d_small[np.arange(137) % 50])
    np.testing.assert_array_equal(big.tiny(120), tiny[20])


def test_synthetic_codes_keep_the_real_ones_and_copy_them_at_real_neighbour_distances():
    rng = np.random.default_rng(1)
    centres = rng.integers(0, 256, size=(30, 24), dtype=np.uint8)
    codes = centres[rng.integers(0, 30, size=2000)] ^ (rng.integers(0, 256, (2000, 24), dtype=np.uint8)
                                                      & rng.integers(0, 256, (2000, 24), dtype=np.uint8)
                                                      & rng.integers(0, 256, (2000, 24), dtype=np.uint8))
    words = pack_words(codes)
    out = scale.synthetic_words(words, 5000, np.random.default_rng(2))
    assert out.shape == (5000, words.shape[1])
    np.testing.assert_array_equal(out[:2000], words)
    moved = np.bitwise_count(out[2000:4000] ^ words).sum(axis=1)
    deltas = scale.delta_pool(words, 500, np.random.default_rng(3))
    # each copy is moved by one real code's difference to its nearest other code, never by nothing
    assert moved.min() > 0 and np.median(moved) <= np.median(np.bitwise_count(deltas).sum(axis=1)) + 2
    # the same seed, the same codes
    np.testing.assert_array_equal(out, scale.synthetic_words(words, 5000, np.random.default_rng(2)))


def test_the_section_runs_on_the_tiny_preset(tmp_path, tiny_config, tiny_artifacts):
    report = run_bench(tiny_config, tmp_path, artifacts=tiny_artifacts, quick=True,
                       sections=(("scale", scale.section_scale),))
    assert report["errors"] == {}, report["errors"]
    sc = report["scale"]
    assert set(sc) == {"480", "4800"}
    real, synth = sc["480"], sc["4800"]
    assert real["codes"] == "real" and synth["codes"] == "synthetic"
    for v in (real, synth):
        assert v["lookup_ms"] > 0 and v["hamming_ms"] > 0 and v["rss_mb"] > 0
        assert 0.0 <= v["recall_at_shortlist"] <= 1.0 and v["index"] == "flat" and v["index_recall"] == 1.0
    # ten times the entries, the real ones tiled: a bigger store
    assert synth["store_mb"] > real["store_mb"]
    assert synth["build_s"] is None and "not built" in report["notes"]["scale"]
    assert json.loads((tmp_path / "report.json").read_text())["scale"] == sc
    assert "## Scale (issue 20)" in (tmp_path / "report.md").read_text()
