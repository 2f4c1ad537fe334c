"""Per-stage CPU time of Tracker.process for two code trees, alternately, in one run (ratios count).
Usage: python ab.py TREE_A TREE_B [--rounds R] [--frames F] [--core C] [--artifacts DIR] [--clip-dir DIR]
(TREE '' = main's editable install; run it from a folder that is not a source tree, or '' finds the tree
in the current folder).  Reads --artifacts (default /work/main/artifacts, 100k) and the clips medley and
medley-cluttered under --clip-dir (default /work/main/bench-out/default/clips); prints JSON.
Each tree runs in its own worker pinned to core C; per round each worker tracks the bench clips
medley and medley-cluttered (100k artifacts), A first in odd rounds. Stage times are the thread's CPU
time (the tracker's perf_counter is pointed at time.thread_time in the worker), plus sub-steps timed
by calling the public functions separately on the same frames."""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

WORKER = r'''
import json, sys, time, types
from pathlib import Path
import cv2, numpy as np
import colorglove
from colorglove.runtime import tracker as trk, normalize as nz
from colorglove.runtime.video import read_video
cv2.setNumThreads(1)
trk.time = types.SimpleNamespace(perf_counter=time.thread_time)
n = int(sys.argv[1])
clips = [Path(sys.argv[3]) / c / "video.avi" for c in ("medley", "medley-cluttered")]
frames = [read_video(c)[:n] for c in clips]
t = trk.Tracker.from_artifacts(sys.argv[2])
for f in frames[0][:20]: t.process(f)
t.reset()
print(json.dumps({"ready": colorglove.__file__}), flush=True)
tt = time.thread_time
for line in sys.stdin:
    out = []
    ci, i0, i1 = map(int, line.split())
    if i0 == 0: t.reset()
    for clip in [frames[ci]]:
        for f in clip[i0:i1]:
            c0 = tt(); r = t.process(f); c1 = tt()
            ms = dict(r.timings_ms); ms["process"] = 1e3 * (c1 - c0)
            # sub-steps through public functions (the block filter first, so that the steps after the
            # whole-frame classify find its labels in cache as in tree A)
            ms["clip"] = ci
            if hasattr(nz, "bilateral_classify"):  # trees that filter only the blocks that can be glove
                b0 = tt(); nz.bilateral_classify(f, t.table); filter_classify = 1e3 * (tt() - b0)
            a0 = tt(); g = cv2.bilateralFilter(f, 5, 30.0, 3.0); a1 = tt(); lab = t.table.classify(g); a2 = tt()
            crop = nz.robust_crop(lab); a3 = tt()
            ms["sub.bilateral"] = 1e3 * (a1 - a0); ms["sub.classify"] = 1e3 * (a2 - a1); ms["sub.crop"] = 1e3 * (a3 - a2)
            # the whole-frame filter, then the table (A), or the block filter (B)
            ms["sub.filter_classify"] = filter_classify if hasattr(nz, "bilateral_classify") else 1e3 * (a2 - a0)
            if crop is not None:
                nz.tiny_image(lab, crop); a4 = tt(); trk.find_blobs(lab, crop); a5 = tt()
                ms["sub.tiny"] = 1e3 * (a4 - a3); ms["sub.blobs"] = 1e3 * (a5 - a4)
            out.append(ms)
    print(json.dumps(out), flush=True)
'''


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("tree_a")
    ap.add_argument("tree_b")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--core", default="1")
    ap.add_argument("--artifacts", default="/work/main/artifacts")
    ap.add_argument("--clip-dir", default="/work/main/bench-out/default/clips")
    a = ap.parse_args()
    env0 = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        env0[k] = "1"
    workers = {}
    for name, tree in (("A", a.tree_a), ("B", a.tree_b)):
        env = dict(env0)
        if tree:
            env["PYTHONPATH"] = tree
        p = subprocess.Popen(["taskset", "-c", a.core, sys.executable, "-c", WORKER, str(a.frames), a.artifacts,
                              a.clip_dir],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        print(name, json.loads(p.stdout.readline())["ready"], file=sys.stderr)
        workers[name] = p
    rec = {"A": [], "B": []}
    chunk = 10  # frames per turn: the two workers alternate often, so both see the same load
    turn = 0
    for _ in range(a.rounds):
        for ci in range(2):
            for i0 in range(0, a.frames, chunk):
                for name in (("A", "B") if turn % 2 == 0 else ("B", "A")):
                    p = workers[name]
                    p.stdin.write(f"{ci} {i0} {i0 + chunk}\n")
                    p.stdin.flush()
                    rec[name] += json.loads(p.stdout.readline())
                turn += 1
    for p in workers.values():
        p.stdin.close()
        p.wait()
    keys = ["normalize", "search", "blend", "ik", "confidence", "total", "process",
            "sub.bilateral", "sub.classify", "sub.filter_classify", "sub.crop", "sub.tiny", "sub.blobs"]
    def medians(clip=None):
        res = {}
        for s in keys:
            va = np.array([m[s] for m in rec["A"] if s in m and "search" in m and clip in (None, m["clip"])])
            vb = np.array([m[s] for m in rec["B"] if s in m and "search" in m and clip in (None, m["clip"])])
            res[s] = [round(float(np.median(va)), 3), round(float(np.median(vb)), 3),
                      round(float(np.median(vb) / np.median(va)), 3)]
        return res

    print(json.dumps({"cols": ["A_ms", "B_ms", "B/A"], "n": [len(rec["A"]), len(rec["B"])], **medians(),
                      "medley": medians(0), "medley-cluttered": medians(1)}, indent=0))


if __name__ == "__main__":
    main()
