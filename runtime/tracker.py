"""The live tracker: camera frame -> 26-DOF hand pose.

    with Tracker.from_artifacts("artifacts") as tracker:
        result = tracker.process(frame_bgr)
        if result.found:
            result.pose, result.keypoints_mm, result.keypoints_px

Per frame (docs/method.md sections 3, 5, 7): bilateral filter, colour classification
by the baked table, mean-shift crop, 40x40 tiny image; Hamming shortlist and
exact re-rank of the database; Gaussian-kernel blend of the 10 nearest
entries' poses (``search.k``; the shortlist is ``search.shortlist``), each first carried into the query camera (``Database.
pose_for_query``), rotations averaged as quaternions; then inverse
kinematics on patch-centroid correspondences with the blended pose as prior
and, with smoothing on, the previous frame's pose as the temporal term; optionally
(``track.label_refine_rounds``, off by default) a refinement of that fit against the frame's
labels themselves (``colorglove.runtime.refine_labels``).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.runtime import artifacts as art
from colorglove.runtime import confidence as conf_model
from colorglove.runtime import frontal, normalize_kernels, refine_labels, tilt_search
from colorglove.runtime.camera import Camera
from colorglove.runtime.code_index import load_index
from colorglove.runtime.compiler_pages import release_compiler_pages
from colorglove.runtime.config import SCHEMA
from colorglove.runtime.database import Database
from colorglove.runtime.errors import ConfigError, InputError
from colorglove.runtime.glove import Glove
from colorglove.runtime.glove_design import check_glove
from colorglove.runtime.hand import Keypoint
from colorglove.runtime.ik import Priors
from colorglove.runtime.ik_fast import (
    forward_kinematics_fast,
    project_points_fast,
    project_vertices_fast,
    solve_fast,
    warm_up,
)
from colorglove.runtime.live_setup import camera_for_size, color_table_file
from colorglove.runtime.normalize import (
    PIXEL_CENTRE_OFFSET,
    ColorTable,
    Crop,
    color_blobs,
    frame_to_tiny_counted,
)
from colorglove.runtime.pose_fast import blend_poses_fast
from colorglove.runtime.rerank import RerankStore
from colorglove.runtime.rotations import average_quaternions, quat_to_rotvec, rotvec_to_quat
from colorglove.runtime.search import BitEncoder, FastSearcher, Searcher

#: Largest distance, tiny pixels, between a query blob and the neighbour's patch it is matched to.
MATCH_GATE_TINY = 8.0
#: Smallest blob, as a fraction of the crop's area, used as an IK correspondence.
MIN_BLOB_FRACTION = 0.002
#: Largest share of the frame the glove may cover.  A hand at the near end of the
#: capture volume covers under 15% of a 640x480 frame; a frame where the colour table
#: calls far more "glove" is noise, a colour-filled scene or a lens cap, not a hand.
MAX_GLOVE_FRACTION = 0.3
#: Plausible depth of every keypoint, mm (camera frame).  The capture volume is a desk in front
#: of a webcam (SPEC 8: about 60 x 50 x 30 cm centred near 600 mm); these bounds leave room for
#: a hand held close or sat back, and reject the metres-away "hands" that glove-coloured clutter
#: and damaged inputs produce.
PLAUSIBLE_DEPTH_MM = (150.0, 1500.0)
#: Largest RMS reprojection error, px, of a fitted pose that is still reported.  On three
#: 90-frame synth clips (small preset) found frames gave median 5.3 px, 99th percentile 24 px,
#: maximum 43 px; 25 px dropped two good frames of the alphabet clip, so the bound sits well
#: above the clean maximum and only catches fits that failed outright (docs/faults.md).
MAX_REPROJECTION_PX = 60.0
#: Largest image distance (``Searcher`` units) from the query's tiny image to its nearest database
#: entry that is still a hand.  Measured on the small preset: found frames of three synth clips
#: 1.1-16.3 (99th percentile 13.4); glove-coloured patches and empty cluttered scenes that the
#: tracker called a hand 19.4-44.6 (1st percentile 21.5).  A denser database (the full preset)
#: only lowers the clean distances.  Real webcam labels are noisier than synthetic ones: if real
#: hands come out as "no hand", this is the constant to raise (``rejected`` says which check fired).
MAX_NEAREST_DISTANCE = 20.0
#: The [track] keys of issue 19's levers: checked against the schema's range, read only when
#: present (an artifact built before them keeps the defaults).
TUNING_KEYS = ("frontal_cone_deg", "frontal_rotation_factor", "tilt_search_deg", "tilt_cone_deg",
               "tilt_temporal_weight", "tilt_start_iterations", "tilt_fit_iterations", "tilt_keep", "tilt_from_fit",
               "label_refine_rounds", "label_refine_iterations", "label_refine_weight")
#: Integer options that may be 0 (off); every other integer option is at least 1.
ZERO_ALLOWED = ("ik_iterations", "label_refine_rounds")


@dataclass(frozen=True)
class TrackerSettings:
    """How the tracker searches, blends and refines; defaults are the configuration schema's.

    k: neighbours blended (``search.k``).  shortlist: Hamming neighbours re-ranked by the
    exact image distance (``search.shortlist``).  ik: refine by inverse kinematics
    (``track.ik``).  smooth: the temporal term of the IK (``track.smooth``).  ik_iterations:
    Gauss-Newton iterations per frame (``track.ik_iterations``).  frontal_cone_deg,
    frontal_rotation_factor: the IK's tighter rotation prior at a palm facing the camera
    (``track.frontal_*``, ``colorglove.runtime.frontal``; cone 0: off).  tilt_search_deg,
    tilt_cone_deg, tilt_temporal_weight, tilt_start_iterations, tilt_fit_iterations, tilt_keep, tilt_from_fit: IK from nine
    tilts of the blend (``track.tilt_*``,
    ``colorglove.runtime.tilt_search``; 0: off).  label_refine_rounds, label_refine_iterations,
    label_refine_weight: after the IK, an ICP of the mesh against the label image
    (``track.label_refine_*``, ``colorglove.runtime.refine_labels``; 0 rounds: off).  bilateral: the bilateral
    filter before colour classification (no configuration key: off only for comparisons).
    min_confidence: a glove seen with a lower confidence is reported as not found
    (``colorglove.runtime.confidence``; no configuration key).
    """

    k: int = SCHEMA["search"]["k"].default
    shortlist: int = SCHEMA["search"]["shortlist"].default
    ik: bool = SCHEMA["track"]["ik"].default
    smooth: bool = SCHEMA["track"]["smooth"].default
    ik_iterations: int = SCHEMA["track"]["ik_iterations"].default
    frontal_cone_deg: float = SCHEMA["track"]["frontal_cone_deg"].default
    frontal_rotation_factor: float = SCHEMA["track"]["frontal_rotation_factor"].default
    tilt_search_deg: float = SCHEMA["track"]["tilt_search_deg"].default
    tilt_cone_deg: float = SCHEMA["track"]["tilt_cone_deg"].default
    tilt_temporal_weight: float = SCHEMA["track"]["tilt_temporal_weight"].default
    tilt_start_iterations: int = SCHEMA["track"]["tilt_start_iterations"].default
    tilt_fit_iterations: int = SCHEMA["track"]["tilt_fit_iterations"].default
    tilt_keep: int = SCHEMA["track"]["tilt_keep"].default
    tilt_from_fit: bool = SCHEMA["track"]["tilt_from_fit"].default
    label_refine_rounds: int = SCHEMA["track"]["label_refine_rounds"].default
    label_refine_iterations: int = SCHEMA["track"]["label_refine_iterations"].default
    label_refine_weight: float = SCHEMA["track"]["label_refine_weight"].default
    bilateral: bool = True
    min_confidence: float = conf_model.FOUND_MIN_CONFIDENCE

    #: Configuration sections ``from_config`` reads.
    SECTIONS = ("search", "track")

    @classmethod
    def overrides(cls, texts: Sequence[str]) -> dict[str, Any]:
        """``--set`` texts of the tracker's own keys (``search.k=5``, ``track.label_refine_rounds=2``)
        as ``with_options`` keywords, each checked against the configuration schema; any other key,
        or a bad value, is a ``ConfigError`` naming it."""
        from colorglove.runtime.config import _check, parse_override

        names = {f.name for f in dataclasses.fields(cls)}
        out: dict[str, Any] = {}
        for text in texts:
            section, key, value = parse_override(text)
            if section not in cls.SECTIONS or key not in names:
                known = ", ".join(f"{s}.{k}" for s in cls.SECTIONS for k in SCHEMA[s] if k in names)
                raise ConfigError(f"--set {text!r}: a tracking run takes only the tracker's keys ({known}); "
                                  "the others are the build's (colorglove build-database --set)")
            out[key] = _check(section, key, value)
        return out

    @classmethod
    def from_config(cls, config: Mapping[str, Mapping[str, Any]], sections: tuple[str, ...] = SECTIONS) -> TrackerSettings:
        """The settings of a configuration (a ``Config`` or the dict stored in an artifact).

        Only ``sections`` are read (the rest stay at their defaults): a build stage that
        tracks with the default IK reads ``("search",)`` and so depends on nothing else.
        A section missing from an old artifact's configuration leaves its defaults.
        """
        out: dict[str, Any] = {}
        if "search" in sections and "search" in config:
            search = config["search"]
            out.update(k=search["k"], shortlist=search["shortlist"])
        if "track" in sections and "track" in config:
            track = config["track"]
            out.update(ik=track["ik"], smooth=track["smooth"], ik_iterations=track["ik_iterations"])
            for key in TUNING_KEYS:  # absent from artifacts built before them
                if key in track:
                    out[key] = type(SCHEMA["track"][key].default)(track[key])
        return cls(**out)

    def replace(self, **changes: Any) -> TrackerSettings:
        """A copy with ``changes``; an unknown name or a value of the wrong type is a ``ConfigError``."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        for name, value in changes.items():
            if name not in fields:
                raise ConfigError(f"unknown tracker option {name!r}; known: {', '.join(fields)}")
            want = type(getattr(self, name))
            if want is float and isinstance(value, int) and not isinstance(value, bool):
                value = changes[name] = float(value)
            if isinstance(value, bool) != (want is bool) or not isinstance(value, want):
                raise ConfigError(f"tracker option {name} must be {want.__name__}, got {value!r}")
            if want is int and value < (0 if name in ZERO_ALLOWED else 1):
                raise ConfigError(f"tracker option {name} must be >= {0 if name in ZERO_ALLOWED else 1}, "
                                  f"got {value}")
            if name in TUNING_KEYS and SCHEMA["track"][name].low is not None:  # a bool key has no range
                opt = SCHEMA["track"][name]
                if not (opt.low <= value <= opt.high):
                    raise ConfigError(f"tracker option {name} must be {opt.low:g}..{opt.high:g}, got {value!r}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def stored_settings(folder: Path | str) -> TrackerSettings:
    """The settings the artifacts in ``folder`` were built with: the configuration stored in
    ``tracker.h5`` (written by the build, current for the last build's ``[search]`` and
    ``[track]``), else in ``database.h5`` (a folder built before tracker.h5 existed), else
    the defaults."""
    for schema in ("colorglove.tracker_settings", "colorglove.database"):
        path = art.default_path(folder, schema)
        if path.exists():
            with art.open_artifact(path, schema, check_inputs=False) as a:
                return TrackerSettings.from_config(a.config)
    return TrackerSettings()


@dataclass
class Prepared:
    """The image half of a frame: what ``Tracker.estimate`` needs (small enough to pass between processes,
    except ``labels``, which is kept for pictures and may be dropped)."""

    tiny: np.ndarray | None
    crop: Crop | None
    #: (colour, centroid (2,) continuous image pixels) per patch blob; None: not found yet (``prepare(blobs=False)``)
    blobs: list[tuple[int, np.ndarray]] | None
    labels: np.ndarray | None
    normalize_ms: float
    #: Glove share of the crop (a confidence feature), computed here because ``labels`` may be dropped.
    crop_fill: float | None = None
    #: (width, height) of the frame, pixels: which camera ``estimate`` uses (None: the calibrated one).
    size: tuple[int, int] | None = None


@dataclass
class TrackResult:
    """What one frame gave.

    found: a hand was seen.  pose: (26,) the final pose (colorglove.runtime.hand layout).
    pose_nn: (26,) the blended neighbours' pose before IK.
    keypoints_mm: (21, 3) camera frame.  keypoints_px: (21, 2) OpenCV pixels.
    reprojection_px: RMS distance between observed patch centroids and the
    projected corresponding vertices after the fit (nan without correspondences).
    confidence: probability in [0, 1] that the frame's MPJPE is under 20 mm (colorglove.runtime.confidence);
    0 when no glove was seen; below ``Tracker.min_confidence`` the frame is reported not found
    (its pose and keypoints are still kept here, for diagnosis).  confidence_features: the (7,)
    inputs of that score (colorglove.runtime.confidence.FEATURES).
    neighbours / neighbour_distances: (k,) database indices and image distances.
    timings_ms: per stage.
    """

    found: bool
    pose: np.ndarray | None = None
    pose_nn: np.ndarray | None = None
    keypoints_mm: np.ndarray | None = None
    keypoints_px: np.ndarray | None = None
    reprojection_px: float = float("nan")
    n_correspondences: int = 0
    confidence: float = 0.0
    confidence_features: np.ndarray | None = None
    neighbours: np.ndarray | None = None
    neighbour_distances: np.ndarray | None = None
    tiny: np.ndarray | None = None
    crop: Crop | None = None
    labels: np.ndarray | None = field(default=None, repr=False)
    timings_ms: dict[str, float] = field(default_factory=dict)
    #: Why a frame whose search found a hand is reported as not found ("" otherwise; see ``implausible``).
    rejected: str = ""
    #: (width, height) of the frame, pixels (``Prepared.size``): ``Tracker.camera_for`` of it is the camera
    #: the pixels and millimetres refer to (None: the calibrated camera's size).
    image_size: tuple[int, int] | None = None


def implausible(pose: np.ndarray, keypoints_mm: np.ndarray, reprojection_px: float,
                nearest_distance: float = 0.0) -> str:
    """Why a fitted hand cannot be right ("" when it can): non-finite values, a keypoint outside
    ``PLAUSIBLE_DEPTH_MM``, a reprojection error beyond ``MAX_REPROJECTION_PX`` or a query unlike
    any database entry (``nearest_distance`` beyond ``MAX_NEAREST_DISTANCE``).
    pose: (26,); keypoints_mm: (21, 3) camera frame; reprojection_px: RMS px (nan: no correspondences);
    nearest_distance: image distance to the nearest neighbour.  About 25 microseconds a call."""
    if not (np.isfinite(pose).all() and np.isfinite(keypoints_mm).all()):
        return "non-finite pose"
    if not nearest_distance <= MAX_NEAREST_DISTANCE:  # NaN fails too
        return f"unlike any database entry (distance {nearest_distance:.1f} > {MAX_NEAREST_DISTANCE:.0f})"
    z = keypoints_mm[:, 2]
    if z.min() < PLAUSIBLE_DEPTH_MM[0] or z.max() > PLAUSIBLE_DEPTH_MM[1]:
        return f"depth {z.min():.0f}-{z.max():.0f} mm outside {PLAUSIBLE_DEPTH_MM[0]:.0f}-{PLAUSIBLE_DEPTH_MM[1]:.0f} mm"
    if np.isfinite(reprojection_px) and reprojection_px > MAX_REPROJECTION_PX:
        return f"reprojection {reprojection_px:.0f} px > {MAX_REPROJECTION_PX:.0f} px"
    return ""


def blend_poses(poses: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """Gaussian radial-basis blend (docs/method.md section 5) of poses (k, 26) at image distances (k,).

    Weights exp(-(d^2 - d_1^2) / s^2) with s the *nearest* neighbour's distance
    d_1, not the paper's mean distance: neighbours as near as the nearest share
    the weight, but one clearly nearer than the rest (the letter M at 2.0
    against S, N, T at 3.6-4.3) is no longer averaged away.  Measured side by
    side on the full database: mean MPJPE over eight clips 14.64 mm against
    14.95 mm with the mean, no clip worse by more than 0.1 mm.  Rotations are
    averaged as quaternions, the rest component-wise.  The tracker runs the compiled
    ``colorglove.runtime.pose_fast.blend_poses_fast``; this is its reference.
    """
    w = blend_weights(distances)
    out = (poses * w[:, None]).sum(axis=0)
    out[3:6] = quat_to_rotvec(average_quaternions(rotvec_to_quat(poses[:, 3:6]), w))
    return out


def blend_weights(distances: np.ndarray) -> np.ndarray:
    """(k,) weights, summing to 1, of neighbours at image distances (k,): see ``blend_poses``."""
    d = np.asarray(distances, dtype=np.float64)
    s = max(float(d.min()), 1e-6)
    w = np.exp(-(d**2 - d.min() ** 2) / s**2)
    return w / w.sum()


def match_patches(
    blobs_tiny: list[tuple[int, np.ndarray]],
    patch_color: np.ndarray,
    patch_centroid: np.ndarray,
    patch_visible: np.ndarray,
    gate: float = MATCH_GATE_TINY,
) -> list[tuple[int, int]]:
    """Pair query blobs with the neighbour's patches of the same colour.

    blobs_tiny: (colour, centroid (2,) tiny coords) per query blob.
    patch_color (P,), patch_centroid (P, 2), patch_visible (P,) of the neighbour.
    Returns (blob index, patch index) pairs: per colour the assignment with the
    smallest total distance, pairs farther apart than ``gate`` dropped.
    """
    pairs = []
    for color in sorted({c for c, _ in blobs_tiny}):
        bi = [i for i, (c, _) in enumerate(blobs_tiny) if c == color]
        pi = [int(p) for p in np.flatnonzero((patch_color == color) & patch_visible)]
        if not pi:
            continue
        d = np.array([[np.linalg.norm(blobs_tiny[b][1] - patch_centroid[p]) for p in pi] for b in bi])
        best, best_cost = [], np.inf
        if len(bi) == 2 and len(pi) == 2:
            options = [[(0, 0), (1, 1)], [(0, 1), (1, 0)]]
        else:
            options = [[(i, j)] for i in range(len(bi)) for j in range(len(pi))]
            if len(bi) >= 2 and len(pi) >= 2:
                options += [[(0, 0), (1, 1)], [(0, 1), (1, 0)]]
        for opt in options:
            cost = sum(d[i, j] for i, j in opt) - 1e3 * len(opt)  # prefer more pairs, then shorter
            if cost < best_cost:
                best, best_cost = opt, cost
        pairs += [(bi[i], pi[j]) for i, j in best if d[i, j] <= gate]
    return pairs


def match_patches_fast(
    blobs_tiny: list[tuple[int, tuple[float, float]]],
    patch_color: list[int],
    patch_centroid: list[list[float]],
    patch_visible: list[bool],
    gate: float = MATCH_GATE_TINY,
) -> list[tuple[int, int]]:
    """``match_patches`` on plain Python numbers: the same pairs (``correspondences`` 2.5-4x faster at 100k).

    The same arguments as ``match_patches`` as lists (``ndarray.tolist()``: float32 centroids
    become the very same doubles numpy promotes them to), and the same arithmetic in the same
    order, with ``sqrt(dx * dx + dy * dy)`` per pair where ``match_patches`` builds a small array
    and calls ``np.linalg.norm`` (that call, not the arithmetic, was the cost); the reference is
    kept for tests/runtime/test_pose_fast.py, which checks both give the same pairs.
    """
    pairs = []
    for color in sorted({c for c, _ in blobs_tiny}):
        bi = [i for i, (c, _) in enumerate(blobs_tiny) if c == color]
        pi = [p for p, (pc, vis) in enumerate(zip(patch_color, patch_visible, strict=True)) if pc == color and vis]
        if not pi:
            continue
        d = []
        for b in bi:
            bx, by = blobs_tiny[b][1]
            row = []
            for p in pi:
                dx = bx - patch_centroid[p][0]
                dy = by - patch_centroid[p][1]
                row.append(math.sqrt(dx * dx + dy * dy))
            d.append(row)
        best, best_cost = [], math.inf
        if len(bi) == 2 and len(pi) == 2:
            options = [[(0, 0), (1, 1)], [(0, 1), (1, 0)]]
        else:
            options = [[(i, j)] for i in range(len(bi)) for j in range(len(pi))]
            if len(bi) >= 2 and len(pi) >= 2:
                options += [[(0, 0), (1, 1)], [(0, 1), (1, 0)]]
        for opt in options:
            cost = sum(d[i][j] for i, j in opt) - 1e3 * len(opt)  # prefer more pairs, then shorter
            if cost < best_cost:
                best, best_cost = opt, cost
        pairs += [(bi[i], pi[j]) for i, j in best if d[i][j] <= gate]
    return pairs


class Tracker:
    """Frame-by-frame hand tracking against a built database.

    Build with ``Tracker.from_artifacts(folder)`` (settings as stored with the artifacts,
    keywords override them); ``tracker.with_options(ik=False)`` is a copy tracking another
    way (for comparisons), sharing the loaded database.  The settings are read-only
    attributes (``tracker.k``, ``tracker.ik``, ...; all of them in ``tracker.settings``).
    ``min_confidence``: a glove seen with a confidence below it is reported as
    not found (``colorglove.runtime.confidence``; the model is calibrated with IK on).
    """

    def __init__(
        self,
        *,
        glove: Glove,
        database: Database,
        searcher: Searcher | FastSearcher,
        table: ColorTable,
        camera: Camera,
        priors: Priors,
        settings: TrackerSettings | None = None,
        **options: Any,
    ):
        self.glove = glove
        self.database = database
        self.searcher = searcher
        self.table = table
        self.camera = camera
        self.priors = priors
        self._settings = (settings or TrackerSettings()).replace(**options)
        self._previous: np.ndarray | None = None
        self._skeleton = glove.skeleton
        self._frontal_cache: tuple[tuple[int, float], Priors] | None = None  # see _ik_priors
        self._patch_colors: tuple[np.ndarray, list[int]] | None = None  # the glove's, as a list (correspondences)
        self._label_models: tuple[Glove, refine_labels.LabelModel] | None = None  # see _label_model
        self._verified = False
        self._artifact_paths: list[Path] = []  # set by from_artifacts: what _wait_verified waits for
        #: which colour table is in use: "user" (colors_user.h5), "synthetic" (colors.h5) or "given"
        self.colors_source = "given"
        #: the user's hand length over the database's (``set_hand_length``)
        self.hand_scale = 1.0
        self._glove_canonical = glove
        # compile (or load from numba's cache) the pose kernels now, not on the first frame
        warm_up(tilt_search=self._settings.tilt_search_deg > 0)
        database.warm_up()
        normalize_kernels.warm_up()  # the same for prepare's kernels (colorglove.runtime.normalize)

    settings = property(lambda self: self._settings, doc="The ``TrackerSettings`` this tracker uses.")
    k = property(lambda self: self._settings.k, doc="Neighbours blended.")
    shortlist = property(lambda self: self._settings.shortlist, doc="Hamming neighbours re-ranked.")
    ik = property(lambda self: self._settings.ik, doc="Refine by inverse kinematics.")
    smooth = property(lambda self: self._settings.smooth, doc="Temporal term of the IK.")
    ik_iterations = property(lambda self: self._settings.ik_iterations, doc="Gauss-Newton iterations per frame.")
    bilateral = property(lambda self: self._settings.bilateral, doc="Bilateral filter before classification.")
    min_confidence = property(lambda self: self._settings.min_confidence, doc="Lowest confidence reported as found.")

    def with_options(self, *, priors: Priors | None = None, **options: Any) -> Tracker:
        """A copy with other settings (``TrackerSettings`` names) and/or ``priors``; this tracker is
        left unchanged.  The copy shares the loaded database, codes and colour table (read-only)
        and starts a new clip (no previous pose)."""
        other = copy.copy(self)
        other._settings = self._settings.replace(**options)
        other.priors = self.priors if priors is None else priors
        other._previous = None
        return other

    @classmethod
    def from_artifacts(
        cls, folder: Path | str, *, priors: Priors | None = None, settings: TrackerSettings | None = None,
        colors: str = "auto", keep_compiler_pages: bool = False, **options: Any,
    ) -> Tracker:
        """Load glove, database, codes, colour table, camera (default webcam if absent) and priors
        (``priors`` given: use those; else priors.h5 if present; else ``Priors.default()``).

        Settings: ``settings`` if given, else those stored with the artifacts
        (``stored_settings``); keyword ``options`` (``k=5``, ``ik=False``, ...) override either.
        colors: "auto" (the user's colors_user.h5 if present, else the build's colors.h5) or
        "synthetic" (colors.h5: what the build's own stages, trained on synthetic clips, use).
        keep_compiler_pages: keep the JIT compiler's code pages resident after the kernels are
        loaded (``colorglove.runtime.compiler_pages``; by default they are given back, 70-90 MB)."""
        folder = Path(folder)
        from colorglove.runtime.verify import warn_missing_optional

        glove = Glove.load(art.default_path(folder, "colorglove.glove"))
        store = RerankStore.load(art.default_path(folder, "colorglove.rerank"))
        database = Database.load(art.default_path(folder, "colorglove.database"), tiny=store.tiny_images(),
                                 mapped=True)
        searcher = load_searcher(folder, store)
        if colors not in ("auto", "synthetic"):
            raise InputError(f"colors must be 'auto' or 'synthetic', got {colors!r}")
        colors_file, colors_source = color_table_file(folder)
        if colors == "synthetic":
            colors_file, colors_source = art.default_path(folder, "colorglove.colors"), "synthetic"
        with art.open_artifact(colors_file, "colorglove.colors") as a:
            table = ColorTable(a["table"])
        check_glove(folder, {"glove": art.default_path(folder, "colorglove.glove"),
                             "database": art.default_path(folder, "colorglove.database"),
                             "codes": art.default_path(folder, "colorglove.codes"),
                             "rerank": art.default_path(folder, "colorglove.rerank"), "colours": colors_file})
        cam_path = art.default_path(folder, "colorglove.camera")
        camera = Camera.load(cam_path) if cam_path.exists() else Camera.default()
        pri_path = art.default_path(folder, "colorglove.tracking_priors")
        if priors is None:
            warn_missing_optional(pri_path, "default IK priors (less accurate)")
        if priors is not None:
            pass
        elif pri_path.exists():
            with art.open_artifact(pri_path, "colorglove.tracking_priors") as a:
                priors = Priors(float(a["r_px2"]), a["q_var"], a["p_var"])
        else:
            priors = Priors.default()
        settings = (settings or stored_settings(folder)).replace(**options)
        tracker = cls(glove=glove, database=database, searcher=searcher, table=table, camera=camera,
                      priors=priors, settings=settings)
        tracker._artifact_paths = sorted(folder.glob("*.h5"))
        tracker.colors_source = colors_source
        if not keep_compiler_pages:
            release_compiler_pages()  # the kernels are loaded (the warm-ups above): LLVM is not run again
        return tracker

    def set_hand_length(self, length_mm: float | None) -> None:
        """Track a hand ``length_mm`` long (wrist crease to middle fingertip; None: the database's).

        The database stays the canonical hand's: its tiny images are scale-free (crop-normalised),
        so the search finds the same configurations; a hand s times as long at the same size in the
        image is s times as far, so the carried poses' translations scale by s (depth and position
        follow from the crop through ``Database.poses_for_query``), and IK fits the scaled mesh.
        """
        kp = self._glove_canonical.rest_keypoints
        canonical = float(np.linalg.norm(kp[Keypoint.MIDDLE_TIP] - kp[Keypoint.WRIST]))
        if length_mm is None:
            scale = 1.0
        elif not (np.isfinite(length_mm) and 100.0 <= length_mm <= 300.0):
            raise InputError(f"hand length must be 100..300 mm (wrist crease to middle fingertip), got {length_mm!r}")
        else:
            scale = float(length_mm) / canonical
        self.hand_scale = scale
        self.glove = self._glove_canonical.scaled(scale) if scale != 1.0 else self._glove_canonical
        self._skeleton = self.glove.skeleton

    def with_hand_length(self, length_mm: float | None) -> Tracker:
        """A copy tracking a hand ``length_mm`` long (``set_hand_length``); this tracker is left unchanged."""
        other = self.with_options()
        other.set_hand_length(length_mm)
        return other

    def camera_for(self, width: int, height: int) -> Camera:
        """The camera of a width x height frame (``colorglove.runtime.live_setup.camera_for_size``)."""
        return camera_for_size(self.camera, width, height)

    def camera_of(self, size: tuple[int, int] | None) -> Camera:
        """The camera of a frame of ``size`` = (width, height) (``TrackResult.image_size``), or the
        calibrated one when the size is not known."""
        return self.camera if size is None else self.camera_for(*size)

    def reset(self) -> None:
        """Forget the previous frame (start of a new clip)."""
        self._previous = None

    def __enter__(self) -> Tracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.reset()

    def process(self, frame_bgr: np.ndarray) -> TrackResult:
        """Track one frame: (H, W, 3) uint8 BGR of any size (see ``camera_for``)."""
        return self.estimate(self.prepare(frame_bgr))

    def _wait_verified(self) -> None:
        """Before the first estimate: the background hash of the large artifacts must have passed."""
        if not self._verified:
            from colorglove.runtime.verify import wait_pending

            wait_pending(self._artifact_paths)
            self._verified = True

    def prepare(self, frame_bgr: np.ndarray, *, blobs: bool = True) -> Prepared:
        """The image half of a frame (filter, classify, crop, tiny image, patch blobs).

        Stateless, so it can run in another process than ``estimate`` (see colorglove.runtime.pipelined).
        blobs=False leaves the patch blobs out (``Prepared.blobs`` None when a hand was cropped; the
        caller adds them with ``blob_window`` and ``blobs_in_window``: pipelined mode may do that
        in the other process).
        """
        if not isinstance(frame_bgr, np.ndarray) or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3 \
                or frame_bgr.dtype != np.uint8:
            shape = getattr(frame_bgr, "shape", None)
            dtype = getattr(frame_bgr, "dtype", type(frame_bgr).__name__)
            raise InputError(f"expected an HxWx3 uint8 BGR image, got shape {shape} and dtype {dtype}")
        size = (int(frame_bgr.shape[1]), int(frame_bgr.shape[0]))
        t0 = time.perf_counter()
        norm, labels, glove = frame_to_tiny_counted(frame_bgr, self.table, filter=self.bilateral)
        if norm is not None and glove > MAX_GLOVE_FRACTION * labels.size:
            norm = None  # "no hand": see MAX_GLOVE_FRACTION
        found = (find_blobs(labels, norm.crop) if blobs else None) if norm is not None else []
        ms = (time.perf_counter() - t0) * 1e3
        crop = None if norm is None else norm.crop
        return Prepared(tiny=None if norm is None else norm.tiny, crop=crop, blobs=found, labels=labels,
                        normalize_ms=ms, crop_fill=conf_model.crop_fill(labels, crop), size=size)

    def estimate(self, prep: Prepared) -> TrackResult:
        """The database half of a frame: search, blend, IK (uses and updates the previous pose)."""
        self._wait_verified()
        timings: dict[str, float] = {"normalize": prep.normalize_ms}
        if prep.tiny is None:
            self._previous = None
            timings["total"] = prep.normalize_ms
            return TrackResult(found=False, labels=prep.labels, timings_ms=timings, image_size=prep.size)
        if prep.blobs is None:
            raise InputError("estimate needs the patch blobs: prepare(frame, blobs=False) left them out")
        t1 = time.perf_counter()
        idx, dist = self.searcher.search(prep.tiny, k=self.k, shortlist=self.shortlist)
        t2 = time.perf_counter()
        timings["search"] = (t2 - t1) * 1e3
        camera = self.camera_of(prep.size)
        carried = self.database.poses_for_query(idx, prep.crop, camera)
        if self.hand_scale != 1.0:  # see set_hand_length
            carried[:, 0:3] *= self.hand_scale
        pose_nn = blend_poses_fast(carried, dist)
        t3 = time.perf_counter()
        timings["blend"] = (t3 - t2) * 1e3
        pose, reproj, n_corr = pose_nn, float("nan"), 0
        if self.ik:
            vids, targets = self.correspondences(prep.blobs, prep.crop, int(idx[0]))
            n_corr = len(vids)
            previous = self._previous if self.smooth else None
            mesh = dict(rest_vertices=self.glove.rest_vertices, weights=self.glove.weights, skeleton=self._skeleton,
                        camera=camera, priors=self._ik_priors(pose_nn), iterations=self.ik_iterations)
            if self._tilt_search(pose_nn, n_corr):
                res = tilt_search.solve_tilts_fast(
                    pose_nn, self.database.palm_centre, tilt_deg=self.settings.tilt_search_deg,
                    temporal_weight=self.settings.tilt_temporal_weight, q_previous=previous,
                    start_iterations=(self.settings.tilt_fit_iterations if self.settings.tilt_from_fit
                                      else self.settings.tilt_start_iterations), keep=self.settings.tilt_keep,
                    from_fit=self.settings.tilt_from_fit,
                    vertex_ids=vids, targets_px=targets, **mesh)
            else:
                res = solve_fast(pose_nn, vids, targets, q_prior=pose_nn, q_previous=previous, **mesh)
            pose, reproj = res.pose, res.residual_px
        t4 = time.perf_counter()
        timings["ik"] = (t4 - t3) * 1e3
        if self.ik and self.settings.label_refine_rounds > 0 and prep.labels is not None and n_corr:
            pose = refine_labels.refine_against_labels(
                pose, prep.labels, prep.crop, vids, targets, model=self._label_model(), skeleton=self._skeleton,
                camera=camera, priors=mesh["priors"], q_prior=pose_nn, q_previous=previous,
                rounds=self.settings.label_refine_rounds, iterations=self.settings.label_refine_iterations,
                weight=self.settings.label_refine_weight)
            # the centroid residual of the refined pose: what the confidence and the plausibility check expect
            reproj = centroid_residual_px(pose, vids, targets, self.glove, self._skeleton, camera)
            t5 = time.perf_counter()
            timings["refine"] = (t5 - t4) * 1e3
            t4 = t5
        # One batched FK for the neighbours, the blend and the result (the confidence needs all three;
        # per call the cost is mostly fixed overhead).
        kps = forward_kinematics_fast(np.vstack([carried, pose_nn[None], pose[None]]), self._skeleton)
        kp = kps[-1]
        features = conf_model.frame_features(
            distances=dist, weights=blend_weights(dist), neighbour_keypoints=kps[:-2],
            blend_keypoints=kps[-2], final_keypoints=kp,
            reprojection_px=reproj, n_blobs=len(prep.blobs), n_matched=n_corr,
            crop_fill=prep.crop_fill if prep.crop_fill is not None else conf_model.crop_fill(prep.labels, prep.crop),
        )
        confidence = float(conf_model.model_for(refined=self.settings.label_refine_rounds > 0).predict(features))
        found = confidence >= self.min_confidence
        timings["confidence"] = (time.perf_counter() - t4) * 1e3
        why = implausible(pose, kp, reproj, float(dist[0]))
        timings["total"] = prep.normalize_ms + (time.perf_counter() - t1) * 1e3
        if why:  # never confidently wrong: a pose that cannot be right is "no hand", and not smoothed from
            self._previous = None
            return TrackResult(found=False, labels=prep.labels, timings_ms=timings, rejected=why, tiny=prep.tiny,
                               crop=prep.crop, confidence_features=features, image_size=prep.size)
        # A rejected frame is a lost frame: the next one starts without the temporal term.
        self._previous = pose if found else None
        return TrackResult(
            found=found, pose=pose, pose_nn=pose_nn, keypoints_mm=kp, keypoints_px=project_points_fast(kp, camera),
            reprojection_px=reproj, n_correspondences=n_corr, confidence=confidence,
            confidence_features=features, neighbours=idx, neighbour_distances=dist,
            tiny=prep.tiny, crop=prep.crop, labels=prep.labels, timings_ms=timings, image_size=prep.size,
        )

    def _tilt_search(self, pose_nn: np.ndarray, n_corr: int) -> bool:
        """Whether this frame's IK starts from nine tilts of the blend (``colorglove.runtime.tilt_search``):
        the search is on, there are correspondences, and the blend's palm is within ``tilt_cone_deg``."""
        s = self.settings
        if s.tilt_search_deg <= 0.0 or n_corr == 0:
            return False
        return s.tilt_cone_deg >= 90.0 or frontal.is_frontal(pose_nn, self.database.palm_centre, s.tilt_cone_deg)

    def _label_model(self) -> refine_labels.LabelModel:
        """The label refinement's view of ``self.glove`` (built on first use; set_hand_length may swap the glove)."""
        if self._label_models is None or self._label_models[0] is not self.glove:
            self._label_models = (self.glove, refine_labels.LabelModel.of(self.glove))
        return self._label_models[1]

    def _ik_priors(self, pose_nn: np.ndarray) -> Priors:
        """The IK's priors for a frame whose blend is ``pose_nn`` (26,): ``self.priors``, with the rotation
        held near the blend's when the palm faces the camera (``colorglove.runtime.frontal``)."""
        if not frontal.is_frontal(pose_nn, self.database.palm_centre, self.settings.frontal_cone_deg):
            return self.priors
        key = (id(self.priors), self.settings.frontal_rotation_factor)
        if self._frontal_cache is None or self._frontal_cache[0] != key:  # with_options may change either
            self._frontal_cache = (key, frontal.frontal_priors(self.priors, self.settings.frontal_rotation_factor))
        return self._frontal_cache[1]

    def correspondences(
        self, blobs: list[tuple[int, np.ndarray]], crop: Crop, neighbour: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(vertex ids (M,), observed pixels (M, 2) OpenCV) from the query's blobs and a neighbour's patches."""
        if not blobs:
            return np.zeros(0, np.int64), np.zeros((0, 2))
        db = self.database
        # Crop.to_tiny on plain floats (the same operations in the same order), then the matching
        x0, y0, scale = crop.cx - crop.half_size, crop.cy - crop.half_size, crop.scale
        xy = [(float(p[0]), float(p[1])) for _, p in blobs]
        colors = self._patch_colors
        if colors is None or colors[0] is not self.glove.patch_color:  # set_hand_length may swap the glove
            colors = self._patch_colors = (self.glove.patch_color, self.glove.patch_color.tolist())
        pairs = match_patches_fast(
            [(c, ((x - x0) * scale, (y - y0) * scale)) for (c, _), (x, y) in zip(blobs, xy, strict=True)],
            colors[1], db.patch_centroid[neighbour].tolist(), db.patch_visible[neighbour].tolist(),
        )
        vertex = db.patch_vertex[neighbour].tolist()
        vids = np.array([vertex[p] for _, p in pairs], dtype=np.int64)
        targets = np.array([(xy[b][0] - PIXEL_CENTRE_OFFSET, xy[b][1] - PIXEL_CENTRE_OFFSET) for b, _ in pairs],
                           dtype=np.float64).reshape(-1, 2)
        return vids, targets

    def correspondences_reference(
        self, blobs: list[tuple[int, np.ndarray]], crop: Crop, neighbour: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """``correspondences`` through numpy and ``match_patches`` (the reference the tests compare with)."""
        if not blobs:
            return np.zeros(0, np.int64), np.zeros((0, 2))
        image_xy = np.array([xy for _, xy in blobs])
        tiny_xy = crop.to_tiny(image_xy)
        db = self.database
        pairs = match_patches(
            [(c, t) for (c, _), t in zip(blobs, tiny_xy, strict=True)], self.glove.patch_color,
            db.patch_centroid[neighbour], db.patch_visible[neighbour],
        )
        vids = np.array([db.patch_vertex[neighbour][p] for _, p in pairs], dtype=np.int64)
        targets = np.array([image_xy[b] - PIXEL_CENTRE_OFFSET for b, _ in pairs]).reshape(-1, 2)
        return vids, targets


def centroid_residual_px(pose: np.ndarray, vertex_ids: np.ndarray, targets_px: np.ndarray, glove: Glove,
                         skeleton, camera: Camera) -> float:
    """RMS px between the centroid correspondences' targets (M, 2) and their vertices (M,) projected at ``pose``."""
    f = project_vertices_fast(pose, glove.rest_vertices[vertex_ids], glove.weights[vertex_ids], skeleton, camera)[0]
    return float(np.sqrt(np.mean(np.sum((targets_px - f) ** 2, axis=1))))


def find_blobs(labels: np.ndarray, crop: Crop) -> list[tuple[int, np.ndarray]]:
    """The query's patch blobs inside the crop: (colour, centroid (2,) in continuous image pixels)."""
    x0, y0, x1, y1 = blob_window(crop, labels.shape)
    return blobs_in_window(labels[y0:y1, x0:x1], (x0, y0), crop)


def blob_window(crop: Crop, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1): the pixels of labels of ``shape`` (H, W) that ``find_blobs`` looks at (the crop, clipped)."""
    x0 = max(int(crop.cx - crop.half_size), 0)
    y0 = max(int(crop.cy - crop.half_size), 0)
    x1 = min(int(np.ceil(crop.cx + crop.half_size)), shape[1])
    y1 = min(int(np.ceil(crop.cy + crop.half_size)), shape[0])
    return x0, y0, x1, y1


def blobs_in_window(window: np.ndarray, origin: tuple[int, int], crop: Crop) -> list[tuple[int, np.ndarray]]:
    """``find_blobs`` of labels[y0:y1, x0:x1] (``window``, from ``blob_window``) with origin (x0, y0)."""
    min_px = max(4, int(MIN_BLOB_FRACTION * (2 * crop.half_size) ** 2))
    blobs = color_blobs(window, min_pixels=min_px)
    x0, y0 = origin  # the same float + int sums as adding the (2,) arrays
    return [(b.color, np.array((b.centroid[0] + x0, b.centroid[1] + y0))) for b in blobs]


def load_searcher(folder: Path, store: RerankStore) -> FastSearcher:
    """The search from codes.h5 and the re-rank store (rerank.h5; features.h5 is not read)."""
    path = art.default_path(folder, "colorglove.codes")
    with art.open_artifact(path, "colorglove.codes") as a:
        encoder = BitEncoder.from_arrays(a["encoder/feature_index"], a["encoder/thresholds"])
        codes = a["codes"]
    if len(codes) != len(store):
        raise art.ArtifactError(path, f"has {len(codes)} codes for the {len(store)} entries of rerank.h5",
                                art.SCHEMAS["colorglove.codes"].command)
    # the index the build chose for this size (search_index.h5); without one, the exact flat scan
    index_path = art.default_path(folder, "colorglove.search_index")
    index = functools.partial(load_index, index_path) if index_path.exists() else None
    searcher = FastSearcher(codes, store, encoder, index=index)
    searcher.warm_up()
    return searcher
