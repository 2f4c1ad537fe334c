"""The real-signer benchmark (issue 22): letters of people the models never saw.

``run_real_bench`` trains the letter model (``real_signers.train_model``) on one real source
plus the authored training strings and tests it on the final split of the other source
(csci218 -> realtime and realtime -> csci218), which nothing was tuned on:

* **true keypoints**: the fitted hand model's keypoints of every final-split frame; each
  frame's most probable class, scored per frame;
* **tracked video**: ``tracked_per_letter`` final-split frames per letter rendered by
  ``synth`` as hold clips (``real_signers.hold_clip``) on the plain and the cluttered
  background and tracked; each hold is read the paper's way, by the majority of its
  tracked frames' votes (``letter_accuracy``: the fraction of holds read right), and per
  frame too;
* **words**: ``build.WORDS`` spelled from the test source's final-split true keypoints
  (each letter ``WORD_LETTER_FRAMES`` consecutive frames of one recording, then
  ``WORD_GAP_FRAMES`` without a hand; csci218's J and Z are its recorded J / Z motions)
  and transcribed by ``FingerSpeller`` with the model, scored like the authored words
  (``bench.score``) raw and lexicon-corrected (``letter_model.correct_word``);
* **J and Z motions**: csci218's final-split J and Z sequences transcribed alone (the
  motions exist in one source only, so this is within-source, across recordings);
* **pooled** (``pooled``): one model trained on both sources' tuning parts (the deployed
  model's recipe) read on both final splits, from true keypoints and the same tracked
  holds: the same people as in training, recordings it never saw; not a cross-signer
  figure, and not the headline.

P exists in the realtime source only: trained on csci218 the model knows P from the
authored shapes alone, and the csci218 test has no P; ``per_letter`` says which
direction every letter's number comes from.  ``section`` is the bench report's
``fingerspelling.real_signers`` section.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.apps.fingerspell import real_data as rd
from colorglove.apps.fingerspell import real_signers as rs
from colorglove.apps.fingerspell.letter_model import LetterModel, correct_word, load_lexicon
from colorglove.runtime.config import Config, seed_for

log = logging.getLogger("colorglove")

WORD_LETTER_FRAMES = 12
WORD_GAP_FRAMES = 6
DIRECTIONS = (("csci218", "realtime"), ("realtime", "csci218"))
#: The 23 letters both sources hold still (not P, which csci218 lacks, nor J and Z, motions).
SHARED_LETTERS = tuple(x for x in rs.LETTERS if x not in "PJZ")


def _per_letter(truth: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    return {x: round(float((pred[truth == x] == x).mean()), 4) for x in rs.LETTERS if (truth == x).any()}


def _predict(model: LetterModel, kp: np.ndarray) -> np.ndarray:
    p = model.probabilities(kp) if len(kp) else np.zeros((0, len(model.classes)))
    return np.array([model.classes[i] for i in p.argmax(axis=1)]) if len(kp) else np.zeros(0, dtype=str)


def _majority(votes) -> str | None:
    """The most frequent letter among a hold's frame votes (``rest`` votes left out), or None."""
    letters_only = [str(v) for v in votes if len(str(v)) == 1]
    return max(sorted(set(letters_only)), key=letters_only.count) if letters_only else None


def _word_frames(word: str, fs: rd.FittedSource, kp: np.ndarray, motion: dict[str, list[np.ndarray]],
                 rng: np.random.Generator) -> list[np.ndarray | None]:
    """Observations spelling ``word`` from final-split frames of one source (see the module notes)."""
    frames: list[np.ndarray | None] = [None] * WORD_GAP_FRAMES
    for c in word:
        if c in motion and motion[c]:
            seq = motion[c][int(rng.integers(len(motion[c])))]
            frames += list(seq)
        else:
            m = np.flatnonzero((fs.labels == c) & fs.final)
            if not len(m):
                m = np.flatnonzero(fs.labels == c)
            m = m[np.argsort(fs.order[m], kind="stable")]
            start = int(rng.integers(max(1, len(m) - WORD_LETTER_FRAMES + 1)))
            take = m[start:start + WORD_LETTER_FRAMES]
            take = np.resize(take, WORD_LETTER_FRAMES)  # a short recording repeats
            frames += [kp[i] for i in take]
        frames += [None] * WORD_GAP_FRAMES
    return frames


def run_real_bench(artifacts: Path | str, out_dir: Path | str, cfg: Config, *, quick: bool = False,
                   root: Path | str = rd.DATA_DIR) -> dict[str, Any]:
    """The benchmark; writes ``real_signers.json`` and confusion PNGs in ``out_dir``; returns the
    report (``{"available": False, ...}`` without the data)."""
    from colorglove.apps.fingerspell.bench import confusion_png, score
    from colorglove.apps.fingerspell.build import WORDS, _library_for
    from colorglove.apps.fingerspell.recognizer import transcribe
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.glove import Glove

    if not rd.available(root):
        return {"available": False, "reason": f"real-signer data not found under {root}"}
    if int(cfg["fingerspell_real"]["fit_per_letter"]) <= 0:
        # No fitted real frames: nothing to train the real side on or to test (the tiny test preset).
        return {"available": False, "reason": "fingerspell_real.fit_per_letter is 0: no real frames are fitted "
                                              "(set it above 0; the small and default presets do)"}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    glove = Glove.load(art.default_path(artifacts, "colorglove.glove"))
    library = _library_for(artifacts)
    folder = Path(artifacts) / "training" / "real"
    src = rs.fitted_sources(cfg, folder, glove.skeleton, root=root)
    true_kp = {k: rs.true_keypoints(v, glove.skeleton) for k, v in src.items()}
    akp, alab = rs.authored_set(cfg, artifacts)
    authored = ("authored", akp, alab, np.char.add(alab.astype(str), (np.arange(len(alab)) // 10).astype(str)))
    n_train_tracked = int(cfg["fingerspell_real"]["tracked_per_letter"])
    n_test_tracked = 1 if quick else max(1, n_train_tracked)
    backgrounds = ("plain",) if quick else ("plain", "cluttered")
    words = WORDS  # spelled from true keypoints: cheap, quick or not
    lexicon = load_lexicon()
    fps = float(cfg["synth"]["fps"])
    mot = src["motion"]
    motion_final = {c: [true_kp["motion"][(mot.sequence == s)] for s in np.unique(mot.sequence[(mot.labels == c) & mot.final])]
                    for c in ("J", "Z")}
    report: dict[str, Any] = {"available": True, "directions": {}, "fit": {k: v.info for k, v in src.items()}}
    pooled_truth, pooled_pred, pooled_from = [], [], {}
    # Each source's training parts (its tuning frames' true keypoints and some of them tracked).
    source_parts: dict[str, list] = {}
    for sname in ("csci218", "realtime"):
        source_parts[sname] = [rs.real_part(sname, src[sname], true_kp[sname])]
        if n_train_tracked:
            idx = rs.tracked_subset(src[sname], n_train_tracked, final=False)
            tkp, of = rs.track_poses(cfg, artifacts, folder, f"train-{sname}", src[sname].poses[idx])
            if len(of):
                source_parts[sname].append(rs.real_part(f"{sname}-tracked", src[sname], tkp, idx[of]))
    motion_part = rs.real_part("motion", mot, true_kp["motion"])
    # Pooled: both sources' tuning parts (the deployed model's recipe), read on both final
    # splits: the same people as in training, recordings never seen; not cross-signer.
    X, labels, groups, blocks = rs.assemble([authored, *source_parts["csci218"], *source_parts["realtime"], motion_part])
    pooled_model, pooled_stats = rs.train_model(X, labels, groups, blocks, seed=seed_for(cfg, "real-bench:pooled"),
                                                **rs.model_options(cfg))
    pooled: dict[str, Any] = {"calibration": pooled_stats, "true_keypoints": {}, "tracked": {}}
    pooled_holds_truth, pooled_holds_pred = [], []
    for train, test in DIRECTIONS:
        name = f"{train}->{test}"
        parts = [authored, *source_parts[train]] + ([motion_part] if train == "csci218" else [])
        X, labels, groups, blocks = rs.assemble(parts)
        model, stats = rs.train_model(X, labels, groups, blocks, seed=seed_for(cfg, f"real-bench:{name}"),
                                      **rs.model_options(cfg))
        model = model.with_(vote_probability=float(cfg["fingerspell_real"]["vote_probability"]),
                            motion=rs.learn_motion(mot, true_kp["motion"]) if train == "csci218" else {})
        fs = src[test]
        fin = np.flatnonzero(fs.final)
        pred = _predict(model, true_kp[test][fin])
        truth = fs.labels[fin]
        shared = np.isin(truth, SHARED_LETTERS)
        d: dict[str, Any] = {"calibration": stats, "train_frames": int(len(labels)),
                             "true_keypoints": {"frame_accuracy": round(float((pred == truth).mean()), 4),
                                                "frame_accuracy_shared": round(float((pred[shared] == truth[shared]).mean()), 4),
                                                "per_letter": _per_letter(truth, pred), "frames": int(len(fin))}}
        ppred = _predict(pooled_model, true_kp[test][fin])
        pooled["true_keypoints"][test] = {"frame_accuracy": round(float((ppred == truth).mean()), 4),
                                          "per_letter": _per_letter(truth, ppred), "frames": int(len(fin))}
        conf = np.zeros((27, 27), dtype=np.int64)
        # Tracked video of the same letters.
        idx = rs.tracked_subset(fs, n_test_tracked, final=True)
        clip, of = rs.hold_clip(fs.poses[idx])
        tracked: dict[str, Any] = {}
        from colorglove.apps.fingerspell.build import _track_word
        from colorglove.runtime.tracker import Tracker

        tracker = Tracker.from_artifacts(artifacts)
        for bg in backgrounds:
            obs = _track_word(cfg, artifacts, out_dir, f"test-{test}", bg, clip, tracker, False,
                              seed_name=f"real-bench:{test}:{bg}")
            ok = np.array([i >= 0 and obs[f] is not None for f, i in enumerate(of)])
            fr = np.flatnonzero(ok)
            fpred = _predict(model, np.stack([obs[f] for f in fr])) if len(fr) else np.zeros(0, str)
            ppred = _predict(pooled_model, np.stack([obs[f] for f in fr])) if len(fr) else np.zeros(0, str)
            hold_truth, hold_pred = [], []
            for h in range(len(idx)):
                best = _majority(fpred[of[fr] == h] if len(fr) else [])
                pooled_holds_truth.append(fs.labels[idx[h]])
                pooled_holds_pred.append(_majority(ppred[of[fr] == h] if len(fr) else []) or "-")
                hold_truth.append(fs.labels[idx[h]])
                hold_pred.append(best if best is not None else "-")
                ti = rs.LETTERS.index(fs.labels[idx[h]])
                conf[ti, rs.LETTERS.index(best) if best else 26] += 1
            ht, hp = np.array(hold_truth), np.array(hold_pred)
            tracked[bg] = {"letter_accuracy": round(float((ht == hp).mean()), 4), "per_letter": _per_letter(ht, hp),
                           "holds": int(len(ht)),
                           "frame_accuracy": round(float((fpred == fs.labels[idx[of[fr]]]).mean()), 4) if len(fr) else None,
                           "tracked_fraction": round(float(ok.sum() / max(1, (of >= 0).sum())), 4)}
            pooled_truth += hold_truth
            pooled_pred += hold_pred
            for x in set(hold_truth):
                pooled_from.setdefault(x, set()).add(name)
        d["tracked"] = tracked
        confusion_png(conf, out_dir / f"confusion-{train}-to-{test}.png",
                      f"real signers {name}, tracked holds ({', '.join(backgrounds)})")
        # Words from real letter frames.
        pairs_raw, pairs_lex = [], []
        for w in words:
            rng = np.random.default_rng(seed_for(cfg, f"real-words:{test}:{w}"))
            obs = _word_frames(w, fs, true_kp[test], motion_final if test == "csci218" else {}, rng)
            text, _ = transcribe(obs, library, fps=fps, model=model)
            pairs_raw.append((w, text))
            pairs_lex.append((w, correct_word(text, lexicon, model) if text else text))
        sr, sl = score(pairs_raw), score(pairs_lex)
        d["words"] = {"raw": {k: sr[k] for k in ("letter_accuracy", "words_correct", "n_words")},
                      "lexicon": {k: sl[k] for k in ("letter_accuracy", "words_correct", "n_words")},
                      "examples": [[w, r, c] for (w, r), (_, c) in zip(pairs_raw[:8], pairs_lex[:8], strict=True)]}
        report["directions"][name] = d
        log.info("real signers %s: true %.3f, tracked %s, words raw %.3f lexicon %.3f", name,
                 d["true_keypoints"]["frame_accuracy"], {k: v["letter_accuracy"] for k, v in tracked.items()},
                 sr["letter_accuracy"], sl["letter_accuracy"])
    # J and Z motions (csci218's final-split sequences), with the deployed-style model trained on csci218.
    report["motion"] = _motion_check(cfg, artifacts, library, src, true_kp, authored, fps)
    report["signer_groups"] = signer_groups(cfg, src, true_kp, authored, root, quick=quick)
    pt, pp = np.array(pooled_truth), np.array(pooled_pred)
    per_letter = {x: (round(float((pp[pt == x] == x).mean()), 4) if (pt == x).any() else None) for x in rs.LETTERS}
    for c in ("J", "Z"):  # motion letters: read from the recorded motions, not from holds
        if report["motion"].get(c) is not None:
            per_letter[c] = report["motion"][c]
    report["letter_accuracy"] = round(float((pt == pp).mean()), 4) if len(pt) else None
    ht, hp = np.array(pooled_holds_truth), np.array(pooled_holds_pred)
    pooled["tracked"] = {"letter_accuracy": round(float((ht == hp).mean()), 4) if len(ht) else None,
                         "per_letter": _per_letter(ht, hp), "holds": int(len(ht))}
    report["pooled"] = pooled
    report["per_letter"] = per_letter
    report["per_letter_from"] = {x: sorted(v) for x, v in pooled_from.items()}
    report["scoring"] = ("letter_accuracy: fraction of tracked holds of the other source's final split read right by "
                         "the majority of their frames, pooled over both directions and backgrounds; J and Z in "
                         "per_letter: fraction of csci218 final-split J/Z motions transcribed as that letter")
    (out_dir / "real_signers.json").write_text(json.dumps({"real_signers": report}, indent=1))
    return report


def signer_groups(cfg: Config, src: dict, true_kp: dict, authored: tuple, root: Path | str = rd.DATA_DIR, *,
                  quick: bool = False) -> dict[str, Any]:
    """Leave one recording group out, on true keypoints: how accuracy grows with the number of
    people in training.

    Groups: csci218's two recording sessions (``real_data.recording_sessions``: each letter's
    recording has one jump, after which the hand's proportions differ: another contributor)
    and the realtime signer.  Each group in turn is the test, all its frames (final split or
    not) of the ``SHARED_LETTERS``; the model (``train_model``, the authored letters
    included, as in the directions) is trained on every non-empty set of the other groups.
    Returns {"<test group>": {"<train groups joined by +>": frame accuracy}, "mean_by_count":
    {"1": mean over one-group trainings, "2": ...}, "frames": {group: frames}}.  quick: the
    two-group trainings only (three models instead of nine)."""
    csci = rd.load_source("csci218", root)
    sess = rd.session_of(csci, src["csci218"].labels, src["csci218"].order)
    every_c, every_r = np.ones(len(sess), bool), np.ones(len(src["realtime"].labels), bool)
    groups = {"csci218-session1": ("csci218", every_c & (sess == 0)),
              "csci218-session2": ("csci218", every_c & (sess == 1)), "realtime": ("realtime", every_r)}
    out: dict[str, Any] = {"frames": {}}
    by_count: dict[int, list[float]] = {}
    for test, (tname, tmask) in groups.items():
        fs = src[tname]
        te = np.flatnonzero(tmask & np.isin(fs.labels, SHARED_LETTERS))
        out["frames"][test] = int(len(te))
        others = [g for g in groups if g != test and groups[g][1].any()]
        res: dict[str, float] = {}
        singles = [] if quick and len(others) > 1 else [[g] for g in others]
        for train in (singles + ([others] if len(others) > 1 else [])) if len(te) else []:
            parts = [authored] + [rs.real_part(g, src[groups[g][0]], true_kp[groups[g][0]], np.flatnonzero(groups[g][1]))
                                  for g in train]
            X, labels, grp, blocks = rs.assemble(parts)
            model, _ = rs.train_model(X, labels, grp, blocks, seed=seed_for(cfg, f"real-bench:groups:{'+'.join(train)}"),
                                      **rs.model_options(cfg))
            acc = float((_predict(model, true_kp[tname][te]) == fs.labels[te]).mean())
            res["+".join(train)] = round(acc, 4)
            by_count.setdefault(len(train), []).append(acc)
        out[test] = res
        log.info("real signers, leave %s out: %s", test, res)
    out["mean_by_count"] = {str(k): round(float(np.mean(v)), 4) for k, v in sorted(by_count.items())}
    return out


def _motion_check(cfg, artifacts, library, src, true_kp, authored, fps) -> dict[str, Any]:
    from colorglove.apps.fingerspell.recognizer import transcribe

    mot = src["motion"]
    parts = [authored, rs.real_part("csci218", src["csci218"], true_kp["csci218"]),
             rs.real_part("motion", mot, true_kp["motion"])]
    X, labels, groups, blocks = rs.assemble(parts)
    model, _ = rs.train_model(X, labels, groups, blocks, seed=seed_for(cfg, "real-bench:motion"),
                              **rs.model_options(cfg))
    model = model.with_(vote_probability=float(cfg["fingerspell_real"]["vote_probability"]),
                        motion=rs.learn_motion(mot, true_kp["motion"]))
    out: dict[str, Any] = {}
    for c in ("J", "Z"):
        seqs = np.unique(mot.sequence[(mot.labels == c) & mot.final])
        hits = 0
        for s in seqs:
            kp = true_kp["motion"][mot.sequence == s]
            # Real sequences were recorded at about 30 fps, every second frame fitted.
            text, _ = transcribe([None] * 4 + list(kp) + [None] * 4, library, fps=fps / 2, model=model)
            hits += c in text
        out[c] = round(hits / len(seqs), 4) if len(seqs) else None
        out[f"{c}_sequences"] = int(len(seqs))
    return out


def section(ctx) -> None:
    """The bench report's ``fingerspelling.real_signers`` section (``ctx``: ``pipeline.bench.report.Context``).
    Skipped, with the reason, when the real-signer data is absent."""
    res = run_real_bench(ctx.artifacts, ctx.out / "fingerspelling" / "real_signers", ctx.cfg, quick=ctx.quick)
    fs = ctx.report.setdefault("fingerspelling", {})
    fs["real_signers"] = res
    if res.get("available"):
        fs["real_signers"]["details"] = "fingerspelling/real_signers/real_signers.json, confusion-*.png"
