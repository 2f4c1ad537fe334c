"""Per-stage time of the image half of a frame (``Tracker.prepare``), for one code tree.

Usage (PYTHONPATH selects the tree; compare trees in alternating runs, pinned to one core):
  PYTHONPATH=/path/to/tree taskset -c 1 python docs/speed_normalize.py [--artifacts DIR] [--frames N]

Reads the build's clips (training/medley-plain, medley-cluttered and the first 3 letter clips under
DIR/training) and DIR's colors.h5; writes one JSON line to stdout: median ms per stage over all
frames (bilateral, classify, crop, tiny, blobs) and of the whole ``frame_to_tiny`` + blobs, as wall
time (``wall``) and as the thread's CPU time (``cpu``: on a shared, loaded machine the time the
process waits for a core lands in wall time, not in CPU time).
Every kernel is run once on the first frame before timing, so no compilation lands in a timed frame.
"""

import argparse
import glob
import json
import time
from pathlib import Path

import cv2
import numpy as np

import colorglove
from colorglove.runtime import artifacts as art
from colorglove.runtime import normalize as nz
from colorglove.runtime.tracker import find_blobs
from colorglove.runtime.video import read_video

ap = argparse.ArgumentParser()
ap.add_argument("--artifacts", default="/work/main/artifacts")
ap.add_argument("--frames", type=int, default=60, help="per clip")
a = ap.parse_args()
cv2.setNumThreads(1)
root = Path(a.artifacts)
with art.open_artifact(art.default_path(root, "colorglove.colors"), "colorglove.colors") as f:
    table = nz.ColorTable(f["table"])
clips = [root / "training" / "medley-plain" / "video.avi", root / "training" / "medley-cluttered" / "video.avi"]
clips += [Path(p) for p in sorted(glob.glob(str(root / "training" / "letters" / "clips" / "*" / "video.avi")))[:3]]
frames = [f for clip in clips for f in read_video(clip)[: a.frames]]
NAMES = ("bilateral", "classify", "crop", "tiny", "blobs", "normalize")
stages = {clock: {k: [] for k in NAMES} for clock in ("wall", "cpu")}


def now():
    return time.perf_counter(), time.thread_time()


def one(frame, record):
    t = [now()]
    filtered = cv2.bilateralFilter(frame, nz.BILATERAL_DIAMETER, nz.BILATERAL_SIGMA_COLOR, nz.BILATERAL_SIGMA_SPACE)
    t.append(now())
    labels = table.classify(filtered)
    t.append(now())
    crop = nz.robust_crop(labels)
    t.append(now())
    if crop is not None:
        nz.tiny_image(labels, crop)
    t.append(now())
    if crop is not None:
        find_blobs(labels, crop)
    t.append(now())
    norm, labels = nz.frame_to_tiny(frame, table)
    if norm is not None:
        find_blobs(labels, norm.crop)
    t.append(now())
    if record:
        for k, t0, t1 in zip(NAMES, t[:-1], t[1:], strict=True):
            stages["wall"][k].append(1e3 * (t1[0] - t0[0]))
            stages["cpu"][k].append(1e3 * (t1[1] - t0[1]))


one(frames[0], False)
for frame in frames:
    one(frame, True)
out = {}
for clock, per_stage in stages.items():
    out[clock] = {k: round(float(np.median(v)), 3) for k, v in per_stage.items()}
    out[clock]["stages_sum"] = round(sum(out[clock][k] for k in NAMES[:-1]), 3)
out.update(tree=str(Path(colorglove.__file__).parent), frames=len(frames))
print(json.dumps(out))
