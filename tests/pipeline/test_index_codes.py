"""Stage `index-codes` on the tiny database: the choice is stored in search_index.h5 and the tracker uses it."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from colorglove.pipeline.stages import index_codes
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import resolve
from colorglove.runtime.rerank import RerankStore
from colorglove.runtime.tracker import Tracker, load_searcher


@pytest.fixture()
def folder(tmp_path, tiny_artifacts):
    """A copy of the tiny artifacts (the session's folder is read-only for tests)."""
    dst = tmp_path / "art"
    shutil.copytree(tiny_artifacts, dst)
    (dst / "search_index.h5").unlink(missing_ok=True)
    return dst


def test_the_default_choice_is_the_flat_scan_and_changes_nothing(folder, tiny_config):
    store = RerankStore.load(folder / "rerank.h5")
    before = load_searcher(folder, store)  # no search_index.h5: the flat scan
    assert before.index.kind == "flat"
    out = index_codes.run(tiny_config, folder)
    with art.open_artifact(out, "colorglove.search_index") as a:
        assert a.attrs["kind"] == "flat"
    after = load_searcher(folder, store)
    assert after.index.kind == "flat"
    for i in range(0, len(store), 37):
        q = store.tiny(i)
        np.testing.assert_array_equal(after.search(q)[0], before.search(q)[0])


def test_an_inverted_file_is_stored_and_the_tracker_searches_with_it(folder, tiny_overrides):
    cfg = resolve("small", [*tiny_overrides, "index.kind=ivf", "index.nlist=8", "index.target_recall=0.9"])
    out = index_codes.run(cfg, folder)
    with art.open_artifact(out, "colorglove.search_index") as a:
        assert a.attrs["kind"] == "ivf"
        nprobe = int(a.attrs["nprobe"])
        ids = a["list_ids"][()]
        import json

        info = json.loads(a.attrs["summary"])
    assert info["nlist"] == 8 and 1 <= nprobe <= 8 and info["recall"] >= 0.9
    assert sorted(ids) == list(range(len(ids)))
    tracker = Tracker.from_artifacts(folder)
    index = tracker.searcher.index
    assert index.kind == "ivf" and index.nprobe == nprobe and index.nlist == 8
    # the shortlist the tracker takes is the index's, not the flat scan's
    store = tracker.searcher.store
    code = tracker.searcher.encode_query(store.tiny(5))[1]
    idx, _ = tracker.searcher.hamming_shortlist(code, 20)
    from colorglove.runtime.hamming import pack_words

    np.testing.assert_array_equal(idx, index.search(pack_words(code[None])[0], 20)[0])


def test_a_stale_index_is_refused_by_name(folder, tiny_config):
    index_codes.run(tiny_config, folder)
    # codes.h5 rewritten with other codes: its content hash changes, search_index.h5 is stale
    with h5py.File(folder / "codes.h5", "r") as f:
        datasets = {"codes": f["codes"][()] ^ np.uint8(1),
                    "encoder": {"feature_index": f["encoder/feature_index"][()],
                                "thresholds": f["encoder/thresholds"][()]}}
    art.write_artifact(folder / "codes.h5", "colorglove.codes", config=tiny_config, datasets=datasets)
    with pytest.raises(art.StaleArtifactError, match=r"search_index\.h5.*`colorglove index-codes`"):
        load_searcher(folder, RerankStore.load(folder / "rerank.h5"))
