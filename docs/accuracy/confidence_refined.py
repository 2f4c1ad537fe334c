"""Is the per-frame confidence still calibrated with the label refinement on?

The confidence model (``colorglove.runtime.confidence``) was fitted on the tracker without the
refinement, and one of its features is the centroid reprojection, which the refinement raises
(it fits the labels, not the centroids).  This tracks the bench's confidence clips (medley, free,
alphabet, medley-cluttered) with the refinement off and on and prints the reliability of each.

    python docs/accuracy/confidence_refined.py ARTIFACTS BENCH_OUT/clips
"""

import json
import sys
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.confidence import collect, reliability
from colorglove.pipeline.bench.evaluate import VARIANTS
from colorglove.runtime.tracker import Tracker

if __name__ == "__main__":
    artifacts, clips_dir = Path(sys.argv[1]), Path(sys.argv[2])
    clips = [clips_dir / name for name in ("medley", "free", "alphabet", "medley-cluttered")]
    base = Tracker.from_artifacts(artifacts)
    out = {}
    for name in ("ik_smooth", "refined"):
        data = collect(base.with_options(**VARIANTS[name]), clips)
        t = reliability(data.confidence, data.good)
        out[name] = {k: t[k] for k in ("ece", "good_rate_above_half", "frames", "frames_above_half")}
        out[name]["good_rate"] = float(np.mean(data.good))
        out[name]["mean_confidence"] = float(np.mean(data.confidence))
    print(json.dumps(out, indent=1))
