"""Issue 19's new figures on full-length small-preset clips (3 s, 90 frames), for the clips they concern:
medley, alphabet (per letter), stb-real on both backgrounds, the medley on hands 10% off (told / not told).
python docs/accuracy/focus.py ARTIFACTS OUT  (PYTHONPATH so that colorglove imports; COLORGLOVE_SHARED for STB)"""
import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

from colorglove.pipeline.bench import accuracy, tracking
from colorglove.pipeline.bench.context import BenchSizes, Context, clean, empty_report
from colorglove.pipeline.bench.evaluate import read_truth_keypoints
from colorglove.pipeline.bench.inputs import clip_of
from colorglove.runtime.config import resolve

logging.basicConfig(level=logging.INFO)
cfg = resolve("small", [])
out = Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
fps = cfg["synth"]["fps"]
sizes = dataclasses.replace(BenchSizes.for_run(cfg, False), stb_frames=int(round(cfg["synth"]["seconds"] * fps)))
ctx = Context(cfg=cfg, out=out, artifacts=Path(sys.argv[1]), quick=False, sizes=sizes, report=empty_report(cfg))
t0 = time.perf_counter()
tr = {}
for m in ("medley", "alphabet"):
    clip = clip_of(ctx, m)
    tr[m] = tracking.evaluate_clip_all(ctx, clip, letters=accuracy.alphabet_letter_frames(len(read_truth_keypoints(clip)))
                                       if m == "alphabet" else None)
for name, clip in tracking.stb_real_clips(ctx).items():
    tr[name] = tracking.evaluate_clip_all(ctx, clip)
tr.update(tracking.hand_size_runs(ctx))
rep = {"tracking": tr, "accuracy": {"goals": accuracy.goals(tr)}, "seconds": time.perf_counter() - t0}
(out / "focus.json").write_text(json.dumps(clean(rep), indent=1))
(out / "focus.md").write_text("\n".join(accuracy.markdown(clean(rep))) + "\n")
accuracy.per_joint_figure(tr, out / "tracking_per_joint.png")
print("done", rep["seconds"])
