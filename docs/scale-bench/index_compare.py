"""Index choice by size: flat scans, inverted files and HNSW over real and synthetic 192-bit codes.

Usage: taskset -c 1 python index_compare.py ARTIFACTS QUERIES.npy OUT.json [--sizes 100000,1000000,3000000]
  ARTIFACTS: the built 100k folder (codes.h5, rerank.h5).  QUERIES: heldout_queries.py's output.

Per size N: the real codes, then synthetic copies (``pipeline.bench.scale.synthetic_words``);
each index answers the queries one at a time on one thread.  Reported per index: median CPU ms
of the top-300 search (time.thread_time), mean recall of the exact Hamming top 300
(``code_index.distance_recall``, ties at the last distance interchangeable), the share of
queries whose shortlist holds an entry at the true nearest exact image distance (entry i of a
synthetic set is real entry i % n, which has its distances), build seconds, and the resident
memory of the index's arrays (codes included; counted from its structures, MB).
"""
import argparse
import json
import os
import time

import faiss
import numpy as np

from colorglove.pipeline.bench.context import clean
from colorglove.pipeline.bench.scale import synthetic_words
from colorglove.pipeline.stages.index_codes import default_nlist
from colorglove.runtime import artifacts as art
from colorglove.runtime.code_index import CodeIndex, build_lists, distance_recall, train_centroids
from colorglove.runtime.distance import squared_distance_transforms
from colorglove.runtime.hamming import hamming_top, pack_words
from colorglove.runtime.rerank import RerankStore
from colorglove.runtime.search import BitEncoder

faiss.omp_set_num_threads(1)
ap = argparse.ArgumentParser()
ap.add_argument("artifacts")
ap.add_argument("queries")
ap.add_argument("out")
ap.add_argument("--sizes", default="100000,1000000,3000000")
ap.add_argument("--hnsw-max", type=int, default=1_000_000, help="largest N HNSW is built for (slow to build)")
ap.add_argument("--seed", type=int, default=20)
a = ap.parse_args()
with art.open_artifact(f"{a.artifacts}/codes.h5", "colorglove.codes") as f:
    enc = BitEncoder.from_arrays(f["encoder/feature_index"], f["encoder/thresholds"])
    real_codes = f["codes"]
real = pack_words(real_codes)
store = RerankStore.load(f"{a.artifacts}/rerank.h5")
n_real = len(store)
queries = np.load(a.queries)
dts = [squared_distance_transforms(q) for q in queries]
q_codes = enc.encode(np.stack(dts).reshape(len(queries), -1))
q_words = pack_words(q_codes)
nearest = np.array([store.distances(q, dt).min() for q, dt in zip(queries, dts, strict=True)])
M = 300
results = []


def evaluate(name, n, search, params, build_s, mem_mb, exact):
    ms, rec, hit = [], [], []
    for qi in range(len(queries)):
        t0 = time.thread_time()
        idx, d = search(qi)
        ms.append(1e3 * (time.thread_time() - t0))
        rec.append(distance_recall(np.sort(d), exact[qi]))
        cand = np.asarray(idx) % n_real
        hit.append(bool(store.distances(queries[qi], dts[qi], cand).min() <= nearest[qi]))
    row = {"database_size": n, "index": name, **params, "ms": float(np.median(ms)), "ms_p95": float(np.percentile(ms, 95)),
           "recall_top300": float(np.mean(rec)), "true_nn_in_shortlist": float(np.mean(hit)),
           "build_s": build_s, "memory_mb": mem_mb}
    print(json.dumps(clean(row)), flush=True)
    results.append(row)


for n in [int(s) for s in a.sizes.split(",")]:
    rng = np.random.default_rng(a.seed)
    words = synthetic_words(real, n, rng)
    codes = np.ascontiguousarray(words.view(np.uint8)[:, : enc.n_bytes])
    exact = [hamming_top(words, q, M)[1] for q in q_words]
    evaluate("flat (compiled scan)", n, lambda qi, w=words: hamming_top(w, q_words[qi], M), {}, 0.0,
             words.nbytes / 2**20, exact)
    t0 = time.perf_counter()
    fl = faiss.IndexBinaryFlat(enc.n_bits)
    fl.add(codes)
    evaluate("faiss IndexBinaryFlat", n, lambda qi, ix=fl: tuple(x[0] for x in ix.search(q_codes[qi : qi + 1], M)[::-1]),
             {}, time.perf_counter() - t0, n * enc.n_bytes / 2**20, exact)
    del fl
    for nlist in (default_nlist(n), 2 * default_nlist(n)):
        # ours (the runtime's): binary k-means, inverted lists in cell order
        t0 = time.perf_counter()
        cent = train_centroids(words, nlist, np.random.default_rng(a.seed))
        off, ids = build_lists(words, cent)
        ix = CodeIndex(words, "ivf", centroids=cent, list_offsets=off, list_ids=ids, nprobe=1)
        bs, mem = time.perf_counter() - t0, (ix.nbytes + words.nbytes) / 2**20
        for nprobe in (4, 8, 16, 32, 64, 128):
            if nprobe > nlist:
                continue
            ix.nprobe = nprobe
            evaluate("ivf (colorglove)", n, lambda qi, ix=ix: ix.search(q_words[qi], M), {"nlist": nlist, "nprobe": nprobe},
                     bs, mem, exact)
        del ix, cent, off, ids
        if nlist != default_nlist(n):
            continue  # faiss's float k-means at twice the cells costs minutes more; one nlist shows the comparison
        # faiss IndexBinaryIVF, trained on the same-size sample
        t0 = time.perf_counter()
        quant = faiss.IndexBinaryFlat(enc.n_bits)
        fivf = faiss.IndexBinaryIVF(quant, enc.n_bits, nlist)
        fivf.train(codes[np.sort(np.random.default_rng(a.seed).choice(n, size=min(n, 64 * nlist), replace=False))])
        fivf.add(codes)
        bs, mem = time.perf_counter() - t0, (n * (enc.n_bytes + 8) + nlist * enc.n_bytes) / 2**20
        for nprobe in (4, 8, 16, 32, 64, 128):
            if nprobe > nlist:
                continue
            fivf.nprobe = nprobe
            evaluate("faiss IndexBinaryIVF", n, lambda qi, ix=fivf: tuple(x[0] for x in ix.search(q_codes[qi : qi + 1], M)[::-1]),
                     {"nlist": nlist, "nprobe": nprobe}, bs, mem, exact)
        del fivf, quant
    if n <= a.hnsw_max:
        t0 = time.perf_counter()
        h = faiss.IndexBinaryHNSW(enc.n_bits, 32)
        h.add(codes)
        bs = time.perf_counter() - t0
        mem = (n * enc.n_bytes + 4 * faiss.vector_to_array(h.hnsw.neighbors).size + 8 * h.hnsw.offsets.size()) / 2**20
        for ef in (300, 600, 1200):
            h.hnsw.efSearch = ef
            evaluate("faiss IndexBinaryHNSW", n, lambda qi, ix=h: tuple(x[0] for x in ix.search(q_codes[qi : qi + 1], M)[::-1]),
                     {"M": 32, "efSearch": ef}, bs, mem, exact)
        del h
    del words, codes
with open(a.out + ".partial", "w") as f:
    json.dump(clean(results), f, indent=1)
os.replace(a.out + ".partial", a.out)
