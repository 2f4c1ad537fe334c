"""docs/accuracy-levers.md's before/after tables: IK + smoothing on existing clips, once per tracker option set.

python docs/accuracy/levers.py ARTIFACTS CLIP [CLIP ...] [--opt NAME=a:k=v,k=v ...]
(PYTHONPATH so that colorglove imports).  CLIP: a synth clip folder (video.avi, truth.jsonl),
read only.  Each --opt names a variant and its ``TrackerSettings`` overrides (default variants:
``before`` = frontal_cone_deg=0, ``after`` = frontal_cone_deg=15; the tilt search's table:
``--opt before=a: --opt after=a:tilt_search_deg=10``).  Prints one line per clip and
variant: root-relative MPJPE, fingertip, joint-angle and depth errors (the bench's definitions)
and the median ``estimate`` time per frame; writes nothing.
"""
import argparse
import time
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.accuracy import accuracy_metrics
from colorglove.pipeline.bench.evaluate import ClipRun, clip_metrics, read_truth_keypoints, read_truth_poses
from colorglove.runtime.tracker import Tracker
from colorglove.runtime.video import open_source


def parse(spec: str) -> tuple[str, dict]:
    name, _, rest = spec.partition("=a:")
    opts = {}
    for kv in filter(None, rest.split(",")):
        k, v = kv.split("=")
        opts[k] = int(v) if v.isdigit() else float(v)
    return name, opts


ap = argparse.ArgumentParser()
ap.add_argument("artifacts")
ap.add_argument("clips", nargs="+")
ap.add_argument("--opt", action="append", default=[])
a = ap.parse_args()
variants = dict(parse(s) for s in a.opt) or {"before": {"frontal_cone_deg": 0.0}, "after": {"frontal_cone_deg": 15.0}}
base = Tracker.from_artifacts(a.artifacts)
for clip in map(Path, a.clips):
    frames = [f for _, _, f in open_source(str(clip / "video.avi"))]
    preps = [base.prepare(f) for f in frames]  # stateless: once per clip
    truth, true_poses = read_truth_keypoints(clip), read_truth_poses(clip)
    for name, opts in variants.items():
        t = base.with_options(ik=True, smooth=True, **opts)
        found, kps, poses, ms = [], [], [], []
        for p in preps:
            t0 = time.perf_counter()
            r = t.estimate(p)
            ms.append((time.perf_counter() - t0) * 1e3)
            found.append(r.found)
            kps.append(r.keypoints_mm if r.found else np.full((21, 3), np.nan))
            poses.append(r.pose if r.found else np.full(26, np.nan))
        run = ClipRun(np.array(found), np.array(kps), np.full(len(found), np.nan), [], [], poses=np.array(poses))
        m = clip_metrics(run, truth, true_poses) | accuracy_metrics(run.found, run.keypoints, run.poses, truth, true_poses)
        print(f"{clip.name:20s} {name:10s} mpjpe {m['mpjpe_mm']:5.1f}  fingertip {m['fingertip_mm']:5.1f}  "
              f"joint angles {m['joint_angle_deg']:5.1f}  depth {m['depth_mm']:5.1f}  found {m['found_rate']:.2f}  "
              f"estimate {np.median(ms):.2f} ms", flush=True)
