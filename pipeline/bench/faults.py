"""Issue 21's measurements: false "found" on glove-coloured clutter, "no hand" on empty scenes,
clip accuracy with and without the plausibility checks, and what verification costs.

``measure(artifacts, clips)`` returns all of it as a dict (the bench can call
it for the full preset); ``python -m colorglove.pipeline.bench.faults
ARTIFACTS CLIP...`` prints it as JSON.

Scenes (seeded): a background (``plain`` or ``cluttered``, the synth
backgrounds) with 1-12 patches of the glove's own palette colours, each
shaded by a random brightness (0.6-1.2), as rectangles or ellipses of
5-80 px.  Empty scenes are the backgrounds alone.  A "found" on either is
false by construction.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np


def glove_scene(palette_rgb: np.ndarray, rng: np.random.Generator, width: int = 640, height: int = 480,
                patches: bool = True) -> np.ndarray:
    """One (H, W, 3) uint8 BGR scene; ``palette_rgb`` (C, 3) with index 0 the background label."""
    from colorglove.pipeline.rendering.camera_effects import make_background

    img = np.ascontiguousarray(make_background(str(rng.choice(["plain", "cluttered"])), rng, width, height))
    if patches:
        colours = palette_rgb[1:]
        for _ in range(int(rng.integers(1, 13))):
            rgb = np.clip(colours[rng.integers(len(colours))] * rng.uniform(0.6, 1.2), 0, 255)
            bgr = tuple(int(v) for v in rgb[::-1])
            cx, cy = int(rng.integers(0, width)), int(rng.integers(0, height))
            a, b = int(rng.integers(5, 81)), int(rng.integers(5, 81))
            if rng.random() < 0.5:
                cv2.rectangle(img, (cx - a // 2, cy - b // 2), (cx + a // 2, cy + b // 2), bgr, -1)
            else:
                cv2.ellipse(img, (cx, cy), (a // 2, b // 2), float(rng.uniform(0, 180)), 0, 360, bgr, -1)
    return img


@contextmanager
def checks(enabled: bool) -> Iterator[None]:
    """Run the tracker with the plausibility checks on (as shipped) or off (as before issue 21)."""
    from colorglove.runtime import tracker as tr

    saved = tr.implausible
    if not enabled:
        tr.implausible = lambda *a, **k: ""
    try:
        yield
    finally:
        tr.implausible = saved


def scene_rates(tracker, n: int = 550, seed: int = 0, patches: bool = True) -> dict:
    """How many of ``n`` scenes give "found" (all false), with their depth and reprojection."""
    rng = np.random.default_rng(seed)
    found, depth, reproj, reasons, dists = 0, [], [], {}, []
    for _ in range(n):
        tracker.reset()
        r = tracker.process(glove_scene(tracker.glove.palette_rgb, rng, tracker.camera.width,
                                        tracker.camera.height, patches))
        if r.neighbours is not None or r.rejected:
            dists.append(float(tracker.searcher.search(r.tiny, k=1, shortlist=tracker.shortlist)[1][0])
                         if r.tiny is not None else np.nan)
        if r.found:
            found += 1
            depth.append(float(np.nanmax(r.keypoints_mm[:, 2])))
            reproj.append(float(r.reprojection_px))
        elif r.rejected:
            key = r.rejected.split()[0]
            reasons[key] = reasons.get(key, 0) + 1
    return {"scenes": n, "found": found, "rate": found / n, "max_depth_mm": max(depth, default=None),
            "max_reprojection_px": float(np.nanmax(reproj)) if np.isfinite(reproj).any() else None,
            "rejected_by": reasons,
            "min_nearest_distance": float(np.nanmin(dists)) if np.isfinite(dists).any() else None}


def clip_rates(tracker, clips: list[Path]) -> dict:
    """Found rate, MPJPE and wrist error per clip (ik_smooth, the shipped tracker) and the
    distribution of the reprojection error on found frames (what MAX_REPROJECTION_PX is set against)."""
    from colorglove.pipeline.bench.evaluate import clip_metrics, read_truth_keypoints, track_clip

    out, reps, dists = {}, [], []
    for clip in clips:
        run = track_clip(tracker, clip, keep_results=True)
        m = clip_metrics(run, read_truth_keypoints(clip))
        out[Path(clip).name] = {k: m[k] for k in ("found_rate", "mpjpe_mm", "wrist_mm", "frames")}
        reps += [float(x) for x in run.reprojection[run.found] if np.isfinite(x)]
        dists += [float(r.neighbour_distances[0]) for r in run.results if r.found]
        run.results.clear()
    for name, values in (("reprojection_px", reps), ("nearest_distance", dists)):
        if values:  # the margins of MAX_REPROJECTION_PX and MAX_NEAREST_DISTANCE on clean frames
            out[f"{name}_percentiles"] = {p: float(np.percentile(values, p)) for p in (50, 99, 100)}
    return out


def plausibility_cost_us(n: int = 20000) -> float:
    """Mean microseconds of one ``implausible`` call on a typical frame's arrays."""
    from colorglove.runtime.tracker import implausible

    pose = np.zeros(26)
    kp = np.full((21, 3), 600.0)
    t0 = time.perf_counter()
    for _ in range(n):
        implausible(pose, kp, 3.0)
    return (time.perf_counter() - t0) / n * 1e6


def verification_cost(artifacts: Path | str) -> dict:
    """Seconds to re-verify each artifact's hashes (and the values checks) from a warm page cache."""
    from colorglove.runtime import verify

    out = {}
    for p in sorted(Path(artifacts).glob("*.h5")):
        import h5py

        with h5py.File(p, "r") as f:
            schema = str(f.attrs.get("schema"))
            t0 = time.perf_counter()
            verify.check_values(f, p, schema, None)
            t1 = time.perf_counter()
        verify.verify_hashes(p, None)
        t2 = time.perf_counter()
        out[p.name] = {"mb": round(p.stat().st_size / 2**20, 1), "values_s": round(t1 - t0, 4),
                       "hash_s": round(t2 - t1, 4)}
    return out


def measure(artifacts: Path | str, clips: list[Path], n_scenes: int = 550, seed: int = 0) -> dict:
    """Everything in the module docstring, with checks off (before) and on (after)."""
    from colorglove.runtime.tracker import Tracker

    tracker = Tracker.from_artifacts(artifacts)
    report: dict = {"verification": verification_cost(artifacts), "plausibility_us": plausibility_cost_us()}
    for label, on in (("before", False), ("after", True)):
        with checks(on):
            report[label] = {
                "glove_scenes": scene_rates(tracker, n_scenes, seed, patches=True),
                "empty_scenes": scene_rates(tracker, n_scenes // 5, seed + 1, patches=False),
                "clips": clip_rates(tracker, clips),
            }
    return report


if __name__ == "__main__":
    print(json.dumps(measure(sys.argv[1], [Path(c) for c in sys.argv[2:]]), indent=1))


def section(ctx) -> None:
    """The bench report's ``faults`` section: false "found" on glove-coloured scenes, "no hand" on
    empty ones, the bench clips' found rate and error with the plausibility checks off and on, and
    what verification on load costs (``measure``; 55 scenes in a quick run, 550 otherwise)."""
    from colorglove.pipeline.bench.inputs import clip_of

    clips = [clip_of(ctx, "medley"), clip_of(ctx, "medley", "cluttered")]
    ctx.report["faults"] = measure(ctx.artifacts, clips, n_scenes=55 if ctx.quick else 550)
