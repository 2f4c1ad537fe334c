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
#: the per-stage cost of a build as docs/scale-bench/build_1m.py keeps it, in the artifacts folder
BUILD_STATS = "build_stats.json"
#: ``run_probe``'s size for "the database as built" (``probe_built``)
BUILT = 0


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
    chosen, info = index_codes.choose(
        words, q_words, kind=ic["kind"], flat_max_entries=ic["flat_max_entries"], nlist=ic["nlist"],
        target_recall=ic["target_recall"], shortlist=shortlist, rng=rng)
    def same_index(w: np.ndarray) -> CodeIndex:  # the chosen index over the searcher's own words, as load_index makes it
        if chosen.kind == "flat":
            return CodeIndex(w, "flat")
        return CodeIndex(w, chosen.kind, centroids=chosen.centroids, list_offsets=chosen.list_offsets,
                         list_ids=chosen.list_ids, nprobe=chosen.nprobe)

    searcher = FastSearcher(codes, store, encoder, index=same_index)
    del words, codes
    chosen = None  # only the searcher's own copy stays resident
    searcher.warm_up()
    return measure(searcher, store, queries, dts, nearest, shortlist, k) | {
        "database_size": int(n_total), "codes": "real" if n_total <= n_real else "synthetic",
        "real_entries": int(n_real), "index": info["kind"],
        "index_params": {key: info[key] for key in ("nlist", "nprobe") if key in info}}


def probe_built(artifacts: Path, cfg, queries: np.ndarray) -> dict:
    """``probe``'s figures for the database in ``artifacts`` as built: the tracker's own searcher
    (``load_searcher``: codes.h5, rerank.h5 and the index ``index-codes`` chose, search_index.h5)."""
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.distance import squared_distance_transforms
    from colorglove.runtime.rerank import RerankStore
    from colorglove.runtime.tracker import load_searcher

    store = RerankStore.load(art.default_path(artifacts, "colorglove.rerank"))
    dts = [squared_distance_transforms(q) for q in queries]
    nearest = np.array([store.distances(q, dt).min() for q, dt in zip(queries, dts, strict=True)])
    searcher = load_searcher(Path(artifacts), store)
    index_path = art.default_path(artifacts, "colorglove.search_index")
    info = {"kind": "flat"}
    if index_path.exists():
        with art.open_artifact(index_path, "colorglove.search_index") as a:
            info = json.loads(str(a.attrs["summary"]))
    return measure(searcher, store, queries, dts, nearest, cfg["search"]["shortlist"], cfg["search"]["k"]) | {
        "database_size": int(len(store)), "codes": "real", "real_entries": int(len(store)), "index": info["kind"],
        "index_params": {key: info[key] for key in ("nlist", "nprobe") if key in info},
        "index_build_recall": info.get("recall")}


def measure(searcher, store, queries: np.ndarray, dts: list, nearest: np.ndarray, shortlist: int, k: int) -> dict:
    """Lookup ms, shortlist ms, true-NN-in-shortlist and index recall of ``searcher`` over the queries
    (``nearest``: each query's exact nearest image distance over the whole database), and this
    process's memory."""
    from colorglove.pipeline.bench.context import proc_status_mb
    from colorglove.runtime.code_index import distance_recall
    from colorglove.runtime.hamming import pack_words

    index = searcher.index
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
            idx_recall.append(distance_recall(ham, hamming_top(searcher.words, pack_words(code[None])[0], shortlist)[1]))
    return {
        "lookup_ms": float(np.median(search_ms)), "lookup_ms_p95": float(np.percentile(search_ms, 95)),
        "lookup_wall_ms": float(np.median(wall_ms)),
        "hamming_ms": float(np.median(hamming_ms)),
        "recall_at_shortlist": float(np.mean(hit)),
        "index_recall": float(np.mean(idx_recall)) if idx_recall else 1.0,
        "rss_mb": proc_status_mb("self", "VmRSS"), "peak_rss_mb": proc_status_mb("self", "VmHWM"),
        "store_mb": store.nbytes / 2**20, "index_mb": (searcher.words.nbytes + index.nbytes) / 2**20,
        "n_queries": int(len(queries)), "shortlist": int(shortlist),
    }


def build_cost(folder: Path) -> dict:
    """The build's cost as ``docs/scale-bench/build_1m.py`` kept it (``BUILD_STATS`` in the artifacts
    folder): total and per-stage seconds, the build process's and the largest worker's peak RSS per
    stage, and the commit(s) that built it; nulls (and ``build_stats: None``) without the file."""
    path = Path(folder) / BUILD_STATS
    if not path.is_file():
        return {"build_s": None, "build_stage_s": None, "build_peak_mb": None, "build_peak_mb_worker": None,
                "build_commits": None, "build_stats": None}
    st = json.loads(path.read_text())
    stages = st.get("stages") or {}
    return {"build_s": float(sum(v["seconds"] for v in stages.values())),
            "build_stage_s": {k: v["seconds"] for k, v in stages.items()},
            "build_peak_mb": {k: v.get("peak_mb") for k, v in stages.items()},
            "build_peak_mb_worker": {k: v["peak_mb_worker"] for k, v in stages.items() if v.get("peak_mb_worker")},
            "build_commits": sorted({r["commit"] for r in st.get("runs", []) if r.get("commit")}),
            "build_finished": any(r.get("finished") for r in st.get("runs", [])),
            "build_stats": str(path)}


def check_same_glove(ctx, folder: Path) -> None:
    """The large database must be of the bench's glove: its held-out renders and clips are rendered with it."""
    from colorglove.pipeline.bench.inputs import glove_of
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.errors import InputError
    from colorglove.runtime.glove import Glove

    mine, theirs = glove_of(ctx), Glove.load(art.default_path(folder, "colorglove.glove"))
    if mine.faces.shape != theirs.faces.shape or not np.array_equal(mine.faces, theirs.faces) \
            or not np.allclose(mine.rest_vertices, theirs.rest_vertices):
        raise InputError(f"{folder}'s glove is not the bench's ({ctx.artifacts}): the scale section renders its "
                         "queries and clips with the bench's glove; build both with the same hand.* settings")


def large_coverage(ctx, folder: Path) -> list[dict]:
    """Figure 8's points on the large database: its nested random subsets (``coverage_sizes``), the
    held-out poses of the coverage section, pose distance over the database's poses and the exact
    image distance from the re-rank store (bit-identical to the DTs' ``distances_to``; features.h5,
    16 GB at 1M, is not read)."""
    from colorglove.pipeline.bench.coverage import coverage_rows, coverage_sizes
    from colorglove.pipeline.bench.inputs import glove_of, heldout_of
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.distance import squared_distance_transforms
    from colorglove.runtime.rerank import RerankStore

    store = RerankStore.load(art.default_path(folder, "colorglove.rerank"))
    with art.open_artifact(art.default_path(folder, "colorglove.database"), "colorglove.database") as a:
        poses = a["poses"].astype(np.float64)
    n = len(store)
    perm = np.random.default_rng(seed_for(ctx.cfg, "bench:coverage")).permutation(n)
    return coverage_rows(glove_of(ctx), heldout_of(ctx), poses,
                         lambda q: store.distances(q, squared_distance_transforms(q))[perm],
                         coverage_sizes(n, ctx.sizes.n_coverage_sizes), perm)


def tracking_clips(ctx) -> list[tuple[str, str]]:
    """(motion, background) of the tracking section's clips: every motion plain, some cluttered."""
    from colorglove.pipeline.authoring.motions import MOTIONS

    return [(m, "plain") for m in MOTIONS] + [(m, "cluttered") for m in ctx.sizes.cluttered]


def tracking_at(ctx, tracker) -> dict:
    """{clip: {variant: metric: value}} of ``tracker`` on the tracking section's clips (scalar metrics)."""
    from colorglove.pipeline.bench.evaluate import PAPER_VARIANTS
    from colorglove.pipeline.bench.inputs import clip_of
    from colorglove.pipeline.bench.tracking import evaluate_clip_all

    out = {}
    for motion, bg in tracking_clips(ctx):
        name = motion if bg == "plain" else f"{motion}-{bg}"
        runs = evaluate_clip_all(ctx, clip_of(ctx, motion, bg), tracker=tracker, variants=PAPER_VARIANTS)
        out[name] = {v: {k: x for k, x in m.items() if isinstance(x, (int, float)) or x is None}
                     for v, m in runs.items()}
    return out


def section_scale(ctx) -> None:
    """``scale.<N>``: lookup ms, recall, memory (and the build's seconds) at the built size and at 1M;
    with ``ctx.large_artifacts``, the large database as built (replacing the synthetic one of its size),
    its build cost, Figure 8 on it and the tracking clips at both sizes."""
    from colorglove.pipeline.bench.inputs import heldout_of, shared_tracker
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.tracker import Tracker

    held = heldout_of(ctx)
    rng = np.random.default_rng(seed_for(ctx.cfg, "bench:scale"))
    queries = camera_queries(held["tiny"][held["found"]], rng)
    n_built = int(ctx.cfg["poses"]["n_database"])
    large = ctx.large_artifacts
    n_large = None
    if large is not None:
        from colorglove.runtime import artifacts as art

        check_same_glove(ctx, large)
        with art.open_artifact(art.default_path(large, "colorglove.database"), "colorglove.database") as a:
            n_large = int(a["poses"].shape[0])
    # a quick run (and the test suite's) stops at ten times the built size: seconds, not a minute
    sizes = [n_built] + ([10 * n_built] if ctx.quick else [s for s in SYNTHETIC_SIZES if s > n_built])
    sizes = [s for s in sizes if s != n_large]  # a built database of that size replaces the synthetic one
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
        if large is not None:
            res = run_probe(large, ctx.cfg, BUILT, qfile, 0) | build_cost(large)
            res["artifacts"] = str(large)
            res["coverage"] = large_coverage(ctx, large)
            out[str(n_large)] = res
            notes.append(f"{n_large:,}: built ({large}); lookup with the tracker's own searcher; coverage on its "
                         "nested random subsets, image distance from its re-rank store"
                         + ("" if res["build_stats"] else f"; no {BUILD_STATS} there, so no build cost"))
    if large is not None:
        out[str(n_built)]["tracking"] = tracking_at(ctx, shared_tracker(ctx))
        out[str(n_large)]["tracking"] = tracking_at(ctx, Tracker.from_artifacts(large))
        means = mean_tracking(out[str(n_built)]["tracking"], out[str(n_large)]["tracking"])
        for j, n in enumerate((n_built, n_large)):
            out[str(n)]["tracking_mean_mpjpe_mm"] = {v: m[j] for v, m in means.items()}
        notes.append(f"tracking: the tracking section's clips ({len(tracking_clips(ctx))}) tracked at both sizes in this run")
    ctx.report["scale"] = out
    head = f"{len(queries)} held-out renders with camera-like label noise; each size in a process of its own"
    ctx.report["notes"]["scale"] = head + ("; " + "; ".join(notes) if notes else "")
    if large is not None:
        from colorglove.pipeline.bench import plots as bench_plots

        rows = {f"{n_built:,} (nested subsets)": ctx.report.get("coverage") or [],
                f"{n_large:,} (nested subsets)": out[str(n_large)]["coverage"]}
        ctx.plots.append(bench_plots.coverage_by_database(rows, ctx.out / "coverage_large.png"))


def markdown(r: dict) -> list[str]:
    """The report.md tables of the ``scale`` section (nothing when it was not measured): lookup by size,
    and for a built large database its build per stage, Figure 8 continued and the tracking clips."""
    sc = r.get("scale") or {}
    if not sc:
        return []

    def f(v, fmt=".2f"):
        return "" if v is None else format(v, fmt)

    L = ["## Scale (issue 20): lookup by database size", "",
         "| entries | codes | index | lookup ms (CPU) | shortlist ms | true NN in shortlist | exact top-300 recall "
         "| RSS MB | build s |", "|---|---|---|---|---|---|---|---|---|"]
    by_size = sorted(sc.items(), key=lambda kv: int(kv[0]))
    for n, v in by_size:
        params = ", ".join(f"{k} {p}" for k, p in (v.get("index_params") or {}).items())
        L.append(f"| {int(n):,} | {v.get('codes')} | {v.get('index')}{f' ({params})' if params else ''} | "
                 f"{f(v.get('lookup_ms'))} | {f(v.get('hamming_ms'))} | {f(v.get('recall_at_shortlist'))} | "
                 f"{f(v.get('index_recall'), '.3f')} | {f(v.get('rss_mb'), '.0f')} | {f(v.get('build_s'), '.0f')} |")
    L.append("")
    for n, v in by_size:
        if not v.get("build_stats"):
            continue
        workers = v.get("build_peak_mb_worker") or {}
        L += [f"### The {int(n):,}-entry build, per stage", "",
              f"From {v['build_stats']} (docs/scale-bench/build_1m.py; commit(s) {', '.join(v.get('build_commits') or [])}"
              f"{'' if v.get('build_finished') else '; not finished'}).", "",
              "| stage | seconds | peak RSS of the build process, MB | largest worker's peak RSS, MB |", "|---|---|---|---|"]
        L += [f"| {stage} | {f(sec, '.0f')} | {f((v.get('build_peak_mb') or {}).get(stage), '.0f')} | "
              f"{f(workers.get(stage), '.0f')} |" for stage, sec in (v.get("build_stage_s") or {}).items()]
        L += [f"| all | {f(v.get('build_s'), '.0f')} | | |", ""]
    covered = [(n, v["coverage"]) for n, v in by_size if v.get("coverage")]
    if covered:
        L += ["### Figure 8 continued: nearest neighbour of held-out poses by database", "",
              "| database | subset size | pose distance mean / p95, mm | image distance mean / p95 |", "|---|---|---|---|"]
        series = [(r.get("database_size"), r.get("coverage") or [])] + [(int(n), rows) for n, rows in covered]
        for built, rows in series:
            L += [f"| {int(built or 0):,} | {c['database_size']:,} | {f(c['pose_nn_mm'], '.1f')} / "
                  f"{f(c.get('pose_nn_mm_p95'), '.1f')} | {f(c.get('image_nn'), '.2f')} / {f(c.get('image_nn_p95'), '.2f')} |"
                  for c in rows]
        L += ["", "![coverage by database](coverage_large.png)", ""]
    tracked = [(int(n), v["tracking"]) for n, v in by_size if v.get("tracking")]
    if len(tracked) >= 2:
        (n_a, a), (n_b, b) = tracked[0], tracked[-1]
        L += [f"### Tracking the bench clips at {n_a:,} and {n_b:,} entries (MPJPE mm; found rate)", "",
              f"| clip | nn {n_a:,} | nn {n_b:,} | ik_smooth {n_a:,} | ik_smooth {n_b:,} | found {n_a:,} | found {n_b:,} |",
              "|---|---|---|---|---|---|---|"]
        for clip in a:
            if clip not in b:
                continue
            L.append(f"| {clip} | {f(a[clip]['nn'].get('mpjpe_mm'), '.1f')} | {f(b[clip]['nn'].get('mpjpe_mm'), '.1f')} | "
                     f"{f(a[clip]['ik_smooth'].get('mpjpe_mm'), '.1f')} | {f(b[clip]['ik_smooth'].get('mpjpe_mm'), '.1f')} | "
                     f"{f(a[clip]['ik_smooth'].get('found_rate'))} | {f(b[clip]['ik_smooth'].get('found_rate'))} |")
        means = mean_tracking(a, b)
        L.append(f"| mean | {f(means['nn'][0], '.1f')} | {f(means['nn'][1], '.1f')} | {f(means['ik_smooth'][0], '.1f')} | "
                 f"{f(means['ik_smooth'][1], '.1f')} | | |")
        L.append("")
    return L


def mean_tracking(a: dict, b: dict) -> dict[str, tuple[float | None, float | None]]:
    """{variant: (mean MPJPE over the clips both sizes tracked, at a, at b)}; None when no clip has one."""
    out = {}
    for v in ("nn", "ik", "ik_smooth"):
        pairs = [(a[c][v].get("mpjpe_mm"), b[c][v].get("mpjpe_mm")) for c in a if c in b]
        pairs = [(x, y) for x, y in pairs if x is not None and y is not None]
        out[v] = (float(np.mean([x for x, _ in pairs])), float(np.mean([y for _, y in pairs]))) if pairs else (None, None)
    return out


def run_probe(artifacts: Path, cfg, size: int, queries_file: Path, seed: int) -> dict:
    """``probe`` (``size`` ``BUILT``: ``probe_built``) in a fresh process (so its memory is the searcher's
    alone); returns its JSON."""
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
    queries = np.load(queries_file)
    res = probe_built(Path(artifacts), cfg, queries) if int(size) == BUILT else \
        probe(Path(artifacts), cfg, int(size), queries, int(seed))
    print(json.dumps(clean(res)))


if __name__ == "__main__":
    _main(sys.argv[1:])
