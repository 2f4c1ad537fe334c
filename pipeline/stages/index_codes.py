"""Stage `index-codes`: choose how the tracker searches the codes, measure it, store it (search_index.h5).

Up to ``index.flat_max_entries`` entries (and always with ``index.kind = "flat"``) the choice is
the exact flat scan, and the file records only that, so a database of that size is searched
exactly as before.  Above it (or with ``kind = "ivf"``) an inverted file is trained on the codes
(``colorglove.runtime.code_index``: binary k-means, ``index.nlist`` cells) and ``nprobe`` is
the smallest of 1, 2, 3, 5, 8, 12, ... (x 1.5) whose mean recall of the exact Hamming top ``search.shortlist`` on
``index.n_queries`` camera-like variants of database entries (``train_codes.perturb_tiny``,
seeded) reaches ``index.target_recall``.  The measured recall at every nprobe tried is stored
with the choice.  Seconds at 100,000 entries; about a minute at 1,000,000.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime.code_index import SCHEMA, CodeIndex, build_lists, distance_recall, train_centroids
from colorglove.runtime.config import Config, seed_for
from colorglove.runtime.hamming import hamming_top, pack_words

log = logging.getLogger("colorglove")


def default_nlist(n: int) -> int:
    """Cells for N codes: 2 * sqrt(N) rounded to a power of two (2,048 at 1,000,000), at most N."""
    return int(min(n, 2 ** round(np.log2(max(1.0, 2.0 * np.sqrt(n))))))


def query_words(tiny: np.ndarray, encoder, n: int, rng: np.random.Generator) -> np.ndarray:
    """Codes ``(n, W)`` uint64 of camera-like variants (``perturb_tiny``) of n random entries' tiny images."""
    from colorglove.pipeline.stages.train_codes import perturb_tiny
    from colorglove.runtime.distance import N_FEATURES, squared_distance_transforms

    pick = np.sort(rng.choice(len(tiny), size=min(n, len(tiny)), replace=False))
    q = np.stack([perturb_tiny(np.asarray(tiny[i]), rng) for i in pick])
    return pack_words(encoder.encode(squared_distance_transforms(q).reshape(len(q), N_FEATURES)))


def measure_recall(index: CodeIndex, queries: np.ndarray, m: int, exact: list | None = None) -> float:
    """Mean ``distance_recall`` of ``index``'s top m against the flat scan's over ``queries (Q, W)``."""
    if exact is None:
        exact = [hamming_top(index.words, q, m)[1] for q in queries]
    return float(np.mean([distance_recall(index.search(q, m)[1], e) for q, e in zip(queries, exact, strict=True)]))


def choose(words: np.ndarray, queries: np.ndarray, *, kind: str, flat_max_entries: int, nlist: int,
           target_recall: float, shortlist: int, rng: np.random.Generator) -> tuple[CodeIndex, dict]:
    """The index for ``words (N, W)`` and what was measured to choose it (module docstring)."""
    n = len(words)
    if kind == "flat" or (kind == "auto" and n <= flat_max_entries):
        return CodeIndex(words, "flat"), {"kind": "flat", "recall": 1.0, "reason": (
            "forced by index.kind" if kind == "flat" else f"{n} entries <= index.flat_max_entries ({flat_max_entries})")}
    nlist = nlist or default_nlist(n)
    t0 = time.perf_counter()
    centroids = train_centroids(words, nlist, rng)
    offsets, ids = build_lists(words, centroids)
    train_s = time.perf_counter() - t0
    exact = [hamming_top(words, q, shortlist)[1] for q in queries]
    tried = {}
    nprobe = 1
    while True:
        index = CodeIndex(words, "ivf", centroids=centroids, list_offsets=offsets, list_ids=ids, nprobe=nprobe)
        tried[nprobe] = measure_recall(index, queries, shortlist, exact)
        log.info("index-codes: ivf nlist %d nprobe %d: recall of the exact top %d %.4f", nlist, nprobe,
                 shortlist, tried[nprobe])
        if tried[nprobe] >= target_recall or nprobe >= nlist:
            break
        nprobe = min(max(nprobe + 1, round(1.5 * nprobe)), nlist)  # 1, 2, 3, 5, 8, 12, 18, 27, 40, 60, ...
    reason = f"{n} entries > index.flat_max_entries ({flat_max_entries})" if kind == "auto" else "forced by index.kind"
    return index, {"kind": "ivf", "nlist": int(nlist), "nprobe": int(nprobe), "recall": tried[nprobe],
                   "recall_by_nprobe": {str(k): v for k, v in tried.items()}, "train_s": train_s,
                   "largest_cell": int(np.diff(offsets).max()), "reason": reason}


def datasets_of(index: CodeIndex) -> dict[str, np.ndarray]:
    """What search_index.h5 holds besides its attributes (empty arrays for the flat scan)."""
    if index.kind == "flat":
        w = index.words.shape[1]
        return {"centroids": np.zeros((0, w), np.uint64), "list_offsets": np.zeros(1, np.int64),
                "list_ids": np.zeros(0, np.int64)}
    return {"centroids": index.centroids, "list_offsets": index.list_offsets, "list_ids": index.list_ids}


def run(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Choose, measure and write search_index.h5 from codes.h5 (+ database.h5's tiny images); returns its path."""
    from colorglove.runtime.search import BitEncoder

    p = stages.plan(cfg, artifacts, SCHEMA, inputs={"codes": "colorglove.codes", "database": "colorglove.database"},
                    sections=("index", "search"), overwrite=overwrite)
    if p.current:
        return p.out
    ic = cfg["index"]
    with art.open_artifact(p.inputs["codes"], "colorglove.codes") as a:
        encoder = BitEncoder.from_arrays(a["encoder/feature_index"], a["encoder/thresholds"])
        words = pack_words(a["codes"])
    queries = np.zeros((0, words.shape[1]), np.uint64)
    if not (ic["kind"] == "flat" or (ic["kind"] == "auto" and len(words) <= ic["flat_max_entries"])):
        with art.open_artifact(p.inputs["database"], "colorglove.database") as a:
            queries = query_words(a["tiny"], encoder, ic["n_queries"], np.random.default_rng(seed_for(cfg, "index:queries")))
    index, info = choose(words, queries, kind=ic["kind"], flat_max_entries=ic["flat_max_entries"], nlist=ic["nlist"],
                         target_recall=ic["target_recall"], shortlist=cfg["search"]["shortlist"],
                         rng=np.random.default_rng(seed_for(cfg, "index:train")))
    info["n_entries"] = int(len(words))
    info["n_queries"] = int(len(queries))
    log.info("index-codes: %s (%s)", info["kind"], info["reason"])
    attrs = {"kind": info["kind"], "nprobe": int(info.get("nprobe", 0)), "summary": json.dumps(info)}
    return art.write_artifact(p.out, SCHEMA, config=cfg, inputs=p.inputs, depends=p.depends,
                              datasets=datasets_of(index), attrs=attrs)
