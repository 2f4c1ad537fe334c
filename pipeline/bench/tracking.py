"""Section 5 of the bench, tracking (Figure 11 and ground truth): every motion on the plain
background, medley (and free, full runs) on the cluttered one, and the
fitted STB motion when ``STB_FILE`` is there; metrics of
``colorglove.pipeline.bench.evaluate.clip_metrics`` for nn, ik, ik_smooth, with the fingertip,
joint-angle and per-joint errors of ``colorglove.pipeline.bench.accuracy`` (and per-letter errors
on the alphabet clip).  Issue 19's clips too: ``stb-real`` and ``stb-real-cluttered`` replay the
STB fit with its true global motion (``stb`` keeps its fingers on a random trajectory), and
``medley-hand90`` / ``medley-hand110`` show the medley on a hand 10% shorter / longer than the
database's model, tracked as is and (``...-told``) after ``Tracker.with_hand_length``; the goals
table is ``report["accuracy"]["goals"]``.  ``reprojection``
(camera pixels, RMS over patch-centroid correspondences) is also computed
for nn, from the blended pose, so that Figure 11's three bars exist.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.context import (
    STB_FILE,
    Context,
)
from colorglove.pipeline.bench.evaluate import VARIANTS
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
    from colorglove.pipeline.bench.evaluate import ClipRun
    from colorglove.runtime.video import open_source

    tracker = tracker.with_options(**VARIANTS[variant])
    found, kps, rep, tim, poses = [], [], [], [], []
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
        poses.append(r.pose if r.found else np.full(26, np.nan))
    return ClipRun(np.array(found), np.array(kps).reshape(-1, 21, 3), np.array(rep, float), tim, [],
                   poses=np.array(poses, float).reshape(-1, 26))


def evaluate_clip_all(ctx: Context, clip: Path, tracker=None, letters: list | None = None,
                      variants=tuple(VARIANTS)) -> dict:
    """{variant: metrics} for one clip (``evaluate.clip_metrics`` with the true poses + ``reprojection``).

    tracker: the one to use (default ``shared_tracker``).  letters: (T,) the letter held at each
    frame (``accuracy.alphabet_letter_frames``): adds ``per_letter_mm``.  variants: names of
    ``evaluate.VARIANTS`` (default all); the frame's refinement time is kept as ``refine_ms``.
    """
    from colorglove.pipeline.bench.accuracy import per_letter_errors
    from colorglove.pipeline.bench.evaluate import clip_metrics, read_truth_keypoints, read_truth_poses

    truth, true_poses = read_truth_keypoints(clip), read_truth_poses(clip)
    out = {}
    for v in variants:
        run = track_variant(tracker or shared_tracker(ctx), clip, v)
        m = clip_metrics(run, truth, true_poses)
        m["reprojection"] = m.get("reprojection_px")
        refine = [t["refine"] for t in run.timings if "refine" in t]
        if refine:
            m["refine_ms"] = float(np.median(refine))
        if letters is not None:
            m["per_letter_mm"] = per_letter_errors(run.found, run.keypoints, truth, letters)
        out[v] = m
    return out


def stb_fit(ctx: Context) -> Path | None:
    """The STB sequence fitted (``fit_keypoints.run``, into DIR/stb/stb.h5, once per run); None without the data."""
    if not STB_FILE.is_file():
        return None
    if "stb_fit" in ctx.cache:
        return ctx.cache["stb_fit"]
    from colorglove.pipeline.stages import fit_keypoints

    src = STB_FILE
    if ctx.sizes.stb_frames is not None:  # quick: only the frames the clip shows
        src = ctx.out / "stb" / "stb_keypoints.npy"
        src.parent.mkdir(parents=True, exist_ok=True)
        np.save(src, fit_keypoints.read_stb(STB_FILE)[: ctx.sizes.stb_frames])
    t0 = time.perf_counter()
    fitted = fit_keypoints.run(ctx.cfg, ctx.artifacts, src, out=ctx.out / "stb" / "stb.h5")
    ctx.report["tracking_stb_fit_seconds"] = time.perf_counter() - t0
    ctx.cache["stb_fit"] = fitted
    return fitted


def stb_clip(ctx: Context) -> Path | None:
    """Fit the STB sequence and render its fingers on a random global trajectory; None without the data."""
    fitted = stb_fit(ctx)
    return None if fitted is None else clip_of(ctx, "stb", "plain", poses_file=fitted)


def stb_real_clips(ctx: Context) -> dict[str, Path]:
    """{name: clip} of the STB fit replayed with its true global motion (``accuracy.stb_real_motion``)
    on the plain and the cluttered background; empty without the data."""
    import os

    from colorglove.pipeline.bench.accuracy import stb_real_motion
    from colorglove.runtime import artifacts as art

    fitted = stb_fit(ctx)
    if fitted is None:
        return {}
    with art.open_artifact(fitted, "colorglove.fitted_poses") as a:
        poses = stb_real_motion(a["poses"][:], int(round(ctx.sizes.clip_seconds * ctx.cfg["synth"]["fps"])))
    path = ctx.out / "stb" / "stb-real.npy"  # its stem names the clip (synth.run)
    tmp = path.with_name(path.name + ".partial")
    with tmp.open("wb") as f:
        np.save(f, poses)
    os.replace(tmp, path)
    return {name: clip_of(ctx, "stb-real", bg, poses_file=path)
            for name, bg in (("stb-real", "plain"), ("stb-real-cluttered", "cluttered"))}


def hand_size_runs(ctx: Context) -> dict[str, dict]:
    """{name: {variant: metrics}} of the medley on hands of ``accuracy.HAND_SIZES``, each tracked with
    the database's model size and (``<name>-told``) after telling the tracker the true length."""
    from colorglove.pipeline.bench.accuracy import (
        HAND_SIZE_MOTION,
        HAND_SIZES,
        model_hand_length,
        write_scaled_glove,
    )
    from colorglove.pipeline.bench.inputs import artifact_path, glove_of

    out = {}
    base = shared_tracker(ctx)
    length = model_hand_length(glove_of(ctx))
    for suffix, scale in HAND_SIZES:
        name = f"{HAND_SIZE_MOTION}-{suffix}"
        gloves = ctx.out / "hand-sizes" / suffix  # a glove.h5 only: all synth reads from an artifacts folder
        write_scaled_glove(artifact_path(ctx, "colorglove.glove"), scale, gloves / "glove.h5")
        # seeded like the model-size clip: the same motion, only the hand's size differs
        clip = clip_of(ctx, HAND_SIZE_MOTION, "plain", name=name, artifacts=gloves,
                       seed_name=f"synth:{HAND_SIZE_MOTION}:plain")
        out[name] = evaluate_clip_all(ctx, clip)
        out[f"{name}-told"] = evaluate_clip_all(ctx, clip, tracker=base.with_hand_length(scale * length))
    return out


def section_tracking(ctx: Context) -> None:
    """Figure 11 and errors against ground truth on every motion, cluttered runs and STB; how
    well each clip's camera-frame crop agrees with its true labels' (``report["crop"]``)."""
    from colorglove.pipeline.authoring.motions import MOTIONS
    from colorglove.pipeline.bench import accuracy
    from colorglove.pipeline.bench import plots as bench_plots
    from colorglove.pipeline.bench.evaluate import crop_agreement, read_truth_keypoints

    tr = ctx.report["tracking"]
    runs = [(m, "plain") for m in MOTIONS] + [(m, "cluttered") for m in ctx.sizes.cluttered]
    for motion, bg in runs:
        name = motion if bg == "plain" else f"{motion}-{bg}"
        clip = clip_of(ctx, motion, bg)
        letters = accuracy.alphabet_letter_frames(len(read_truth_keypoints(clip))) if name == "alphabet" else None
        tr[name] = evaluate_clip_all(ctx, clip, letters=letters)
        ctx.report["crop"][name] = crop_agreement([clip], shared_tracker(ctx).table)
    clip = stb_clip(ctx)
    if clip is None:
        tr["stb"] = None
        ctx.report["notes"]["stb"] = f"{STB_FILE} is absent: no STB run"
    else:
        tr["stb"] = evaluate_clip_all(ctx, clip)
    real = stb_real_clips(ctx)
    for name in ("stb-real", "stb-real-cluttered"):
        tr[name] = evaluate_clip_all(ctx, real[name]) if name in real else None
    if not real:
        ctx.report["notes"]["stb_real"] = f"{STB_FILE} is absent: no STB real-motion runs"
    tr.update(hand_size_runs(ctx))
    ctx.report["accuracy"] = {"goals": accuracy.goals(tr), "variant": accuracy.GOAL_VARIANT,
                              "goals_refined": accuracy.goals(tr, accuracy.REFINED_VARIANT),
                              "refinement": accuracy.refinement_summary(tr),
                              "joint_angle_dofs": list(accuracy.ANGLE_DOFS),
                              "fingertips": [int(k) for k in accuracy.FINGERTIPS]}
    ctx.plots.append(accuracy.per_joint_figure(tr, ctx.out / "tracking_per_joint.png"))
    ctx.plots.append(bench_plots.figure11(tr, ctx.out / "figure11.png"))
    ctx.plots.append(bench_plots.truth_errors(tr, ctx.out / "tracking_truth.png"))
