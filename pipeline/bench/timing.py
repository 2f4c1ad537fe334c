"""Section 6 of the bench, timing: per-stage ``TrackResult.timings_ms`` over the medley clip (one
process, one thread; the first frames, which compile, are left out);
pipelined (``colorglove.runtime.pipelined.run_pipelined``, two processes):
throughput with every frame processed unpaced, latency in the live mode
(paced at the clip's fps, dropping).
"""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np

from colorglove.pipeline.bench.context import (
    PAPER,
    TIMING_WARMUP_FRAMES,
    Context,
)
from colorglove.pipeline.bench.inputs import (
    clip_of,
    database_of,
    shared_tracker,
)


def found_frame_timings(tracker, video: str) -> list[dict]:
    """``TrackResult.timings_ms`` of every frame of ``video`` that found a hand, after the first
    ``TIMING_WARMUP_FRAMES`` (they compile kernels)."""
    from colorglove.runtime.video import open_source

    rows = []
    for i, _, frame in open_source(video):
        r = tracker.process(frame)
        if i >= TIMING_WARMUP_FRAMES and r.found:
            rows.append(r.timings_ms)
    return rows


def section_timing(ctx: Context) -> None:
    """Per-stage ms per frame on one thread; pipelined throughput and latency when available."""
    from colorglove.pipeline.bench import plots as bench_plots

    tm = ctx.report["timing"]
    clip = clip_of(ctx, "medley")
    rows = found_frame_timings(shared_tracker(ctx).with_options(ik=True, smooth=True), str(clip / "video.avi"))
    if not rows:
        raise RuntimeError(f"no frame of {clip} found a hand: nothing to time")
    known = ["normalize", "search", "blend", "ik", "total"]
    stages = [s for s in known if any(s in r for r in rows)] + sorted({k for r in rows for k in r} - set(known))
    tm["stage_ms"] = {s: float(np.median([r.get(s, 0.0) for r in rows])) for s in stages}
    tm["stage_ms_p95"] = {s: float(np.percentile([r.get(s, 0.0) for r in rows], 95)) for s in stages}
    total = np.array([r["total"] for r in rows])
    tm["frame_ms_median"] = float(np.median(total))
    tm["frame_ms_p95"] = float(np.percentile(total, 95))
    tm["fps_single"] = 1e3 / tm["frame_ms_median"]
    tm["frames"] = len(rows)
    tm["note"] = (f"one process, one thread, {ctx.cfg['synth']['width']}x{ctx.cfg['synth']['height']}, "
                  f"{len(database_of(ctx)['tiny'])} entries, ik + smoothing; frame decode not included")
    # The label refinement (issue 19, off by default) on the same frames, right after: its own cost.
    from colorglove.pipeline.bench.evaluate import VARIANTS

    rows = [r for r in found_frame_timings(shared_tracker(ctx).with_options(**VARIANTS["refined"]),
                                           str(clip / "video.avi")) if "refine" in r]
    tm["refined"] = ({"frame_ms_median": float(np.median([r["total"] for r in rows])),
                      "refine_ms_median": float(np.median([r["refine"] for r in rows])),
                      "refine_ms_p95": float(np.percentile([r["refine"] for r in rows], 95)),
                      "frames": len(rows), "options": VARIANTS["refined"]} if rows else None)
    if importlib.util.find_spec("colorglove.runtime.pipelined") is None:
        ctx.report["notes"]["pipelined"] = "colorglove.runtime.pipelined does not exist yet: pipelined fps and latency are null"
    else:
        from colorglove.runtime.pipelined import run_pipelined

        video = str(clip / "video.avi")
        # throughput: every frame as fast as the two halves go; latency: the live mode (paced, dropping)
        every = run_pipelined(video, ctx.artifacts, drop=False)
        live = run_pipelined(video, ctx.artifacts, drop=True, fps=float(ctx.cfg["synth"]["fps"]))
        tm["pipelined_fps"] = every.throughput_fps
        tm["pipelined_latency_ms"] = live.latency_ms_median
        tm["pipelined"] = {"unpaced": dataclasses.asdict(every), "paced_live": dataclasses.asdict(live)}
    ctx.plots.append(bench_plots.timing(tm, PAPER, ctx.out / "timing.png"))
