"""The tracker's search (FastSearcher: compiled Hamming scan, re-rank from glove-pixel runs)
against the reference (Searcher: faiss and the stored distance transforms): identical
shortlists, distances and neighbours, bit for bit; the re-rank store and its artifact."""

from __future__ import annotations

import shutil

import faiss
import numpy as np
import pytest

from colorglove.runtime import artifacts as art
from colorglove.runtime import distance as D
from colorglove.runtime.hamming import hamming_top, pack_words
from colorglove.runtime.rerank import RerankStore, RerankStoreError, runs_from_tiny
from colorglove.runtime.search import BitEncoder, FastSearcher, Searcher, SearchError, hamming_distances


def _random_tiny(rng, n, density):
    tiny = np.zeros((n, 40, 40), np.uint8)
    mask = rng.random((n, 40, 40)) < density
    tiny[mask] = rng.integers(1, D.N_COLORS + 1, mask.sum())
    return tiny


def _blob_tiny(rng, n, n_blobs=12):
    yy, xx = np.mgrid[:40, :40]
    tiny = np.zeros((n, 40, 40), np.uint8)
    for i in range(n):
        for _ in range(n_blobs):
            cy, cx = rng.uniform(4, 36, 2)
            r = rng.uniform(1.5, 7)
            tiny[i][(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = rng.integers(1, D.N_COLORS + 1)
    return tiny


@pytest.fixture(scope="module")
def images():
    """Structured, sparse (most colours missing), dense, empty, single-pixel and full-row images."""
    rng = np.random.default_rng(11)
    single = np.zeros((2, 40, 40), np.uint8)
    single[0, 39, 0] = 7  # far corner: clipped distances
    single[1, 0, :] = 3  # one run the width of the image
    return np.concatenate([
        _blob_tiny(rng, 150), _blob_tiny(rng, 20, n_blobs=3), _random_tiny(rng, 10, 0.003),
        _random_tiny(rng, 10, 0.1), _random_tiny(rng, 6, 0.9), np.zeros((2, 40, 40), np.uint8), single,
    ])


def test_runs_paint_back_the_images(images):
    store = RerankStore.from_tiny(images)
    assert len(store) == len(images)
    for i in range(len(images)):
        np.testing.assert_array_equal(store.tiny(i), images[i])
    view = store.tiny_images()
    np.testing.assert_array_equal(view[[3, 0, 7]], images[[3, 0, 7]])
    np.testing.assert_array_equal(np.asarray(view), images)
    assert view.shape == images.shape and len(view) == len(images) and view[np.int64(5)].shape == (40, 40)
    offsets, runs = runs_from_tiny(images[:1])
    assert offsets.shape == (11,) and runs.shape[1] == 3
    assert np.all(runs[:, 1] <= runs[:, 2])


@pytest.mark.parametrize("stored", ["quantized", "exact"])
def test_rerank_distances_are_bit_identical_to_the_dt_store(images, stored):
    """Every pair (query, entry) of the set, including empty and clipped ones, both DT forms."""
    store = RerankStore.from_tiny(images, stored=stored)
    dt = D.squared_distance_transforms(images)
    db_dt = D.quantize_dt(dt) if stored == "quantized" else dt
    rng = np.random.default_rng(3)
    queries = np.concatenate([images[::7], _blob_tiny(rng, 10), np.roll(images[:10], 2, axis=2)])
    for q in queries:
        qdt = D.squared_distance_transforms(q)
        ref = D.distances_to(q, qdt, images, db_dt)
        got = store.distances(q, qdt)
        np.testing.assert_array_equal(got, ref)  # bit for bit, not approximately
    cand = np.array([5, 5, 0, len(images) - 1])
    np.testing.assert_array_equal(store.distances(queries[0], D.squared_distance_transforms(queries[0]), cand),
                                  D.distances_to(queries[0], D.squared_distance_transforms(queries[0]), images,
                                                 db_dt, cand))


def test_rerank_store_validation(images):
    offsets, runs = runs_from_tiny(images[:3])
    with pytest.raises(RerankStoreError, match="offsets must rise"):
        RerankStore(offsets[::-1].copy(), runs)
    with pytest.raises(RerankStoreError, match=r"\(R, 3\) uint8"):
        RerankStore(offsets, runs.astype(np.int32))
    bad = runs.copy()
    bad[0, 0] = 40
    with pytest.raises(RerankStoreError, match="40x40"):
        RerankStore(offsets, bad)
    with pytest.raises(RerankStoreError, match="stored must be"):
        RerankStore(offsets, runs, stored="approximate")
    store = RerankStore(offsets, runs)
    q = images[0]
    with pytest.raises(RerankStoreError, match="exact squared DT"):
        store.distances(q, D.quantize_dt(D.squared_distance_transforms(q)))
    with pytest.raises(RerankStoreError, match=r"in \[0, 3\)"):
        store.distances(q, D.squared_distance_transforms(q), np.array([3]))
    with pytest.raises(RerankStoreError, match="not in"):
        store.tiny(3)


@pytest.mark.parametrize("n_bits, n, dup", [(8, 500, 0.6), (16, 3000, 0.5), (64, 2000, 0.0), (192, 5000, 0.0),
                                            (72, 700, 0.3)])
def test_hamming_top_is_faiss_shortlist_with_ties_to_the_lower_index(n_bits, n, dup):
    rng = np.random.default_rng(n_bits)
    codes = rng.integers(0, 256, (n, n_bits // 8), dtype=np.uint8)
    codes[rng.random(n) < dup] = codes[0]  # many exact ties
    faiss.omp_set_num_threads(1)
    index = faiss.IndexBinaryFlat(n_bits)
    index.add(codes)
    words = pack_words(codes)
    for qi in range(12):
        q = codes[rng.integers(0, n)] if qi % 2 else rng.integers(0, 256, n_bits // 8, dtype=np.uint8)
        for m in (1, 10, 300, n + 5):
            idx, d = hamming_top(words, pack_words(q[None])[0], m)
            h = hamming_distances(q, codes)
            ref = np.lexsort((np.arange(n), h))[: min(m, n)]
            np.testing.assert_array_equal(idx, ref)
            np.testing.assert_array_equal(d, h[idx])
            _, fi = index.search(q[None], min(m, n))
            np.testing.assert_array_equal(np.sort(idx), np.sort(fi[0]))  # the set the re-rank sees


def _searchers(images, n_bits, seed):
    dt = D.squared_distance_transforms(images)
    enc = BitEncoder.from_arrays(np.random.default_rng(seed).integers(0, D.N_FEATURES, n_bits),
                                 np.random.default_rng(seed + 1).uniform(0, 400, n_bits))
    codes = enc.encode(dt)
    return Searcher(codes, images, D.quantize_dt(dt), enc), FastSearcher(codes, RerankStore.from_tiny(images), enc)


@pytest.mark.parametrize("n_bits", [16, 64])
def test_fast_searcher_equals_the_reference(images, n_bits):
    """16 bits: coarse codes, so that the shortlist's last distance is shared by many entries."""
    ref, fast = _searchers(images, n_bits, seed=n_bits)
    rng = np.random.default_rng(5)
    queries = np.concatenate([images[::9], np.roll(images[:12], 1, axis=1), _blob_tiny(rng, 8)])
    for q in queries:
        for k, shortlist in ((10, 50), (1, 10), (10, len(images) + 20)):
            _, code = ref.encode_query(q)
            rc, _ = ref.hamming_shortlist(code, shortlist)
            fc, fh = fast.hamming_shortlist(code, shortlist)
            np.testing.assert_array_equal(np.sort(rc), np.sort(fc))
            ri, rd = ref.search(q, k=k, shortlist=shortlist)
            fi, fd = fast.search(q, k=k, shortlist=shortlist)
            np.testing.assert_array_equal(fi, ri)
            np.testing.assert_array_equal(fd, rd)
        bi, bd = ref.search_bruteforce(q, k=5)
        fbi, fbd = fast.search_bruteforce(q, k=5)
        np.testing.assert_array_equal(fbi, bi)
        np.testing.assert_array_equal(fbd, bd)
    np.testing.assert_array_equal(fast.codes, ref.codes)
    assert len(fast) == len(ref)


def test_fast_searcher_arguments(images):
    ref, fast = _searchers(images[:20], 32, seed=1)
    with pytest.raises(SearchError, match="codes"):
        FastSearcher(ref.codes[:19], RerankStore.from_tiny(images[:20]), ref.encoder)
    with pytest.raises(SearchError, match="RerankStore"):
        FastSearcher(ref.codes, images[:20], ref.encoder)
    with pytest.raises(SearchError, match="shortlist"):
        fast.search(images[0], k=10, shortlist=5)
    with pytest.raises(SearchError, match="bytes"):
        fast.hamming_shortlist(np.zeros(3, np.uint8), 10)


# --------------------------------------------------------------------------- on built artifacts


def test_tracker_searches_the_rerank_store_exactly_like_the_dt_store(tiny_artifacts):
    """The session's database: the tracker's FastSearcher against the reference on features.h5."""
    from colorglove.runtime.database import load_dts
    from colorglove.runtime.tracker import Tracker

    tracker = Tracker.from_artifacts(tiny_artifacts)
    fast = tracker.searcher
    assert isinstance(fast, FastSearcher)
    with art.open_artifact(tiny_artifacts / "database.h5", "colorglove.database") as a:
        tiny = a["tiny"]
    np.testing.assert_array_equal(np.asarray(tracker.database.tiny), tiny)
    ref = Searcher(np.array(fast.codes), tiny, load_dts(tiny_artifacts / "features.h5"), fast.encoder)
    rng = np.random.default_rng(0)
    queries = np.concatenate([tiny[rng.integers(0, len(tiny), 20)], np.roll(tiny[:20], 1, axis=2)])
    for q in queries:
        _, code = ref.encode_query(q)
        np.testing.assert_array_equal(np.sort(fast.hamming_shortlist(code, tracker.shortlist)[0]),
                                      np.sort(ref.hamming_shortlist(code, tracker.shortlist)[0]))
        fi, fd = fast.search(q, k=tracker.k, shortlist=tracker.shortlist)
        ri, rd = ref.search(q, k=tracker.k, shortlist=tracker.shortlist)
        np.testing.assert_array_equal(fi, ri)
        np.testing.assert_array_equal(fd, rd)


def test_tracker_names_a_missing_or_stale_rerank_store_and_its_command(tiny_artifacts, tiny_config, tmp_path):
    from colorglove.pipeline.stages import rerank
    from colorglove.runtime.tracker import Tracker

    folder = tmp_path / "art"
    shutil.copytree(tiny_artifacts, folder, ignore=shutil.ignore_patterns("training", "features.h5"))
    (folder / "rerank.h5").unlink()
    with pytest.raises(art.MissingArtifactError, match=r"rerank\.h5: does not exist.*`colorglove rerank-store`"):
        Tracker.from_artifacts(folder)
    rerank.run(tiny_config, folder)
    Tracker.from_artifacts(folder)  # features.h5 is not needed any more
    # a database rebuilt since: the store is stale and says so
    with art.open_artifact(folder / "database.h5", "colorglove.database") as a:
        data = {k: a[k] for k in ("tiny", "poses", "crop", "render_camera")}
        data["patch"] = a["patch"]
        config = a.config
    data["tiny"][0] = 0
    art.write_artifact(folder / "database.h5", "colorglove.database", config=config, datasets=data)
    with pytest.raises(art.StaleArtifactError, match=r"rerank\.h5: was built from database.*`colorglove rerank-store`"):
        Tracker.from_artifacts(folder)


def test_mapped_database_equals_the_read_one_and_never_writes_the_file(tiny_artifacts, tmp_path):
    from colorglove.runtime.database import Database
    from colorglove.runtime.rerank import RerankStore

    path = tmp_path / "database.h5"
    shutil.copy2(tiny_artifacts / "database.h5", path)
    before = path.read_bytes()
    read = Database.load(path)
    mapped = Database.load(path, tiny=RerankStore.load(tiny_artifacts / "rerank.h5").tiny_images(), mapped=True)
    assert isinstance(mapped.poses, np.memmap) and len(mapped) == len(read)
    for name in ("poses", "crop", "patch_centroid", "patch_visible", "patch_vertex"):
        np.testing.assert_array_equal(getattr(mapped, name), getattr(read, name))
    np.testing.assert_array_equal(mapped.palm_centre, read.palm_centre)
    np.testing.assert_array_equal(mapped.tiny[[0, 3]], read.tiny[[0, 3]])
    mapped.poses[0, 0] += 1.0  # copy-on-write: this process's copy only
    del mapped
    assert path.read_bytes() == before
    with pytest.raises(art.ArtifactError, match="tiny images given"):
        Database.load(path, tiny=np.zeros((3, 40, 40), np.uint8))
