"""`colorglove demo`: the small preset end to end, on one screen.

Builds the small database (skipping what is current), renders a synthetic
medley clip the database never saw, tracks it (writing the JSONL results and
an overlay video), and prints the accuracy of the blended neighbours, of IK,
and of IK with smoothing against the clip's ground truth.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from colorglove.runtime.config import Config
from colorglove.runtime.output import dumps


def run_demo(cfg: Config, artifacts: Path | str, out: Path | str) -> str:
    from colorglove.apps.build import build_all
    from colorglove.pipeline.bench.evaluate import evaluate_clip
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.track_loop import track_source

    out = Path(out)
    t0 = time.perf_counter()
    stats = build_all(cfg, artifacts)
    clip = synth.run(cfg, artifacts, out / "clip-medley-plain", motion="medley", background="plain")
    summary = track_source(str(clip / "video.avi"), artifacts, out / "track.jsonl", overlay=out / "overlay.avi")
    metrics = evaluate_clip(artifacts, clip)
    # NaN metrics (no reprojection for "nn", nothing found) become null: accuracy.json stays JSON.
    tmp = out / "accuracy.json.partial"
    tmp.write_text(dumps(metrics, indent=1) + "\n")
    os.replace(tmp, out / "accuracy.json")
    lines = [
        f"colorglove demo: preset {cfg.preset}, built in {sum(s.seconds for s in stats.values()):.0f} s, "
        f"total {time.perf_counter() - t0:.0f} s",
        f"tracked {clip / 'video.avi'}: {summary}",
        f"overlay video: {out / 'overlay.avi'}",
        "",
        f"{'variant':10s} {'MPJPE mm':>9s} {'wrist mm':>9s} {'depth mm':>9s} {'jitter mm':>10s} {'reproj px':>10s} {'found':>6s}",
    ]
    for v, m in metrics.items():
        lines.append(f"{v:10s} {m['mpjpe_mm']:9.1f} {m['wrist_mm']:9.1f} {m['depth_mm']:9.1f} {m['jitter_mm']:10.1f} "
                     f"{m['reprojection_px']:10.2f} {m['found_rate']:6.2f}")
    lines.append("(MPJPE: root-relative mean per-joint error against ground truth; paper target <= 12 mm on medley)")
    text = "\n".join(lines)
    (out / "summary.txt").write_text(text + "\n")
    return text
