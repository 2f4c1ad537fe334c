"""Issue 15's Must-show table: tracking under simulated webcam colour with three colour tables.

For each ``camera_effects.WEBCAM_CONDITIONS`` entry (and the unaltered footage as a reference),
on a held-out medley clip seen through that webcam, the tracker's MPJPE (and found rate, and the
table's glove-pixel accuracy on the clip's true labels) with

- (a) ``synthetic``: the build's colors.h5, trained on default synthetic footage;
- (b) ``masks``: ``calibrate-colors`` on 8 labelled frames (plus 4 held out) of a calibration
  clip through the same webcam (the painted-mask route);
- (c) ``video``: ``calibrate-colors --video`` on that calibration clip, no masks: the hand
  for ``CALIBRATION_SECONDS``, then the empty scene for ``EMPTY_SECONDS`` (the hand moved aside).

The calibration clip and the test clip are two medley clips of different seeds (different motion
and lighting) in one scene: the same cluttered desk photo (``scene_image``) behind both, as a
user calibrates where they then track (a table calibrated in front of one wall knows nothing of
another wall's colour; the synthetic table was trained over many).  Each condition's clips are derived from the two default clips by
``derive_clip``: the default video's decoded frames through ``apply_webcam`` (what
``colorglove synth --webcam`` does before encoding; here after one near-lossless MJPG round
trip, so the scene is identical across conditions and rendered once).

``measure(cfg, artifacts, work)`` returns the table as a dict (and leaves each condition's
colour tables in ``WORK/COND/tables.json`` for the letter twin,
``colorglove.apps.fingerspell.webcam_bench``); ``section(ctx)`` is the bench section (report key
``webcam``; it runs only when ``COLORGLOVE_BENCH_WEBCAM=1``, see ``ENABLE_ENV``); ``python -m colorglove.pipeline.bench.webcam ARTIFACTS WORK
[--config small] [--seconds 3]`` prints it as JSON and a Markdown table.  Nothing is written
into ARTIFACTS: each table gets a folder under WORK of links to the artifacts plus its own
colors_user.h5.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys
from pathlib import Path

import numpy as np

log = logging.getLogger("colorglove")

#: The tables compared (the Must-show's (a), (b), (c)).
TABLES = ("synthetic", "masks", "video")
#: Labelled frames of the calibration clip for the mask route: the paper's 8, and 4 held out.
MASK_TRAIN_FRAMES, MASK_TEST_FRAMES = 8, 4
#: Frames of the test clip on which each table's glove-pixel accuracy is measured.
ACCURACY_FRAMES = 6
#: Clip lengths, s: the user shows the hand "about ten seconds"; shorter keeps the bench minutes.
TEST_SECONDS, CALIBRATION_SECONDS = 3.0, 5.0
#: The empty scene at the end of the calibration clip (the hand moved 4 m aside), s.
EMPTY_SECONDS = 2.0
#: How far aside the hand goes for the empty scene, mm (camera x).
AWAY_MM = 4000.0


def draw_seed_name(name: str, draw: int) -> str:
    """The seed name of one of ``measure``'s independent draws: draw 0 is the bench's one draw of
    the committed tables (``name`` itself); draw k > 0 another scene, motion, lighting and webcam noise."""
    return name if draw == 0 else f"{name}:draw{draw}"


def calibration_poses(cfg, artifacts: Path, path: Path, n_hand: int, n_empty: int, draw: int = 0) -> Path:
    """(n_hand + n_empty, 26) poses as .npy: a medley, then its last pose ``AWAY_MM`` aside (out
    of view), so the calibration clip ends with the empty scene ``calibrate-colors --video`` asks for."""
    from colorglove.pipeline.authoring.motions import make_motion
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.glove import Glove

    glove = Glove.load(art.default_path(artifacts, "colorglove.glove"))
    rng = np.random.default_rng(seed_for(cfg, draw_seed_name("webcam-bench:calibration-motion", draw)))
    poses = make_motion("medley", n_hand, float(cfg["synth"]["fps"]), rng, glove.rest_keypoints)
    away = np.repeat(poses[-1:], n_empty, axis=0).copy()
    away[:, 0] += AWAY_MM
    all_poses = np.concatenate([poses, away])
    if not (path.is_file() and np.array_equal(np.load(path), all_poses)):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + ".partial.npy")
        np.save(tmp, all_poses)
        os.replace(tmp, path)
    return path


def derive_clip(src: Path | str, out: Path | str, condition: str | None, seed: int,
                max_frames: int | None = None) -> Path:
    """Clip folder ``out``: ``src``'s video through webcam ``condition`` (None: a copy), same truth and labels.

    ``max_frames``: keep only the first that many frames (video, truth and labels).
    The webcam's randomness (gain noise, exposure phase) is seeded by ``seed``.  Written to
    ``out.partial`` and renamed; an ``out`` with a meta.json naming the same source, condition
    and seed is kept.
    """
    from colorglove.pipeline.rendering import camera_effects as fx
    from colorglove.runtime.video import open_source

    src, out = Path(src), Path(out)
    meta = json.loads((src / "meta.json").read_text())
    meta.update(webcam=condition, derived_from=str(src.resolve()), webcam_seed=int(seed))
    if max_frames is not None:
        meta["frames"] = min(int(meta["frames"]), int(max_frames))
    if (out / "meta.json").is_file() and json.loads((out / "meta.json").read_text()) == meta:
        return out
    model = fx.webcam_condition(condition) if condition else None
    rng = np.random.default_rng(seed)
    phase = float(rng.uniform(0, 2 * np.pi))
    fps = float(meta["fps"])
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)

    def frames():
        for i, _t, frame in open_source(str(src / "video.avi")):
            if i >= meta["frames"]:
                return
            yield frame if model is None else fx.apply_webcam(frame, model, rng, i / fps, phase)

    fx.encode_video(frames(), tmp / "video.avi", fps=fps)
    lines = (src / "truth.jsonl").read_text().splitlines(keepends=True)
    (tmp / "truth.jsonl").write_text("".join(lines[: 1 + meta["frames"]]))  # the header, then the frames kept
    (tmp / "labels").mkdir()
    for i in range(meta["frames"]):
        shutil.copy2(src / "labels" / f"{i:06d}.png", tmp / "labels" / f"{i:06d}.png")
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    if out.exists():
        shutil.rmtree(out)  # a derived clip of an older run (this module wrote it: it has our meta keys)
    os.replace(tmp, out)
    return out


def linked_artifacts(artifacts: Path | str, folder: Path | str) -> Path:
    """``folder`` holding a symlink to every artifact of ``artifacts`` but a user colour table,
    so a calibration written into it never touches ``artifacts`` and the tracker falls back to
    the synthetic colors.h5 until one is written."""
    from colorglove.runtime.live_setup import USER_COLORS_FILENAME

    artifacts, folder = Path(artifacts).resolve(), Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for p in artifacts.glob("*.h5"):
        if p.name == USER_COLORS_FILENAME:
            continue
        link = folder / p.name
        if not link.is_symlink():
            link.symlink_to(p)
    return folder


def scene_image(path: Path, seed: int, width: int = 800, height: int = 600) -> Path:
    """A cluttered desk (``make_background``), larger than a frame, as the scene both clips share."""
    import cv2

    from colorglove.pipeline.rendering.camera_effects import make_background

    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + ".partial.png")
        cv2.imwrite(str(tmp), make_background("cluttered", np.random.default_rng(seed), width, height))
        os.replace(tmp, path)
    return path


def _glove_accuracy(table, clip: Path, seed: int) -> float:
    from colorglove.pipeline.stages.calibrate_colors import evaluate, labelled_frames

    images, masks = labelled_frames([clip], ACCURACY_FRAMES, np.random.default_rng(seed))
    return float(evaluate(table, images, masks)["glove_pixel_accuracy"])


def calibrate_condition(cfg, artifacts: Path, calib: Path, calib_hand: Path, work: Path) -> dict:
    """{table: {"folder": str} or {"error": str}}: each ``TABLES`` entry's artifacts folder under
    ``work`` (links to ``artifacts`` and, for masks / video, its own colors_user.h5), or why its
    calibration refused.  Also written to ``work/tables.json`` so the apps' letter twin
    (``colorglove.apps.fingerspell.webcam_bench``) tracks with the same tables."""
    from colorglove.pipeline.stages import calibrate_colors, calibrate_video

    out = {}
    for name in TABLES:
        folder = linked_artifacts(artifacts, work / f"art-{name}")
        try:
            if name == "masks":
                calibrate_colors.run(cfg, folder, [calib_hand], n_train=MASK_TRAIN_FRAMES, n_test=MASK_TEST_FRAMES,
                                     user=True, overwrite=True)
            elif name == "video":
                calibrate_video.run(cfg, folder, str(calib / "video.avi"), empty_seconds=EMPTY_SECONDS,
                                    review=work / "video_review.png", overwrite=True)
        except calibrate_video.VideoCalibrationError as exc:  # a refusal is a result of the table
            log.warning("webcam bench: %s / %s: calibration refused: %s", work.name, name, exc)
            out[name] = {"error": str(exc)}
            continue
        out[name] = {"folder": str(folder)}
    tmp = work / "tables.partial.json"
    tmp.write_text(json.dumps(out, indent=1))
    os.replace(tmp, work / "tables.json")
    return out


def measure_condition(cfg, artifacts: Path, test: Path, calib: Path, calib_hand: Path, work: Path) -> dict:
    """{table: {mpjpe_mm, found_rate, glove_pixel_accuracy, ...}} for one condition's clips."""
    from colorglove.pipeline.bench.evaluate import clip_metrics, read_truth_keypoints, track_clip
    from colorglove.runtime.tracker import Tracker

    truth = read_truth_keypoints(test)
    out = {}
    for name, entry in calibrate_condition(cfg, artifacts, calib, calib_hand, work).items():
        if "error" in entry:
            out[name] = {"error": entry["error"], "found_rate": 0.0, "mpjpe_mm": None, "glove_pixel_accuracy": None}
            continue
        tracker = Tracker.from_artifacts(entry["folder"])
        m = clip_metrics(track_clip(tracker, test), truth)
        m["glove_pixel_accuracy"] = _glove_accuracy(tracker.table, test, seed=1)
        m["colour_table"] = tracker.colors_source
        out[name] = m
        log.info("webcam bench: %s / %s: MPJPE %.1f mm, found %.2f, glove-pixel accuracy %.3f", work.name, name,
                 m.get("mpjpe_mm", float("nan")), m["found_rate"], m["glove_pixel_accuracy"])
    return out


def calibration_clips(cfg, artifacts: Path | str, work: Path | str,
                      calibration_seconds: float = CALIBRATION_SECONDS, draw: int = 0) -> tuple[Path, Path, int]:
    """(scene.png, the default calibration clip, its number of hand frames), rendered under ``work``
    once (``synth`` keeps a current clip); ``draw``: see ``draw_seed_name``."""
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.config import seed_for

    artifacts, work = Path(artifacts), Path(work)
    scene = scene_image(work / "scene.png", seed_for(cfg, draw_seed_name("webcam-bench:scene", draw)))
    fps = float(cfg["synth"]["fps"])
    n_hand = int(round(calibration_seconds * fps))
    base_calib = synth.run(cfg, artifacts, work / "base-calibration", background="image", background_image=scene,
                           poses_file=calibration_poses(cfg, artifacts, work / "calibration_poses.npy", n_hand,
                                                        int(round(EMPTY_SECONDS * fps)), draw),
                           seed_name=draw_seed_name("webcam-bench:calibration", draw))
    return scene, base_calib, n_hand


def condition_calibration(cfg, base_calib: Path, work: Path, cond: str, n_hand: int,
                          draw: int = 0) -> tuple[Path, Path]:
    """(calibration clip, its hand-only part) of condition ``cond`` (``default``: no webcam) under ``work/cond``."""
    from colorglove.runtime.config import seed_for

    webcam = None if cond == "default" else cond
    seed = seed_for(cfg, draw_seed_name(f"webcam-bench:{cond}:calibration", draw))
    calib = derive_clip(base_calib, work / cond / "calibration", webcam, seed)
    # the masks' frames are drawn from the hand part only (the empty scene has no glove to label)
    calib_hand = derive_clip(base_calib, work / cond / "calibration-hand", webcam, seed, max_frames=n_hand)
    return calib, calib_hand


def measure_draw(cfg, artifacts: Path, work: Path, conditions: list[str], test_seconds: float,
                 calibration_seconds: float, draw: int = 0) -> dict:
    """{condition: {table: metrics}} of one draw (``draw_seed_name``): its own scene, clips and calibrations."""
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.config import seed_for

    scene, base_calib, n_hand = calibration_clips(cfg, artifacts, work, calibration_seconds, draw)
    base_test = synth.run(cfg, artifacts, work / "base-test", motion="medley", seconds=test_seconds,
                          seed_name=draw_seed_name("webcam-bench:test", draw), background="image",
                          background_image=scene)
    rows = {}
    for cond in conditions:
        webcam = None if cond == "default" else cond
        d = work / cond
        test = derive_clip(base_test, d / "test", webcam, seed_for(cfg, draw_seed_name(f"webcam-bench:{cond}:test", draw)))
        calib, calib_hand = condition_calibration(cfg, base_calib, work, cond, n_hand, draw)
        rows[cond] = measure_condition(cfg, artifacts, test, calib, calib_hand, d)
    return rows


def _mean_over_draws(per_draw: list[dict]) -> dict:
    """One table's metrics over draws: the means over the draws it calibrated in (MPJPE over those
    in which it found a hand at all), each draw's MPJPE, and how many draws refused (a refusal has
    no MPJPE to average).  The (c) - (b) gap is compared draw by draw: ``gap_over_draws``."""
    calibrated = [m for m in per_draw if "error" not in m]
    tracked = [m for m in calibrated if m.get("mpjpe_mm") is not None and np.isfinite(m["mpjpe_mm"])]
    out = {k: float(np.mean([m[k] for m in group])) if group else None
           for k, group in (("mpjpe_mm", tracked), ("found_rate", calibrated), ("glove_pixel_accuracy", calibrated))}
    out["per_draw_mpjpe_mm"] = [m.get("mpjpe_mm") if "error" not in m else None for m in per_draw]
    out["refused_draws"] = sum("error" in m for m in per_draw)
    if out["refused_draws"]:
        out["errors"] = [m["error"] for m in per_draw if "error" in m]
    if not calibrated:
        out.update(error=out["errors"][0], found_rate=0.0)
    return out


def gap_over_draws(per_draw: list[dict]) -> dict:
    """(c) - (b) over draws in which both calibrated: each draw's, their mean and its standard error
    (the spread of the draws' gaps / sqrt(n)), mm."""
    gaps = [row["video"]["mpjpe_mm"] - row["masks"]["mpjpe_mm"] for row in per_draw
            if all("error" not in row[t] and row[t].get("mpjpe_mm") is not None for t in ("masks", "video"))]
    gaps = [float(g) for g in gaps if np.isfinite(g)]
    sem = float(np.std(gaps, ddof=1) / np.sqrt(len(gaps))) if len(gaps) > 1 else None
    return {"per_draw_mm": gaps, "mean_mm": float(np.mean(gaps)) if gaps else None, "standard_error_mm": sem}


def measure(cfg, artifacts: Path | str, work: Path | str, *, conditions: list[str] | None = None,
            test_seconds: float = TEST_SECONDS, calibration_seconds: float = CALIBRATION_SECONDS,
            draws: int = 1) -> dict:
    """The Must-show table (module doc) for ``conditions`` (default: every one, and ``default``).

    ``draws`` > 1 repeats it on independent draws (``draw_seed_name``: another scene, calibration
    and test clip, so another 8 masked frames and another video; draw k under ``WORK/drawK``, draw 0
    in WORK itself, where the letter twin finds its tables) and reports each table's mean over the
    draws, every draw's MPJPE, and the (c) - (b) gap per draw with its standard error: one 90-frame
    clip and one draw of 8 frames move a table by 1-2 mm (docs/webcam.md), more than the goal's 1 mm.
    """
    from colorglove.pipeline.rendering.camera_effects import WEBCAM_CONDITIONS

    if int(draws) < 1:
        raise ValueError(f"draws must be at least 1, got {draws}")
    artifacts, work = Path(artifacts), Path(work)
    conditions = conditions or ["default", *WEBCAM_CONDITIONS]
    per_draw = [measure_draw(cfg, artifacts, work if k == 0 else work / f"draw{k}", conditions, test_seconds,
                             calibration_seconds, k) for k in range(int(draws))]
    if draws == 1:
        rows = per_draw[0]
    else:
        rows = {c: {t: _mean_over_draws([d[c][t] for d in per_draw]) for t in TABLES} for c in conditions}
    return {"conditions": rows, "draws": int(draws),
            "gap_video_minus_masks": {c: gap_over_draws([d[c] for d in per_draw]) for c in conditions},
            "test_seconds": test_seconds, "calibration_seconds": calibration_seconds,
            "mask_frames": MASK_TRAIN_FRAMES, "metric": "root-relative MPJPE over found frames, mm (bench.evaluate)"
            + ("" if draws == 1 else f"; each table's mean over {draws} independent draws"),
            "description": {c: WEBCAM_CONDITIONS[c].description for c in conditions if c in WEBCAM_CONDITIONS}}


def markdown(result: dict) -> str:
    """The table as Markdown: one row per condition, MPJPE / found rate per colour table, and with
    several draws the gap's standard error and each draw's gap."""
    draws = int(result.get("draws", 1))
    head = "| condition | " + " | ".join(f"({k}) {t} MPJPE mm (found, glove px acc.)" for k, t in zip("abc", TABLES, strict=True))
    extra = " +- s.e. | (c) - (b) per draw |" if draws > 1 else " |"
    lines = [head + " | (c) - (b) mm" + extra, "|---" * (len(TABLES) + (4 if draws > 1 else 2)) + "|"]

    def cell(m: dict) -> str:
        if "error" in m:
            return "refused"
        mp = m.get("mpjpe_mm")
        mp = "n/a" if mp is None or not np.isfinite(mp) else f"{mp:.1f}"
        refused = f", {m['refused_draws']} refused" if m.get("refused_draws") else ""
        return f"{mp} ({m['found_rate']:.2f}, {m['glove_pixel_accuracy']:.3f}{refused})"

    for cond, row in result["conditions"].items():
        gap = result.get("gap_video_minus_masks", {}).get(cond)
        if draws > 1 and gap is not None:
            mean, sem = gap["mean_mm"], gap["standard_error_mm"]
            diff = "n/a" if mean is None else f"{mean:+.1f}" + ("" if sem is None else f" +- {sem:.1f}")
            diff += " | " + ", ".join(f"{g:+.1f}" for g in gap["per_draw_mm"])
        else:
            b, c = row["masks"].get("mpjpe_mm"), row["video"].get("mpjpe_mm")
            diff = f"{c - b:+.1f}" if b is not None and c is not None and np.isfinite(b) and np.isfinite(c) else "n/a"
        lines.append(f"| {cond} | " + " | ".join(cell(row[t]) for t in TABLES) + f" | {diff} |")
    return "\n".join(lines)


#: The bench runs the webcam sections only when this environment variable is 1: on the small
#: preset the MPJPE half costs about 26 s of CPU per draw and condition (4 draws x 7 conditions:
#: about 12 min of CPU, some 50 min of wall time on a loaded 2-core machine) and the letter half
#: (one draw) about 20 min; more at the default preset's database.
ENABLE_ENV = "COLORGLOVE_BENCH_WEBCAM"
DISABLED_REASON = (f"not run: set {ENABLE_ENV}=1 to run it (docs/webcam.md: about an hour on the small "
                   "preset, 7 simulated webcams x 3 colour tables x 4 draws, and the letters)")
#: A quick bench's conditions (1 s test clips, 2 s calibration clips).
QUICK_CONDITIONS = ("default", "warm", "matrix")
#: Independent draws the full section averages (``measure``'s ``draws``; a quick bench: 1), unless
#: ``DRAWS_ENV`` says otherwise.  Why 4: between draws (another scene, clips and 8 masked frames)
#: the (c) - (b) gap of one condition moved by 2-3 mm (sd; docs/webcam.md, 2026-12-25), so one draw
#: cannot tell a 1 mm gap from none; 4 halve that, at 4 times the section's time.
DRAWS = 4
DRAWS_ENV = "COLORGLOVE_BENCH_WEBCAM_DRAWS"


def bench_draws(quick: bool) -> int:
    """The section's draws: ``DRAWS_ENV`` when set (a positive integer), else 1 quick and ``DRAWS`` full."""
    from colorglove.runtime.errors import ConfigError

    value = os.environ.get(DRAWS_ENV, "").strip()
    if not value:
        return 1 if quick else DRAWS
    if not value.isdigit() or int(value) < 1:
        raise ConfigError(f"{DRAWS_ENV} must be a positive whole number of draws, got {value!r}")
    return int(value)


def enabled() -> bool:
    """Whether the bench's webcam sections run (``ENABLE_ENV`` is 1)."""
    return os.environ.get(ENABLE_ENV, "").strip() == "1"


def section(ctx) -> None:
    """The bench report's ``webcam`` section: the Must-show table of issue 15 (``measure``), when
    ``ENABLE_ENV`` is 1 (else ``available: False`` and why); a quick run measures
    ``QUICK_CONDITIONS`` on 1 s clips, one draw; a full one averages ``bench_draws`` draws."""
    from colorglove.pipeline.bench.context import clean

    if not enabled():
        ctx.report["webcam"] = {"available": False, "reason": DISABLED_REASON}
        return
    kw = {"conditions": list(QUICK_CONDITIONS), "test_seconds": 1.0, "calibration_seconds": 2.0} if ctx.quick else {}
    kw["draws"] = bench_draws(ctx.quick)
    ctx.report["webcam"] = {"available": True, **clean(measure(ctx.cfg, ctx.artifacts, ctx.out / "webcam", **kw))}


def main(argv: list[str] | None = None) -> int:
    import argparse

    from colorglove.pipeline.bench.context import clean
    from colorglove.runtime.config import resolve

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("artifacts", type=Path, help="built artifacts (read only)")
    ap.add_argument("work", type=Path, help="folder for the clips, linked artifacts and calibrations")
    ap.add_argument("--config", default="small")
    ap.add_argument("--conditions", nargs="*", default=None)
    ap.add_argument("--seconds", type=float, default=TEST_SECONDS, help="test clip length, s")
    ap.add_argument("--calibration-seconds", type=float, default=CALIBRATION_SECONDS)
    ap.add_argument("--draws", type=int, default=1, help="independent draws (scene, clips, calibrations) to average")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    result = measure(resolve(a.config, []), a.artifacts, a.work, conditions=a.conditions, test_seconds=a.seconds,
                     calibration_seconds=a.calibration_seconds, draws=a.draws)
    (a.work / "webcam.json").write_text(json.dumps(clean(result), indent=1, allow_nan=False))
    print(json.dumps(clean(result), indent=1, allow_nan=False))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
