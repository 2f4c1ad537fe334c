"""Section 3 of the bench, retrieval (Figure 9): queries are held-out renders perturbed by
``train_codes.perturb_tiny`` and normalized frames of the medley clip; the
true neighbour comes from brute force against the stored DTs (what the
re-rank uses).  One model of ``max(256, codes.n_bits)`` bits is trained on
the very pairs ``train-codes`` draws (same seeds): GentleBoost bits are
sequential, so its first B bits ARE the B-bit model
(``retrieval.prefix_matches_database`` checks that against codes.h5).
Lookup (codes + re-rank of 300) and brute force are timed interleaved on
the same queries, one thread.  Runtime memory: RSS of a fresh process
that only loads ``Tracker.from_artifacts``, minus that of a bare
python + numpy process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.context import (
    CODE_LENGTHS,
    PAPER,
    REPO,
    SHORTLIST,
    Context,
)
from colorglove.pipeline.bench.inputs import (
    artifact_path,
    clip_of,
    database_of,
    heldout_of,
    shared_tracker,
)
from colorglove.runtime.config import seed_for


def _retrieval_queries(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """(tiny (Q, 40, 40), kind (Q,) str 'heldout' | 'frame')."""
    from colorglove.pipeline.stages.train_codes import perturb_tiny
    from colorglove.runtime.video import open_source

    held = heldout_of(ctx)
    rng = np.random.default_rng(seed_for(ctx.cfg, "bench:retrieval"))
    idx = np.flatnonzero(held["found"])[: ctx.sizes.n_retrieval_heldout]
    queries = [perturb_tiny(held["tiny"][i], rng) for i in idx]
    kinds = ["heldout"] * len(queries)
    tracker = shared_tracker(ctx)
    frames = []
    for _, _, frame in open_source(str(clip_of(ctx, "medley") / "video.avi")):
        prep = tracker.prepare(frame)
        if prep.tiny is not None:
            frames.append(prep.tiny)
    pick = np.linspace(0, len(frames) - 1, min(len(frames), ctx.sizes.n_retrieval_frames)).round().astype(int)
    queries += [frames[i] for i in np.unique(pick)] if frames else []
    kinds += ["frame"] * (len(queries) - len(kinds))
    return np.stack(queries), np.array(kinds)


def section_retrieval(ctx: Context) -> None:
    """Figure 9: rank of the true neighbour against code length; recall, speed-up, runtime memory."""
    from colorglove.pipeline.stages.train_codes import BoostSSC, rank_of_true_neighbour
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.distance import squared_distance_transforms
    from colorglove.runtime.search import BitEncoder

    ret = ctx.report["retrieval"]
    db = database_of(ctx)
    tracker = shared_tracker(ctx)
    searcher = tracker.searcher
    queries, kinds = _retrieval_queries(ctx)
    k, shortlist = tracker.k, SHORTLIST
    true_idx = np.empty(len(queries), np.int64)
    fast_ms, brute_ms, in_shortlist, fast_exact = [], [], [], []
    searcher.search(queries[0], k=k, shortlist=shortlist)  # compile outside the timings
    for i, q in enumerate(queries):
        def fast(q=q):
            t = time.perf_counter()
            idx, _ = searcher.search(q, k=k, shortlist=shortlist)
            return idx, 1e3 * (time.perf_counter() - t)

        def brute(q=q):
            t = time.perf_counter()
            idx, _ = searcher.search_bruteforce(q, k=k)
            return idx, 1e3 * (time.perf_counter() - t)

        # interleaved, order alternating, so that drifts of the machine hit both alike
        (fi, ft), (bi, bt) = (fast(), brute()) if i % 2 == 0 else tuple(reversed((brute(), fast())))
        fast_ms.append(ft)
        brute_ms.append(bt)
        true_idx[i] = bi[0]
        fast_exact.append(fi[0] == bi[0])
        _, code = searcher.encode_query(q)
        cand, _ = searcher.hamming_shortlist(code, shortlist)
        in_shortlist.append(bool(np.isin(bi[0], cand)))
    ret["n_queries"] = {"total": int(len(queries)), "heldout": int((kinds == "heldout").sum()),
                        "frame": int((kinds == "frame").sum())}
    ret["recall_at_300"] = float(np.mean(in_shortlist))
    ret["recall_at_300_bits"] = int(searcher.encoder.n_bits)
    ret["recall_at_300_by_kind"] = {kd: float(np.mean(np.array(in_shortlist)[kinds == kd])) for kd in set(kinds)}
    ret["fast_path_exact_rate"] = float(np.mean(fast_exact))
    ret["lookup_ms"] = float(np.median(fast_ms))
    ret["bruteforce_ms"] = float(np.median(brute_ms))
    ret["speedup"] = ret["bruteforce_ms"] / ret["lookup_ms"]
    ret["timing_note"] = "median per query, one thread, interleaved; lookup = encode + Hamming top-300 + re-rank"

    # Figure 9: one long model; its first B bits are the B-bit model
    n_long = max(max(CODE_LENGTHS), int(ctx.cfg["codes"]["n_bits"]))
    t0 = time.perf_counter()
    from colorglove.pipeline.stages.train_codes import stage_training_pairs

    fa, fb, z = stage_training_pairs(ctx.cfg, db["tiny"], db["dts"])
    c = ctx.cfg["codes"]
    model = BoostSSC(n_bits=n_long, random_state=seed_for(ctx.cfg, "boost"),
                     feature_subsample=c["feature_subsample"] or None).fit(fa, fb, z)
    del fa, fb
    ret["train_seconds"] = time.perf_counter() - t0
    with art.open_artifact(artifact_path(ctx, "colorglove.codes"), "colorglove.codes") as a:
        stored_k, stored_t = a["encoder/feature_index"], a["encoder/thresholds"]
    nb = len(stored_k)
    ret["prefix_matches_database"] = bool(np.array_equal(model.feature_index_[:nb], stored_k)
                                          and np.array_equal(model.thresholds_[:nb], stored_t))
    enc = model.encoder_
    codes = np.empty((len(db["tiny"]), enc.n_bytes), np.uint8)
    for s in range(0, len(codes), 2000):
        f = squared_distance_transforms(db["tiny"][s : s + 2000])
        codes[s : s + 2000] = enc.encode(f.reshape(len(f), -1))
    bits = [b for b in CODE_LENGTHS if b <= n_long]
    mean_rank, std_rank, median_rank, recall_b = [], [], [], []
    for b in bits:
        enc_b = BitEncoder.from_arrays(model.feature_index_[:b], model.thresholds_[:b])
        ranks = rank_of_true_neighbour(queries, (np.ascontiguousarray(codes[:, : b // 8]), enc_b), true_idx)
        mean_rank.append(float(ranks.mean()))
        std_rank.append(float(ranks.std()))
        median_rank.append(float(np.median(ranks)))
        recall_b.append(float(np.mean(ranks <= shortlist)))
    ret.update(bits=bits, mean_rank=mean_rank, std_rank=std_rank, median_rank=median_rank,
               recall_at_300_by_bits=recall_b)
    ret["rank_note"] = ("rank 1 = first; ties at the true neighbour's Hamming distance count half (TieRule.MEAN); "
                        "recall_at_300_by_bits counts ranks <= 300, recall_at_300 uses the runtime's faiss shortlist")
    from colorglove.pipeline.bench import plots as bench_plots

    ctx.plots.append(bench_plots.retrieval(ret, PAPER, len(db["tiny"]), ctx.out / "retrieval.png"))
    ctx.report["memory"].update(runtime_memory(ctx.artifacts))


_RSS_PROBE = """
import json, sys
import numpy
def rss(key="VmRSS"):
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
base = rss()
if sys.argv[1] != "-":
    from colorglove.runtime.tracker import Tracker
    t = Tracker.from_artifacts(sys.argv[1])
print(json.dumps({"rss_mb": rss(), "hwm_mb": rss("VmHWM")}))
"""


def runtime_memory(artifacts: Path) -> dict:
    """Resident memory of a fresh process holding ``Tracker.from_artifacts`` minus a bare python+numpy one."""
    def probe(arg: str) -> dict:
        proc = subprocess.run([sys.executable, "-c", _RSS_PROBE, arg], capture_output=True, text=True,
                              cwd=REPO, env=dict(os.environ), check=True)
        return json.loads(proc.stdout.strip().splitlines()[-1])

    base, full = probe("-"), probe(str(artifacts))
    return {"runtime_rss_mb": full["rss_mb"] - base["rss_mb"], "runtime_rss_total_mb": full["rss_mb"],
            "baseline_rss_mb": base["rss_mb"], "runtime_peak_mb": full["hwm_mb"],
            "note": "distance transforms are memory-mapped: pages count once touched by a search"}
