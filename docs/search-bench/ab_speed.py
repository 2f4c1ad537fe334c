"""Per-stage tracker timings of two code trees, alternately, in one run (ratios, not absolutes).

Usage: python ab_speed.py ARTIFACTS_A TREE_A ARTIFACTS_B TREE_B [--rounds R] [--frames F] [--core C]
TREE is a PYTHONPATH (main's: /work/main/.. is not importable as colorglove, so pass '' to use the
venv's editable install of /work/main).  Each tree runs in its own worker process pinned to core C;
the driver tells them in turn to track every clip once (fresh temporal state per clip), R rounds,
A first in odd rounds and B first in even ones.  Prints medians per stage of each tree and B / A.
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

WORKER = r'''
import glob, json, sys, time
from pathlib import Path
import numpy as np
import colorglove
from colorglove.runtime.tracker import Tracker
from colorglove.runtime.video import read_video
art = Path(sys.argv[1]); n = int(sys.argv[2])
clips = [art / "training" / "medley-plain" / "video.avi", art / "training" / "medley-cluttered" / "video.avi"]
clips += sorted(glob.glob(str(art / "training" / "letters" / "clips" / "*" / "video.avi")))[:3]
frames = [read_video(c)[:n] for c in clips]
t = Tracker.from_artifacts(art)
for f in frames[0][:20]:
    t.process(f)  # compile / page in outside the timings
t.reset()
print(json.dumps({"ready": colorglove.__file__}), flush=True)
for line in sys.stdin:
    out = []
    for clip in frames:
        t.reset()
        for f in clip:
            t0 = time.perf_counter()
            r = t.process(f)
            ms = dict(r.timings_ms)
            ms["wall"] = 1e3 * (time.perf_counter() - t0)
            out.append(ms)
    print(json.dumps(out), flush=True)
'''

ap = argparse.ArgumentParser()
ap.add_argument("art_a")
ap.add_argument("tree_a")
ap.add_argument("art_b")
ap.add_argument("tree_b")
ap.add_argument("--rounds", type=int, default=6)
ap.add_argument("--frames", type=int, default=120)
ap.add_argument("--core", default="1")
a = ap.parse_args()
env0 = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    env0[k] = "1"
workers = {}
for name, art, tree in (("A", a.art_a, a.tree_a), ("B", a.art_b, a.tree_b)):
    env = dict(env0)
    if tree:
        env["PYTHONPATH"] = tree
    p = subprocess.Popen(["taskset", "-c", a.core, sys.executable, "-c", WORKER, art, str(a.frames)],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    ready = json.loads(p.stdout.readline())
    print(name, "tree", ready["ready"], "artifacts", art, file=sys.stderr)
    workers[name] = p
rec = {"A": [], "B": []}
for r in range(a.rounds):
    for name in (("A", "B") if r % 2 == 0 else ("B", "A")):
        p = workers[name]
        p.stdin.write("go\n")
        p.stdin.flush()
        rec[name] += json.loads(p.stdout.readline())
for p in workers.values():
    p.stdin.close()
    p.wait()
stages = ["normalize", "search", "blend", "ik", "confidence", "total", "wall"]
res = {}
for s in stages:
    va = np.array([m[s] for m in rec["A"] if s in m and "search" in m])
    vb = np.array([m[s] for m in rec["B"] if s in m and "search" in m])
    res[s] = {"A_ms": round(float(np.median(va)), 3), "B_ms": round(float(np.median(vb)), 3),
              "B_over_A": round(float(np.median(vb) / np.median(va)), 3), "n": [int(va.size), int(vb.size)]}
print(json.dumps(res, indent=1))
