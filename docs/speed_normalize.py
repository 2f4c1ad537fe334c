"""Per-stage time of the image half of a frame (``Tracker.prepare``), for one code tree.

Usage (PYTHONPATH selects the tree; compare trees in alternating runs, pinned to one core):
  PYTHONPATH=/path/to/tree taskset -c 1 python docs/speed_normalize.py [--artifacts DIR] [--frames N]

Reads the build's clips (training/medley-plain, medley-cluttered and the first 3 letter clips under
DIR/training) and DIR's colors.h5; writes one JSON line to stdout: median wall ms per stage over
all frames (bilateral, classify, crop, tiny, blobs) and of the whole ``frame_to_tiny`` + blobs.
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
stages = {k: [] for k in ("bilateral", "classify", "crop", "tiny", "blobs", "normalize")}


def one(frame, record):
    t = [time.perf_counter()]
    filtered = cv2.bilateralFilter(frame, nz.BILATERAL_DIAMETER, nz.BILATERAL_SIGMA_COLOR, nz.BILATERAL_SIGMA_SPACE)
    t.append(time.perf_counter())
    labels = table.classify(filtered)
    t.append(time.perf_counter())
    crop = nz.robust_crop(labels)
    t.append(time.perf_counter())
    if crop is not None:
        nz.tiny_image(labels, crop)
    t.append(time.perf_counter())
    if crop is not None:
        find_blobs(labels, crop)
    t.append(time.perf_counter())
    norm, labels = nz.frame_to_tiny(frame, table)
    if norm is not None:
        find_blobs(labels, norm.crop)
    t.append(time.perf_counter())
    if record:
        for k, t0, t1 in zip(stages, t[:-1], t[1:], strict=True):
            stages[k].append(1e3 * (t1 - t0))


one(frames[0], False)
for frame in frames:
    one(frame, True)
out = {k: round(float(np.median(v)), 3) for k, v in stages.items()}
out["stages_sum"] = round(sum(out[k] for k in ("bilateral", "classify", "crop", "tiny", "blobs")), 3)
out.update(tree=str(Path(colorglove.__file__).parent), frames=len(frames))
print(json.dumps(out))
