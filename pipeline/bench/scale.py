"""The bench's ``scale`` section: lookup at the built size and at synthetic larger sizes (issue 20).

``scale.<N>`` for the database actually built (N = ``poses.n_database``; codes and re-rank store
real) and for N = 1,000,000 (``SYNTHETIC_SIZES``; only sizes above the built one), whose codes
and re-rank store are synthetic, made from the real ones (``synthetic_words``, ``tiled_store``):

* codes: the real codes, then copies of them, each code XORed with the difference between a
  real code and its nearest different real code (a seeded pool of ``N_DELTAS`` such
  differences), so that the copies are as far from the originals as real neighbours are
  from each other and keep the real codes' bit statistics and correlations;
* re-rank store: the real entries' pixel runs repeated (entry ``i`` is real entry ``i % n``),
  so per-entry memory and re-rank cost are the real ones.

Each size is measured in a process of its own (``python -m colorglove.pipeline.bench.scale``),
which builds the searcher the tracker would have (the index ``index-codes`` chooses for that
size, under the configuration's ``[index]``), runs the queries and reports:

* ``lookup_ms``: median CPU ms (this thread's, immune to sharing the machine) of one
  ``FastSearcher.search`` (query DT and code, shortlist, exact re-rank, best k), one thread;
  ``lookup_wall_ms`` the same by the wall clock; ``hamming_ms`` the shortlist alone (CPU);
* ``recall_at_shortlist``: share of queries whose shortlist holds an entry at the exact
  nearest image distance of the whole database (the true nearest neighbour; at a synthetic
  size every copy of an entry has its distances, so the true nearest distance is the real
  database's);
* ``index_recall``: mean recall of the exact Hamming top ``search.shortlist`` (1 for the flat scan);
* ``rss_mb``: that process's resident memory after the lookups (Python, numba, codes, index,
  re-rank store; the tracker's memory-mapped ``database.h5`` pages come on top, a few MB);
* ``build_s``: the build's seconds over every stage (the ``build`` section's, when the report has
  them) at the built size; null at a synthetic size, which was not built.

Queries: the held-out poses' renders (``heldout_of``, as coverage and retrieval use), each
passed through ``train_codes.perturb_tiny`` (seeded) so they carry a camera's label noise.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from colorglove.runtime.hamming import hamming_top

#: synthetic database sizes the section measures beyond the built one (a quick run: ten times the built size)
SYNTHETIC_SIZES = (1_000_000,)
#: real code differences drawn for the synthetic copies
N_DELTAS = 5000


def delta_pool(words: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n', W)`` uint64: code XOR nearest different code, for up to n random real codes (n' <= n; zeros dropped)."""
    pick = np.sort(rng.choice(len(words), size=min(n, len(words)), replace=False))
    out = []
    for a in pick:
        idx, d = hamming_top(words, words[a], min(len(words), 64))
        far = idx[d > 0]
        if len(far):
            out.append(words[a] ^ words[far[0]])
    if not out:
        out.append(np.zeros(words.shape[1], np.uint64))
    return np.stack(out)


def synthetic_words(words: np.ndarray, n_total: int, rng: np.random.Generator, n_deltas: int = N_DELTAS) -> np.ndarray:
    """``(n_total, W)`` uint64 codes: the n real ones, then copies XORed with real neighbour differences."""
    n = len(words)
    if n_total <= n:
        return np.ascontiguousarray(words[:n_total])
    deltas = delta_pool(words, n_deltas, rng)
    out = np.empty((n_total, words.shape[1]), np.uint64)
    out[:n] = words
    for s in range(n, n_total, n):
        e = min(n_total, s + n)
        out[s:e] = words[: e - s] ^ deltas[rng.integers(0, len(deltas), size=e - s)]
    return out


def tiled_store(store, n_total: int):
    """A ``RerankStore`` of n_total entries, entry i being real entry ``i % n`` (the same runs)."""
    from colorglove.runtime.distance import N_COLORS
    from colorglove.runtime.rerank import RerankStore

    n = len(store)
    if n_total <= n:
        return store
    reps = -(-n_total // n)
    r = len(store.runs)
    if reps * r >= 2**31:
        raise ValueError(f"{reps * r} runs do not fit the store's int32 offsets")
    body = store.offsets[1:].astype(np.int64)
    offsets = np.concatenate([[0]] + [body + k * r for k in range(reps)])[: n_total * N_COLORS + 1]
    runs = np.tile(store.runs, (reps, 1))[: int(offsets[-1])]
    return RerankStore(offsets.astype(np.int32), runs, stored=store.stored)


def camera_queries(tiny: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``(Q, 40, 40)`` uint8: ``perturb_tiny`` of each non-empty tiny image."""
    from colorglove.pipeline.stages.train_codes import perturb_tiny

    return np.stack([perturb_tiny(t, rng) for t in tiny if t.any()])


def probe(artifacts: Path, cfg, n_total: int, queries: np.ndarray, seed: int) -> dict:
    """Build the searcher for ``n_total`` entries from the artifacts' codes and store, and measure it."""
    from colorglove.pipeline.bench.context import proc_status_mb
    from colorglove.pipeline.stages import index_codes
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.code_index import CodeIndex
    from colorglove.runtime.distance import squared_distance_transforms
    from colorglove.runtime.hamming import pack_words
    from colorglove.runtime.rerank import RerankStore
    from colorglove.runtime.search import BitEncoder, FastSearcher

    rng = np.random.default_rng(seed)
    with art.open_artifact(art.default_path(artifacts, "colorglove.codes"), "colorglove.codes") as a:
        encoder = BitEncoder.from_arrays(a["encoder/feature_index"], a["encoder/thresholds"])
        real = pack_words(a["codes"])
    store = RerankStore.load(art.default_path(artifacts, "colorglove.rerank"))
    n_real = len(store)
    shortlist, k = cfg["search"]["shortlist"], cfg["search"]["k"]
    # the true nearest distance of every query over the real entries (a copy has its original's distances)
    dts = [squared_distance_transforms(q) for q in queries]
    nearest = np.array([store.distances(q, dt).min() for q, dt in zip(queries, dts, strict=True)])
    words = synthetic_words(real, n_total, rng)
    store = tiled_store(store, n_total)
    codes = words.view(np.uint8)[:, : encoder.n_bytes]
    del real
    ic = cfg["index"]
    q_words = index_codes.query_words(store.tiny_images(), encoder, ic["n_queries"], rng) \
        if not (ic["kind"] == "flat" or (ic["kind"] == "auto" and n_total <= ic["flat_max_entries"])) else None
    index, info = index_codes.choose(
        words, q_words, kind=ic["kind"], flat_max_entries=ic["flat_max_entries"], nlist=ic["nlist"],
        target_recall=ic["target_recall"], shortlist=shortlist, rng=rng)
    def same_index(w: np.ndarray) -> CodeIndex:  # the chosen index over the searcher's own words, as load_index makes it
        if index.kind == "flat":
            return CodeIndex(w, "flat")
        return CodeIndex(w, index.kind, centroids=index.centroids, list_offsets=index.list_offsets,
                         list_ids=index.list_ids, nprobe=index.nprobe)

    searcher = FastSearcher(codes, store, encoder, index=same_index)
    del words, codes, index
    index = searcher.index
    searcher.warm_up()
    search_ms, wall_ms, hamming_ms, hit, idx_recall = [], [], [], [], []
    for q, dt, best in zip(queries, dts, nearest, strict=True):
        t0, w0 = time.thread_time(), time.perf_counter()
        searcher.search(q, k=k, shortlist=shortlist)
        search_ms.append(1e3 * (time.thread_time() - t0))
        wall_ms.append(1e3 * (time.perf_counter() - w0))
        code = searcher.encoder.encode(dt.reshape(1, -1))[0]
        t0 = time.thread_time()
        cand, ham = searcher.hamming_shortlist(code, shortlist)
        hamming_ms.append(1e3 * (time.thread_time() - t0))
        hit.append(bool(store.distances(q, dt, cand).min() <= best))
        if index.kind != "flat":
            from colorglove.runtime.code_index import distance_recall

            idx_recall.append(distance_recall(ham, hamming_top(searcher.words, pack_words(code[None])[0], shortlist)[1]))
    return {
        "database_size": int(n_total), "codes": "real" if n_total <= n_real else "synthetic",
        "real_entries": int(n_real), "index": info["kind"],
        "index_params": {key: info[key] for key in ("nlist", "nprobe") if key in info},
        "lookup_ms": float(np.median(search_ms)), "lookup_ms_p95": float(np.percentile(search_ms, 95)),
        "lookup_wall_ms": float(np.median(wall_ms)),
        "hamming_ms": float(np.median(hamming_ms)),
        "recall_at_shortlist": float(np.mean(hit)),
        "index_recall": float(np.mean(idx_recall)) if idx_recall else 1.0,
        "rss_mb": proc_status_mb("self", "VmRSS"), "peak_rss_mb": proc_status_mb("self", "VmHWM"),
        "store_mb": store.nbytes / 2**20, "index_mb": (searcher.words.nbytes + index.nbytes) / 2**20,
        "n_queries": int(len(queries)), "shortlist": int(shortlist),
    }


def section_scale(ctx) -> None:
    """``scale.<N>``: lookup ms, recall, memory (and the build's seconds) at the built size and at 1M."""
    from colorglove.pipeline.bench.inputs import heldout_of
    from colorglove.runtime.config import seed_for

    held = heldout_of(ctx)
    rng = np.random.default_rng(seed_for(ctx.cfg, "bench:scale"))
    queries = camera_queries(held["tiny"][held["found"]], rng)
    n_built = int(ctx.cfg["poses"]["n_database"])
    # a quick run (and the test suite's) stops at ten times the built size: seconds, not a minute
    sizes = [n_built] + ([10 * n_built] if ctx.quick else [s for s in SYNTHETIC_SIZES if s > n_built])
    build_s = ctx.report.get("build", {}).get("seconds") or {}
    out, notes = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        qfile = Path(tmp) / "queries.npy"
        np.save(qfile, queries)
        for size in sizes:
            res = run_probe(ctx.artifacts, ctx.cfg, size, qfile, seed_for(ctx.cfg, f"bench:scale:{size}"))
            res["build_s"] = float(sum(build_s.values())) if size == n_built and build_s else None
            res["build_stage_s"] = dict(build_s) if size == n_built and build_s else None
            out[str(size)] = res
            if size != n_built:
                notes.append(f"{size:,}: not built (synthetic codes and a tiled re-rank store from the {n_built:,} "
                             f"built entries); build_s null")
    ctx.report["scale"] = out
    ctx.report["notes"]["scale"] = (
        f"{len(queries)} held-out renders with camera-like label noise; each size in a process of its own; "
        + "; ".join(notes) if notes else f"{len(queries)} held-out renders with camera-like label noise")


def markdown(r: dict) -> list[str]:
    """The report.md table of the ``scale`` section (nothing when it was not measured)."""
    sc = r.get("scale") or {}
    if not sc:
        return []

    def f(v, fmt=".2f"):
        return "" if v is None else format(v, fmt)

    L = ["## Scale (issue 20): lookup by database size", "",
         "| entries | codes | index | lookup ms (CPU) | shortlist ms | true NN in shortlist | exact top-300 recall "
         "| RSS MB | build s |", "|---|---|---|---|---|---|---|---|---|"]
    for n, v in sorted(sc.items(), key=lambda kv: int(kv[0])):
        params = ", ".join(f"{k} {p}" for k, p in (v.get("index_params") or {}).items())
        L.append(f"| {int(n):,} | {v.get('codes')} | {v.get('index')}{f' ({params})' if params else ''} | "
                 f"{f(v.get('lookup_ms'))} | {f(v.get('hamming_ms'))} | {f(v.get('recall_at_shortlist'))} | "
                 f"{f(v.get('index_recall'), '.3f')} | {f(v.get('rss_mb'), '.0f')} | {f(v.get('build_s'), '.0f')} |")
    return L + [""]


def run_probe(artifacts: Path, cfg, size: int, queries_file: Path, seed: int) -> dict:
    """``probe`` in a fresh process (so its memory is the searcher's alone); returns its JSON."""
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        cfg_file = f.name
    try:
        Path(cfg_file).write_text(json.dumps({"preset": cfg.preset, "values": cfg.to_dict()}))
        cmd = [sys.executable, "-m", "colorglove.pipeline.bench.scale", str(artifacts), cfg_file, str(size),
               str(queries_file), str(seed)]
        res = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
        if res.returncode:
            raise RuntimeError(f"scale probe at {size} failed: {res.stderr.strip().splitlines()[-1:]}")
        return json.loads(res.stdout.strip().splitlines()[-1])
    finally:
        os.unlink(cfg_file)


def _main(argv: list[str]) -> None:
    from colorglove.pipeline.bench.context import clean
    from colorglove.runtime.config import Config

    artifacts, cfg_file, size, queries_file, seed = argv
    c = json.loads(Path(cfg_file).read_text())
    cfg = Config(c["values"], preset=c["preset"])
    print(json.dumps(clean(probe(Path(artifacts), cfg, int(size), np.load(queries_file), int(seed)))))


if __name__ == "__main__":
    _main(sys.argv[1:])
