"""docs/accuracy-levers.md's before/after tables: IK + smoothing on existing clips, once per tracker option set.

python docs/accuracy/levers.py ARTIFACTS CLIP [CLIP ...] [--opt NAME=a:k=v,k=v ...]
(PYTHONPATH so that colorglove imports).  CLIP: a synth clip folder (video.avi, truth.jsonl),
read only.  Each --opt names a variant and its ``TrackerSettings`` overrides (default variants:
``before`` = frontal_cone_deg=0, ``after`` = frontal_cone_deg=15; the tilt search's table:
``--opt before=a: --opt after=a:tilt_search_deg=10``).  The pseudo-option ``plain=1`` runs that
variant on the IK as it was before issue 19's speed-up (``ik_fast._gauss_newton_plain``, the
tilts one ``solve_fast`` call at a time: the same poses, the old cost).  Prints one line per clip
and variant: root-relative MPJPE, fingertip, joint-angle and depth errors (the bench's
definitions), the medians per frame of the IK (``timings_ms["ik"]``), of the whole frame
(``normalize`` + ``estimate``, the bench's ``total``) and of the IK on the frames the tilt search
ran on, and that share of frames, and with the label refinement on (``label_refine_rounds``) its own
median (``timings_ms["refine"]``, wall); writes nothing.  Run it under ``taskset -c 1`` with the
variants side by side: only timings from one run compare.
"""
import argparse
import contextlib
import time
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.accuracy import accuracy_metrics
from colorglove.pipeline.bench.evaluate import ClipRun, clip_metrics, read_truth_keypoints, read_truth_poses
from colorglove.runtime import ik_fast, tilt_search
from colorglove.runtime import tracker as tracker_module
from colorglove.runtime.tracker import Tracker
from colorglove.runtime.video import open_source


def parse(spec: str) -> tuple[str, dict]:
    name, _, rest = spec.partition("=a:")
    opts = {}
    for kv in filter(None, rest.split(",")):
        k, v = kv.split("=")
        opts[k] = v == "true" if v in ("true", "false") else int(v) if v.isdigit() else float(v)
    return name, opts


ik_cpu = [0.0]  # CPU seconds of this thread inside the IK (the tracker's solve calls), for the running frame


def cpu_timed(fn):
    def wrapped(*args, **kwargs):
        t0 = time.thread_time()
        try:
            return fn(*args, **kwargs)
        finally:
            ik_cpu[0] += time.thread_time() - t0
    return wrapped


@contextlib.contextmanager
def plain_ik(on: bool):
    """The IK before the speed-up while inside (see the module docstring); nothing when ``on`` is false."""
    if not on:
        yield
        return
    fast_kernel, fast_tilts = ik_fast._gauss_newton, tilt_search.solve_tilts_fast
    ik_fast._gauss_newton = ik_fast._gauss_newton_plain  # solve_fast looks it up per call
    tilt_search.solve_tilts_fast = cpu_timed(
        lambda pose, palm, keep=1, from_fit=False, **kw: tilt_search.solve_tilts(ik_fast.solve_fast, pose, palm, **kw))
    try:
        yield
    finally:
        ik_fast._gauss_newton, tilt_search.solve_tilts_fast = fast_kernel, fast_tilts


ap = argparse.ArgumentParser()
ap.add_argument("artifacts")
ap.add_argument("clips", nargs="+")
ap.add_argument("--opt", action="append", default=[])
ap.add_argument("--timing-only", action="store_true", help="skip the accuracy metrics (e.g. a clip without truth)")
a = ap.parse_args()
variants = dict(parse(s) for s in a.opt) or {"before": {"frontal_cone_deg": 0.0}, "after": {"frontal_cone_deg": 15.0}}
base = Tracker.from_artifacts(a.artifacts)
tracker_module.solve_fast = cpu_timed(tracker_module.solve_fast)
tilt_search.solve_tilts_fast = cpu_timed(tilt_search.solve_tilts_fast)
for clip in map(Path, a.clips):
    frames = [f for _, _, f in open_source(str(clip / "video.avi"))]
    preps = [base.prepare(f) for f in frames]  # stateless: once per clip
    # Every variant tracks the clip frame by frame, interleaved (frame 1 by every variant, then
    # frame 2 ...), so that the machine's load falls on all variants alike; wall time
    # (perf_counter, as the tracker's timings_ms) and CPU time (thread_time) are both kept.
    runs = {}
    for name, opts in variants.items():
        opts = dict(opts)
        plain = bool(opts.pop("plain", 0))
        runs[name] = dict(plain=plain, t=base.with_options(ik=True, smooth=True, **opts), found=[], kps=[], poses=[],
                          ms=[], cpu=[], ik=[], ik_cpu=[], frame=[], searched=[], searched_cpu=[], refine=[])
    for p in preps:
        for v in runs.values():
            t = v["t"]
            with plain_ik(v["plain"]):
                ik_cpu[0] = 0.0
                c0, t0 = time.thread_time(), time.perf_counter()
                r = t.estimate(p)
                v["ms"].append((time.perf_counter() - t0) * 1e3)
                v["cpu"].append((time.thread_time() - c0) * 1e3)
            v["frame"].append(p.normalize_ms + v["ms"][-1])
            v["ik"].append(r.timings_ms.get("ik", np.nan))
            if "refine" in r.timings_ms:
                v["refine"].append(r.timings_ms["refine"])
            v["ik_cpu"].append(ik_cpu[0] * 1e3)
            if r.pose_nn is not None and r.n_correspondences and t._tilt_search(r.pose_nn, r.n_correspondences):
                v["searched"].append(v["ik"][-1])
                v["searched_cpu"].append(v["ik_cpu"][-1])
            v["found"].append(r.found)
            v["kps"].append(r.keypoints_mm if r.found else np.full((21, 3), np.nan))
            v["poses"].append(r.pose if r.found else np.full(26, np.nan))
    truth, true_poses = (None, None) if a.timing_only else (read_truth_keypoints(clip), read_truth_poses(clip))
    for name, v in runs.items():
        if a.timing_only:
            acc = ""
        else:
            run = ClipRun(np.array(v["found"]), np.array(v["kps"]), np.full(len(preps), np.nan), [], [],
                          poses=np.array(v["poses"]))
            m = clip_metrics(run, truth, true_poses) | accuracy_metrics(run.found, run.keypoints, run.poses, truth,
                                                                         true_poses)
            acc = (f"mpjpe {m['mpjpe_mm']:5.1f}  fingertip {m['fingertip_mm']:5.1f}  joint angles "
                   f"{m['joint_angle_deg']:5.1f}  depth {m['depth_mm']:5.1f}  found {m['found_rate']:.2f}  ")
        med = lambda x: float(np.median(x)) if len(x) else float("nan")  # noqa: E731
        print(f"{clip.name:20s} {name:10s} {acc}estimate {med(v['ms']):.2f} ms (cpu {med(v['cpu']):.2f})  "
              f"frame {med(v['frame']):.2f} ms  ik {np.nanmedian(v['ik']):.3f} ms (cpu {med(v['ik_cpu']):.3f}, "
              f"mean {np.mean(v['ik_cpu']):.3f})  searched {len(v['searched']) / len(preps):.2f} at ik "
              f"{med(v['searched']):.3f} ms (cpu {med(v['searched_cpu']):.3f})"
              + (f"  refine {med(v['refine']):.3f} ms" if v["refine"] else ""), flush=True)
