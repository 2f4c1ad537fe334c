"""Fit the confidence model for the tracker with the label refinement on (``MODEL_REFINED``).

The shipped ``MODEL`` (``colorglove/runtime/confidence.py``) was fitted on tracking without the
refinement; with it on, the centroid reprojection it reads is larger and the model is off
calibration (docs/accuracy-levers.md).  This fits the same logistic model the same way (the
build's training clips and six seeded clips of other motions, four of them also fed RGB-as-BGR
as negatives; ``colorglove.pipeline.bench.confidence.fit``, C = 0.1) on the default preset's
build, tracked with ``evaluate.VARIANTS["refined"]``, and prints the literal to paste.

    python docs/accuracy/fit_confidence_refined.py ARTIFACTS OUT
"""

import sys
from pathlib import Path

from colorglove.pipeline.bench.confidence import collect, concatenate, fit, model_literal, reliability
from colorglove.pipeline.bench.evaluate import VARIANTS
from colorglove.pipeline.stages import synth
from colorglove.runtime.config import resolve
from colorglove.runtime.tracker import Tracker

OTHER = (("alphabet", "cluttered"), ("free", "cluttered"), ("free", "plain"), ("jiggle", "plain"),
         ("open-close", "cluttered"), ("rigid", "plain"))

if __name__ == "__main__":
    artifacts, out = Path(sys.argv[1]), Path(sys.argv[2])
    cfg = resolve("default")
    letters = artifacts / "training" / "letters" / "clips"
    build = [artifacts / "training" / "medley-plain", artifacts / "training" / "medley-cluttered"]
    for t in ("t00", "t01", "t02"):
        build += sorted(p for p in letters.glob(f"{t}-*-plain") if p.is_dir())
        build += sorted(p for p in letters.glob(f"{t}-*-cluttered") if p.is_dir())
    build += sorted(p for p in letters.glob("t03-*-plain") if p.is_dir())
    other = [synth.run(cfg, artifacts, out / f"{m}-{bg}", motion=m, background=bg, seconds=4.0,
                       seed_name=f"confidence:{m}:{bg}") for m, bg in OTHER]
    clips = build + other
    tracker = Tracker.from_artifacts(artifacts).with_options(**VARIANTS["refined"])
    swapped = build[:2] + other[:2]  # the two medleys, alphabet/cluttered and free/cluttered
    data = concatenate([collect(tracker, clips), collect(tracker, swapped, swap_channels=True)])
    made_with = (f"preset default (100,000 entries), IK + label refinement ({VARIANTS['refined']['label_refine_rounds']} "
                 "rounds) + smoothing, MPJPE < 20 mm, C=0.1; " + f"{len(clips)} seeded synth clips: the build's training "
                 "clips (medley plain and cluttered, letters t00-t02 plain and cluttered, t03 plain) and seed names "
                 "confidence:<motion>:<background> (4 s) for " + ", ".join(f"{m}/{bg}" for m, bg in OTHER)
                 + "; plus the two medleys, alphabet/cluttered and free/cluttered fed RGB-as-BGR")
    model = fit(data, made_with=made_with, c=0.1)
    print(model_literal(model).replace("MODEL =", "MODEL_REFINED ="))
    t = reliability(model.predict(data.features), data.good)
    print({k: t[k] for k in ("frames", "good_rate", "frames_above_half", "good_rate_above_half", "ece")})
