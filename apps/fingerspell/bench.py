"""The finger-spelling benchmark: signed words rendered, tracked, transcribed and scored.

``run_bench`` renders each word of ``build.WORDS`` with ``colorglove.pipeline.stages.synth``
(a saved (T, 26) .npy replayed as it is) on each background, tracks it with
``Tracker.from_artifacts``, transcribes it (``colorglove.apps.fingerspell.recognizer``) and
scores it; ``use_tracker=False`` is the oracle mode: the ground-truth poses with noise, no
rendering, which separates recognizer errors from tracker errors.  ``section`` is the
bench report's ``fingerspelling`` section.

Scoring: per word, the transcribed letters are aligned to the true letters by edit distance
(Levenshtein, unit costs); over all words, ``letter_accuracy = 1 - (S + D + I) / N`` with S
substitutions, D deletions, I insertions and N true letters (it can drop below 0 when a
transcript babbles); ``matched_fraction = matches / N`` is reported too.  A true letter
counts as right in ``per_letter`` when it is aligned to itself.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.apps.fingerspell.build import (
    HARD_LETTERS,
    WORDS,
    _library_for,
    _track_word,
    letter_library,
    word_motion,
)
from colorglove.apps.fingerspell.recognizer import transcribe
from colorglove.pipeline.authoring import pose_library as lib
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config, seed_for
from colorglove.runtime.hand import FINGER_SLICE
from colorglove.runtime.output import dumps

log = logging.getLogger("colorglove")

#: Oracle noise levels: iid per-frame noise of the finger angles, degrees.
ORACLE_NOISE_DEG = (0.0, 4.0, 8.0)
#: Oracle noise of the global pose per frame: translation, mm, and rotation, degrees.
ORACLE_GLOBAL_NOISE = (2.0, 1.5)

# ---------------------------------------------------------------------------
# Scoring
# ---------------------------------------------------------------------------


def align(truth: str, text: str) -> list[tuple[str | None, str | None]]:
    """Levenshtein alignment (unit costs) as pairs (true letter or None, transcribed letter or None)."""
    n, m = len(truth), len(text)
    d = np.zeros((n + 1, m + 1), dtype=np.int64)
    d[:, 0] = np.arange(n + 1)
    d[0, :] = np.arange(m + 1)
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            d[i, j] = min(d[i - 1, j] + 1, d[i, j - 1] + 1, d[i - 1, j - 1] + (truth[i - 1] != text[j - 1]))
    pairs: list[tuple[str | None, str | None]] = []
    i, j = n, m
    while i > 0 or j > 0:
        if i > 0 and j > 0 and d[i, j] == d[i - 1, j - 1] + (truth[i - 1] != text[j - 1]):
            pairs.append((truth[i - 1], text[j - 1]))
            i, j = i - 1, j - 1
        elif i > 0 and d[i, j] == d[i - 1, j] + 1:
            pairs.append((truth[i - 1], None))
            i -= 1
        else:
            pairs.append((None, text[j - 1]))
            j -= 1
    return pairs[::-1]


def score(results: Sequence[tuple[str, str]]) -> dict[str, Any]:
    """Scores of (true word, transcribed text) pairs (see the module notes)."""
    letters = [chr(ord("A") + i) for i in range(26)]
    conf = np.zeros((27, 27), dtype=np.int64)  # rows: true A..Z, insertion; cols: A..Z, deletion
    s = d = ins = hits = n = 0
    for truth, text in results:
        for a, b in align(truth, text):
            if a is None:
                ins += 1
                conf[26, letters.index(b)] += 1
                continue
            n += 1
            if b is None:
                d += 1
                conf[letters.index(a), 26] += 1
            else:
                conf[letters.index(a), letters.index(b)] += 1
                if a == b:
                    hits += 1
                else:
                    s += 1
    per_letter = {}
    for i, x in enumerate(letters):
        total = int(conf[i].sum())
        if total:
            per_letter[x] = round(float(conf[i, i] / total), 4)
    return {
        "letter_accuracy": round(1.0 - (s + d + ins) / max(n, 1), 4),
        "matched_fraction": round(hits / max(n, 1), 4),
        "n_letters": n, "substitutions": s, "deletions": d, "insertions": ins,
        "per_letter": per_letter,
        "hard_letters": {x: per_letter.get(x) for x in HARD_LETTERS},
        "words_correct": int(sum(t == x for t, x in results)), "n_words": len(results),
        "confusion": conf.tolist(),
    }


def confusion_png(conf: np.ndarray, path: Path | str, title: str) -> Path:
    """Draw the (27, 27) confusion counts (true rows, transcribed columns; last row
    insertions, last column deletions) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conf = np.asarray(conf, dtype=np.float64)
    rows = conf.sum(axis=1, keepdims=True)
    frac = conf / np.maximum(rows, 1.0)
    labels = [chr(ord("A") + i) for i in range(26)]
    fig, ax = plt.subplots(figsize=(8.5, 8))
    ax.imshow(frac, cmap="Blues", vmin=0, vmax=1)
    for i, j in zip(*np.nonzero(conf), strict=True):
        ax.text(j, i, str(int(conf[i, j])), ha="center", va="center", fontsize=6,
                color="white" if frac[i, j] > 0.6 else "black")
    ax.set_xticks(range(27), labels + ["del"], fontsize=7)
    ax.set_yticks(range(27), labels + ["ins"], fontsize=7)
    for k, x in enumerate(labels):
        if x in HARD_LETTERS:
            ax.get_xticklabels()[k].set_color("tab:red")
            ax.get_yticklabels()[k].set_color("tab:red")
    ax.set_xlabel("transcribed")
    ax.set_ylabel("signed")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------
# The benchmark
# ---------------------------------------------------------------------------


def noisy_poses(poses: np.ndarray, rng: np.random.Generator, noise_deg: float) -> np.ndarray:
    """Ground-truth poses (T, 26) with iid noise: finger angles ``noise_deg`` degrees and the
    global pose ``ORACLE_GLOBAL_NOISE`` (mm, degrees) when ``noise_deg`` > 0."""
    q = np.array(poses, dtype=np.float64)
    if noise_deg <= 0:
        return q
    q[:, FINGER_SLICE] += np.deg2rad(noise_deg) * rng.standard_normal((len(q), 20))
    q[:, 0:3] += ORACLE_GLOBAL_NOISE[0] * rng.standard_normal((len(q), 3))
    q[:, 3:6] += np.deg2rad(ORACLE_GLOBAL_NOISE[1]) * rng.standard_normal((len(q), 3))
    q[:, FINGER_SLICE] = lib.clip_fingers(q[:, FINGER_SLICE])
    return q


def run_bench(
    artifacts: Path | str,
    out_dir: Path | str,
    cfg: Config,
    *,
    words: Sequence[str] = WORDS,
    backgrounds: Sequence[str] = ("plain", "cluttered"),
    use_tracker: bool = True,
    noise_deg: float = ORACLE_NOISE_DEG[1],
    overwrite: bool = False,
    use_model: bool = True,
) -> dict[str, Any]:
    """Sign, (render, track,) transcribe and score ``words``; writes ``fingerspelling.json`` and
    ``confusion.png`` in ``out_dir`` and returns the report.

    use_tracker=True: each word is rendered by ``colorglove.pipeline.stages.synth`` per background (clips under
    ``out_dir/clips``, reused when current unless ``overwrite``) and tracked.  False: the
    oracle: the ground-truth poses with ``noise_deg`` of finger-angle noise (backgrounds are
    irrelevant and ignored).  use_model: the headline votes with the learnt letter model
    (``letter_model.h5``) too, when present (the default, as in ``colorglove fingerspell``: at
    100k it read 0.959 of the tracked authored letters against the library's 0.903; False: the
    library alone); either way, when the artifacts have a model, the report gives
    ``letter_accuracy_model`` (library and model) and ``letter_accuracy_library`` (the library
    alone) on the same observations, and ``recognizer_ms_per_frame`` the CPU time of each per
    observed frame.
    """
    import time

    from colorglove.apps.fingerspell.letter_model import LetterModel
    from colorglove.runtime.glove import Glove

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    glove = Glove.load(art.default_path(artifacts, "colorglove.glove"))
    library = _library_for(artifacts)
    model = LetterModel.from_artifacts(artifacts)
    fps = float(cfg["synth"]["fps"])
    tracker = None
    if use_tracker:
        from colorglove.runtime.tracker import Tracker

        tracker = Tracker.from_artifacts(artifacts)
    # The ablation: the canonical shapes alone (no tracked exemplars), on the same observations.
    canonical = letter_library(glove.skeleton) if len(library.exemplars) else None
    rows, pairs, pairs_canonical, pairs_library, pairs_model = [], [], [], [], []
    cpu = {"library": 0.0, "model": 0.0}  # process CPU seconds of transcribing, over n_frames
    n_frames = 0

    def timed(kind: str, observations, **options):
        t0 = time.process_time()
        out = transcribe(observations, library, fps=fps, **options)
        cpu[kind] += time.process_time() - t0
        return out

    for bg in (backgrounds if use_tracker else ("none",)):
        for word in words:
            rng = np.random.default_rng(seed_for(cfg, f"fingerspell:{word}"))
            poses, spans = word_motion(word, fps, rng, glove.rest_keypoints, skeleton=glove.skeleton)
            if use_tracker:
                observations = _track_word(cfg, artifacts, out_dir, word, bg, poses, tracker, overwrite)
            else:
                nrng = np.random.default_rng(seed_for(cfg, f"fingerspell-noise:{word}:{noise_deg}"))
                observations = list(noisy_poses(poses, nrng, noise_deg))
            n_frames += len(observations)
            text, events = timed("library", observations)
            if model is not None:
                pairs_library.append((word, text))
                with_model = timed("model", observations, model=model)
                pairs_model.append((word, with_model[0]))
                if use_model:
                    text, events = with_model
            pairs.append((word, text))
            if canonical is not None:
                pairs_canonical.append((word, transcribe(observations, canonical, fps=fps)[0]))
            rows.append({"word": word, "background": bg, "text": text, "correct": text == word,
                         "events": [[e.letter, round(e.start_s, 3), round(e.end_s, 3), e.how] for e in events]})
            log.info("fingerspell %s/%s: %s", word, bg, text)
    report = score(pairs)
    report["n_exemplars"] = int(len(library.exemplars))
    report["by_background"] = {}
    for bg in sorted({r["background"] for r in rows}):
        part = score([(r["word"], r["text"]) for r in rows if r["background"] == bg])
        report["by_background"][bg] = {k: part[k] for k in ("letter_accuracy", "words_correct", "n_words", "per_letter")}
    report["letter_model"] = bool(use_model and model is not None)
    report["recognizer_ms_per_frame"] = {
        "library": 1e3 * cpu["library"] / max(n_frames, 1),
        "model": 1e3 * cpu["model"] / max(n_frames, 1) if model is not None else None,
        "frames": n_frames, "how": "process CPU time of transcribe (FingerSpeller.update per frame) over the "
                                   "observed frames of every word, library alone and library + model"}
    report["letter_accuracy_library"] = score(pairs_library)["letter_accuracy"] if model is not None else None
    report["letter_accuracy_model"] = score(pairs_model)["letter_accuracy"] if model is not None else None
    report["letter_accuracy_canonical_only"] = (score(pairs_canonical)["letter_accuracy"] if canonical is not None
                                                else report["letter_accuracy"])
    report.update(mode="tracked" if use_tracker else "oracle", noise_deg=None if use_tracker else noise_deg,
                  backgrounds=list(backgrounds) if use_tracker else [], words=rows,
                  scoring="letter_accuracy = 1 - (S + D + I) / N over Levenshtein alignments")
    title = (f"finger spelling, {'tracked' if use_tracker else f'oracle {noise_deg:g} deg noise'}: "
             f"letter accuracy {report['letter_accuracy']:.3f} over {report['n_letters']} letters")
    confusion_png(np.array(report["confusion"]), out_dir / "confusion.png", title)
    (out_dir / "fingerspelling.json").write_text(dumps({"fingerspelling": report}, indent=1))  # NaN -> null
    return report


def section(ctx) -> None:
    """The bench report's ``fingerspelling`` section (``ctx``: ``pipeline.bench.context.Context``).

    Quick: the shortest word, plain background only.  Full: every word of ``WORDS`` (36, all
    26 letters) on both backgrounds, about 16 minutes."""
    from colorglove.pipeline.bench.evaluate import crop_agreement
    from colorglove.pipeline.bench.inputs import shared_tracker

    quick = {"words": (min(WORDS, key=len),), "backgrounds": ("plain",)}
    full = {"words": WORDS, "backgrounds": ("plain", "cluttered")}
    res = run_bench(ctx.artifacts, ctx.out / "fingerspelling", ctx.cfg, **(quick if ctx.quick else full))
    fs = ctx.report["fingerspelling"]
    fs.update({k: v for k, v in res.items() if k not in ("words", "confusion")})
    fs["letter_accuracy"] = res.get("letter_accuracy")
    fs["details"] = "fingerspelling/fingerspelling.json, fingerspelling/confusion.png"
    clips = ctx.out / "fingerspelling" / "clips"
    table = shared_tracker(ctx).table
    fs["crop"] = {bg: crop_agreement(sorted(clips.glob(f"*-{bg}")), table) for bg in res["backgrounds"]}
