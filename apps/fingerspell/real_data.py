"""Real signers' alphabet landmarks mapped onto the hand model (issue 22; build side only).

The data (``/work/shared/data/asl``, read-only, absent on users' machines and maybe in CI:
nothing at run time reads it) holds MediaPipe Hands output of two public datasets:
``csci218`` (Apache-2.0; 23 static letters, no P; J and Z as motion sequences; the image
was mirrored before detection) and ``realtime`` (MIT; all 26 letters as single frames;
probably one signer).  Each sample is 21 landmarks: x, y normalised to the image width and
height (the image size, so the aspect ratio, is not recorded) and z, MediaPipe's relative
depth in roughly image-width units.

How the unknowns are resolved (``to_camera_mm``):

* **Aspect ratio and depth scale**: a hand's bones are rigid, so with the right aspect
  ratio ``A`` (x is multiplied by it, to image-height units) and depth scale ``zs`` the
  ratios of the 24 bone and palm lengths are the same in every frame, whatever the hand's
  orientation.  ``estimate_scales`` picks (A, zs) on a grid minimising the mean
  coefficient of variation of those ratios over a source's frames (csci218: A = 1.5,
  zs = 1.6; realtime: A = 1.85, zs = 1.6; 4:3 and 16:9 webcams bracket them).
* **Handedness**: the hand model is a right hand, and both sources mix right and left
  hands within a letter (the realtime source 45 % left hands; csci218 mostly right in its
  first recording session and left in its second, the other way round for H, M and N).
  ``fit_real`` mirrors (camera x negated) each frame whose ``chirality`` (the side of the
  palm plane its bent fingers are on) is negative; the older choices by fit residual
  (``detect_mirror``: a left hand fitted by a right-hand model needs fingers bent
  backwards, which the joint limits forbid) per source or per recording session remain as
  options (``handedness=``).
* **Metric scale and distance**: each frame is scaled so that its palm (mean wrist-to-MCP
  distance) is the glove skeleton's, and placed at ``DEPTH_MM`` in front of the camera
  with its image position kept (a motion sequence gets one scale for all its frames, so
  that its motion survives).

``fit_real`` then fits the hand model (``colorglove.pipeline.stages.fit_keypoints``) with a
skeleton calibrated per source and returns the poses; their forward kinematics on the
glove's skeleton are the "true keypoints" of the benchmark and what ``synth --poses``
renders for the tracked training and test clips.
"""

from __future__ import annotations

import csv
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import Skeleton

log = logging.getLogger("colorglove")

#: ``$COLORGLOVE_SHARED/data/asl``, by default ``../shared`` next to the repository (the build's
#: and the bench's data folder; ``--set`` cannot move it: it is not part of any artifact).
DATA_DIR = Path(os.environ.get("COLORGLOVE_SHARED", Path(__file__).resolve().parents[3] / "shared")) / "data" / "asl"
SOURCES = {
    "csci218": ("csci218-group-project", "static_landmarks.csv"),
    "realtime": ("realtime-asl-recognizer", "landmarks_v2_destandardized.csv"),
}
DYNAMIC = ("csci218-group-project", "dynamic_JZ_landmarks.csv")
#: Distance of the palm from the camera, mm (the synthetic clips' distance).
DEPTH_MM = 550.0
#: The rigid lengths whose ratios ``estimate_scales`` keeps constant: every bone and four palm spans.
RIGID = ((0, 1), (1, 2), (2, 3), (3, 4), (0, 5), (5, 6), (6, 7), (7, 8), (0, 9), (9, 10), (10, 11), (11, 12),
         (0, 13), (13, 14), (14, 15), (15, 16), (0, 17), (17, 18), (18, 19), (19, 20), (5, 9), (9, 13), (13, 17),
         (5, 17))
#: Fraction of each letter's recording (its last rows) of csci218 kept as the final split.
FINAL_FRACTION = 0.2
#: A recording session of a letter (``recording_sessions``) is at least this fraction of its rows.
MIN_SESSION_FRACTION = 0.2


def available(root: Path | str = DATA_DIR) -> bool:
    """True when the real-signer data is present."""
    return all((Path(root) / d / f).is_file() for d, f in SOURCES.values())


@dataclass
class RealSamples:
    """One source's samples: ``landmarks`` (N, 21, 3) as recorded (normalised image units);
    ``labels`` (N,) letters; ``order`` (N,) int, position in the recording within the letter
    (csci218's h5 key number; row number otherwise); ``final`` (N,) bool: the split never
    tuned on (csci218: the last ``FINAL_FRACTION`` of each letter; realtime: its own test
    split); ``sequence`` (N,) int, the motion sequence a frame belongs to (-1: a still
    sample); ``session`` (N,) int, the recording session within the letter
    (``recording_sessions``: 0 or 1 for csci218, 0 elsewhere)."""

    source: str
    landmarks: np.ndarray
    labels: np.ndarray
    order: np.ndarray
    final: np.ndarray
    sequence: np.ndarray
    session: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.session is None:
            self.session = np.zeros(len(self.labels), np.int64)


def _read_csv(path: Path, n_meta: int) -> tuple[list[list[str]], np.ndarray]:
    if not path.is_file():
        raise InputError(f"real-signer data {path} does not exist")
    with path.open(newline="") as f:
        rows = list(csv.reader(f))[1:]
    meta = [[r[i] for r in rows] for i in range(n_meta)]
    values = np.array([[float(v) for v in r[n_meta:]] for r in rows], dtype=np.float64)
    if values.shape[1] != 63:
        raise InputError(f"{path}: expected 63 landmark values per row, got {values.shape[1]}")
    return meta, values.reshape(-1, 21, 3)


def load_source(name: str, root: Path | str = DATA_DIR) -> RealSamples:
    """Read one source (``csci218`` or ``realtime``)."""
    if name not in SOURCES:
        raise InputError(f"unknown real-signer source {name!r}; known: {sorted(SOURCES)}")
    folder, file = SOURCES[name]
    meta, lm = _read_csv(Path(root) / folder / file, 2)
    labels = np.array(meta[0])
    if name == "csci218":
        order = np.array([int(k.rsplit("_", 1)[1]) for k in meta[1]])
        final = np.zeros(len(labels), bool)
        for x in np.unique(labels):
            m = labels == x
            final[m] = order[m] >= np.quantile(order[m], 1.0 - FINAL_FRACTION)
    else:
        order = np.zeros(len(labels), np.int64)
        for x in np.unique(labels):
            m = np.flatnonzero(labels == x)
            order[m] = np.arange(len(m))
        final = np.array(meta[1]) == "test"
    out = RealSamples(name, lm, labels, order, final, np.full(len(labels), -1))
    if name == "csci218":
        out.session = recording_sessions(lm, labels, order)
    return out


def recording_sessions(landmarks: np.ndarray, labels: np.ndarray, order: np.ndarray) -> np.ndarray:
    """(N,) int: 0 before, 1 after the largest jump of each letter's recording.

    csci218's rows of a letter are consecutive webcam frames, and every letter's recording
    has one jump where the wrist moves across the image and the hand's size changes at once
    (0.19-0.60 in wrist displacement plus palm-size change, normalised image units, against
    about 0.01 between neighbouring frames): a new session, by the hand proportions
    measured there probably another contributor.  The jump is looked for in the middle of
    the recording (each side at least ``MIN_SESSION_FRACTION`` of its rows), so a glitch at
    either end is not taken for one.  landmarks (N, 21, 3) as recorded; labels, order (N,)."""
    lm = np.asarray(landmarks, dtype=np.float64)
    out = np.zeros(len(labels), np.int64)
    for x in np.unique(labels):
        m = np.flatnonzero(labels == x)
        m = m[np.argsort(order[m], kind="stable")]
        n = len(m)
        lo, hi = int(MIN_SESSION_FRACTION * n), int((1.0 - MIN_SESSION_FRACTION) * n)
        if hi <= lo:
            continue
        step = np.linalg.norm(np.diff(lm[m, 0, :2], axis=0), axis=1) + np.abs(np.diff(palm_size(lm[m][..., :2])))
        j = lo + int(np.argmax(step[lo:hi]))
        out[m[j + 1:]] = 1
    return out


def session_of(samples: RealSamples, labels: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Sessions (N,) of frames given by (label, order) (a ``FittedSource``'s) in ``samples``."""
    lookup = {(str(a), int(b)): int(c) for a, b, c in zip(samples.labels, samples.order, samples.session, strict=True)}
    try:
        return np.array([lookup[(str(a), int(b))] for a, b in zip(labels, order, strict=True)], dtype=np.int64)
    except KeyError as e:
        raise InputError(f"frame {e.args[0]} is not in the {samples.source} samples") from None


def load_motion(root: Path | str = DATA_DIR) -> RealSamples:
    """csci218's J and Z sequences (frames in order); every fifth sequence is the final split."""
    meta, lm = _read_csv(Path(root) / DYNAMIC[0] / DYNAMIC[1], 3)
    labels, keys, frame = np.array(meta[0]), meta[1], np.array([int(x) for x in meta[2]])
    uniq = {k: i for i, k in enumerate(dict.fromkeys(f"{a}:{k}" for a, k in zip(labels, keys, strict=True)))}
    seq = np.array([uniq[f"{a}:{k}"] for a, k in zip(labels, keys, strict=True)])
    return RealSamples("csci218-motion", lm, labels, frame, seq % 5 == 4, seq)


def _rigid_cv(lm: np.ndarray, aspect: float, zscale: float) -> float:
    p = np.stack([lm[..., 0] * aspect, lm[..., 1], lm[..., 2] * aspect * zscale], -1)
    i = np.array(RIGID)
    lengths = np.linalg.norm(p[:, i[:, 0]] - p[:, i[:, 1]], axis=-1)
    lengths = lengths / lengths.mean(axis=1, keepdims=True)
    return float((lengths.std(axis=0) / lengths.mean(axis=0)).mean())


def estimate_scales(landmarks: np.ndarray) -> tuple[float, float]:
    """(aspect ratio W/H, depth scale) of a source's landmarks (N, 21, 3): the grid point
    (aspect 0.8-2.3 by 0.05, depth 0-2.5 by 0.1) whose rigid-length ratios vary least."""
    lm = np.asarray(landmarks, dtype=np.float64)
    grid = [(a, z) for a in np.arange(0.8, 2.301, 0.05) for z in np.arange(0.0, 2.501, 0.1)]
    a, z = min(grid, key=lambda g: _rigid_cv(lm, *g))
    return round(float(a), 3), round(float(z), 3)


def palm_size(kp: np.ndarray) -> np.ndarray:
    """Mean wrist-to-MCP distance of keypoints (..., 21, 3)."""
    return np.linalg.norm(kp[..., [5, 9, 13, 17], :] - kp[..., :1, :], axis=-1).mean(axis=-1)


def to_camera_mm(landmarks: np.ndarray, aspect: float, zscale: float, mirror: bool, skeleton: Skeleton,
                 *, per_sequence: bool = False) -> np.ndarray:
    """Landmarks (N, 21, 3) -> keypoints (N, 21, 3) mm, camera frame (x right, y down, z
    forward), palm the size of ``skeleton``'s, at ``DEPTH_MM`` (see the module notes).
    per_sequence: one scale for all N frames (a motion) instead of one per frame."""
    lm = np.asarray(landmarks, dtype=np.float64)
    p = np.stack([(lm[..., 0] - 0.5) * aspect, lm[..., 1] - 0.5, lm[..., 2] * aspect * zscale], -1)
    if mirror:
        p[..., 0] *= -1.0
    target = float(palm_size(skeleton.rest_keypoints))
    s = target / np.maximum(palm_size(p), 1e-9)
    if per_sequence:
        s = np.full_like(s, np.median(s))
    # The image plane spans DEPTH_MM * (image height / focal length); the webcam's field of
    # view is unknown, so the wrist's image position is scaled like the hand (weak perspective).
    wrist = p[:, 0].copy()
    wrist[:, 2] = 0.0
    out = (p - p[:, :1]) * s[:, None, None] + wrist[:, None] * s[:, None, None]
    out[..., 2] += DEPTH_MM
    return out


def _fit(kp_mm: np.ndarray, skeleton: Skeleton, temporal_weight: float = 0.0):
    from colorglove.pipeline.stages.fit_keypoints import Calibration, fit_sequence

    return fit_sequence(kp_mm, skeleton, calibrate=Calibration.NONE, temporal_weight=temporal_weight)


def detect_mirror(landmarks: np.ndarray, aspect: float, zscale: float, skeleton: Skeleton,
                  rng: np.random.Generator, n: int = 60) -> tuple[bool, dict[str, float]]:
    """(mirror, {"as_given_mm", "mirrored_mm"} median fit residuals) of ``n`` random frames."""
    from colorglove.runtime.hand import calibrate_bone_lengths

    idx = rng.choice(len(landmarks), size=min(n, len(landmarks)), replace=False)
    res = {}
    for mirror in (False, True):
        kp = to_camera_mm(landmarks[idx], aspect, zscale, mirror, skeleton)
        sk = calibrate_bone_lengths(kp)
        r = [float(np.nanmedian(_fit(kp[i:i + 1], sk).residuals_mm)) for i in range(len(kp))]
        res["mirrored_mm" if mirror else "as_given_mm"] = round(float(np.median(r)), 3)
    return res["mirrored_mm"] < res["as_given_mm"], res


@dataclass
class FittedSource:
    """A source fitted to the hand model: ``poses`` (N, 26) (joint limits respected; the
    global pose in the camera frame of ``to_camera_mm``), ``labels``, ``final``, ``sequence``
    and ``order`` (N,) as in ``RealSamples``; ``residual_mm`` (N,) median fit residual per
    frame; ``info``: aspect, depth scale, mirror and their evidence."""

    source: str
    poses: np.ndarray
    labels: np.ndarray
    final: np.ndarray
    sequence: np.ndarray
    order: np.ndarray
    residual_mm: np.ndarray
    info: dict


def subsample(samples: RealSamples, per_letter: int, rng: np.random.Generator) -> np.ndarray:
    """Indices: per letter, ``per_letter`` samples spread evenly over its tuning part and half
    as many over its final part (the recordings are consecutive frames, strongly correlated:
    evenly spaced samples cover more of them than random ones)."""
    out = []
    for x in sorted(set(samples.labels.tolist())):
        for final, n in ((False, per_letter), (True, max(1, per_letter // 2))):
            m = np.flatnonzero((samples.labels == x) & (samples.final == final))
            m = m[np.argsort(samples.order[m], kind="stable")]
            if len(m):
                take = np.unique(np.linspace(0, len(m) - 1, min(n, len(m))).round().astype(int))
                out.append(m[take])
    return np.concatenate(out) if out else np.zeros(0, np.int64)


#: Keypoints whose offset from the palm plane ``chirality`` averages: the PIP, DIP and tip of
#: the four fingers (a bent finger leaves the palm plane on the palm's side).
_CHIRALITY_KEYPOINTS = (6, 7, 8, 10, 11, 12, 14, 15, 16, 18, 19, 20)
#: The ways ``fit_real`` chooses the handedness (see there).
HANDEDNESS = ("frame", "session", "source")


def chirality(keypoints: np.ndarray) -> np.ndarray:
    """(N,) signed handedness score of keypoints (N, 21, 3) (any unit, any camera frame):
    the mean offset of the four fingers' PIP, DIP and tip keypoints from the palm plane along
    ``hand_frames``' +z (x towards the index side, y towards the middle MCP, z = x cross y),
    over the palm size (dimensionless).

    Fingers bend towards the palm, and for a right hand the palm side is +z: a bent right
    hand scores about +0.3 to +0.5 (the hand model's fitted frames: median +0.3), a mirrored
    one (a left hand) as much negative; a flat hand scores near 0, and there the choice
    hardly matters (mirroring a flat hand moves it little).  A mirror (camera x negated)
    flips the sign exactly.  It agrees with the fit residual: realtime frames scoring below
    -0.15 fit at 25.3 mm median as given and 6.3 mm mirrored, those above +0.15 at 8.0
    against 23.4 mm (``detect_mirror``, 20 frames each)."""
    from colorglove.runtime.hand import hand_frames

    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise InputError(f"keypoints must be (N, 21, 3), got shape {kp.shape}")
    T = hand_frames(kp)
    local = np.einsum("tji,tkj->tki", T[:, :3, :3], kp - T[:, None, :3, 3])
    size = np.maximum(np.linalg.norm(local[:, [5, 9, 13, 17]], axis=-1).mean(axis=1), 1e-9)
    return local[:, list(_CHIRALITY_KEYPOINTS), 2].mean(axis=1) / size


def fit_real(samples: RealSamples, idx: np.ndarray, skeleton: Skeleton, rng: np.random.Generator,
             *, motion: bool = False, handedness: str = "frame", per_session_mirror: bool = False) -> FittedSource:
    """Fit the frames ``idx`` of ``samples`` (see the module notes for the conversion).

    handedness: how each frame is made a right hand (the hand model is one):

    * ``"frame"`` (default): a frame (a motion: each sequence, by its median) is mirrored
      when its ``chirality`` is negative.  Both sources mix the hands within a letter: 2,000
      of the realtime source's 5,080 frames score below -0.15 (27-60 % of every letter; the
      wrist on the other side of the image), and csci218's H, M and N recordings hold their
      two sessions the other way round from its other letters (session 1 fits at 30.6 mm as
      given, 7.6 mm mirrored);
    * ``"session"`` (or ``per_session_mirror``): one choice per recording session
      (``samples.session``) by the fit residual (``detect_mirror``);
    * ``"source"``: one choice for the source by the fit residual (the build's choice before
      2026-12-15: it fitted the realtime source's left hands, and half of csci218, as right
      hands bent out of shape)."""
    from colorglove.runtime.hand import calibrate_bone_lengths

    if per_session_mirror:
        handedness = "session"
    if handedness not in HANDEDNESS:
        raise InputError(f"handedness must be one of {HANDEDNESS}, got {handedness!r}")
    aspect, zscale = estimate_scales(samples.landmarks[samples.sequence < 0] if not motion else samples.landmarks)
    idx = np.asarray(idx, dtype=np.int64)
    mirrors, evidence = {}, {}
    by_letter = None
    if handedness == "frame":
        score = (chirality(to_camera_mm(samples.landmarks[idx], aspect, zscale, False, skeleton)) if len(idx)
                 else np.zeros(0))
        if motion:  # one choice per sequence: a motion must not be mirrored half-way through
            for s in np.unique(samples.sequence[idx]):
                m = samples.sequence[idx] == s
                score[m] = np.median(score[m])
        mirror_of = score < 0.0
        session = np.zeros(len(samples.labels), np.int64)
        mirrors[0] = bool(mirror_of.mean() > 0.5) if len(idx) else False
        by_letter = {str(x): round(float(mirror_of[samples.labels[idx] == x].mean()), 3)
                     for x in np.unique(samples.labels[idx])}
    else:
        session = samples.session if handedness == "session" else np.zeros(len(samples.labels), np.int64)
        n_per = max(20, 60 // len(np.unique(session)))  # the fits a single choice took, shared out
        for k in np.unique(session):
            mirrors[int(k)], evidence[int(k)] = detect_mirror(samples.landmarks[session == k], aspect, zscale,
                                                              skeleton, rng, n=n_per)
        mirror_of = np.array([mirrors[int(k)] for k in session[idx]], dtype=bool)
    kp = np.zeros((len(idx), 21, 3))
    if motion:
        for s in np.unique(samples.sequence[idx]):
            m = samples.sequence[idx] == s
            kp[m] = to_camera_mm(samples.landmarks[idx[m]], aspect, zscale, bool(mirror_of[m][0]), skeleton,
                                 per_sequence=True)
    else:
        for mirror in (False, True):
            m = mirror_of == mirror
            if m.any():
                kp[m] = to_camera_mm(samples.landmarks[idx[m]], aspect, zscale, mirror, skeleton)
    mirror = bool(mirror_of.mean() > 0.5) if len(idx) else bool(mirrors[min(mirrors)])
    sk = calibrate_bone_lengths(kp)
    poses = np.zeros((len(idx), 26))
    resid = np.zeros(len(idx))
    # Fit letter by letter (motion: sequence by sequence, with the temporal term) so that a
    # warm start comes from the same letter, and from a frame of the same handedness.
    keys = (samples.sequence[idx] if motion else
            np.char.add(np.char.add(samples.labels[idx].astype(str), session[idx].astype(str)),
                        mirror_of.astype(int).astype(str)))
    for key in dict.fromkeys(keys.tolist()):
        m = np.flatnonzero(keys == key)
        fit = _fit(kp[m], sk, temporal_weight=5.0 if motion else 0.0)
        poses[m] = fit.poses
        resid[m] = np.nanmedian(fit.residuals_mm, axis=1)
    info = {"aspect": aspect, "depth_scale": zscale, "mirrored": bool(mirror), "handedness": handedness,
            "mirrored_fraction": round(float(mirror_of.mean()), 4) if len(idx) else 0.0}
    if by_letter is not None:
        info["mirrored_fraction_by_letter"] = by_letter
    else:
        info["mirrored_by_session"] = [bool(mirrors[k]) for k in sorted(mirrors)]
        info["handedness_residuals_mm"] = (evidence[min(evidence)] if len(evidence) == 1 else
                                           {f"session{k + 1}": evidence[k] for k in sorted(evidence)})
    info.update({"fit_residual_median_mm": round(float(np.median(resid)), 3),
                 "fit_residual_p95_mm": round(float(np.percentile(resid, 95)), 3), "frames": int(len(idx))})
    log.info("real signers %s: aspect %.2f, depth scale %.1f, mirrored %s, fit residual median %.1f mm",
             samples.source, aspect, zscale, mirror, info["fit_residual_median_mm"])
    return FittedSource(samples.source, poses, samples.labels[idx], samples.final[idx], samples.sequence[idx],
                        samples.order[idx], resid, info)
