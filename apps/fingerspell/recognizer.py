"""American Sign Language finger spelling from tracked hand poses (docs/method.md section 9, issue 9).

The paper's recognizer matches each frame's hand against one labelled pose
per letter and registers a letter when it wins the majority of ten frames.
It failed on J and Z (they are motions) and on E, M, N, S, T (the thumb).
This module keeps the majority vote and adds what those letters need:

* ``LetterLibrary``: one reference hand shape per letter, compared through a
  descriptor that ignores global rotation, translation and hand size: the
  15 non-palm keypoints expressed in the hand frame estimated from the palm
  keypoints (``colorglove.runtime.hand.hand_frames``), scaled to the library hand's palm
  size, plus the thumb tip relative to each finger's PIP joint (weighted up:
  that is what tells A, S, T, E, M and N apart) and the index-middle,
  middle-ring and ring-little tip offsets (U / V / R).  Letters whose shapes
  coincide (G/Q, K/P, H/U: the same hand turned) form a *twin group* and are
  told apart by the hand's orientation in the camera frame, nearest to each
  letter's signing orientation.  J has the shape of I and Z the shape of a
  pointing index: those two are recognized only by their motion.
* Tracked exemplars: the build signs training strings (seeded apart from
  the benchmark's words), renders and tracks them, and adds the tracked hands
  of every letter hold to the library (``LetterLibrary.with_exemplars``): a
  letter's distance is the smallest over its canonical shape and its
  exemplars, so the tracker's consistent errors (an O that comes out looking
  like an E) are learned rather than fought.
* ``FingerSpeller``: the streaming recognizer.  Per frame the best letter is a
  *vote* when it is close (``accept_mm``) and clearly closer than the best
  other shape (``margin_fraction``); a letter registers when it holds
  ``votes`` of the last ``window`` frames; the same letter held registers
  once; it registers again only after the hand leaves it (its votes drop to
  ``release_votes``) or slides/bounces (the ASL way of signing a doubled
  letter: the palm moves by more than ``slide_mm`` within ``slide_frames``
  and comes to rest).  J is the I shape whose little fingertip traces a J
  (down, then hooking towards the thumb side), Z the pointing shape whose
  index tip traces a Z; both are found by matching the fingertip's image-
  plane trajectory over the last 0.3-1.6 s against a template.  I is only
  registered once a J is ruled out (the I shape was left, or held still
  longer than a J takes), so a J never first prints an I.
* ``transcribe``: a whole sequence at once; ``fingerspell_source``: a camera,
  video or image folder through the tracker, printing letters as they register.

Where the library comes from: ``letters.h5`` (schema ``colorglove.letters``)
in the artifacts folder, written by ``colorglove.apps.fingerspell.build.
write_letter_library`` from ``colorglove.pipeline.authoring.pose_library.ASL_LETTERS`` and the
glove's skeleton.  This module never imports ``pipeline``; tests and the
benchmark may also build a library in memory with ``LetterLibrary.from_poses``.

Frames and units: keypoints ``(21, 3)`` mm in the camera frame (OpenCV: x
right, y down, z forward); poses ``(26,)`` in the ``colorglove.runtime.hand`` layout;
times in seconds.  Trajectories are compared in the image plane: a point
``(x, y, z)`` becomes ``(x / z, y / z) * z_window`` with ``z_window`` the
window's median depth, so that depth jitter does not bend the traced shape.
"""

from __future__ import annotations

import sys
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from colorglove.apps.fingerspell.letter_model import LetterModel
from colorglove.runtime import artifacts as art
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import (
    N_DOF,
    N_FINGER_DOF,
    N_KEYPOINTS,
    Keypoint,
    Skeleton,
    finger_joints,
    forward_kinematics,
    hand_frames,
    rotvec_to_matrix,
)

SCHEMA = "colorglove.letters"

# ---------------------------------------------------------------------------
# Constants (units in the comments)
# ---------------------------------------------------------------------------

#: Descriptor terms: (keypoint, reference keypoint or None, weight).  A term is the
#: keypoint's hand-frame position (mm at the library's palm size), relative to the
#: reference keypoint when one is given.  Weights are dimensionless; the distance is
#: the weighted RMS of the terms, so it stays in millimetres.
_K = Keypoint
DESCRIPTOR_TERMS: tuple[tuple[int, int | None, float], ...] = (
    (_K.THUMB_MCP, None, 1.0),
    (_K.THUMB_IP, None, 1.5),
    (_K.THUMB_TIP, None, 3.0),
    *((k, None, 1.0) for k in (_K.INDEX_PIP, _K.INDEX_DIP, _K.MIDDLE_PIP, _K.MIDDLE_DIP,
                               _K.RING_PIP, _K.RING_DIP, _K.LITTLE_PIP, _K.LITTLE_DIP)),
    *((k, None, 1.5) for k in (_K.INDEX_TIP, _K.MIDDLE_TIP, _K.RING_TIP, _K.LITTLE_TIP)),
    # The thumb tip against the fingers it tucks under or lies across (A S T E M N).
    *((_K.THUMB_TIP, k, 3.0) for k in (_K.INDEX_PIP, _K.MIDDLE_PIP, _K.RING_PIP, _K.LITTLE_PIP)),
    # Spread and crossing of neighbouring fingertips (U V R W).
    (_K.INDEX_TIP, _K.MIDDLE_TIP, 2.0),
    (_K.MIDDLE_TIP, _K.RING_TIP, 1.0),
    (_K.RING_TIP, _K.LITTLE_TIP, 1.0),
)
#: Keypoints whose mean distance to the wrist is the hand size used for normalization.
_SIZE_KEYPOINTS = (_K.INDEX_MCP, _K.MIDDLE_MCP, _K.RING_MCP, _K.LITTLE_MCP)
#: Library letters closer than this, mm (descriptor distance), are shape twins.
TWIN_MM = 6.0

#: A frame votes for its best letter when the distance is at most this, mm ...
#: (ACCEPT_MM and MARGIN_FRACTION were chosen by two-fold cross-validation on the build's
#: tracked training strings, never on the benchmark's words, as the most permissive pair
#: under which a pose half-way between two letters still votes for neither.)
ACCEPT_MM = 30.0
#: ... and the best other shape is farther by at least this fraction of it ...
MARGIN_FRACTION = 0.35
#: ... and by at least this much, mm.
MIN_MARGIN_MM = 2.0
#: Frames whose hand-frame shapes are averaged before a frame votes (tracker jitter).
SHAPE_SMOOTH_FRAMES = 3
#: Frames of the vote (the paper: ten).
VOTE_WINDOW = 10
#: Votes of the window a letter needs to register (a majority of ten).
VOTE_MAJORITY = 6
#: A registered letter is released (can register again) when its votes in the window drop to this.
RELEASE_VOTES = 4

#: Doubled letters by a slide or bounce: the palm moves at least this far, mm (image plane) ...
SLIDE_MM = 18.0
#: ... within this many frames ...
SLIDE_FRAMES = 6
#: ... and then rests: it moves less than this, mm, over STILL_FRAMES frames.
STILL_MM = 8.0
STILL_FRAMES = 3
#: Frames of the moving average of the palm position the slide detector looks at.
_PALM_SMOOTH = 3

#: Motion letters: the fingertip that traces the letter, the fewest / most frames of a
#: trace at 30 fps, the shortest traced path, mm, and the largest RMS template mismatch as
#: a fraction of the path length.
MOTION_TIP = {"J": _K.LITTLE_TIP, "Z": _K.INDEX_TIP}
#: Seconds without a letter held (after a word's last letter released, or out of view) that end a word.
#: Between two letters of a word the hand is moving for well under half a second.
PAUSE_S = 1.0
MOTION_MIN_S = 0.3
MOTION_MAX_S = 1.6
MOTION_MIN_PATH_MM = {"J": 45.0, "Z": 90.0}
MOTION_MAX_MISMATCH = 0.085
#: Rotations of the template tried, degrees: the hand is never held quite square to the camera.
MOTION_ROTATIONS_DEG = (-24.0, -12.0, 0.0, 12.0, 24.0)
#: Fraction of a trace's frames whose nearest shape (within ACCEPT_MM, clear or not: a
#: moving hand is tracked less sharply than a held one) is the motion letter's start shape.
MOTION_SHAPE_FRACTION = 0.6
#: Points of the arc-length resampling of traces and templates.
_TRACE_POINTS = 32
#: Frames of the moving average that smooths a trace before resampling (tracker jitter).
_TRACE_SMOOTH = 3

#: Templates, image plane of the camera (x right, y down), for a right hand seen by a camera
#: facing the signer.  J: the little finger strokes down, then hooks towards the thumb side
#: (image right) and up a little.  Z: the signer writes Z from the signer's viewpoint, which
#: the camera sees mirrored: a stroke to image left, a diagonal down to image right, a stroke
#: to image left.  Arbitrary units: traces are compared after scaling to unit path length.
MOTION_TEMPLATES: dict[str, np.ndarray] = {
    "J": np.concatenate([
        np.stack([np.zeros(12), np.linspace(0.0, 50.0, 12)], 1),
        np.stack([18.0 - 18.0 * np.cos(np.linspace(0.0, 0.8 * np.pi, 14)),
                  50.0 + 18.0 * np.sin(np.linspace(0.0, 0.8 * np.pi, 14))], 1),
    ]),
    "Z": np.array([[0.0, 0.0], [-60.0, 0.0], [0.0, 55.0], [-60.0, 55.0]]),
}


#: With a learnt model, this many frames in a row not voting for the held letter release it
#: (a relaxation between doubled letters takes 2 x 0.2 s, of which 3-5 frames leave the letter).
MODEL_RELEASE_RUN = 3
#: With a learnt model, a frame's most probable class at least this likely counts as the start
#: shape of a motion letter (J, Z) when it is one.
MODEL_NEAREST_PROBABILITY = 0.3


def is_letter(label: str) -> bool:
    """True for a letter label (one character A-Z); the library may also hold non-letter
    shapes (e.g. ``"rest"``, the relaxed hand) that absorb the votes of hands between letters."""
    return len(label) == 1 and "A" <= label <= "Z"


def _frames(seconds: float, fps: float) -> int:
    return max(2, int(round(seconds * fps)))


# ---------------------------------------------------------------------------
# Descriptor
# ---------------------------------------------------------------------------


def _as_keypoints(keypoints: np.ndarray) -> tuple[np.ndarray, bool]:
    kp = np.asarray(keypoints, dtype=np.float64)
    single = kp.ndim == 2
    if single:
        kp = kp[None]
    if kp.ndim != 3 or kp.shape[1:] != (N_KEYPOINTS, 3):
        raise InputError(f"keypoints must be (21, 3) or (T, 21, 3) mm, got shape {np.shape(keypoints)}")
    if not np.all(np.isfinite(kp)):
        raise InputError("keypoints hold NaN or infinite values")
    return kp, single


def hand_local_keypoints(keypoints: np.ndarray, size_mm: float | None = None) -> np.ndarray:
    """Keypoints ``(T, 21, 3)`` mm, any frame -> the same in the hand frame of their palm.

    The hand frame is ``colorglove.runtime.hand.hand_frames``' (origin at the wrist, +y to
    the middle MCP, +x to the index side).  With ``size_mm`` the result is
    scaled so that the mean wrist-to-MCP distance equals it.
    """
    return _local_and_rotations(keypoints, size_mm)[0]


def _local_and_rotations(keypoints: np.ndarray, size_mm: float | None) -> tuple[np.ndarray, np.ndarray]:
    """``hand_local_keypoints`` and the hand-to-camera rotations ``(T, 3, 3)`` of the same palm
    frames (matching needs both; the frames are estimated once)."""
    kp, _ = _as_keypoints(keypoints)
    T = hand_frames(kp)
    local = np.einsum("tji,tkj->tki", T[:, :3, :3], kp - T[:, None, :3, 3])
    if size_mm is not None:
        size = np.linalg.norm(local[:, list(_SIZE_KEYPOINTS)], axis=-1).mean(axis=1)
        local = local * (size_mm / np.maximum(size, 1e-6))[:, None, None]
    return local, T[:, :3, :3]


def _descriptor(local: np.ndarray) -> np.ndarray:
    """Hand-frame keypoints (T, 21, 3) -> weighted descriptors (T, 3 * n_terms); distances are
    Euclidean distances of these divided by sqrt(sum of weights)."""
    cols = []
    for k, ref, w in DESCRIPTOR_TERMS:
        v = local[:, k] - (local[:, ref] if ref is not None else 0.0)
        cols.append(v * np.sqrt(w))
    return np.concatenate(cols, axis=1)


_WEIGHT_SUM = float(sum(w for _, _, w in DESCRIPTOR_TERMS))


class LetterMatch(NamedTuple):
    """The nearest letter of one hand: ``letter``; ``distance`` mm (descriptor RMS);
    ``margin`` mm: how much farther the best letter of another shape is."""

    letter: str
    distance: float
    margin: float


# ---------------------------------------------------------------------------
# Library
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LetterLibrary:
    """One reference hand per letter.

    letters: (N,) labels: one character A-Z for a letter; longer names are non-letter shapes
    (the relaxed hand between letters) whose votes count as no letter.  keypoints: (N, 21, 3) float64 mm,
    hand frame (``finger_joints`` of the letter's finger configuration).
    rotations: (N, 3, 3) hand-to-camera rotation of the letter as signed
    (twins are told apart by it).  motion: (N,) bool, letters recognized by
    their motion (J, Z); their keypoints are the start shape.  skeleton: the
    hand the keypoints were made with, used to turn poses into keypoints.
    exemplars: (M, 21, 3) float64 mm, hand frame at the library's size
    (``hand_local_keypoints(kp, size_mm)``): tracked hands known to show letter
    ``letters[exemplar_of[m]]``.  A letter's distance is the smallest over its
    canonical shape and its exemplars, so the recognizer knows how the tracker
    renders each letter (its consistent errors: a tracked O that looks like an
    E to the canonical shapes is still nearest the tracked O's).  Twin groups
    are defined by the canonical shapes alone.
    """

    letters: tuple[str, ...]
    keypoints: np.ndarray
    rotations: np.ndarray
    motion: np.ndarray
    skeleton: Skeleton
    exemplars: np.ndarray | None = None
    exemplar_of: np.ndarray | None = None
    size_mm: float = field(init=False)
    descriptors: np.ndarray = field(init=False, repr=False)
    exemplar_descriptors: np.ndarray = field(init=False, repr=False)
    _exemplar_runs: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)
    group: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        letters = tuple(str(x) for x in self.letters)
        n = len(letters)
        kp = np.asarray(self.keypoints, dtype=np.float64)
        rot = np.asarray(self.rotations, dtype=np.float64)
        mot = np.asarray(self.motion, dtype=bool)
        if n == 0 or len(set(letters)) != n:
            raise InputError(f"letters must be distinct and not empty, got {letters!r}")
        if kp.shape != (n, N_KEYPOINTS, 3) or rot.shape != (n, 3, 3) or mot.shape != (n,):
            raise InputError(
                f"expected keypoints ({n}, 21, 3), rotations ({n}, 3, 3) and motion ({n},), "
                f"got {kp.shape}, {rot.shape} and {mot.shape}"
            )
        object.__setattr__(self, "letters", letters)
        object.__setattr__(self, "keypoints", kp)
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "motion", mot)
        size = float(np.linalg.norm(kp[:, list(_SIZE_KEYPOINTS)], axis=-1).mean())
        object.__setattr__(self, "size_mm", size)
        desc = _descriptor(hand_local_keypoints(kp, size))
        object.__setattr__(self, "descriptors", desc)
        ex = np.zeros((0, N_KEYPOINTS, 3)) if self.exemplars is None else np.asarray(self.exemplars, dtype=np.float64)
        of = np.zeros(0, dtype=np.int64) if self.exemplar_of is None else np.asarray(self.exemplar_of, dtype=np.int64)
        if ex.ndim != 3 or ex.shape[1:] != (N_KEYPOINTS, 3) or of.shape != (len(ex),):
            raise InputError(f"exemplars must be (M, 21, 3) mm with exemplar_of (M,), got {ex.shape} and {of.shape}")
        if of.size and (of.min() < 0 or of.max() >= n):
            raise InputError(f"exemplar_of must index the {n} letters, got values in [{of.min()}, {of.max()}]")
        if not np.all(np.isfinite(ex)):
            raise InputError("exemplars hold NaN or infinite values")
        # Kept sorted by letter (stable): the nearest exemplar of every letter is then one
        # np.minimum.reduceat over contiguous runs, not a mask per letter per frame.
        order = np.argsort(of, kind="stable")
        ex, of = ex[order], of[order]
        starts = np.flatnonzero(np.r_[True, of[1:] != of[:-1]]) if of.size else np.zeros(0, dtype=np.int64)
        object.__setattr__(self, "exemplars", ex)
        object.__setattr__(self, "exemplar_of", of)
        object.__setattr__(self, "_exemplar_runs", (starts, of[starts]))
        object.__setattr__(self, "exemplar_descriptors", _descriptor(ex) if len(ex) else np.zeros((0, desc.shape[1])))
        # Twin groups: connected components of "closer than TWIN_MM".
        d = self._pairwise(desc, desc)
        group = np.arange(n)
        for i in range(n):
            for j in range(i + 1, n):
                if d[i, j] < TWIN_MM:
                    gi, gj = group[i], group[j]
                    group[group == gj] = gi
        object.__setattr__(self, "group", group)

    # -- construction -------------------------------------------------------
    @classmethod
    def from_poses(
        cls,
        letters: Sequence[str],
        finger_configs: np.ndarray,
        rotvecs: np.ndarray,
        skeleton: Skeleton,
        *,
        motion_letters: Iterable[str] = ("J", "Z"),
    ) -> LetterLibrary:
        """A library from finger configurations ``(N, 20)`` radians and signing rotations
        ``(N, 3)`` (axis-angle, hand to camera, radians)."""
        cf = np.asarray(finger_configs, dtype=np.float64)
        if cf.ndim != 2 or cf.shape[1] != N_FINGER_DOF:
            raise InputError(f"finger_configs must be (N, 20) radians, got shape {cf.shape}")
        motion = set(motion_letters)
        return cls(
            letters=tuple(letters), keypoints=finger_joints(cf, skeleton),
            rotations=rotvec_to_matrix(np.asarray(rotvecs, dtype=np.float64)),
            motion=np.array([x in motion for x in letters]), skeleton=skeleton,
        )

    @classmethod
    def load(cls, path: Path | str) -> LetterLibrary:
        """Read a ``colorglove.letters`` artifact (``letters.h5``)."""
        with art.open_artifact(path, SCHEMA) as a:
            return cls(
                letters=tuple(str(x) for x in a["letters"]), keypoints=a["keypoints"],
                rotations=a["rotations"], motion=a["motion"],
                skeleton=Skeleton(a["skeleton/rest_keypoints"], a["skeleton/axes"]),
                exemplars=a["exemplars"], exemplar_of=a["exemplar_of"],
            )

    def with_exemplars(self, keypoints: np.ndarray, labels: Sequence[str]) -> LetterLibrary:
        """This library plus tracked exemplars: keypoints ``(M, 21, 3)`` mm in any frame
        (camera frame as tracked) showing ``labels[m]``; added to the exemplars already held."""
        kp, _ = _as_keypoints(keypoints)
        labels = list(labels)
        if len(labels) != len(kp):
            raise InputError(f"{len(kp)} exemplar hands but {len(labels)} labels")
        unknown = sorted(set(labels) - set(self.letters))
        if unknown:
            raise InputError(f"exemplar labels {unknown} are not letters of the library")
        local = hand_local_keypoints(kp, self.size_mm) if len(kp) else np.zeros((0, N_KEYPOINTS, 3))
        of = np.array([self.letters.index(x) for x in labels], dtype=np.int64)
        return LetterLibrary(
            letters=self.letters, keypoints=self.keypoints, rotations=self.rotations, motion=self.motion,
            skeleton=self.skeleton, exemplars=np.concatenate([self.exemplars, local]),
            exemplar_of=np.concatenate([self.exemplar_of, of]),
        )

    @classmethod
    def from_artifacts(cls, folder: Path | str) -> LetterLibrary:
        """The library of an artifacts folder (``letters.h5``)."""
        return cls.load(art.default_path(folder, SCHEMA))

    def datasets(self) -> dict[str, Any]:
        """What ``letters.h5`` stores (for ``colorglove.runtime.artifacts.write_artifact``)."""
        return {
            "letters": np.array(self.letters),
            "keypoints": self.keypoints,
            "rotations": self.rotations,
            "motion": self.motion,
            "skeleton": {"rest_keypoints": self.skeleton.rest_keypoints, "axes": self.skeleton.axes},
            "exemplars": self.exemplars,
            "exemplar_of": self.exemplar_of,
        }

    def _letter_distances(self, desc: np.ndarray) -> np.ndarray:
        """Descriptors (T, D) -> (T, N) mm: to each letter's canonical shape or its nearest exemplar."""
        d = self._pairwise(desc, self.descriptors)
        if len(self.exemplar_descriptors):
            starts, letters = self._exemplar_runs
            nearest = np.minimum.reduceat(self._pairwise(desc, self.exemplar_descriptors), starts, axis=1)
            d[:, letters] = np.minimum(d[:, letters], nearest)
        return d

    # -- matching -----------------------------------------------------------
    @staticmethod
    def _pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
        return np.sqrt(d2 / _WEIGHT_SUM)

    def keypoints_of(self, observation: np.ndarray) -> np.ndarray:
        """A pose ``(26,)`` / ``(T, 26)`` or keypoints ``(21, 3)`` / ``(T, 21, 3)`` -> keypoints (T, 21, 3) mm."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1:] == (N_DOF,) and obs.ndim in (1, 2):
            if not np.all(np.isfinite(obs)):
                raise InputError("pose holds NaN or infinite values")
            return forward_kinematics(np.atleast_2d(obs), self.skeleton)
        kp, _ = _as_keypoints(obs)
        return kp

    def shape_distances(self, observation: np.ndarray) -> np.ndarray:
        """Descriptor distances ``(T, N)`` mm from observations to every letter."""
        kp = self.keypoints_of(observation)
        return self._letter_distances(_descriptor(hand_local_keypoints(kp, self.size_mm)))

    def match(self, observation: np.ndarray) -> LetterMatch:
        """The nearest letter of one pose ``(26,)`` or keypoints ``(21, 3)`` mm, camera frame.

        Among twins (same shape) the letter whose signing orientation is
        nearest wins; static twins are preferred over motion letters (the I
        shape is I, not J).  ``margin`` is measured to the nearest letter of a
        different shape.
        """
        return self.match_many(observation)[0]

    def match_many(self, observation: np.ndarray) -> list[LetterMatch]:
        """``match`` for a batch: poses (T, 26) or keypoints (T, 21, 3)."""
        kp = self.keypoints_of(observation)
        return self.match_local(*_local_and_rotations(kp, self.size_mm))

    def match_local(self, local: np.ndarray, rotations: np.ndarray) -> list[LetterMatch]:
        """``match`` of hand-frame keypoints ``(T, 21, 3)`` at the library's size
        (``hand_local_keypoints(kp, library.size_mm)``) and hand-to-camera rotations ``(T, 3, 3)``."""
        d = self._letter_distances(_descriptor(np.asarray(local, dtype=np.float64)))
        R = np.asarray(rotations, dtype=np.float64)
        out = []
        for t in range(len(d)):
            i = int(np.argmin(d[t]))
            others = d[t][self.group != self.group[i]]
            margin = float(others.min() - d[t, i]) if others.size else float("inf")
            twins = np.flatnonzero(self.group == self.group[i])
            static = twins[~self.motion[twins]]
            pool = static if static.size else twins
            if pool.size > 1:
                # Geodesic angle between the observed and each letter's signing orientation.
                cosang = (np.einsum("kij,ij->k", self.rotations[pool], R[t]) - 1.0) / 2.0
                i = int(pool[np.argmax(cosang)])
            else:
                i = int(pool[0])
            out.append(LetterMatch(self.letters[i], float(d[t, i]), margin))
        return out


# ---------------------------------------------------------------------------
# Trajectories
# ---------------------------------------------------------------------------


def _resample(points: np.ndarray, n: int = _TRACE_POINTS) -> tuple[np.ndarray, float]:
    """Polyline (M, 2) -> (n, 2) points equally spaced along it, start at 0, unit path length;
    and the path length."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(s[-1])
    if length <= 1e-9:
        return np.zeros((n, 2)), 0.0
    u = np.linspace(0.0, length, n)
    res = np.stack([np.interp(u, s, points[:, 0]), np.interp(u, s, points[:, 1])], axis=1)
    return (res - res[0]) / length, length


_TEMPLATES_RESAMPLED = {k: _resample(v)[0] for k, v in MOTION_TEMPLATES.items()}


def trace_mismatch(points: np.ndarray, letter: str, template: np.ndarray | None = None) -> tuple[float, float]:
    """(RMS mismatch as a fraction of the path length, path length) of a traced path
    ``(M, 2)`` mm (image plane) against the template of ``letter`` (or ``template``, (32, 2)
    resampled to unit length from 0, e.g. a learnt one), best over the template rotations
    of ``MOTION_ROTATIONS_DEG``."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) >= _TRACE_SMOOTH:
        k = np.ones(_TRACE_SMOOTH) / _TRACE_SMOOTH
        pts = np.stack([np.convolve(pts[:, 0], k, "valid"), np.convolve(pts[:, 1], k, "valid")], 1)
    res, length = _resample(pts)
    if length == 0.0:
        return float("inf"), 0.0
    tpl = _TEMPLATES_RESAMPLED[letter] if template is None else np.asarray(template, dtype=np.float64)
    best = float("inf")
    for a in np.deg2rad(MOTION_ROTATIONS_DEG):
        c, s = np.cos(a), np.sin(a)
        rot = tpl @ np.array([[c, s], [-s, c]])
        best = min(best, float(np.sqrt(((res - rot) ** 2).sum(1).mean())))
    return best, length


def _image_plane(points: np.ndarray) -> np.ndarray:
    """Camera-frame points (M, 3) mm -> image-plane points (M, 2) mm at the median depth."""
    z = np.maximum(points[:, 2], 1.0)
    return points[:, :2] / z[:, None] * float(np.median(z))


# ---------------------------------------------------------------------------
# Streaming recognizer
# ---------------------------------------------------------------------------


@dataclass
class LetterEvent:
    """One registered letter: ``letter``; ``start_s``/``end_s`` seconds and ``start_frame``/
    ``end_frame`` (inclusive) of the frames it was held (or traced); ``how``: "hold",
    "repeat" (a doubled letter after a slide) or "motion" (J, Z).  ``end_s`` grows while the
    letter is still held after it registered."""

    letter: str
    start_s: float
    end_s: float
    start_frame: int
    end_frame: int
    how: str = "hold"


@dataclass
class _Frame:
    index: int
    time_s: float
    label: str | None  # the frame's vote (None: no hand, or no confident letter)
    nearest: str | None  # the nearest shape within accept_mm, clear or not (what motion traces look at)
    palm: np.ndarray | None  # (3,) mm camera frame: mean of wrist and MCPs
    tips: dict[str, np.ndarray]  # motion letter -> (3,) mm camera frame of its tracing fingertip


class FingerSpeller:
    """Streaming finger-spelling recognizer (see the module notes).

        speller = FingerSpeller(library, fps=30)
        for i, t, result in ...:
            for event in speller.update(i, t, result):
                print(event.letter, end="")
        speller.finish()
        speller.text, speller.events
    """

    def __init__(
        self,
        library: LetterLibrary,
        *,
        fps: float = 30.0,
        window: int = VOTE_WINDOW,
        votes: int = VOTE_MAJORITY,
        release_votes: int = RELEASE_VOTES,
        accept_mm: float = ACCEPT_MM,
        margin_fraction: float = MARGIN_FRACTION,
        min_margin_mm: float = MIN_MARGIN_MM,
        slide_mm: float = SLIDE_MM,
        smooth: int = SHAPE_SMOOTH_FRAMES,
        model: LetterModel | None = None,
    ):
        if not isinstance(library, LetterLibrary):
            raise InputError(f"library must be a LetterLibrary, got {type(library).__name__}")
        if not (0 < release_votes < votes <= window):
            raise InputError(f"need 0 < release_votes < votes <= window, got {release_votes}, {votes}, {window}")
        if not fps > 0:
            raise InputError(f"fps must be positive, got {fps!r}")
        if model is not None and not isinstance(model, LetterModel):
            raise InputError(f"model must be a LetterModel, got {type(model).__name__}")
        self.library = library
        self.model = model
        self.fps = float(fps)
        self.window = int(window)
        self.votes = int(votes)
        self.release_votes = int(release_votes)
        self.accept_mm = float(accept_mm)
        self.margin_fraction = float(margin_fraction)
        self.min_margin_mm = float(min_margin_mm)
        self.slide_mm = float(slide_mm)
        if int(smooth) < 1:
            raise InputError(f"smooth must be at least 1 frame, got {smooth!r}")
        self.smooth = int(smooth)
        self._motion = [x for x in library.letters if x in MOTION_TEMPLATES and library.motion[library.letters.index(x)]]
        # Static labels that are a motion letter's start shape: a vote for them counts for the trace.
        self._start_labels: dict[str, set[str]] = {}
        for m in self._motion:
            g = library.group[library.letters.index(m)]
            self._start_labels[m] = {library.letters[i] for i in np.flatnonzero(library.group == g)}
        # Static letters that must wait until their motion twin is ruled out (I for J).
        self._deferred = {x for m in self._motion for x in self._start_labels[m] if x != m}
        # The learnt model has a class for the hand of a motion letter (a J is an I turned):
        # its votes count for the static twin, which waits (deferred) until the motion is
        # ruled out, exactly as an I vote does.
        self._vote_alias = {}
        for m in self._motion:
            static = sorted(x for x in self._start_labels[m] if x != m and not self._is_motion_only(x))
            if len(static) == 1:
                self._vote_alias[m] = static[0]
        self._history: deque[_Frame] = deque(maxlen=_frames(MOTION_MAX_S, self.fps) + self.window)
        self.reset()

    # -- state --------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything (a new sequence)."""
        self.events: list[LetterEvent] = []
        self._history.clear()
        self._latched: str | None = None  # the letter held now (registered once)
        self._latched_event: LetterEvent | None = None
        self._slide_state = "wait_rest"  # doubled-letter detector: wait_rest, armed, moving
        self._pending: LetterEvent | None = None  # a deferred letter (I) waiting for J to be ruled out
        self._released_at: dict[str, int] = {}  # letter -> frame it was released by a run (model only)
        self._motion_after: dict[str, int] = {m: -1 for m in self._motion}  # traces start after this frame
        self._last_index = -1
        self._recent_local: deque[np.ndarray] = deque(maxlen=self.smooth)
        self._recent_prob: deque[np.ndarray] = deque(maxlen=self.smooth)

    @property
    def text(self) -> str:
        """The letters registered so far."""
        return "".join(e.letter for e in self.events)

    # -- per frame ----------------------------------------------------------
    def classify(self, keypoints: np.ndarray) -> tuple[str | None, LetterMatch]:
        """The vote of one hand ``(21, 3)`` mm, camera frame: its letter, or None when no letter is
        close and clear.  The shape compared is the mean hand-frame shape of this frame and the
        ``smooth - 1`` before it (when the hand was seen in all of them)."""
        kp = self.library.keypoints_of(keypoints)
        local, rotation = _local_and_rotations(kp, self.library.size_mm)
        local = local[0]
        self._recent_local.append(local)
        shape = np.mean(np.stack(self._recent_local), axis=0)
        m = self.library.match_local(shape[None], rotation)[0]
        ok = (is_letter(m.letter) and m.distance <= self.accept_mm and m.margin >= self.min_margin_mm
              and m.margin >= self.margin_fraction * m.distance)
        if self.model is not None:
            vote = self._classify_model(kp)
            # The authored shapes stay a source: a hand close to one and clear of the others
            # (the library's own test) votes for it; the learnt model reads every other hand
            # (real signers' letters are mostly 15-50 mm from the authored shapes).
            return (m.letter if ok else vote), m
        return (m.letter if ok else None), m

    def _classify_model(self, kp: np.ndarray) -> str | None:
        """The learnt model's vote: the most probable class of the mean probabilities of this frame
        and the ``smooth - 1`` before it, when it is a letter at least ``vote_probability`` likely."""
        self._recent_prob.append(self.model.probabilities(kp)[0])
        p = np.mean(np.stack(self._recent_prob), axis=0)
        best = int(np.argmax(p))
        label = self.model.classes[best]
        self._model_best = (label, float(p[best]))
        if not (is_letter(label) and p[best] >= self.model.vote_probability):
            return None
        return self._vote_alias.get(label, label)

    def update(self, frame_index: int, time_s: float, observation: Any) -> list[LetterEvent]:
        """Feed one frame; returns the letters that registered with it (usually none).

        observation: a ``TrackResult`` (its ``keypoints_mm``, or ``pose``;
        ``found=False`` is no hand), a pose ``(26,)``, keypoints ``(21, 3)`` mm
        camera frame, or None (no hand).
        """
        if frame_index <= self._last_index:
            raise InputError(f"frame indices must increase, got {frame_index} after {self._last_index}")
        self._last_index = int(frame_index)
        kp = self._keypoints(observation)
        if kp is None:
            self._recent_local.clear()
            self._recent_prob.clear()
            frame = _Frame(int(frame_index), float(time_s), None, None, None, {})
        else:
            label, match = self.classify(kp)
            nearest = match.letter if match.distance <= self.accept_mm else None
            if self.model is not None and self._model_best[1] >= MODEL_NEAREST_PROBABILITY:
                # A motion letter's start shape as the learnt model sees it (real J frames are
                # an I turned, far from the authored I).
                cand = self._model_best[0]
                if any(cand in s for s in self._start_labels.values()):
                    nearest = cand
            palm = kp[[_K.WRIST, _K.INDEX_MCP, _K.MIDDLE_MCP, _K.RING_MCP, _K.LITTLE_MCP]].mean(axis=0)
            frame = _Frame(int(frame_index), float(time_s), label, nearest, palm,
                           {m: kp[MOTION_TIP[m]] for m in self._motion})
        self._history.append(frame)
        new: list[LetterEvent] = []
        new += self._step_motion(frame)
        new += self._step_static(frame)
        self.events.extend(new)
        return new

    def finish(self) -> list[LetterEvent]:
        """End of the sequence: registers a deferred letter still waiting (I held at the end)."""
        new = []
        if self._pending is not None:
            new.append(self._pending)
            self._pending = None
        self.events.extend(new)
        return new

    def _keypoints(self, observation: Any) -> np.ndarray | None:
        if observation is None:
            return None
        if hasattr(observation, "found"):
            if not observation.found:
                return None
            kp = getattr(observation, "keypoints_mm", None)
            observation = kp if kp is not None else observation.pose
            if observation is None:
                return None
        return self.library.keypoints_of(observation)[0]

    def _window_labels(self) -> list[str | None]:
        return [f.label for f in list(self._history)[-self.window:]]

    def _step_static(self, frame: _Frame) -> list[LetterEvent]:
        window = list(self._history)[-self.window:]
        labels = [f.label for f in window]
        counts: dict[str, int] = {}
        for f in window:
            # A letter released by a run counts again only from the frames after its release.
            if f.label is not None and f.index > self._released_at.get(f.label, -1):
                counts[f.label] = counts.get(f.label, 0) + 1
        new: list[LetterEvent] = []
        # The held letter grows while the hand keeps it.
        for ev in (self._latched_event, self._pending):
            if ev is not None and frame.label == (self._latched if ev is self._latched_event else ev.letter):
                ev.end_s, ev.end_frame = frame.time_s, frame.index
        # Release: the hand left the letter.  The learnt model is confident about more of the
        # frames around a letter than the library's margin test, so a short relaxation between
        # doubled letters leaves the window's count high: with it, MODEL_RELEASE_RUN frames in a
        # row without the letter release it too.
        left = (self.model is not None and self._latched is not None and len(labels) >= MODEL_RELEASE_RUN
                and all(x != self._latched for x in labels[-MODEL_RELEASE_RUN:]))
        if self._latched is not None and (counts.get(self._latched, 0) <= self.release_votes or left):
            if left:
                self._released_at[self._latched] = frame.index
                counts.pop(self._latched, None)
            self._latched, self._latched_event, self._slide_state = None, None, "wait_rest"
        pend = self._pending
        if pend is not None:
            held = frame.time_s - pend.start_s
            if counts.get(pend.letter, 0) <= self.release_votes or held > MOTION_MAX_S:
                # J ruled out: the I shape was left, or held longer than any J trace.
                new.append(pend)
                self._pending = None
                if held > MOTION_MAX_S and counts.get(pend.letter, 0) > self.release_votes:
                    self._latched, self._latched_event = pend.letter, pend
        best = max(counts, key=counts.get) if counts else None
        if best is None or counts[best] < self.votes:
            return new
        if self._is_motion_only(best):
            return new
        if best != self._latched and (self._pending is None or self._pending.letter != best):
            if self._pending is not None:  # another letter took over: the I before it stands
                new.append(self._pending)
                self._pending = None
            first = next(f for f in list(self._history)[-self.window:] if f.label == best)
            ev = LetterEvent(best, first.time_s, frame.time_s, first.index, frame.index)
            if best in self._deferred:
                self._pending = ev
                self._latched, self._latched_event, self._slide_state = None, None, "wait_rest"
            else:
                new.append(ev)
                self._latched, self._latched_event, self._slide_state = best, ev, "wait_rest"
            return new
        if best == self._latched and frame.label == best and not self._is_motion_letter(best):
            new += self._step_slide(best)
        return new

    def _is_motion_only(self, label: str) -> bool:
        i = self.library.letters.index(label)
        return bool(self.library.motion[i])

    def _is_motion_letter(self, label: str) -> bool:
        return any(label in s for s in self._start_labels.values())

    def _step_slide(self, letter: str) -> list[LetterEvent]:
        """A doubled letter: with the shape held, the palm rested, slid (or bounced) and rested again.

        The first rest after the letter registered arms the detector, so that a hand still
        arriving from the previous letter (or from a J or Z trace) is not taken for a slide.
        """
        hist = list(self._history)
        need = SLIDE_FRAMES + _PALM_SMOOTH
        recent = hist[-need:]
        if len(recent) < need or any(f.palm is None for f in recent):
            return []
        pts = _image_plane(np.stack([f.palm for f in recent]))
        # Moving average over _PALM_SMOOTH frames: tracker jitter is not a slide.
        k = np.ones(_PALM_SMOOTH) / _PALM_SMOOTH
        sm = np.stack([np.convolve(pts[:, 0], k, "valid"), np.convolve(pts[:, 1], k, "valid")], 1)
        moved = float(np.linalg.norm(sm[-1] - sm[0]))  # over SLIDE_FRAMES frames
        settled = float(np.linalg.norm(sm[-1] - sm[-1 - STILL_FRAMES])) < STILL_MM and moved < 0.5 * self.slide_mm
        at_rest = float(np.linalg.norm(sm[-1] - sm[-1 - STILL_FRAMES])) < STILL_MM
        if self._slide_state == "wait_rest":
            if settled:
                self._slide_state = "armed"
            return []
        if self._slide_state == "armed":
            if moved >= self.slide_mm:
                self._slide_state = "moving"
            return []
        # moving: register again once at rest, the shape held throughout.
        if not at_rest or any(f.label != letter for f in recent[-(STILL_FRAMES + _PALM_SMOOTH):]):
            return []
        self._slide_state = "wait_rest"
        f = hist[-1]
        ev = LetterEvent(letter, f.time_s, f.time_s, f.index, f.index, how="repeat")
        self._latched_event = ev
        return [ev]

    def _step_motion(self, frame: _Frame) -> list[LetterEvent]:
        hist = list(self._history)
        lo, hi = _frames(MOTION_MIN_S, self.fps), _frames(MOTION_MAX_S, self.fps)
        new = []
        for m in self._motion:
            start_labels = self._start_labels[m]
            if frame.nearest not in start_labels and frame.nearest is not None:
                continue
            best = None
            for n in range(lo, min(hi, len(hist)) + 1, 2):
                win = hist[-n:]
                if win[0].index <= self._motion_after[m]:
                    break
                if sum(f.nearest in start_labels for f in win) < MOTION_SHAPE_FRACTION * n:
                    continue
                tips = [f.tips[m] for f in win if m in f.tips]
                if len(tips) < 0.8 * n:
                    continue
                trace = _image_plane(np.stack(tips))
                mismatch, length = trace_mismatch(trace, m)
                ok = length >= MOTION_MIN_PATH_MM[m] and mismatch <= MOTION_MAX_MISMATCH
                learnt = self.model.motion.get(m) if self.model is not None else None
                if not ok and learnt is not None:
                    # The trace a real signer makes (learnt from recorded motions), scored
                    # against its own threshold: a fraction of the authored one's mismatch scale.
                    lm, length = trace_mismatch(trace, m, learnt["template"])
                    ok = length >= learnt["min_path_mm"] and lm <= learnt["max_mismatch"]
                    mismatch = lm / max(learnt["max_mismatch"], 1e-9) * MOTION_MAX_MISMATCH
                if ok:
                    if best is None or mismatch < best[0]:
                        best = (mismatch, win)
            if best is None:
                continue
            win = best[1]
            ev = LetterEvent(m, win[0].time_s, frame.time_s, win[0].index, frame.index, how="motion")
            new.append(ev)
            self._motion_after[m] = frame.index
            # The start shape is consumed by the trace: no I after a J, no slide-repeat.
            if self._pending is not None and self._pending.letter in start_labels:
                self._pending = None
            static = sorted(x for x in start_labels if x != m)
            self._latched, self._latched_event, self._slide_state = (static[0] if static else m), None, "wait_rest"
        return new


# ---------------------------------------------------------------------------
# Whole sequences and sources
# ---------------------------------------------------------------------------


def transcribe(
    results: Iterable[Any],
    library: LetterLibrary,
    *,
    fps: float = 30.0,
    times: Sequence[float] | None = None,
    **options: Any,
) -> tuple[str, list[LetterEvent]]:
    """Transcribe a whole sequence of observations (see ``FingerSpeller.update``).

    Frame i is at ``times[i]`` seconds, or ``i / fps``.  Returns the text and
    the events; ``options`` go to ``FingerSpeller``.
    """
    speller = FingerSpeller(library, fps=fps, **options)
    for i, obs in enumerate(results):
        t = float(times[i]) if times is not None else i / fps
        speller.update(i, t, obs)
    speller.finish()
    return speller.text, speller.events


#: Letters further apart than this, seconds (end of one to start of the next), belong to different words.
WORD_GAP_S = 0.8


def split_words(events: Sequence[LetterEvent], gap_s: float = WORD_GAP_S) -> list[str]:
    """The registered letters cut into words where the hand paused longer than ``gap_s``."""
    words: list[str] = []
    last_end = None
    for ev in events:
        if last_end is None or ev.start_s - last_end > gap_s:
            words.append("")
        words[-1] += ev.letter
        last_end = ev.end_s
    return words


def corrected_text(events: Sequence[LetterEvent], lexicon: Sequence[str], model: LetterModel | None = None,
                   gap_s: float = WORD_GAP_S) -> str:
    """The words of ``events`` (``split_words``), each replaced by its nearest lexicon word when
    one is close (``letter_model.correct_word``), joined by spaces; the raw stream stays in
    the events."""
    from colorglove.apps.fingerspell.letter_model import correct_word

    return " ".join(correct_word(w, tuple(lexicon), model) for w in split_words(events, gap_s))


def fingerspell_source(
    source: str | int,
    artifacts: Path | str,
    *,
    library: LetterLibrary | None = None,
    out: Path | str | None = None,
    max_frames: int | None = None,
    echo: Callable[[str], None] | None = None,
    pause_s: float = PAUSE_S,
    on_frame: Callable[..., bool] | None = None,
    use_model: bool = True,
    lexicon: Sequence[str] | None = None,
) -> str:
    """Finger-spell a camera index, video file or image folder; returns the text (words separated by
    spaces).

    Tracks every frame with ``Tracker.from_artifacts(artifacts)``, feeds the recognizer (the library:
    ``letters.h5`` of the artifacts folder unless given), prints each letter as it registers and a
    space at each word break (``echo``, default: stdout without a newline).  A word ends after
    ``pause_s`` seconds with no letter held.  With ``out``, writes the output schema's JSONL
    (``colorglove.runtime.output``, docs/output.md): a header, then a ``letter`` record as each letter
    registers (letter, start/end time and frame, how, confidence, word) and a ``word_break`` record at
    each pause, each flushed at once into a temporary file beside ``out`` that replaces it at the end
    (``colorglove.runtime.safe_io.StreamingOutput``), so a truncated video or Ctrl-C keeps every
    letter registered so far, and an ``out`` that cannot be written is reported before any frame.
    A letter's confidence is the mean tracking confidence over the frames it was held until it
    registered (``TrackResult.confidence``).  ``on_frame(index, t, frame, result, spelled)`` (the live
    window; spelled: ``{"letter": held letter or None, "text": spelled so far}``) is called per frame;
    returning False stops there, as the end of the source would.  With ``use_model`` (the default),
    the learnt letter model ``letter_model.h5`` (real signers) votes too when present; with ``lexicon``, the
    returned text is the lexicon-corrected words (``corrected_text``), while the raw letters still
    print and are written as they register.
    """
    from colorglove.runtime import safe_io
    from colorglove.runtime.output import dumps, header_record
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import open_source

    if echo is None:
        def echo(s: str) -> None:
            sys.stdout.write(s)
            sys.stdout.flush()

    if out is not None:
        artifact_files = {f"artifact {p.name}": p for p in Path(artifacts).glob("*.h5")}
        safe_io.check_distinct({"--out": out}, {**safe_io.source_paths(source), **artifact_files})
    library = library or LetterLibrary.from_artifacts(artifacts)
    model = LetterModel.from_artifacts(artifacts) if use_model else None
    tracker = Tracker.from_artifacts(artifacts)
    writer = safe_io.StreamingOutput(out) if out is not None else None

    speller: FingerSpeller | None = None

    def write(record: dict) -> None:
        if writer is not None:
            writer.write_line(dumps(record))

    header_written = False

    def write_header(size: tuple[int, int] | None) -> None:
        """The schema's header, once: the camera of the first frame's size (``Tracker.camera_for``;
        a 1280x720 clip is tracked with a 1280x720 camera), the calibrated one for a source without frames."""
        nonlocal header_written
        if not header_written:
            camera = tracker.camera_of(size)
            write(header_record(camera, fmt="colorglove.fingerspell", source=source))
            header_written = True

    confidences: deque[tuple[int, float]] = deque(maxlen=600)  # (frame, confidence): ~20 s at 30 fps
    text: list[str] = []
    word = 0
    in_word = False

    def register(ev: LetterEvent) -> None:
        nonlocal in_word
        c = [v for i, v in confidences if ev.start_frame <= i <= ev.end_frame]
        write({"type": "letter", "letter": ev.letter, "start_s": round(ev.start_s, 4), "end_s": round(ev.end_s, 4),
               "start_frame": ev.start_frame, "end_frame": ev.end_frame, "how": ev.how,
               "confidence": round(float(np.mean(c)) if c else 0.0, 4), "word": word})
        text.append(ev.letter)
        in_word = True
        echo(ev.letter)

    n = 0
    try:
        for index, t, frame in open_source(source):
            write_header((frame.shape[1], frame.shape[0]))
            if speller is None:
                speller = FingerSpeller(library, fps=30.0, model=model)
            result = tracker.process(frame)
            confidences.append((index, float(result.confidence)))
            for ev in speller.update(index, t, result):
                register(ev)
            # events[-1].end_s grows while its letter is held, so this is "no letter held for pause_s".
            if in_word and speller.events and t - speller.events[-1].end_s >= pause_s:
                write({"type": "word_break", "timestamp_s": round(float(t), 4), "frame": int(index), "word": word})
                word += 1
                in_word = False
                text.append(" ")
                echo(" ")
            n += 1
            if on_frame is not None:
                last = speller.events[-1] if speller.events else None
                held = last.letter if last is not None and last.end_frame >= index - 1 else None
                if on_frame(index, t, frame, result, {"letter": held, "text": "".join(text)}) is False:
                    break
            if max_frames is not None and n >= max_frames:
                break
    except BaseException:
        if speller is not None:  # the letters seen up to the failure still register
            for ev in speller.finish():
                register(ev)
        if writer is not None:
            writer.abort()
        raise
    write_header(None)
    if speller is not None:
        for ev in speller.finish():
            register(ev)
    if writer is not None:
        writer.close()
    if lexicon is not None and speller is not None:
        return corrected_text(speller.events, lexicon, model)
    return "".join(text).rstrip(" ")
