"""Section 5 of the bench, tracking (Figure 11 and ground truth): every motion on the plain
background, medley (and free, full runs) on the cluttered one, and the
fitted STB motion when ``STB_FILE`` is there; metrics of
``colorglove.pipeline.bench.evaluate.clip_metrics`` for nn, ik, ik_smooth.  ``reprojection``
(camera pixels, RMS over patch-centroid correspondences) is also computed
for nn, from the blended pose, so that Figure 11's three bars exist.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.context import (
    STB_FILE,
    VARIANTS,
    Context,
)
from colorglove.pipeline.bench.inputs import (
    clip_of,
    shared_tracker,
)


def track_variant(tracker, clip: Path, variant: str):
    """An ``evaluate.ClipRun`` of one variant over a clip, with the blended pose's reprojection for ``nn``.

    The nn reprojection is the RMS pixel distance between the observed patch
    centroids and their corresponding vertices of the blended pose (the
    same correspondences IK would fit), so all three variants of Figure 11
    have a value.
    """
    from colorglove.pipeline.bench.evaluate import VARIANTS as EV
    from colorglove.pipeline.bench.evaluate import ClipRun
    from colorglove.runtime.video import open_source

    tracker = tracker.with_options(ik=EV[variant]["ik"], smooth=EV[variant]["smooth"])
    found, kps, rep, tim = [], [], [], []
    for _, _, frame in open_source(str(Path(clip) / "video.avi")):
        prep = tracker.prepare(frame)
        r = tracker.estimate(prep)
        reproj = r.reprojection_px
        if r.found and not tracker.ik:
            vids, targets = tracker.correspondences(prep.blobs, prep.crop, int(r.neighbours[0]))
            if len(vids):
                v = tracker.glove.skin(r.pose_nn)[vids]
                reproj = float(np.sqrt(np.mean(np.sum((tracker.camera.project(v) - targets) ** 2, axis=1))))
        found.append(r.found)
        kps.append(r.keypoints_mm if r.found else np.full((21, 3), np.nan))
        rep.append(reproj)
        tim.append(r.timings_ms)
    return ClipRun(np.array(found), np.array(kps).reshape(-1, 21, 3), np.array(rep, float), tim, [])


def evaluate_clip_all(ctx: Context, clip: Path) -> dict:
    """{variant: metrics} for one clip (``evaluate.clip_metrics`` + ``reprojection``)."""
    from colorglove.pipeline.bench.evaluate import clip_metrics, read_truth_keypoints

    truth = read_truth_keypoints(clip)
    out = {}
    for v in VARIANTS:
        m = clip_metrics(track_variant(shared_tracker(ctx), clip, v), truth)
        m["reprojection"] = m.get("reprojection_px")
        out[v] = m
    return out


def stb_clip(ctx: Context) -> Path | None:
    """Fit the STB sequence (``fit_keypoints.run``, into DIR/stb/) and render it; None without the data."""
    if not STB_FILE.is_file():
        return None
    from colorglove.pipeline.stages import fit_keypoints

    src = STB_FILE
    if ctx.sizes.stb_frames is not None:  # quick: only the frames the clip shows
        src = ctx.out / "stb" / "stb_keypoints.npy"
        src.parent.mkdir(parents=True, exist_ok=True)
        np.save(src, fit_keypoints.read_stb(STB_FILE)[: ctx.sizes.stb_frames])
    t0 = time.perf_counter()
    fitted = fit_keypoints.run(ctx.cfg, ctx.artifacts, src, out=ctx.out / "stb" / "stb.h5")
    ctx.report["tracking_stb_fit_seconds"] = time.perf_counter() - t0
    return clip_of(ctx, "stb", "plain", poses_file=fitted)


def section_tracking(ctx: Context) -> None:
    """Figure 11 and errors against ground truth on every motion, cluttered runs and STB; how
    well each clip's camera-frame crop agrees with its true labels' (``report["crop"]``)."""
    from colorglove.pipeline.authoring.motions import MOTIONS
    from colorglove.pipeline.bench import plots as bench_plots
    from colorglove.pipeline.bench.evaluate import crop_agreement

    tr = ctx.report["tracking"]
    runs = [(m, "plain") for m in MOTIONS] + [(m, "cluttered") for m in ctx.sizes.cluttered]
    for motion, bg in runs:
        name = motion if bg == "plain" else f"{motion}-{bg}"
        clip = clip_of(ctx, motion, bg)
        tr[name] = evaluate_clip_all(ctx, clip)
        ctx.report["crop"][name] = crop_agreement([clip], shared_tracker(ctx).table)
    clip = stb_clip(ctx)
    if clip is None:
        tr["stb"] = None
        ctx.report["notes"]["stb"] = f"{STB_FILE} is absent: no STB run"
    else:
        tr["stb"] = evaluate_clip_all(ctx, clip)
    ctx.plots.append(bench_plots.figure11(tr, ctx.out / "figure11.png"))
    ctx.plots.append(bench_plots.truth_errors(tr, ctx.out / "tracking_truth.png"))
