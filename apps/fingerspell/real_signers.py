"""Letter models learnt from real signers: the ``letter-model`` stage and the real-signer benchmark.

Build side (may use scikit-learn and the pipeline); the runtime half is
``colorglove.apps.fingerspell.letter_model``.

Training data (``training_set``), each frame labelled with its letter (or ``rest``):

* **authored**: the training strings of the letter library (``build.training_words``,
  never the benchmark's words) signed by ``build.word_motion``: their ground-truth poses
  with the bench's oracle noise, and the same strings rendered and tracked on both
  backgrounds (the letter library's cached clips: ``build.tracked_exemplars``);
* **real, true keypoints**: the real signers' frames fitted to the hand model
  (``real_data.fit_real``), forward kinematics on the glove's skeleton;
* **real, tracked**: some of those fitted frames rendered by ``synth`` (``--poses``
  replay: each pose held ``HOLD_FRAMES`` frames with ``BLEND_FRAMES`` of smoothstep in
  between) on both backgrounds and tracked, so that tracking error is part of what the
  model expects.

The classifier (``train_model``): an ensemble of ``MODEL_MEMBERS`` scikit-learn MLPs (one
hidden layer of ``hidden`` ReLUs each, their probabilities averaged) on standardised
``hand_features``, each (source, class) balanced by resampling (each member its own resample);
a temperature fitted on a held-out fifth (by recording block) makes the probabilities
calibrated (expected calibration error reported); exported to numpy arrays
(``LetterModel``).  J and Z: the static model has J and Z classes (the frames of the
authored traces and of the real recorded motions), so that a hand tracing a Z is not
read as an X or a D; the speller registers J and Z only from their motion, with the
traces ``learn_motion`` learns from the recorded ones next to the authored templates.

Splits: ``real_data`` marks a final split per source (csci218: the last fifth of every
letter's recording; realtime: its own test split).  Nothing is tuned on it; the
deployed model is trained on everything else, and the benchmark trains on one source
and tests on the final split of the other.
"""

from __future__ import annotations

import json
import logging
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.apps.fingerspell import real_data as rd
from colorglove.apps.fingerspell.letter_model import REST, SCHEMA, LetterModel, hand_features, softmax
from colorglove.runtime.config import Config, seed_for
from colorglove.runtime.hand import forward_kinematics

log = logging.getLogger("colorglove")

LETTERS = tuple(chr(ord("A") + i) for i in range(26))
CLASSES = (*LETTERS, REST)
#: Tracked real clips: frames each fitted pose is held, and of the blend to the next one.
HOLD_FRAMES = 6
BLEND_FRAMES = 4
#: Frames at the start of a hold not used (the tracker is still arriving).
SETTLE_FRAMES = 2
#: Vote threshold candidates (probability of the most probable letter), picked by validation.
VOTE_PROBABILITIES = (0.3, 0.4, 0.5, 0.6, 0.7)


# ---------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------


def fitted_sources(cfg: Config, cache_dir: Path | str, skeleton, *, root: Path | str = rd.DATA_DIR) -> dict:
    """{"csci218", "realtime", "motion": FittedSource}: the subsampled real frames fitted to the
    hand model, cached in ``cache_dir/fitted.pkl`` (keyed by the per-letter count and seed)."""
    per_letter = int(cfg["fingerspell_real"]["fit_per_letter"])
    cache = Path(cache_dir) / "fitted.pkl"
    # version 2: the handedness chosen per frame (real_data.fit_real), not per source.
    key = {"per_letter": per_letter, "seed": seed_for(cfg, "real-signers"), "version": 2}
    if cache.exists():
        with cache.open("rb") as f:
            stored = pickle.load(f)
        if stored.get("key") == key:
            return stored["sources"]
    rng = np.random.default_rng(key["seed"])
    out = {}
    for name in ("realtime", "csci218"):
        s = rd.load_source(name, root)
        out[name] = rd.fit_real(s, rd.subsample(s, per_letter, rng), skeleton, rng)
    m = rd.load_motion(root)
    out["motion"] = rd.fit_real(m, motion_subsample(m, per_letter), skeleton, rng, motion=True)
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_suffix(".tmp")
    with tmp.open("wb") as f:
        pickle.dump({"key": key, "sources": out}, f)
    tmp.replace(cache)
    return out


def motion_subsample(m: rd.RealSamples, per_letter: int) -> np.ndarray:
    """Indices: every second frame of ``per_letter`` motion sequences per letter not in the final
    split and half as many in it (evenly spread over the recordings)."""
    out = []
    for x in ("J", "Z"):
        for final, n in ((False, per_letter), (True, max(1, per_letter // 2))):
            seqs = np.unique(m.sequence[(m.labels == x) & (m.final == final)])
            if len(seqs):
                take = seqs[np.unique(np.linspace(0, len(seqs) - 1, min(n, len(seqs))).round().astype(int))]
                out.append(np.flatnonzero(np.isin(m.sequence, take) & (m.order % 2 == 0)))
    return np.sort(np.concatenate(out)) if out else np.zeros(0, np.int64)


def true_keypoints(fs: rd.FittedSource, skeleton) -> np.ndarray:
    """Forward kinematics (N, 21, 3) mm, camera frame, of a fitted source on ``skeleton``."""
    return forward_kinematics(fs.poses, skeleton)


def hold_clip(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses (N, 26) -> a replayable clip (T, 26) holding each ``HOLD_FRAMES`` frames with
    ``BLEND_FRAMES`` of smoothstep between, and (T,) the index of the pose a frame holds
    (-1 in blends and while settling)."""
    frames, of = [], []
    for i, q in enumerate(poses):
        if i:
            for s in np.arange(1, BLEND_FRAMES + 1) / (BLEND_FRAMES + 1):
                s = s * s * (3 - 2 * s)
                frames.append((1 - s) * poses[i - 1] + s * q)
                of.append(-1)
        for k in range(HOLD_FRAMES):
            frames.append(q)
            of.append(i if k >= SETTLE_FRAMES else -1)
    return np.array(frames), np.array(of)


def track_poses(cfg: Config, artifacts: Path | str, folder: Path | str, name: str, poses: np.ndarray,
                backgrounds: Sequence[str] = ("plain", "cluttered")) -> tuple[np.ndarray, np.ndarray]:
    """Render the fitted ``poses`` (N, 26) as a hold clip on each background, track it; returns
    (keypoints (M, 21, 3) mm camera frame, pose index (M,)) of the tracked held frames."""
    from colorglove.apps.fingerspell.build import _track_word
    from colorglove.runtime.tracker import Tracker

    tracker = Tracker.from_artifacts(artifacts)
    clip, of = hold_clip(poses)
    kps, idx = [], []
    for bg in backgrounds:
        obs = _track_word(cfg, artifacts, Path(folder), name, bg, clip, tracker, False,
                          seed_name=f"real-signers:{name}:{bg}")
        for f, i in enumerate(of):
            if i >= 0 and obs[f] is not None:
                kps.append(obs[f])
                idx.append(i)
    if not kps:
        return np.zeros((0, 21, 3)), np.zeros(0, np.int64)
    return np.stack(kps), np.array(idx)


def tracked_subset(fs: rd.FittedSource, per_letter: int, final: bool) -> np.ndarray:
    """Indices of ``per_letter`` frames per letter of ``fs`` (its final split or not), spread evenly."""
    out = []
    for x in LETTERS:
        m = np.flatnonzero((fs.labels == x) & (fs.final == final))
        if len(m):
            out.append(m[np.unique(np.linspace(0, len(m) - 1, min(per_letter, len(m))).round().astype(int))])
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def authored_set(cfg: Config, artifacts: Path | str, *, tracked: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Authored training frames: (keypoints (M, 21, 3) mm camera frame, labels (M,))."""
    from colorglove.apps.fingerspell import build
    from colorglove.apps.fingerspell.bench import noisy_poses
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.glove import Glove

    glove = Glove.load(art.default_path(artifacts, "colorglove.glove"))
    repeats = max(1, int(cfg["fingerspell"]["training_repeats"]))
    words = build.training_words(repeats, np.random.default_rng(seed_for(cfg, "fingerspell-training")))
    fps = float(cfg["synth"]["fps"])
    kps, labels = [], []
    for i, word in enumerate(words):
        rng = np.random.default_rng(seed_for(cfg, f"fingerspell-training:{i}:{word}"))
        poses, spans = build.word_motion(word, fps, rng, glove.rest_keypoints, skeleton=glove.skeleton)
        n_rest = max(1, int(round(build.REST_S * fps)))
        truth = {f: REST for f in [*range(n_rest), *range(len(poses) - n_rest, len(poses))]}
        for letter, a, b in spans:  # J and Z traces too: the model must know those hands
            truth.update({f: letter for f in range(a, b + 1)})
        for noise in (2.0, 6.0):
            q = noisy_poses(poses, np.random.default_rng(seed_for(cfg, f"real-signers:authored:{i}:{noise}")), noise)
            f = np.array(sorted(truth))
            kps.append(forward_kinematics(q[f], glove.skeleton))
            labels += [truth[k] for k in f]
    if tracked and int(cfg["fingerspell"]["training_repeats"]) > 0:
        kp, lab = build.tracked_exemplars(cfg, artifacts, words, Path(artifacts) / "training" / "letters",
                                          motion_letters=True)
        kps.append(kp)
        labels += list(lab)
    return np.concatenate(kps), np.array(labels)


# ---------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------


def _balanced(groups: np.ndarray, rng: np.random.Generator, per_group: int) -> np.ndarray:
    """Indices drawing ``per_group`` (with replacement when fewer) from every group value."""
    out = []
    for g in np.unique(groups):
        m = np.flatnonzero(groups == g)
        out.append(rng.choice(m, size=per_group, replace=len(m) < per_group))
    return np.concatenate(out)


def expected_calibration_error(p: np.ndarray, y: np.ndarray, bins: int = 10) -> float:
    """ECE of probabilities (N, C) against class indices (N,): the mean |accuracy - confidence|
    over equal-width confidence bins, weighted by their counts."""
    conf = p.max(axis=1)
    hit = p.argmax(axis=1) == y
    edges = np.linspace(0, 1, bins + 1)
    e = 0.0
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        m = (conf > lo) & (conf <= hi)
        if m.any():
            e += m.mean() * abs(hit[m].mean() - conf[m].mean())
    return float(e)


#: MLPs of the letter model (each seeded and resampled apart, their probabilities averaged).
#: Chosen on csci218's recording-session swap (true keypoints, neither source's final split):
#: three read the unseen session 0.847 -> 0.870 and 0.763 -> 0.792 against one, ECE 0.074 ->
#: 0.061 and 0.108 -> 0.084 (docs/fingerspelling-real-signers.md, "Ensemble").  A constant, not a
#: config key: a key in ``runtime.config`` changes the code hash of every stage that reads the
#: config, so every clip and database artifact would turn stale for it.
MODEL_MEMBERS = 3


def model_options(cfg: Config) -> dict[str, int]:
    """``train_model``'s size options: ``fingerspell_real.hidden`` units in each of ``MODEL_MEMBERS`` MLPs."""
    return {"hidden": int(cfg["fingerspell_real"]["hidden"]), "members": MODEL_MEMBERS}


def train_model(X: np.ndarray, labels: np.ndarray, groups: np.ndarray, blocks: np.ndarray, *,
                seed: int, hidden: int = 64, per_group: int = 300, alpha: float = 1e-2,
                members: int = 1) -> tuple[LetterModel, dict]:
    """Train, calibrate and export the letter classifier.

    X (N, N_FEATURES) features; labels (N,) classes of ``CLASSES``; groups (N,) the
    (source, class) strings balanced by resampling; blocks (N,) recording blocks: a fifth of
    them (seeded) is held out for the temperature and the vote threshold.  members > 1: an
    ensemble of that many MLPs of ``hidden`` units, each on its own seed and its own balanced
    resample, their probabilities averaged (``LetterModel.members``).
    Returns (model, {"ece_before", "ece_after", "temperature", "heldout_accuracy"}).
    """
    from sklearn.neural_network import MLPClassifier

    rng = np.random.default_rng(seed)
    y = np.array([CLASSES.index(x) for x in labels])
    # A fifth of every class's blocks (when it has two or more): a class held out whole would
    # look unlearnable and inflate the temperature.
    held_blocks: set[str] = set()
    for c in np.unique(labels):
        ub = np.unique(blocks[labels == c])
        if len(ub) >= 2:
            held_blocks |= set(rng.choice(ub, size=max(1, len(ub) // 5), replace=False).tolist())
    held = np.isin(blocks, list(held_blocks))
    mean = X[~held].mean(axis=0)
    scale = np.maximum(X[~held].std(axis=0), 1e-6)
    w1, b1, w2, b2 = [], [], [], []
    for k in range(int(members)):
        fit_idx = np.flatnonzero(~held)[_balanced(groups[~held], rng, per_group)]
        clf = MLPClassifier(hidden_layer_sizes=(hidden,), alpha=alpha, max_iter=300, random_state=seed + k,
                            early_stopping=False)
        clf.fit((X[fit_idx] - mean) / scale, y[fit_idx])
        # Every class must have a column in the exported layer, seen by this member or not.
        w2k = np.zeros((hidden, len(CLASSES)))
        b2k = np.full(len(CLASSES), -30.0)  # a class never seen is never predicted
        w2k[:, clf.classes_] = clf.coefs_[1]
        b2k[clf.classes_] = clf.intercepts_[1]
        w1.append(clf.coefs_[0])
        b1.append(clf.intercepts_[0])
        w2.append(w2k)
        b2.append(b2k)
    exported = {"w1": np.hstack(w1), "b1": np.concatenate(b1), "w2": np.vstack(w2),
                "b2": b2[0] if members == 1 else np.stack(b2), "members": int(members)}
    model = LetterModel(CLASSES, mean, scale, **exported)
    stats: dict[str, Any] = {}
    if held.any():
        z = model.member_logits(X[held], temperature=1.0)
        yh = y[held]

        def probs(t: float) -> np.ndarray:
            return np.mean([softmax(z[:, k] / t) for k in range(z.shape[1])], axis=0)

        temps = np.exp(np.linspace(np.log(0.3), np.log(5.0), 60))
        nll = [-np.log(probs(t)[np.arange(len(yh)), yh] + 1e-12).mean() for t in temps]
        t = float(temps[int(np.argmin(nll))])
        p = probs(t)
        conf = np.zeros((len(CLASSES), len(CLASSES)))
        np.add.at(conf, (yh, p.argmax(axis=1)), 1.0)
        conf /= np.maximum(conf.sum(axis=1, keepdims=True), 1.0)
        stats = {"ece_before": round(expected_calibration_error(probs(1.0), yh), 4),
                 "ece_after": round(expected_calibration_error(p, yh), 4), "temperature": round(t, 4),
                 "heldout_accuracy": round(float((p.argmax(1) == yh).mean()), 4), "heldout_frames": int(held.sum())}
        model = model.with_(temperature=t, confusion=conf)
    return model, stats


def assemble(parts: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    """Parts (source name, keypoints (N, 21, 3), labels (N,), blocks (N,)) -> X, labels, groups, blocks."""
    X = np.concatenate([hand_features(kp) for _, kp, _, _ in parts])
    labels = np.concatenate([lab for _, _, lab, _ in parts])
    groups = np.concatenate([np.char.add(f"{name}:", lab.astype(str)) for name, _, lab, _ in parts])
    blocks = np.concatenate([np.char.add(f"{name}:", b.astype(str)) for name, _, _, b in parts])
    return X, labels, groups, blocks


#: Letters signed by a motion: a still frame of them (the realtime source has J and Z as single
#: frames) is the motion's first or last hand, an I or a D-like hand, and teaching the static
#: model that hand as J / Z made it read real I as J (0.00 of csci218's I frames right,
#: realtime -> csci218) and D as Z.  The J and Z classes come from recorded and authored motions.
MOTION_LETTERS = ("J", "Z")


def real_part(name: str, fs: rd.FittedSource, kp: np.ndarray, idx: np.ndarray | None = None):
    """A training part of a fitted source (frames ``idx``, default: all not in its final split,
    without still frames of ``MOTION_LETTERS``); blocks: the letter and a tenth of its recording."""
    if idx is None:
        idx = np.flatnonzero(~fs.final)
    idx = np.asarray(idx, dtype=np.int64)
    keep = ~(np.isin(fs.labels[idx], MOTION_LETTERS) & (fs.sequence[idx] < 0))
    # kp: keypoints of every frame of fs (true keypoints), or of the frames idx (tracked ones).
    kp = kp[idx[keep]] if len(kp) == len(fs.labels) else kp[keep]
    idx = idx[keep]
    order = fs.order[idx]
    block = np.char.add(fs.labels[idx].astype(str), (order // max(1, int(np.ptp(order) // 10 + 1))).astype(str))
    return (name, kp, fs.labels[idx], block)


def learn_motion(fs: rd.FittedSource, kp: np.ndarray, *, final: bool = False) -> dict[str, dict]:
    """J and Z traces learnt from recorded motions (the sequences of ``fs`` not in its final
    split, or only those with ``final``): per letter the mean of the tracing fingertip's
    image-plane paths, resampled to unit length (``recognizer.trace_mismatch``'s form);
    ``max_mismatch``: the 90th percentile of the training paths' mismatch against it, times
    1.25 (a margin for tracking error); ``min_path_mm``: half the 10th percentile of their
    path lengths."""
    from colorglove.apps.fingerspell.recognizer import MOTION_TIP, _image_plane, _resample, trace_mismatch

    out = {}
    for c in ("J", "Z"):
        paths = []
        for s in np.unique(fs.sequence[(fs.labels == c) & (fs.final == final)]):
            m = np.flatnonzero(fs.sequence == s)
            m = m[np.argsort(fs.order[m], kind="stable")]
            if len(m) >= 4:
                paths.append(_image_plane(kp[m][:, MOTION_TIP[c]]))
        res = [_resample(p) for p in paths]
        res = [(r, n) for r, n in res if n > 0]
        if len(res) < 3:
            continue
        tpl = np.mean([r for r, _ in res], axis=0)
        tpl, _ = _resample(tpl)  # the mean of unit-length paths is shorter: resample it again
        mism = [trace_mismatch(p, c, tpl)[0] for p in paths]
        out[c] = {"template": tpl, "max_mismatch": float(1.25 * np.percentile(mism, 90)),
                  "min_path_mm": float(0.5 * np.percentile([n for _, n in res], 10)), "sequences": len(res)}
    return out


# ---------------------------------------------------------------------------
# The stage
# ---------------------------------------------------------------------------


def write_letter_model(cfg: Config, artifacts: Path | str, *, overwrite: bool = False,
                       root: Path | str = rd.DATA_DIR) -> Path:
    """The ``letter-model`` stage: ``letter_model.h5`` from the authored training strings and,
    when the real-signer data is present, the real signers (true keypoints and tracked)."""
    from colorglove.pipeline import stages
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.glove import Glove

    have_real = rd.available(root) and int(cfg["fingerspell_real"]["fit_per_letter"]) > 0
    p = stages.plan(cfg, artifacts, SCHEMA, inputs={"glove": "colorglove.glove", "letters": "colorglove.letters"},
                    sections=("fingerspell", "fingerspell_real", "synth", "track"), overwrite=overwrite,
                    extra={"real_data": have_real, "code": 4})  # 3: per-frame handedness; 4: an ensemble
    if p.current:
        return p.out
    glove = Glove.load(p.inputs["glove"])
    akp, alab = authored_set(cfg, artifacts)
    parts = [("authored", akp, alab, np.char.add(alab.astype(str), (np.arange(len(alab)) // 10).astype(str)))]
    info: dict[str, Any] = {"real_data": have_real}
    if have_real:
        folder = Path(artifacts) / "training" / "real"
        src = fitted_sources(cfg, folder, glove.skeleton, root=root)
        n_tracked = int(cfg["fingerspell_real"]["tracked_per_letter"])
        for name in ("csci218", "realtime"):
            fs = src[name]
            parts.append(real_part(name, fs, true_keypoints(fs, glove.skeleton)))
            if n_tracked:
                idx = tracked_subset(fs, n_tracked, final=False)
                tkp, of = track_poses(cfg, artifacts, folder, f"train-{name}", fs.poses[idx])
                parts.append(real_part(f"{name}-tracked", fs, tkp, idx[of]) if len(of) else None)
            info[name] = fs.info
        mot = src["motion"]
        mkp = true_keypoints(mot, glove.skeleton)
        parts.append(real_part("motion", mot, mkp))
        parts = [x for x in parts if x is not None]
        motion = learn_motion(mot, mkp)
        info["motion"] = {c: {k: v for k, v in d.items() if k != "template"} for c, d in motion.items()}
    else:
        motion = {}
    X, labels, groups, blocks = assemble(parts)
    model, stats = train_model(X, labels, groups, blocks, seed=seed_for(cfg, "letter-model"),
                               **model_options(cfg))
    info.update(stats, frames=int(len(labels)), parts={name: int(len(lab)) for name, _, lab, _ in parts})
    model = model.with_(vote_probability=float(cfg["fingerspell_real"]["vote_probability"]),
                        motion={c: {k: d[k] for k in ("template", "max_mismatch", "min_path_mm")} for c, d in motion.items()},
                        info=json.dumps(info))
    log.info("letter model: %d frames, held-out accuracy %s, ECE %s -> %s", len(labels),
             stats.get("heldout_accuracy"), stats.get("ece_before"), stats.get("ece_after"))
    return art.write_artifact(p.out, SCHEMA, config=cfg, depends=p.depends, inputs=p.inputs,
                              datasets=model.datasets())
