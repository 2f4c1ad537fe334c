"""The search stage alone at 100k, reference (faiss + features.h5 memmap) against the fast path
(compiled Hamming + rerank.h5), interleaved per query, alternating order; one process, one core.

Usage: PYTHONPATH=/work/wt/fastsearch python search_ab.py ARTIFACTS REF_DUMP.npz [--repeat R]
Queries: the tiny images of the exactness dump (its frames with a hand).  Between two queries a
2 MB buffer is rewritten, as the other stages of a frame would, so that neither path finds the
codes still in cache.  Prints medians (ms) of: Hamming shortlist, re-rank, whole search; ratios.
"""
import argparse
import json
import time
from pathlib import Path

import numpy as np

from colorglove.runtime import artifacts as art
from colorglove.runtime.database import load_dts
from colorglove.runtime.rerank import RerankStore
from colorglove.runtime.search import BitEncoder, FastSearcher, Searcher

ap = argparse.ArgumentParser()
ap.add_argument("artifacts")
ap.add_argument("dump")
ap.add_argument("--repeat", type=int, default=2)
ap.add_argument("--clock", choices=["wall", "cpu"], default="wall", help="cpu: this thread's CPU time (immune to being descheduled on a shared machine)")
a = ap.parse_args()
clock = time.thread_time if a.clock == "cpu" else time.perf_counter
folder = Path(a.artifacts)
with art.open_artifact(folder / "codes.h5", "colorglove.codes") as f:
    enc = BitEncoder.from_arrays(f["encoder/feature_index"], f["encoder/thresholds"])
    codes = f["codes"]
with art.open_artifact(folder / "database.h5", "colorglove.database") as f:
    tiny = f["tiny"]
ref = Searcher(codes, tiny, load_dts(folder / "features.h5"), enc)
fast = FastSearcher(codes, RerankStore.load(folder / "rerank.h5"), enc)
d = np.load(a.dump)
queries = [q for q in d["tiny"] if q.max() <= 10 and q.any()]
shortlist, k = 300, 10
scratch = np.zeros(2 << 20, np.uint8)
t = {(p, s): [] for p in ("ref", "fast") for s in ("hamming", "rerank", "search")}
same = 0


def run(s, name, q):
    scratch[:] += 1  # evict, as a frame's other stages do
    t0 = clock()
    dt, code = s.encode_query(q)
    t1 = clock()
    cand, _ = s.hamming_shortlist(code, shortlist)
    t2 = clock()
    dist = s._rerank(q, dt, cand)
    t3 = clock()
    best = np.lexsort((cand, dist))[:k]
    t4 = clock()
    t[name, "hamming"].append(t2 - t1)
    t[name, "rerank"].append(t3 - t2)
    t[name, "search"].append(t4 - t0)
    return cand[best], dist[best]


for s in (ref, fast):  # compile and page in outside the timings
    for q in queries[:30]:
        s.search(q)
for rep in range(a.repeat):
    for i, q in enumerate(queries):
        order = ((ref, "ref"), (fast, "fast")) if (i + rep) % 2 == 0 else ((fast, "fast"), (ref, "ref"))
        out = {name: run(s, name, q) for s, name in order}
        same += np.array_equal(out["ref"][0], out["fast"][0]) and np.array_equal(out["ref"][1], out["fast"][1])
res = {"clock": a.clock, "queries": len(queries) * a.repeat, "identical_results": int(same)}
for s in ("hamming", "rerank", "search"):
    r, f = np.median(t["ref", s]) * 1e3, np.median(t["fast", s]) * 1e3
    res[s] = {"ref_ms": round(r, 3), "fast_ms": round(f, 3), "speedup": round(r / f, 2)}
print(json.dumps(res))
