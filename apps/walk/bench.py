"""The walk application's benchmark: the ``finger-walk`` clip walked from ground truth and from
tracked poses.

Figures: the feet's mean distance to their targets (leg lengths), the character's steps
against the clip's finger steps (counted from the ground truth, independently of the
walker: ``count_finger_steps``), the distance walked (leg lengths), and, to say where
tracking falls short, the tracked errors that matter to the mapping: fingertip
relative to its MCP in the hand frame (mm, what the feet follow), hand heading
(degrees, what turns the character) and depth (mm, which the walk ignores: every
target is hand-relative).  Hybrid runs (``colorglove.apps.hybrids``: the truth with the
tracked index and middle, or the tracked hand frame, or the tracked depth, or the
tracker's dropouts) say which error moves the figures; a step "matches" the truth's
when it falls within ``MATCH_FRAMES`` of one.  Every figure is under the walker's
``ROBUST`` step rules, and again under ``LITERAL`` (the first version's) for before/after.  ``section(ctx)`` is the bench report's ``walk`` section.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from colorglove.apps.hand_input import drop_legacy_cache, read_track, tracked_cache, tracked_frames
from colorglove.apps.hybrids import hybrid
from colorglove.apps.walk.app import run_walk
from colorglove.apps.walk.character import (
    FOOT_FINGERS,
    LEG_M,
    LITERAL,
    ROBUST,
    StepRules,
    finger_length,
    foot_targets_local,
)
from colorglove.runtime.hand import hand_frames

log = logging.getLogger("colorglove")

#: A fingertip is lifted (a swing) when it rises this far above its stance depth, and has
#: landed when back within the second figure (fractions of the index finger's length).
LIFT_ON, LIFT_OFF = 0.12, 0.05
CLIP_SECONDS = {"full": 10.0, "quick": 4.0}


def tip_depths(kps: np.ndarray) -> np.ndarray:
    """(T, 2) depth of the index and middle tips below their MCPs, hand frame, finger lengths."""
    T = hand_frames(kps)
    out = np.zeros((len(kps), 2))
    for i, k in enumerate(kps):
        for f, (tip, mcp) in enumerate(FOOT_FINGERS):
            out[i, f] = (T[i, :3, :3].T @ (k[tip] - k[mcp]))[2] / finger_length(k)
    return out


def count_finger_steps(kps: np.ndarray) -> int:
    """Swings of the index and middle fingers in keypoints (T, 21, 3) mm: each time a tip
    lifts ``LIFT_ON`` above its stance depth (the clip's 90th percentile) and lands again."""
    d = tip_depths(kps)
    n = 0
    for f in range(2):
        stance = np.percentile(d[:, f], 90)
        lifted = False
        for v in d[:, f]:
            if not lifted and v < stance - LIFT_ON:
                lifted = True
            elif lifted and v > stance - LIFT_OFF:
                lifted = False
                n += 1
    return n


def tracking_errors(truth: list, tracked: list) -> dict:
    """Errors of the tracked frames against the truth on the frames where a hand was found."""
    tip, head, depth = [], [], []
    for a, b in zip(truth, tracked, strict=False):
        if not (a.found and b.found):
            continue
        la, ha = foot_targets_local(a.keypoints_mm)
        lb, hb = foot_targets_local(b.keypoints_mm)
        tip.append(np.linalg.norm(la - lb, axis=1).mean() * finger_length(a.keypoints_mm))
        head.append(abs(np.rad2deg(np.angle(np.exp(1j * (ha - hb))))))
        depth.append(abs(a.keypoints_mm[:, 2].mean() - b.keypoints_mm[:, 2].mean()))
    m = lambda x: float(np.mean(x)) if x else None  # noqa: E731
    return {"fingertip_in_hand_frame_mm": m(tip), "heading_deg": m(head), "depth_mm": m(depth),
            "found_rate": sum(f.found for f in tracked) / max(1, len(tracked))}


#: A step matches a reference step within this many frames.
MATCH_FRAMES = 6
HYBRIDS = ("fingers", "global", "depth", "dropouts")  # of colorglove.apps.hybrids


def match_steps(steps: list[int], reference: list[int], window: int = MATCH_FRAMES) -> int:
    """How many of ``steps`` (frame numbers) pair one-to-one with a ``reference`` step within ``window``."""
    used, n = set(), 0
    for s in steps:
        best = min((abs(s - r), j) for j, r in enumerate(reference) if j not in used) if len(used) < len(reference) else None
        if best is not None and best[0] <= window:
            used.add(best[1])
            n += 1
    return n


def _run_summary(frames: list, reference: list[int] | None = None,
                 rules: StepRules = ROBUST) -> tuple[dict, list[int]]:
    run = run_walk(frames, rules=rules)
    s = run.summary()
    out = {"steps": s["steps"], "distance_leg_lengths": s["distance_leg_lengths"],
           "net_leg_lengths": s["net_leg_lengths"], "feet_to_target_leg_lengths": s["feet_to_target_leg_lengths"]}
    if reference is not None:
        out["steps_matching_truth"] = match_steps(run.step_frames, reference)
    return out, run.step_frames


#: Tolerance sweep: iid keypoint noise on the truth, mm per coordinate per frame.
NOISE_MM = (1.0, 2.0, 5.0, 10.0)


def tolerance(truth: list, reference: list[int], seed: int = 0) -> dict:
    """Steps, matches and net distance of the truth under each level of keypoint noise."""
    from colorglove.apps.hand_input import HandFrame

    rng = np.random.default_rng(seed)
    return {str(s): _run_summary([HandFrame(f.index, f.time_s, True, f.keypoints_mm + rng.normal(0, s, (21, 3)))
                                  for f in truth], reference)[0] for s in NOISE_MM}


def run_bench(clip: Path, *, tracker=None, artifacts: Path | None = None) -> dict:
    """Walk ``clip`` (a synth ``finger-walk`` folder) from its truth and tracked (tracked once,
    cached beside the clip: ``hand_input.tracked_cache``)."""
    truth = read_track(clip / "truth.jsonl")
    cache = tracked_cache(clip)
    if not cache.exists():
        for _ in tracked_frames(str(clip / "video.avi"), artifacts, tracker=tracker, record=cache):
            pass
    tracked = read_track(cache)
    kps = np.stack([f.keypoints_mm for f in truth])
    truth_run, ref = _run_summary(truth)
    res = {"clip": str(clip), "frames": len(truth), "finger_steps": count_finger_steps(kps), "rules": "robust",
           "truth": truth_run, "tracked": _run_summary(tracked, ref)[0], "tracking_errors": tracking_errors(truth, tracked),
           "leg_length_m": LEG_M}
    # before: the first version's rules (every crossing of the feet a step, no filter), same clip
    lit_truth, lit_ref = _run_summary(truth, rules=LITERAL)
    res["literal"] = {"truth": lit_truth, "tracked": _run_summary(tracked, lit_ref, rules=LITERAL)[0]}
    for kind in HYBRIDS:
        res[kind] = _run_summary(hybrid(kind, truth, tracked), ref)[0]
    res["keypoint_noise_mm"] = tolerance(truth, ref)
    return res


def section(ctx) -> None:
    """The bench report's ``walk`` section (``ctx``: ``pipeline.bench.report.Context``)."""
    from colorglove.pipeline.bench.inputs import shared_tracker
    from colorglove.pipeline.stages import synth

    seconds = CLIP_SECONDS["quick" if ctx.quick else "full"]
    drop_legacy_cache(ctx.out / "walk" / "clips" / "finger-walk")
    clip = synth.run(ctx.cfg, ctx.artifacts, ctx.out / "walk" / "clips" / "finger-walk", motion="finger-walk",
                     background="plain", seconds=seconds)
    ctx.report.setdefault("walk", {}).update(run_bench(clip, tracker=shared_tracker(ctx)))
