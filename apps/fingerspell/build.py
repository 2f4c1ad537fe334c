"""The finger-spelling app's build stage, and the words it signs.

* ``write_letter_library(cfg, artifacts)``: the ``letter-library`` stage, which writes
  ``letters.h5`` (schema ``colorglove.letters``), the letter library the recognizer reads
  (``colorglove.apps.fingerspell.recognizer.LetterLibrary``): the canonical letters of
  ``colorglove.pipeline.authoring.pose_library.ASL_LETTERS`` posed on the glove's skeleton,
  with their signing orientations, and tracked exemplars of training words.
* ``WORDS``: English words covering all 26 letters, with doubled letters and the letters
  the paper could not spell (E M N S T J Z) often (the bench signs them:
  ``colorglove.apps.fingerspell.bench``).
* ``word_motion``: one word signed at a natural pace (about 2.5 letters per second): each
  letter held 0.22-0.32 s, smoothstep transitions of the finger angles and the signing
  orientation between letters, doubled letters by a short sideways slide of the hand (or,
  now and then, a relaxation between), J and Z by moving and turning the whole hand so that
  the little / index fingertip traces the letter, the palm centre about 550 mm from the
  camera with a slight natural drift and wobble.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from colorglove.apps.fingerspell.recognizer import MOTION_TIP, SCHEMA, LetterLibrary
from colorglove.pipeline import stages
from colorglove.pipeline.authoring import pose_library as lib
from colorglove.pipeline.authoring.motions import assemble, global_trajectory
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config, seed_for
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import Skeleton, default_skeleton, forward_kinematics, rotvec_to_matrix
from colorglove.runtime.stamps import Stamp, code_hash, read_stamp

log = logging.getLogger("colorglove")

#: At least 30 words, all 26 letters; doubled letters (HELLO, JAZZ, ...) and E M N S T J Z often.
WORDS: tuple[str, ...] = (
    "HELLO", "JAZZ", "PIZZA", "QUICK", "BROWN", "FOX", "JUMPS", "OVER", "LAZY", "DOG",
    "MOMENT", "SUNSET", "NEST", "STEM", "MEET", "TENT", "JEST", "ZEST", "JUNE", "MAZE",
    "WAVY", "KNEW", "QUEST", "GLYPH", "VEX", "FJORD", "WALTZ", "SIXTEEN", "MISSES", "EMBERS",
    "JAM", "ZONE", "MINT", "SEEM", "BUZZ", "TEAM",
)
#: Gestures of ``pose_library.GESTURES`` put into the letter library as non-letters: the
#: relaxed hand a signer passes through (it resembles C, and would vote for it otherwise).
NON_LETTER_SHAPES = ("rest",)
#: The letters the paper failed on, reported separately.
HARD_LETTERS = ("E", "M", "N", "S", "T", "J", "Z")

# -- signing pace, seconds ---------------------------------------------------
HOLD_S = (0.22, 0.32)  # each static letter held
TRANSITION_S = (0.14, 0.2)  # smoothstep between two letters
REST_S = 0.35  # relaxed hand before the first and after the last letter
SLIDE_S = 0.2  # a doubled letter: the hand slides sideways ...
SLIDE_MM = 40.0  # ... this far, mm (towards the signer's right, image left)
RELAX_PROBABILITY = 0.3  # or, instead, relaxes towards the rest shape and back:
RELAX_DEPTH = 0.7  # this fraction of the way to the rest shape ...
RELAX_S = 0.2  # ... in this long, and as long back
MOTION_PRE_S = 0.1  # J, Z: start shape held before the trace
MOTION_POST_S = 0.12  # ... and after it
J_TRACE_S = 0.7
Z_TRACE_S = 0.9
Z_RETURN_S = 0.3  # a doubled Z: back to the start before the second trace
#: J: the little fingertip strokes this far down, mm, then hooks with this radius, mm,
#: towards the thumb side while the hand twists about the forearm by up to this, degrees.
J_DOWN_MM = 55.0
J_HOOK_MM = 18.0
J_TWIST_DEG = 35.0
#: Z: width and height of the traced Z, mm (camera image plane).
Z_SIZE_MM = (60.0, 55.0)
#: Palm centre, camera frame, mm, and the drift / wobble amounts of ``global_trajectory``
#: (fractions of the capture volume and of the rotation range).
PALM_CENTRE_MM = (0.0, 0.0, 550.0)
DRIFT_AMOUNT = 0.08
WOBBLE_SPIN = 0.08


# ---------------------------------------------------------------------------
# The letter library stage
# ---------------------------------------------------------------------------


def letter_library(skeleton: Skeleton) -> LetterLibrary:
    """The canonical ASL letters (``ASL_LETTERS``, signing orientations) on ``skeleton``, and the
    non-letter shapes of ``NON_LETTER_SHAPES`` (palm towards the camera)."""
    letters = sorted(lib.ASL_LETTERS)
    configs = [lib.ASL_LETTERS[x] for x in letters] + [lib.GESTURES[g] for g in NON_LETTER_SHAPES]
    rotvecs = [lib.asl_global_rotation(x) for x in letters] + [lib.PALM_FACING_CAMERA_ROTVEC] * len(NON_LETTER_SHAPES)
    return LetterLibrary.from_poses(
        letters + list(NON_LETTER_SHAPES), np.stack(configs), np.stack(rotvecs), skeleton,
        motion_letters=lib.MOTION_LETTERS,
    )


#: What the tracker reads: the letter library's exemplars depend on all of it.
_TRACKER_INPUTS = {
    "database": "colorglove.database", "codes": "colorglove.codes", "colors": "colorglove.colors",
    "priors": "colorglove.tracking_priors", "camera": "colorglove.camera",
}
#: The code that turns a clip into tracked keypoints: these modules and the colorglove
#: modules they import (``colorglove.runtime.stamps.code_hash``; the recognizer is not among them).
TRACKING_MODULES = ("colorglove.runtime.tracker", "colorglove.runtime.video")
#: Configuration sections the letter library reads: ``[search]`` through the build's tracker
#: settings (``learn_priors.build_settings``), not ``[track]``.
SECTIONS = ("fingerspell", "synth", "search")
#: Backgrounds the training strings are signed on.
TRAINING_BACKGROUNDS = ("plain", "cluttered")


def write_letter_library(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Write ``letters.h5`` (the runtime letter library): the canonical letters on the glove's
    skeleton and, with ``fingerspell.training_repeats`` > 0, tracked exemplars of each letter:
    ``training_words`` signed (``word_motion``), rendered on ``TRAINING_BACKGROUNDS``
    (clips under ``artifacts/training/letters``) and tracked by the artifacts' tracker."""
    from colorglove.runtime.glove import Glove

    repeats = int(cfg["fingerspell"]["training_repeats"])
    p = plan_letter_library(cfg, artifacts, overwrite=overwrite)
    if p.current:
        return p.out
    glove = Glove.load(p.inputs["glove"])
    library = letter_library(glove.skeleton)
    if repeats:
        words = training_words(repeats, np.random.default_rng(seed_for(cfg, "fingerspell-training")))
        kp, labels = tracked_exemplars(cfg, artifacts, words, Path(artifacts) / "training" / "letters",
                                       overwrite=overwrite)
        prune_training_clips(Path(artifacts) / "training" / "letters" / "clips",
                             [f"t{i:02d}-{word}" for i, word in enumerate(words)])
        library = library.with_exemplars(kp, labels)
        log.info("letter library: %d tracked exemplars from %d training strings x %d backgrounds",
                 len(labels), len(words), len(TRAINING_BACKGROUNDS))
    return art.write_artifact(p.out, SCHEMA, config=cfg, depends=p.depends, inputs=p.inputs,
                              datasets=library.datasets())


def plan_letter_library(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> stages.Plan:
    """letters.h5's plan: the glove, with training repeats the tracker's artifacts, and ``SECTIONS``."""
    repeats = int(cfg["fingerspell"]["training_repeats"])
    inputs = {"glove": "colorglove.glove", **(_TRACKER_INPUTS if repeats else {})}
    if not art.default_path(artifacts, "colorglove.camera").exists():
        inputs.pop("camera", None)  # a folder built before the build wrote camera.h5: the default camera
    return stages.plan(cfg, artifacts, SCHEMA, inputs=inputs, sections=SECTIONS, overwrite=overwrite)


_TRAINING_CLIP = re.compile(r"^(t\d{2}-[a-z]+)(?:-(?:plain|cluttered)|\.npy)$")


def prune_training_clips(clips: Path | str, names: Sequence[str]) -> list[Path]:
    """Delete training clips of strings no longer signed (another ``training_repeats`` or
    seed leaves the old ones behind, 3-4 MB each); other files are never touched.
    names: the current strings' clip stems (``t00-kvgpf``).  Returns what was deleted."""
    import shutil

    keep = {n.lower() for n in names}
    gone = []
    for entry in sorted(Path(clips).glob("t*")) if Path(clips).is_dir() else []:
        m = _TRAINING_CLIP.match(entry.name)
        if m and m.group(1) not in keep:
            if entry.is_dir():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            gone.append(entry)
    if gone:
        log.info("letter library: deleted %d stale training clips from %s", len(gone), clips)
    return gone


def tracked_exemplars(
    cfg: Config,
    artifacts: Path | str,
    words: Sequence[str],
    folder: Path | str,
    *,
    backgrounds: Sequence[str] = TRAINING_BACKGROUNDS,
    overwrite: bool = False,
    motion_letters: bool = False,
) -> tuple[np.ndarray, list[str]]:
    """Sign each of ``words`` (seeded apart from the benchmark's), render it on each background
    into ``folder``, track it, and return the tracked hands of every static letter's hold and
    of the relaxed hand before and after: (keypoints (M, 21, 3) mm camera frame, labels (M,)).
    J and Z are left out (they are told by their motion, not their shape) unless
    ``motion_letters``: then their traces' frames are labelled J and Z (the learnt letter
    model needs to know those hands, or it calls a Z trace an X or a D)."""
    from colorglove.pipeline.stages.learn_priors import build_settings
    from colorglove.runtime.glove import Glove
    from colorglove.runtime.tracker import Tracker

    glove = Glove.load(art.default_path(artifacts, "colorglove.glove"))
    # colors="synthetic": what letters.h5's inputs name, whatever the user calibrated.
    tracker = Tracker.from_artifacts(artifacts, settings=build_settings(cfg), colors="synthetic")
    fps = float(cfg["synth"]["fps"])
    n_rest = max(1, int(round(REST_S * fps)))
    keypoints, labels = [], []
    for i, word in enumerate(words):
        rng = np.random.default_rng(seed_for(cfg, f"fingerspell-training:{i}:{word}"))
        poses, spans = word_motion(word, fps, rng, glove.rest_keypoints, skeleton=glove.skeleton)
        truth: dict[int, str] = {f: "rest" for f in [*range(n_rest), *range(len(poses) - n_rest, len(poses))]}
        for letter, a, b in spans:
            if letter not in lib.MOTION_LETTERS or motion_letters:
                truth.update({f: letter for f in range(a, b + 1)})
        for bg in backgrounds:
            observed = _track_word(cfg, artifacts, Path(folder), f"t{i:02d}-{word}", bg, poses, tracker, overwrite,
                                   seed_name=f"training:letters:{i}:{word}:{bg}")
            for f, label in sorted(truth.items()):
                if observed[f] is not None:
                    keypoints.append(observed[f])
                    labels.append(label)
    if not keypoints:
        return np.zeros((0, 21, 3)), []
    return np.stack(keypoints), labels


def _library_for(artifacts: Path | str) -> LetterLibrary:
    path = art.default_path(artifacts, SCHEMA)
    if path.exists():
        return LetterLibrary.load(path)
    from colorglove.runtime.glove import Glove

    return letter_library(Glove.load(art.default_path(artifacts, "colorglove.glove")).skeleton)


# ---------------------------------------------------------------------------
# Signed words
# ---------------------------------------------------------------------------


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _polyline_at(points: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points (K, 2) of a polyline at arc-length fractions ``u`` (n,) -> (n, 2)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()
    return np.stack([np.interp(u, s, points[:, 0]), np.interp(u, s, points[:, 1])], axis=1)


def _j_path(n: int, scale: float) -> np.ndarray:
    """(n, 2) mm, image plane: the J of the little fingertip, from (0, 0)."""
    down, r = J_DOWN_MM * scale, J_HOOK_MM * scale
    a = np.linspace(0.0, 0.8 * math.pi, 24)
    pts = np.concatenate([np.stack([np.zeros(8), np.linspace(0, down, 8)], 1),
                          np.stack([r - r * np.cos(a), down + r * np.sin(a)], 1)[1:]])
    return _polyline_at(pts, _smoothstep(np.linspace(0, 1, n)))


def _z_path(n: int, scale: float) -> np.ndarray:
    """(n, 2) mm, image plane: the Z of the index fingertip as the camera sees it, from (0, 0)."""
    w, h = Z_SIZE_MM[0] * scale, Z_SIZE_MM[1] * scale
    pts = np.array([[0.0, 0.0], [-w, 0.0], [0.0, h], [-w, h]])
    # A slight ease at both ends only: a drawn Z keeps its pace through the corners.
    u = np.linspace(0, 1, n)
    u = 0.7 * u + 0.3 * _smoothstep(u)
    return _polyline_at(pts, u)


class _Timeline:
    """Per-frame finger configuration, relative orientation, twist and tip offset being built."""

    def __init__(self, fps: float):
        self.fps = fps
        self.fingers: list[np.ndarray] = []
        self.orient: list[np.ndarray] = []  # (3,) rotvec relative to palm-facing, hand frame
        self.twist: list[float] = []  # radians about the hand's +y
        self.offset: list[np.ndarray] = []  # (3,) mm, camera frame: tip displacement wanted
        self.tip: list[int] = []  # keypoint whose position the offset moves (-1: palm)

    def n(self, seconds: float) -> int:
        return max(1, int(round(seconds * self.fps)))

    def last(self) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, int]:
        return self.fingers[-1], self.orient[-1], self.twist[-1], self.offset[-1], self.tip[-1]

    def hold(self, frames: int, fingers=None, orient=None) -> None:
        f, o, tw, off, tip = self.last() if self.fingers else (fingers, orient, 0.0, np.zeros(3), -1)
        f = f if fingers is None else fingers
        o = o if orient is None else orient
        for _ in range(frames):
            self.fingers.append(np.asarray(f, dtype=np.float64))
            self.orient.append(np.asarray(o, dtype=np.float64))
            self.twist.append(tw)
            self.offset.append(off)
            self.tip.append(tip)

    def blend(self, frames: int, fingers, orient, *, offset=None, twist: float | None = 0.0) -> None:
        """Smoothstep from the current state to the given one over ``frames`` frames."""
        f0, o0, tw0, off0, tip = self.last()
        off1 = np.zeros(3) if offset is None else offset
        tw1 = tw0 if twist is None else twist
        for s in _smoothstep(np.arange(1, frames + 1) / frames):
            self.fingers.append((1 - s) * f0 + s * np.asarray(fingers))
            self.orient.append((1 - s) * o0 + s * np.asarray(orient))
            self.twist.append((1 - s) * tw0 + s * tw1)
            self.offset.append((1 - s) * off0 + s * off1)
            self.tip.append(tip)


def word_motion(
    word: str,
    fps: float,
    rng: np.random.Generator,
    rest_keypoints: np.ndarray,
    *,
    skeleton: Skeleton | None = None,
) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    """``word`` signed at a natural pace: (poses (T, 26), letter_spans).

    poses: float64 in the ``colorglove.runtime.hand`` layout, camera frame, palm centre
    about ``PALM_CENTRE_MM``.  letter_spans: (letter, start_frame,
    end_frame) inclusive: the hold of a static letter, the trace of J and Z.
    rest_keypoints: (21, 3) mm of the hand (``glove.rest_keypoints``);
    ``skeleton`` (default: those keypoints with the default joint axes) is
    used to place the tracing fingertip of J and Z.
    """
    word = str(word).upper()
    if not word or any(c not in lib.ASL_LETTERS for c in word):
        raise InputError(f"word must be letters A-Z, got {word!r}")
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    rest_kp = np.asarray(rest_keypoints, dtype=np.float64)
    sk = skeleton or Skeleton(rest_kp, default_skeleton().axes)
    tl = _Timeline(fps)
    rest = lib.GESTURES["rest"]
    tl.hold(tl.n(REST_S), fingers=rest, orient=np.zeros(3))
    spans: list[tuple[str, int, int]] = []
    prev = None
    base = np.zeros(3)  # mm: where the slides of doubled letters have moved the hand (it stays there)
    for letter in word:
        shape, orient = lib.ASL_LETTERS[letter], lib.ASL_ORIENTATION[letter]
        if letter in lib.MOTION_LETTERS:
            tip = int(MOTION_TIP[letter])
            repeat = prev == letter
            if repeat and letter == "Z":
                # Back to where the first Z started (the offset decays to zero), shape kept.
                tl.blend(tl.n(Z_RETURN_S), shape, orient, offset=base)
            elif not repeat:
                tl.blend(tl.n(rng.uniform(*TRANSITION_S)), shape, orient, offset=base)
            else:  # JJ: relax between
                tl.blend(tl.n(0.2), RELAX_DEPTH * rest + (1 - RELAX_DEPTH) * shape, orient, offset=base)
                tl.blend(tl.n(0.2), shape, orient, offset=base)
            start = len(tl.fingers)
            tl.hold(tl.n(MOTION_PRE_S))
            scale = rng.uniform(0.85, 1.15)
            m = tl.n(J_TRACE_S if letter == "J" else Z_TRACE_S)
            path = _j_path(m, scale) if letter == "J" else _z_path(m, scale)
            for k in range(m):
                tl.fingers.append(np.asarray(shape, dtype=np.float64))
                tl.orient.append(np.asarray(orient, dtype=np.float64))
                tl.twist.append(-math.radians(J_TWIST_DEG) * (k / max(1, m - 1)) if letter == "J" else 0.0)
                tl.offset.append(base + np.array([path[k, 0], path[k, 1], 0.0]))
                tl.tip.append(tip)
            spans.append((letter, start, len(tl.fingers) - 1))
            tl.hold(tl.n(MOTION_POST_S))
        else:
            if prev == letter:
                if rng.uniform() < RELAX_PROBABILITY:
                    relaxed = RELAX_DEPTH * rest + (1 - RELAX_DEPTH) * np.asarray(shape)
                    tl.blend(tl.n(RELAX_S), relaxed, orient, offset=base, twist=None)
                    tl.blend(tl.n(RELAX_S), shape, orient, offset=base, twist=None)
                else:
                    tl.tip[-1] = -1
                    base = base + np.array([-SLIDE_MM, rng.uniform(-5.0, 5.0), 0.0])
                    tl.blend(tl.n(SLIDE_S), shape, orient, offset=base, twist=None)
            else:
                # The displacement of a J or Z trace decays during the transition.
                tl.blend(tl.n(rng.uniform(*TRANSITION_S)), shape, orient, offset=base)
            start = len(tl.fingers)
            tl.hold(tl.n(rng.uniform(*HOLD_S)))
            spans.append((letter, start, len(tl.fingers) - 1))
        prev = letter
    tl.blend(tl.n(REST_S), rest, np.zeros(3), offset=base)
    tl.hold(tl.n(REST_S))

    n = len(tl.fingers)
    centres, wobble = global_trajectory(n, fps, rng, amount=DRIFT_AMOUNT, spin=WOBBLE_SPIN)
    centres = centres - centres.mean(axis=0) + np.asarray(PALM_CENTRE_MM)
    wobble_rel = lib.PALM_FACING_CAMERA.T[None] @ wobble  # (n, 3, 3): small, hand frame
    base_rot = lib.PALM_FACING_CAMERA[None] @ rotvec_to_matrix(np.stack(tl.orient)) @ wobble_rel
    tw = np.stack(tl.twist)
    twist = rotvec_to_matrix(np.stack([np.zeros(n), tw, np.zeros(n)], axis=1))
    fingers = np.stack(tl.fingers)
    q_plain = assemble(fingers, centres, base_rot, rest_kp)
    q = assemble(fingers, centres, base_rot @ twist, rest_kp)
    # Translate so that the tracing fingertip sits where the untwisted hand's would, plus the offset.
    tips = np.array(tl.tip)
    kp_plain = forward_kinematics(q_plain, sk)
    kp_twist = forward_kinematics(q, sk)
    idx = np.where(tips >= 0, tips, 0)
    shift = kp_plain[np.arange(n), idx] - kp_twist[np.arange(n), idx]
    q[:, 0:3] += shift + np.stack(tl.offset)
    return q, spans


def training_words(n_repeats: int, rng: np.random.Generator, *, length: int = 5) -> list[str]:
    """Letter strings the recognizer learns the tracker's letter shapes from: every letter
    ``n_repeats`` times in a seeded random order, cut into strings of ``length`` letters
    (no letter twice in a row, so every hold is a fresh arrival).  They are not words on
    purpose: the benchmark's words are never seen in training."""
    letters = [chr(ord("A") + i) for i in range(26)] * int(n_repeats)
    order = list(rng.permutation(letters))
    for i in range(1, len(order)):  # break up doubled letters by swapping with a later one
        if order[i] == order[i - 1]:
            for j in range(i + 1, len(order)):
                if order[j] != order[i - 1] and (j + 1 >= len(order) or order[j + 1] != order[i]):
                    order[i], order[j] = order[j], order[i]
                    break
    return ["".join(order[i:i + length]) for i in range(0, len(order), length)]


def tracked_stamp(artifacts: Path | str, clip: Path | str, tracker) -> Stamp:
    """The stamp of a clip's tracked keypoints: the tracker's settings, the content hashes of
    the artifacts it loaded and of the clip (its own stamp), and the tracking code."""
    inputs = {name: art.read_content_hash(art.default_path(artifacts, schema))
              for name, schema in _TRACKER_INPUTS.items() if art.default_path(artifacts, schema).exists()}
    clip_stamp = read_stamp(clip)
    inputs["clip"] = clip_stamp.key() if clip_stamp is not None else ""
    return Stamp(depends={"tracker": tracker.settings.to_dict()}, inputs=inputs, code=code_hash(*TRACKING_MODULES))


def save_poses(path: Path, poses: np.ndarray) -> None:
    """Write a clip's pose file ``path`` (.npy) only when its poses changed, and then by replacing
    the file, never writing into it: an artifacts folder copied with hard links (``cp -al``)
    must not write through to the original's files."""
    if path.exists():
        try:
            old = np.load(path)
        except (OSError, ValueError):  # a truncated file from an older, interrupted write: rewritten
            old = None
        if old is not None and old.shape == np.shape(poses) and np.array_equal(old, poses):
            return
    tmp = path.with_name(path.stem + ".partial.npy")
    np.save(tmp, poses)
    os.replace(tmp, path)


def _track_word(cfg, artifacts, out_dir, word, background, poses, tracker, overwrite, seed_name=None) -> list:
    """Render (``colorglove.pipeline.stages.synth``) and track one signed word; returns per frame the tracked
    keypoints (21, 3) mm or None.  The tracked keypoints are kept in the clip folder
    (``tracked.npz``, with their ``tracked_stamp``) and reused while that stamp is unchanged."""
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.video import open_source

    clips = out_dir / "clips"
    clips.mkdir(parents=True, exist_ok=True)
    npy = clips / f"{word.lower()}.npy"
    save_poses(npy, poses)
    clip = synth.run(cfg, artifacts, clips / f"{word.lower()}-{background}", background=background,
                     poses_file=npy, seed_name=seed_name, overwrite=overwrite)
    cache = clip / "tracked.npz"
    stamp = tracked_stamp(artifacts, clip, tracker)
    if cache.exists() and not overwrite:
        with np.load(cache) as z:
            if "stamp" in z and Stamp.parse(str(z["stamp"])) == stamp:  # an older format parses to None
                return [kp if ok else None for kp, ok in zip(z["keypoints_mm"], z["found"], strict=True)]
    tracker.reset()
    results = [tracker.process(frame) for _, _, frame in open_source(str(clip / "video.avi"))]
    found = np.array([r.found for r in results])
    kps = np.stack([r.keypoints_mm if r.found else np.full((21, 3), np.nan) for r in results])
    tmp = cache.with_name("tracked.partial.npz")
    np.savez(tmp, keypoints_mm=kps, found=found, stamp=np.array(stamp.to_json()))
    os.replace(tmp, cache)
    return [kp if ok else None for kp, ok in zip(kps, found, strict=True)]
