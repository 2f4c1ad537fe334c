"""Letter accuracy under simulated webcams: the finger-spelling half of issue 15's Must-show table.

The twin of ``colorglove.pipeline.bench.webcam`` (which measures MPJPE; it lives in ``pipeline/``
and cannot import the transcriber of ``apps/``).  For each condition and each colour table of
that module ((a) the build's synthetic colors.h5, (b) masks on 8 frames, (c) ``calibrate-colors
--video``, no masks), the held-out words ``WEBCAM_WORDS`` are signed (``build.word_motion``, the
finger-spelling bench's motion), rendered once in front of the webcam bench's scene
(``scene.png``, the scene the calibration clip was recorded in), seen through the condition's
webcam (``webcam.derive_clip``), tracked with the table and transcribed (library alone, as the
``fingerspelling`` section's headline); ``letter_accuracy`` as ``bench.score``.

The tables are the ones the MPJPE table calibrated (``WORK/COND/tables.json``, written by
``webcam.calibrate_condition``); a condition without one is calibrated here the same way.

``measure_letters(cfg, artifacts, work)`` returns the table; ``section(ctx)`` is the bench
section ``webcam_letters`` (after ``webcam`` in ``colorglove.apps.bench``, behind the same
switch); ``python -m colorglove.apps.fingerspell.webcam_bench ARTIFACTS WORK [--config small]``.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path

import numpy as np

log = logging.getLogger("colorglove")

#: Held-out words (none is in ``build.WORDS``, which the letter exemplars are tracked from):
#: 19 letters over 16 of the alphabet, about 3 s each at the bench's signing pace.
WEBCAM_WORDS = ("GLOVE", "CRISP", "HAND", "BLITZ")


def condition_tables(cfg, artifacts: Path, work: Path, cond: str) -> dict:
    """The colour tables of ``cond`` (``webcam.calibrate_condition``'s dict), calibrated if not yet."""
    from colorglove.pipeline.bench import webcam

    tables = work / cond / "tables.json"
    if tables.is_file():
        return json.loads(tables.read_text())
    _scene, base_calib, n_hand = webcam.calibration_clips(cfg, artifacts, work)
    calib, calib_hand = webcam.condition_calibration(cfg, base_calib, work, cond, n_hand)
    return webcam.calibrate_condition(cfg, artifacts, calib, calib_hand, work / cond)


def word_clips(cfg, artifacts: Path, work: Path, words) -> dict[str, Path]:
    """{word: default clip} of each word signed in front of the webcam bench's scene (rendered once)."""
    from colorglove.apps.fingerspell.build import word_motion
    from colorglove.pipeline.bench import webcam
    from colorglove.pipeline.stages import synth
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.glove import Glove

    glove = Glove.load(art.default_path(artifacts, "colorglove.glove"))
    scene = webcam.scene_image(work / "scene.png", seed_for(cfg, "webcam-bench:scene"))
    fps = float(cfg["synth"]["fps"])
    out = {}
    for word in words:
        rng = np.random.default_rng(seed_for(cfg, f"webcam-letters:{word}"))
        poses, _spans = word_motion(word, fps, rng, glove.rest_keypoints, skeleton=glove.skeleton)
        npy = work / "words" / f"{word.lower()}.npy"
        npy.parent.mkdir(parents=True, exist_ok=True)
        if not (npy.is_file() and np.array_equal(np.load(npy), poses)):
            tmp = npy.with_name(npy.stem + ".partial.npy")
            np.save(tmp, poses)
            os.replace(tmp, npy)
        out[word] = synth.run(cfg, artifacts, work / "words" / word.lower(), background="image",
                              background_image=scene, poses_file=npy, seed_name=f"webcam-letters:{word}")
    return out


def _track(tracker, clip: Path) -> list:
    """Per frame the tracked keypoints (21, 3) mm, or None where no hand was found."""
    from colorglove.runtime.video import open_source

    tracker.reset()
    out = []
    for _, _, frame in open_source(str(clip / "video.avi")):
        r = tracker.process(frame)
        out.append(r.keypoints_mm if r.found else None)
    return out


def measure_letters(cfg, artifacts: Path | str, work: Path | str, *, conditions: list[str] | None = None,
                    words=WEBCAM_WORDS) -> dict:
    """{"conditions": {cond: {table: {letter_accuracy, words, ...}}}, ...} (module doc)."""
    from colorglove.apps.fingerspell.bench import score
    from colorglove.apps.fingerspell.build import _library_for
    from colorglove.apps.fingerspell.recognizer import transcribe
    from colorglove.pipeline.bench import webcam
    from colorglove.pipeline.rendering.camera_effects import WEBCAM_CONDITIONS
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.tracker import Tracker

    artifacts, work = Path(artifacts), Path(work)
    conditions = conditions or ["default", *WEBCAM_CONDITIONS]
    library = _library_for(artifacts)
    fps = float(cfg["synth"]["fps"])
    clips = word_clips(cfg, artifacts, work, words)
    rows: dict = {}
    for cond in conditions:
        tables = condition_tables(cfg, artifacts, work, cond)
        seen = {w: webcam.derive_clip(c, work / cond / "words" / w.lower(), None if cond == "default" else cond,
                                      seed_for(cfg, f"webcam-letters:{cond}:{w}")) for w, c in clips.items()}
        rows[cond] = {}
        for name in webcam.TABLES:
            entry = tables.get(name, {"error": "not calibrated"})
            if "error" in entry:
                rows[cond][name] = {"error": entry["error"], "letter_accuracy": None}
                continue
            tracker = Tracker.from_artifacts(entry["folder"])
            pairs = []
            for w, clip in seen.items():
                text, _events = transcribe(_track(tracker, clip), library, fps=fps)
                pairs.append((w, text))
            sc = score(pairs)
            rows[cond][name] = {"letter_accuracy": sc["letter_accuracy"], "n_letters": sc["n_letters"],
                                "words_correct": sc["words_correct"], "transcripts": dict(pairs)}
            log.info("webcam letters: %s / %s: letter accuracy %.3f (%s)", cond, name, sc["letter_accuracy"],
                     ", ".join(t or "-" for _, t in pairs))
    return {"conditions": rows, "words": list(words),
            "metric": "letter accuracy 1 - (S + D + I) / N (apps.fingerspell.bench.score), library alone"}


def markdown(result: dict) -> str:
    """One row per condition: letter accuracy per colour table, and (c) - (b)."""
    from colorglove.pipeline.bench.webcam import TABLES

    lines = ["| condition | " + " | ".join(f"({k}) {t}" for k, t in zip("abc", TABLES, strict=True))
             + " | (c) - (b) |", "|---" * (len(TABLES) + 2) + "|"]
    for cond, row in result["conditions"].items():
        cells = ["refused" if row[t].get("letter_accuracy") is None else f"{row[t]['letter_accuracy']:.3f}"
                 for t in TABLES]
        b, c = row["masks"].get("letter_accuracy"), row["video"].get("letter_accuracy")
        diff = f"{c - b:+.3f}" if b is not None and c is not None else "n/a"
        lines.append(f"| {cond} | " + " | ".join(cells) + f" | {diff} |")
    return "\n".join(lines)


def section(ctx) -> None:
    """The bench report's ``webcam_letters`` section (see ``colorglove.pipeline.bench.webcam.section``
    for when it runs; quick: ``default`` and ``warm``, one word)."""
    from colorglove.pipeline.bench import webcam
    from colorglove.pipeline.bench.context import clean

    if not webcam.enabled():
        ctx.report["webcam_letters"] = {"available": False, "reason": webcam.DISABLED_REASON}
        return
    kw = {"conditions": list(webcam.QUICK_CONDITIONS), "words": WEBCAM_WORDS[2:3]} if ctx.quick else {}
    ctx.report["webcam_letters"] = {"available": True,
                                    **clean(measure_letters(ctx.cfg, ctx.artifacts, ctx.out / "webcam", **kw))}


def main(argv: list[str] | None = None) -> int:
    import argparse

    from colorglove.pipeline.bench.context import clean
    from colorglove.runtime.config import resolve

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("artifacts", type=Path, help="built artifacts (read only)")
    ap.add_argument("work", type=Path, help="the webcam bench's folder (its tables.json are reused)")
    ap.add_argument("--config", default="small")
    ap.add_argument("--conditions", nargs="*", default=None)
    ap.add_argument("--words", nargs="*", default=list(WEBCAM_WORDS))
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    result = clean(measure_letters(resolve(a.config, []), a.artifacts, a.work, conditions=a.conditions,
                                   words=a.words))
    tmp = a.work / "webcam_letters.partial.json"
    tmp.write_text(json.dumps(result, indent=1, allow_nan=False))
    tmp.replace(a.work / "webcam_letters.json")
    print(json.dumps(result, indent=1, allow_nan=False))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
