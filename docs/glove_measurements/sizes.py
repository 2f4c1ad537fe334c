"""Experiment: tracking a hand 10% smaller / larger than the database's, with and without --hand-length.

python sizes.py ART OUT
"""
import json
import sys
from pathlib import Path

from colorglove.pipeline.bench.evaluate import clip_metrics, read_truth_keypoints, track_clip
from colorglove.pipeline.stages import design_glove, synth
from colorglove.runtime.config import resolve
from colorglove.runtime.tracker import Tracker

ART, OUT = Path(sys.argv[1]), Path(sys.argv[2])
res = {}
for s in (0.9, 1.0, 1.1):
    cfg = resolve("small", [f"hand.scale={s}"])
    g = OUT / f"glove-{s}"
    design_glove.run(cfg, g)
    clip = synth.run(cfg, g, OUT / f"clip-{s}", motion="medley", background="plain", seconds=4.0,
                     seed_name="exp:sizes")
    truth = read_truth_keypoints(clip)
    for told in ("without", "with"):
        t = Tracker.from_artifacts(ART)
        if told == "with":
            t.set_hand_length(190.0 * s)
        m = clip_metrics(track_clip(t, clip), truth)
        res[f"{s} {told}"] = {k: round(m[k], 2) for k in ("mpjpe_mm", "wrist_mm", "depth_mm", "found_rate")}
        print(s, told, res[f"{s} {told}"], flush=True)
(OUT / "sizes.json").write_text(json.dumps(res, indent=1))
