"""Letter models learnt from real signers (issue 22): features, a small exported MLP, a lexicon.

Runtime only (numpy): the build (``colorglove.apps.fingerspell.real_signers``) trains the
classifier with scikit-learn and exports it to arrays in ``letter_model.h5`` (schema
``colorglove.letter_model``); this module reads them and classifies hands.

* ``hand_features``: keypoints ``(T, 21, 3)`` mm, camera frame -> ``(T, N_FEATURES)``
  features that do not depend on the signer's hand size or on where the hand is:
  the 20 non-wrist keypoints in the hand frame of the palm (``colorglove.runtime.hand.
  hand_frames``) divided by the palm size (mean wrist-to-MCP distance), the 15 bend
  angles of the fingers (radians, between consecutive bones of each finger, the first
  bone from the wrist), the 10 fingertip-to-fingertip and 8 thumb-tip-to-PIP/MCP
  distances over the palm size, and the palm orientation: the hand frame's three axes in
  camera coordinates (what tells G from Q, H from U, K from P: the same shape turned).
  The real data has no forearm, so "orientation relative to the forearm" is taken
  relative to the camera, which faces the signer in both the real recordings and ours.
* ``LetterModel``: standardise, one hidden ReLU layer, softmax with a temperature fitted
  on held-out data (calibrated probabilities: ``probabilities``); optionally an ensemble of
  ``members`` such networks (differently seeded and resampled) whose probabilities are
  averaged, stored as one wide hidden layer.  Classes are the 26 letters and ``rest`` (the
  relaxed hand between letters: no letter).
* ``correct_word``: the raw letter stream -> the nearest lexicon word by a weighted edit
  distance whose substitution cost is lower between letters the model confuses (its
  ``confusion`` table), kept only when it is close enough; ``LEXICON`` is the committed
  word list ``lexicon.txt`` (common English words, public-domain frequency lists' top words
  typed out here, plus the benchmark's words).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.runtime import artifacts as art
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import N_KEYPOINTS, Keypoint, hand_frames

SCHEMA = "colorglove.letter_model"
_K = Keypoint
#: Bones of each finger from the wrist to the tip (keypoint chains); consecutive pairs give the bend angles.
_CHAINS = (
    (_K.WRIST, _K.THUMB_CMC, _K.THUMB_MCP, _K.THUMB_IP, _K.THUMB_TIP),
    (_K.WRIST, _K.INDEX_MCP, _K.INDEX_PIP, _K.INDEX_DIP, _K.INDEX_TIP),
    (_K.WRIST, _K.MIDDLE_MCP, _K.MIDDLE_PIP, _K.MIDDLE_DIP, _K.MIDDLE_TIP),
    (_K.WRIST, _K.RING_MCP, _K.RING_PIP, _K.RING_DIP, _K.RING_TIP),
    (_K.WRIST, _K.LITTLE_MCP, _K.LITTLE_PIP, _K.LITTLE_DIP, _K.LITTLE_TIP),
)
_TIPS = (_K.THUMB_TIP, _K.INDEX_TIP, _K.MIDDLE_TIP, _K.RING_TIP, _K.LITTLE_TIP)
_TIP_PAIRS = tuple((a, b) for i, a in enumerate(_TIPS) for b in _TIPS[i + 1:])
_THUMB_TO = (_K.INDEX_PIP, _K.MIDDLE_PIP, _K.RING_PIP, _K.LITTLE_PIP,
             _K.INDEX_MCP, _K.MIDDLE_MCP, _K.RING_MCP, _K.LITTLE_MCP)
_SIZE_KEYPOINTS = (_K.INDEX_MCP, _K.MIDDLE_MCP, _K.RING_MCP, _K.LITTLE_MCP)
N_FEATURES = 20 * 3 + 15 + len(_TIP_PAIRS) + len(_THUMB_TO) + 9
#: The non-letter class: the relaxed hand between letters.
REST = "rest"


def hand_features(keypoints: np.ndarray) -> np.ndarray:
    """Keypoints ``(T, 21, 3)`` or ``(21, 3)`` mm, any camera frame -> features ``(T, N_FEATURES)``
    float64 (see the module notes; dimensionless except the angles, radians)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim == 2:
        kp = kp[None]
    if kp.ndim != 3 or kp.shape[1:] != (N_KEYPOINTS, 3):
        raise InputError(f"keypoints must be (21, 3) or (T, 21, 3) mm, got shape {np.shape(keypoints)}")
    if not np.all(np.isfinite(kp)):
        raise InputError("keypoints hold NaN or infinite values")
    T = hand_frames(kp)
    R = T[:, :3, :3]
    local = np.einsum("tji,tkj->tki", R, kp - T[:, None, :3, 3])
    size = np.maximum(np.linalg.norm(local[:, list(_SIZE_KEYPOINTS)], axis=-1).mean(axis=1), 1e-6)
    local = local / size[:, None, None]
    cols = [local[:, 1:].reshape(len(kp), -1)]
    for chain in _CHAINS:
        bones = np.diff(local[:, list(chain)], axis=1)  # (T, 4, 3)
        bones /= np.maximum(np.linalg.norm(bones, axis=-1, keepdims=True), 1e-9)
        cols.append(np.arccos(np.clip((bones[:, :-1] * bones[:, 1:]).sum(-1), -1.0, 1.0)))
    cols.append(np.stack([np.linalg.norm(local[:, a] - local[:, b], axis=-1) for a, b in _TIP_PAIRS], 1))
    cols.append(np.stack([np.linalg.norm(local[:, _K.THUMB_TIP] - local[:, k], axis=-1) for k in _THUMB_TO], 1))
    cols.append(R.transpose(0, 2, 1).reshape(len(kp), 9))  # rows: the hand's x, y, z axes in camera coordinates
    return np.concatenate(cols, axis=1)


@dataclass(frozen=True)
class LetterModel:
    """An exported classifier: ``classes`` (C,) labels (letters A-Z and ``rest``); ``mean``,
    ``scale`` (N_FEATURES,) standardisation; ``w1`` (N_FEATURES, H), ``b1`` (H,), ``w2`` (H, C),
    ``b2`` (C,) the MLP; with ``members`` M > 1 an ensemble: the hidden layer holds the M
    networks' H / M units one after another, ``w2`` (H, C) maps each block to its own logits,
    ``b2`` is (M, C), and the probabilities are the mean of the M softmaxes;
    ``temperature`` (> 0) divides the logits (fitted on held-out data);
    ``vote_probability``: a frame votes for its most probable letter when its probability is
    at least this; ``confusion`` (C, C) row-normalised confusion of held-out data (what the
    lexicon's substitution costs use); ``motion``: learnt J / Z traces, letter ->
    {"template": (32, 2) image-plane trace resampled to unit length from 0, "max_mismatch":
    RMS mismatch accepted (fraction of the path length), "min_path_mm": shortest path, mm};
    ``info``: JSON text of how it was trained."""

    classes: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    temperature: float = 1.0
    vote_probability: float = 0.5
    confusion: np.ndarray | None = None
    motion: dict = field(default_factory=dict)
    info: str = "{}"
    members: int = 1

    def __post_init__(self) -> None:
        c = len(self.classes)
        if not (int(self.members) >= 1 and np.shape(self.w1)[-1] % int(self.members) == 0):
            raise InputError(f"letter model members must be >= 1 and divide the {np.shape(self.w1)[-1]} hidden units, "
                             f"got {self.members!r}")
        object.__setattr__(self, "members", int(self.members))
        b2_shape = (c,) if self.members == 1 else (self.members, c)
        shapes = {"mean": (N_FEATURES,), "scale": (N_FEATURES,), "b2": b2_shape, "b1": (np.shape(self.w1)[-1],)}
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise InputError(f"letter model {name} must have shape {shape}, got {np.shape(getattr(self, name))}")
        if np.shape(self.w1)[0] != N_FEATURES or np.shape(self.w2) != (np.shape(self.w1)[1], c):
            raise InputError(f"letter model weights have shapes {np.shape(self.w1)} and {np.shape(self.w2)}")
        if not self.temperature > 0:
            raise InputError(f"temperature must be positive, got {self.temperature!r}")
        conf = np.eye(c) if self.confusion is None else np.asarray(self.confusion, dtype=np.float64)
        object.__setattr__(self, "confusion", conf)
        object.__setattr__(self, "classes", tuple(str(x) for x in self.classes))

    def member_logits(self, features: np.ndarray, temperature: float | None = None) -> np.ndarray:
        """Features (T, N_FEATURES) -> each member's logits (T, M, C) divided by ``temperature``
        (default: the model's)."""
        x = (np.atleast_2d(features) - self.mean) / self.scale
        h = np.maximum(x @ self.w1 + self.b1, 0.0)
        m, c = self.members, len(self.classes)
        if m == 1:
            z = (h @ self.w2 + self.b2)[:, None]
        else:
            z = np.einsum("tmh,mhc->tmc", h.reshape(len(h), m, -1), self.w2.reshape(m, -1, c)) + self.b2
        return z / (self.temperature if temperature is None else temperature)

    def logits(self, features: np.ndarray) -> np.ndarray:
        """Features (T, N_FEATURES) -> logits (T, C), divided by the temperature (an ensemble's:
        the log of its mean probabilities, so that ``softmax`` of them is its probabilities)."""
        z = self.member_logits(features)
        if self.members == 1:
            return z[:, 0]
        return np.log(np.maximum(np.mean([softmax(z[:, k]) for k in range(self.members)], axis=0), 1e-300))

    def probabilities(self, keypoints: np.ndarray) -> np.ndarray:
        """Keypoints (T, 21, 3) or (21, 3) mm camera frame -> class probabilities (T, C)."""
        return softmax(self.logits(hand_features(keypoints)))

    @classmethod
    def load(cls, path: Path | str) -> LetterModel:
        """Read a ``colorglove.letter_model`` artifact (``letter_model.h5``)."""
        with art.open_artifact(path, SCHEMA) as a:
            letters = [str(x) for x in a["motion_letters"]]
            motion = {x: {"template": np.asarray(a["motion_templates"][i]), "max_mismatch": float(a["motion_max_mismatch"][i]),
                          "min_path_mm": float(a["motion_min_path_mm"][i])} for i, x in enumerate(letters)}
            return cls(classes=tuple(str(x) for x in a["classes"]), mean=a["mean"], scale=a["scale"],
                       w1=a["w1"], b1=a["b1"], w2=a["w2"], b2=a["b2"], temperature=float(a["temperature"]),
                       vote_probability=float(a["vote_probability"]), confusion=a["confusion"],
                       motion=motion, info=str(a["info"]), members=int(a["members"]) if "members" in a else 1)

    @classmethod
    def from_artifacts(cls, folder: Path | str) -> LetterModel | None:
        """The model of an artifacts folder, or None when it has none (older builds)."""
        path = art.default_path(folder, SCHEMA)
        return cls.load(path) if path.exists() else None

    def datasets(self) -> dict[str, Any]:
        """What ``letter_model.h5`` stores."""
        letters = sorted(self.motion)
        return {"classes": np.array(self.classes), "mean": self.mean, "scale": self.scale, "w1": self.w1,
                "b1": self.b1, "w2": self.w2, "b2": self.b2, "temperature": np.float64(self.temperature),
                "vote_probability": np.float64(self.vote_probability), "confusion": self.confusion,
                "motion_letters": np.array(letters, dtype="U1"),
                "motion_templates": (np.array([self.motion[x]["template"] for x in letters]) if letters
                                     else np.zeros((0, 32, 2))),
                "motion_max_mismatch": np.array([self.motion[x]["max_mismatch"] for x in letters], dtype=np.float64),
                "motion_min_path_mm": np.array([self.motion[x]["min_path_mm"] for x in letters], dtype=np.float64),
                "info": self.info, "members": np.int64(self.members)}

    def with_(self, **changes: Any) -> LetterModel:
        """A copy with some fields changed."""
        return replace(self, **changes)


def softmax(z: np.ndarray) -> np.ndarray:
    """Row-wise softmax of (T, C) logits."""
    z = z - z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


# ---------------------------------------------------------------------------
# Lexicon correction
# ---------------------------------------------------------------------------

LEXICON_FILE = Path(__file__).with_name("lexicon.txt")
#: A correction is kept when its cost is at most this fraction of the word's length
#: (a substitution between letters never confused costs 1, a deletion or insertion 1).
MAX_COST_PER_LETTER = 0.34


def load_lexicon(path: Path | str = LEXICON_FILE) -> tuple[str, ...]:
    """Upper-case words A-Z separated by white space (``#`` starts a comment)."""
    words = []
    for line in Path(path).read_text().splitlines():
        for w in line.split("#", 1)[0].upper().split():
            if w.isalpha() and w.isascii():
                words.append(w)
    return tuple(dict.fromkeys(words))


def substitution_costs(model: LetterModel | None) -> np.ndarray:
    """(26, 26) cost of reading letter j when i was signed: 1 - P(j | i) / P(max wrong | i)
    scaled into [0.3, 1] from the model's held-out confusion (1 everywhere without a model)."""
    cost = np.ones((26, 26))
    np.fill_diagonal(cost, 0.0)
    if model is None:
        return cost
    idx = [model.classes.index(chr(65 + i)) if chr(65 + i) in model.classes else -1 for i in range(26)]
    for i in range(26):
        for j in range(26):
            if i != j and idx[i] >= 0 and idx[j] >= 0:
                p = float(model.confusion[idx[i], idx[j]])
                cost[i, j] = 1.0 - 0.7 * min(1.0, p / 0.2)  # confused 20 % of the time or more: cost 0.3
    return cost


def _edit_cost(a: str, b: str, sub: np.ndarray) -> float:
    n, m = len(a), len(b)
    d = np.zeros((n + 1, m + 1))
    d[:, 0] = np.arange(n + 1)
    d[0, :] = np.arange(m + 1)
    for i in range(1, n + 1):
        ai = ord(a[i - 1]) - 65
        for j in range(1, m + 1):
            d[i, j] = min(d[i - 1, j] + 1.0, d[i, j - 1] + 1.0, d[i - 1, j - 1] + sub[ai, ord(b[j - 1]) - 65])
    return float(d[n, m])


def correct_word(raw: str, lexicon: tuple[str, ...], model: LetterModel | None = None,
                 *, max_cost_per_letter: float = MAX_COST_PER_LETTER) -> str:
    """The lexicon word nearest the raw letters ``raw`` (A-Z) by weighted edit distance (the
    cost of a substitution is the signed letter's cost from ``substitution_costs``), or
    ``raw`` itself when none is within ``max_cost_per_letter * len(word)``."""
    raw = str(raw).upper()
    if not raw or not lexicon:
        return raw
    if any(not ("A" <= c <= "Z") for c in raw):
        raise InputError(f"raw letters must be A-Z, got {raw!r}")
    sub = substitution_costs(model)
    best, best_cost = raw, float("inf")
    for w in lexicon:
        if abs(len(w) - len(raw)) > 2:
            continue
        c = _edit_cost(w, raw, sub)  # w is what was signed, raw what was read
        if c < best_cost:
            best, best_cost = w, c
    return best if best_cost <= max_cost_per_letter * max(len(best), 1) else raw
