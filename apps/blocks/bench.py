"""The blocks application's benchmark: seeded ``stack`` clips run from ground truth and from
tracked poses.

Per clip and input: whether the three blocks end stacked (``BlocksRun.stacked``), and the
grasp events: the truth run's against the script's six (start and end on block 0, then 1,
then 2, in order), every other run's against the truth run's, within ``EVENT_WINDOW``
frames (``score_events``): events with no counterpart are *spurious* starts or ends (a
block dropped too early is a spurious end), counterparts never seen are *missed*.  The simulation's cost: wall ms per camera frame of physics and
grasp logic (rendering apart, reported on its own).

Where tracked falls short: *hybrid* inputs (``colorglove.apps.hybrids``) put one part of
the tracking error into the ground truth at a time: depth, thumb, articulation, the hand
frame, dropouts.  A tolerance sweep (``tolerance``) adds known depth offsets and keypoint
noise to the truth, to say how accurate the tracking must be.

Latency is not among them: the clips are open-loop scripts, so a delay shifts every
event alike and changes no outcome; it matters only to a user closing the loop by eye.
Every run uses the grasp rules for tracked hands (``grasp.ROBUST``), and each clip is run
again under the first version's rules (``literal_truth``, ``literal_tracked``) for
before/after; ``held_out`` totals the clips the rules were not tuned on (not ``TUNED_ON``).
``section(ctx)`` is the bench report's ``blocks`` section.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from colorglove.apps.blocks.app import run_blocks
from colorglove.apps.hand_input import HandFrame, drop_legacy_cache, read_track, tracked_cache, tracked_frames
from colorglove.apps.hybrids import hybrid, to_frame
from colorglove.runtime.hand import Keypoint, hand_frames

log = logging.getLogger("colorglove")

N_CLIPS = {"full": 10, "quick": 1}
#: Frames the render cost is measured on (all of the first clip's in a full run).
RENDER_COST_FRAMES = {"full": None, "quick": 60}
CLIP_SECONDS = 9.0
EXPECTED = (("start", 0), ("end", 0), ("start", 1), ("end", 1), ("start", 2), ("end", 2))
HYBRIDS = ("depth", "thumb", "articulation", "global", "dropouts")  # of colorglove.apps.hybrids
#: The clips ``grasp.ROBUST`` was tuned on (tracked with the 100k database); the others are held out.
TUNED_ON = tuple(f"stack-{i:02d}" for i in range(5))


def seed_name(i: int) -> str:
    """The synth seed name of bench clip ``i``."""
    return f"apps:stack:{i}"


#: An event matches a reference event of the same kind and block within this many frames.
EVENT_WINDOW = 10


def score_events(events, reference=None, window: int = EVENT_WINDOW) -> dict:
    """{"spurious_starts", "spurious_ends", "missed"} of a run's grasp events.

    Without ``reference``: against the script's sequence ``EXPECTED`` (in order, any time).
    With ``reference`` (the truth run's events of the same clip): an event is right when a
    reference event of the same kind and block lies within ``window`` frames (one-to-one), so
    a grasp released too early counts as a spurious end and a missed one."""
    sp = {"start": 0, "end": 0}
    if reference is None:
        j = 0
        for e in events:
            if j < len(EXPECTED) and (e.kind, e.block) == EXPECTED[j]:
                j += 1
            else:
                sp[e.kind] += 1
        return {"spurious_starts": sp["start"], "spurious_ends": sp["end"], "missed": len(EXPECTED) - j}
    used: set[int] = set()
    for e in events:
        hit = [(abs(e.frame - r.frame), k) for k, r in enumerate(reference)
               if k not in used and (r.kind, r.block) == (e.kind, e.block) and abs(e.frame - r.frame) <= window]
        if hit:
            used.add(min(hit)[1])
        else:
            sp[e.kind] += 1
    return {"spurious_starts": sp["start"], "spurious_ends": sp["end"], "missed": len(reference) - len(used)}


def tracking_errors(truth: list[HandFrame], tracked: list[HandFrame]) -> dict:
    """Mean errors (mm) of the tracked hand on the frames it was found: hand depth, thumb tip and
    index tip in the hand frame, and the thumb-index aperture (what the grasp reads)."""
    depth, thumb, index, aperture = [], [], [], []
    for a, b in zip(truth, tracked, strict=False):
        if not b.found:
            continue
        t, r = a.keypoints_mm, b.keypoints_mm
        Ta, Tb = hand_frames(np.stack([t, r]))
        lt, lr = to_frame(Ta, t), to_frame(Tb, r)
        depth.append(abs(r[:, 2].mean() - t[:, 2].mean()))
        thumb.append(np.linalg.norm(lt[Keypoint.THUMB_TIP] - lr[Keypoint.THUMB_TIP]))
        index.append(np.linalg.norm(lt[Keypoint.INDEX_TIP] - lr[Keypoint.INDEX_TIP]))
        ap = lambda k: np.linalg.norm(k[Keypoint.THUMB_TIP] - k[Keypoint.INDEX_TIP])  # noqa: E731
        aperture.append(abs(ap(t) - ap(r)))
    m = lambda x: float(np.mean(x)) if x else None  # noqa: E731
    return {"depth_mm": m(depth), "thumb_tip_mm": m(thumb), "index_tip_mm": m(index), "aperture_mm": m(aperture),
            "found_rate": sum(f.found for f in tracked) / max(1, len(tracked))}


def _outcome(run, reference=None) -> dict:
    s = run.summary()
    return {"stacked": s["stacked"], "stacked_levels": s["stacked_levels"], **score_events(run.events, reference),
            "events": s["events"], "sim_ms_per_frame": s["sim_ms_per_frame"]}


#: Tolerance sweep on the truth: constant depth errors (mm, away from the camera) and iid
#: keypoint noise (mm, per coordinate per frame), to say how accurate tracking must be.
DEPTH_OFFSETS_MM = (5.0, 10.0, 20.0, 40.0)
NOISE_MM = (1.0, 2.0, 5.0, 10.0)


def tolerance(truths: list[list[HandFrame]], seed: int = 0) -> dict:
    """Stacked runs and spurious events of the truth clips under each depth offset and noise level."""
    rng = np.random.default_rng(seed)
    out: dict = {"depth_offset_mm": {}, "keypoint_noise_mm": {}}

    refs = [run_blocks(tr).events for tr in truths]

    def total(runs):
        rows = [_outcome(r, ref) for r, ref in zip(runs, refs, strict=True)]
        return {"runs": len(rows), "stacked": sum(r["stacked"] for r in rows),
                "spurious_starts": sum(r["spurious_starts"] for r in rows),
                "spurious_ends": sum(r["spurious_ends"] for r in rows), "missed": sum(r["missed"] for r in rows)}

    for off in DEPTH_OFFSETS_MM:
        runs = []
        for tr in truths:
            runs.append(run_blocks([HandFrame(f.index, f.time_s, True, f.keypoints_mm * (1 + off / f.keypoints_mm[:, 2].mean()))
                                    for f in tr]))
        out["depth_offset_mm"][str(off)] = total(runs)
    for sigma in NOISE_MM:
        runs = [run_blocks([HandFrame(f.index, f.time_s, True, f.keypoints_mm + rng.normal(0, sigma, (21, 3)))
                            for f in tr]) for tr in truths]
        out["keypoint_noise_mm"][str(sigma)] = total(runs)
    return out


def truth_frames(cfg, artifacts: Path, i: int, seconds: float = CLIP_SECONDS) -> list[HandFrame]:
    """Clip ``i``'s ground truth without rendering it: the same seeded motion synth renders."""
    from colorglove.pipeline.authoring.motions import make_motion
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.glove import Glove
    from colorglove.runtime.hand import forward_kinematics

    glove = Glove.load(art.default_path(artifacts, "colorglove.glove"))
    fps = cfg["synth"]["fps"]
    n = int(round(seconds * fps))
    rng = np.random.default_rng(seed_for(cfg, seed_name(i)))
    kp = forward_kinematics(make_motion("stack", n, fps, rng, glove.rest_keypoints), glove.skeleton)
    return [HandFrame(t, t / fps, True, kp[t]) for t in range(n)]


def run_bench(clips: list[Path], *, tracker=None, artifacts: Path | None = None,
              extra_truth: list[list[HandFrame]] = ()) -> dict:
    """Every clip (synth ``stack`` folders) from its truth, tracked (tracked once, cached as
    beside the clip: ``hand_input.tracked_cache``) and each hybrid; ``extra_truth``: more truth-only runs."""
    per_clip = []
    for clip in clips:
        truth = read_track(clip / "truth.jsonl")
        cache = tracked_cache(clip)
        if not cache.exists():
            log.info("tracking %s", clip)
            for _ in tracked_frames(str(clip / "video.avi"), artifacts, tracker=tracker, record=cache):
                pass
        tracked = read_track(cache)
        truth_run = run_blocks(truth)
        ref = truth_run.events  # the events this clip should give (checked against EXPECTED in "truth")
        row = {"clip": clip.name, "truth": _outcome(truth_run), "tracked": _outcome(run_blocks(tracked), ref),
               "tracking_errors": tracking_errors(truth, tracked)}
        # before: the first version's grasp rules (exact contact, absolute margins), same clip
        lit = run_blocks(truth, rules=None)
        row["literal_truth"] = _outcome(lit)
        row["literal_tracked"] = _outcome(run_blocks(tracked, rules=None), lit.events)
        for kind in HYBRIDS:
            row[kind] = _outcome(run_blocks(hybrid(kind, truth, tracked)), ref)
        per_clip.append(row)
        log.info("%s: truth %s, tracked %s", clip.name, row["truth"]["stacked"], row["tracked"]["stacked"])
    truth_only = [_outcome(run_blocks(fr)) for fr in extra_truth]
    res: dict = {"clips": per_clip, "truth_only": truth_only}
    variants = ("truth", "tracked", "literal_truth", "literal_tracked", *HYBRIDS)

    def total(rows):
        return {"runs": len(rows), "stacked": sum(r["stacked"] for r in rows),
                "levels_placed": sum(sum(r["stacked_levels"]) for r in rows),
                "spurious_starts": sum(r["spurious_starts"] for r in rows),
                "spurious_ends": sum(r["spurious_ends"] for r in rows),
                "missed": sum(r["missed"] for r in rows)}

    res["totals"] = {v: total([r[v] for r in per_clip] + (truth_only if v == "truth" else [])) for v in variants}
    # the grasp rules were tuned on TUNED_ON; the clips they never saw, apart
    held_out = [r for r in per_clip if r["clip"] not in TUNED_ON]
    res["held_out"] = {"clips": [r["clip"] for r in held_out],
                       **{v: total([r[v] for r in held_out]) for v in ("truth", "tracked", "literal_truth", "literal_tracked")}}
    sims = [r["truth"]["sim_ms_per_frame"] for r in per_clip] + [r["sim_ms_per_frame"] for r in truth_only]
    res["sim_ms_per_frame"] = float(np.mean(sims)) if sims else None
    lit_sims = [r["literal_truth"]["sim_ms_per_frame"] for r in per_clip]
    res["sim_ms_per_frame_literal"] = float(np.mean(lit_sims)) if lit_sims else None
    # for scale: what the tracker itself took per frame on the same machine (median, ms)
    track_ms = [json.loads(line).get("timings_ms", {}).get("total") for clip in clips
                for line in tracked_cache(clip).read_text().splitlines() if line.strip()]
    track_ms = [t for t in track_ms if t is not None]
    res["tracker_ms_per_frame"] = float(np.median(track_ms)) if track_ms else None
    errs = [r["tracking_errors"] for r in per_clip]
    res["tracking_errors"] = {k: (float(np.mean([e[k] for e in errs if e[k] is not None]))
                                  if any(e[k] is not None for e in errs) else None) for k in errs[0]} if errs else {}
    return res


def render_cost(frames: list[HandFrame], video: Path, last_frame: Path) -> float:
    """Mean ms per frame of offscreen rendering (shadows on), writing the video and its last frame."""
    run = run_blocks(frames, video=video, last_frame=last_frame)
    return float(np.mean(run.render_ms))


def section(ctx) -> None:
    """The bench report's ``blocks`` section (``ctx``: ``pipeline.bench.report.Context``)."""
    from colorglove.pipeline.bench.inputs import shared_tracker
    from colorglove.pipeline.stages import synth

    n = N_CLIPS["quick" if ctx.quick else "full"]
    for i in range(n):
        drop_legacy_cache(ctx.out / "blocks" / "clips" / f"stack-{i:02d}")
    clips = [synth.run(ctx.cfg, ctx.artifacts, ctx.out / "blocks" / "clips" / f"stack-{i:02d}", motion="stack",
                       background="plain", seconds=CLIP_SECONDS, seed_name=seed_name(i)) for i in range(n)]
    res = run_bench(clips, tracker=shared_tracker(ctx))
    res["tolerance"] = tolerance([read_track(c / "truth.jsonl") for c in clips[:3]])
    frames = read_track(clips[0] / "truth.jsonl")[: RENDER_COST_FRAMES["quick" if ctx.quick else "full"]]
    res["render_ms_per_frame"] = render_cost(frames, ctx.out / "blocks" / "stack-00.avi",
                                             ctx.out / "blocks" / "last_frame.png")
    ctx.report.setdefault("blocks", {}).update(res)
