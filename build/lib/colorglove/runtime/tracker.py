"""The live tracker: camera frame -> 26-DOF hand pose.

    with Tracker.from_artifacts("artifacts") as tracker:
        result = tracker.process(frame_bgr)
        if result.found:
            result.pose, result.keypoints_mm, result.keypoints_px

Per frame (SPEC sections 3, 5, 7): bilateral filter, colour classification
by the baked table, mean-shift crop, 40x40 tiny image; Hamming shortlist and
exact re-rank of the database; Gaussian-kernel blend of the 10 nearest
entries' poses, each first carried into the query camera (``Database.
pose_for_query``), rotations averaged as quaternions; then inverse
kinematics on patch-centroid correspondences with the blended pose as prior
and, with smoothing on, the previous frame's pose as the temporal term.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from colorglove.runtime import artifacts as art
from colorglove.runtime.camera import Camera
from colorglove.runtime.database import Database, load_dts
from colorglove.runtime.errors import InputError
from colorglove.runtime.glove import Glove
from colorglove.runtime.hand import forward_kinematics
from colorglove.runtime.ik import Priors
from colorglove.runtime.ik_fast import solve_fast, warm_up
from colorglove.runtime.normalize import PIXEL_CENTRE_OFFSET, ColorTable, Crop, color_blobs, frame_to_tiny
from colorglove.runtime.rotations import average_quaternions, quat_to_rotvec, rotvec_to_quat
from colorglove.runtime.search import BitEncoder, Searcher

#: Largest distance, tiny pixels, between a query blob and the neighbour's patch it is matched to.
MATCH_GATE_TINY = 8.0
#: Smallest blob, as a fraction of the crop's area, used as an IK correspondence.
MIN_BLOB_FRACTION = 0.002
#: Largest share of the frame the glove may cover.  A hand at the near end of the
#: capture volume covers under 15% of a 640x480 frame; a frame where the colour table
#: calls far more "glove" is noise, a colour-filled scene or a lens cap, not a hand.
MAX_GLOVE_FRACTION = 0.3


@dataclass
class Prepared:
    """The image half of a frame: what ``Tracker.estimate`` needs (small enough to pass between processes,
    except ``labels``, which is kept for pictures and may be dropped)."""

    tiny: np.ndarray | None
    crop: Crop | None
    blobs: list[tuple[int, np.ndarray]]
    labels: np.ndarray | None
    normalize_ms: float


@dataclass
class TrackResult:
    """What one frame gave.

    found: a hand was seen.  pose: (26,) the final pose (colorglove.runtime.hand layout).
    pose_nn: (26,) the blended neighbours' pose before IK.
    keypoints_mm: (21, 3) camera frame.  keypoints_px: (21, 2) OpenCV pixels.
    reprojection_px: RMS distance between observed patch centroids and the
    projected corresponding vertices after the fit (nan without correspondences).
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
    neighbours: np.ndarray | None = None
    neighbour_distances: np.ndarray | None = None
    tiny: np.ndarray | None = None
    crop: Crop | None = None
    labels: np.ndarray | None = field(default=None, repr=False)
    timings_ms: dict[str, float] = field(default_factory=dict)


def blend_poses(poses: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """Gaussian radial-basis blend (SPEC section 5) of poses (k, 26) at image distances (k,).

    Weights exp(-(d^2 - d_1^2) / s^2) with s the *nearest* neighbour's distance
    d_1, not the paper's mean distance: neighbours as near as the nearest share
    the weight, but one clearly nearer than the rest (the letter M at 2.0
    against S, N, T at 3.6-4.3) is no longer averaged away.  Measured side by
    side on the full database: mean MPJPE over eight clips 14.64 mm against
    14.95 mm with the mean, no clip worse by more than 0.1 mm.  Rotations are
    averaged as quaternions, the rest component-wise.
    """
    d = np.asarray(distances, dtype=np.float64)
    s = max(float(d.min()), 1e-6)
    w = np.exp(-(d**2 - d.min() ** 2) / s**2)
    w /= w.sum()
    out = (poses * w[:, None]).sum(axis=0)
    out[3:6] = quat_to_rotvec(average_quaternions(rotvec_to_quat(poses[:, 3:6]), w))
    return out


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


class Tracker:
    """Frame-by-frame hand tracking against a built database.

    Build with ``Tracker.from_artifacts(folder)``; ``ik`` and ``smooth``
    switch the inverse kinematics and its temporal term (for comparisons).
    """

    def __init__(
        self,
        *,
        glove: Glove,
        database: Database,
        searcher: Searcher,
        table: ColorTable,
        camera: Camera,
        priors: Priors,
        k: int = 10,
        shortlist: int = 300,
        ik: bool = True,
        smooth: bool = True,
        ik_iterations: int = 10,
        bilateral: bool = True,
    ):
        self.glove = glove
        self.database = database
        self.searcher = searcher
        self.table = table
        self.camera = camera
        self.priors = priors
        self.k = k
        self.shortlist = shortlist
        self.ik = ik
        self.smooth = smooth
        self.ik_iterations = ik_iterations
        self.bilateral = bilateral
        self._previous: np.ndarray | None = None
        self._skeleton = glove.skeleton
        if ik:
            warm_up()  # compile (or load from numba's cache) the IK kernels now, not on the first frame

    @classmethod
    def from_artifacts(cls, folder: Path | str, *, priors: Priors | None = None, **options) -> Tracker:
        """Load glove, database, codes, colour table, camera (default webcam if absent) and priors
        (``priors`` given: use those; else priors.h5 if present; else ``Priors.default()``)."""
        folder = Path(folder)
        glove = Glove.load(art.default_path(folder, "colorglove.glove"))
        database = Database.load(art.default_path(folder, "colorglove.database"))
        searcher = load_searcher(folder, database)
        with art.open_artifact(art.default_path(folder, "colorglove.colors"), "colorglove.colors") as a:
            table = ColorTable(a["table"])
        cam_path = art.default_path(folder, "colorglove.camera")
        camera = Camera.load(cam_path) if cam_path.exists() else Camera.default()
        pri_path = art.default_path(folder, "colorglove.tracking_priors")
        if priors is not None:
            pass
        elif pri_path.exists():
            with art.open_artifact(pri_path, "colorglove.tracking_priors") as a:
                priors = Priors(float(a["r_px2"]), a["q_var"], a["p_var"])
        else:
            priors = Priors.default()
        return cls(glove=glove, database=database, searcher=searcher, table=table, camera=camera,
                   priors=priors, **options)

    def reset(self) -> None:
        """Forget the previous frame (start of a new clip)."""
        self._previous = None

    def __enter__(self) -> Tracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.reset()

    def process(self, frame_bgr: np.ndarray) -> TrackResult:
        """Track one frame: (H, W, 3) uint8 BGR of the calibrated camera's size."""
        return self.estimate(self.prepare(frame_bgr))

    def prepare(self, frame_bgr: np.ndarray) -> Prepared:
        """The image half of a frame (filter, classify, crop, tiny image, patch blobs).

        Stateless, so it can run in another process than ``estimate`` (see colorglove.runtime.pipelined).
        """
        if not isinstance(frame_bgr, np.ndarray) or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3 \
                or frame_bgr.dtype != np.uint8:
            shape = getattr(frame_bgr, "shape", None)
            dtype = getattr(frame_bgr, "dtype", type(frame_bgr).__name__)
            raise InputError(f"expected an HxWx3 uint8 BGR image, got shape {shape} and dtype {dtype}")
        if frame_bgr.shape[:2] != (self.camera.height, self.camera.width):
            raise InputError(
                f"expected a {self.camera.width}x{self.camera.height} frame (the calibrated camera), "
                f"got {frame_bgr.shape[1]}x{frame_bgr.shape[0]}"
            )
        t0 = time.perf_counter()
        norm, labels = frame_to_tiny(frame_bgr, self.table, filter=self.bilateral)
        if norm is not None and np.count_nonzero(labels) > MAX_GLOVE_FRACTION * labels.size:
            norm = None  # "no hand": see MAX_GLOVE_FRACTION
        blobs = find_blobs(labels, norm.crop) if norm is not None else []
        ms = (time.perf_counter() - t0) * 1e3
        return Prepared(tiny=None if norm is None else norm.tiny, crop=None if norm is None else norm.crop,
                        blobs=blobs, labels=labels, normalize_ms=ms)

    def estimate(self, prep: Prepared) -> TrackResult:
        """The database half of a frame: search, blend, IK (uses and updates the previous pose)."""
        timings: dict[str, float] = {"normalize": prep.normalize_ms}
        if prep.tiny is None:
            self._previous = None
            timings["total"] = prep.normalize_ms
            return TrackResult(found=False, labels=prep.labels, timings_ms=timings)
        t1 = time.perf_counter()
        idx, dist = self.searcher.search(prep.tiny, k=self.k, shortlist=self.shortlist)
        t2 = time.perf_counter()
        timings["search"] = (t2 - t1) * 1e3
        carried = self.database.poses_for_query(idx, prep.crop, self.camera)
        pose_nn = blend_poses(carried, dist)
        t3 = time.perf_counter()
        timings["blend"] = (t3 - t2) * 1e3
        pose, reproj, n_corr = pose_nn, float("nan"), 0
        if self.ik:
            vids, targets = self.correspondences(prep.blobs, prep.crop, int(idx[0]))
            n_corr = len(vids)
            previous = self._previous if self.smooth else None
            res = solve_fast(
                pose_nn, vids, targets, rest_vertices=self.glove.rest_vertices, weights=self.glove.weights,
                skeleton=self._skeleton, camera=self.camera, priors=self.priors, q_prior=pose_nn,
                q_previous=previous, iterations=self.ik_iterations,
            )
            pose, reproj = res.pose, res.residual_px
        t4 = time.perf_counter()
        timings["ik"] = (t4 - t3) * 1e3
        self._previous = pose
        kp = forward_kinematics(pose, self._skeleton)
        timings["total"] = prep.normalize_ms + (time.perf_counter() - t1) * 1e3
        return TrackResult(
            found=True, pose=pose, pose_nn=pose_nn, keypoints_mm=kp, keypoints_px=self.camera.project(kp),
            reprojection_px=reproj, n_correspondences=n_corr, neighbours=idx, neighbour_distances=dist,
            tiny=prep.tiny, crop=prep.crop, labels=prep.labels, timings_ms=timings,
        )

    def correspondences(
        self, blobs: list[tuple[int, np.ndarray]], crop: Crop, neighbour: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(vertex ids (M,), observed pixels (M, 2) OpenCV) from the query's blobs and a neighbour's patches."""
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


def find_blobs(labels: np.ndarray, crop: Crop) -> list[tuple[int, np.ndarray]]:
    """The query's patch blobs inside the crop: (colour, centroid (2,) in continuous image pixels)."""
    x0 = max(int(crop.cx - crop.half_size), 0)
    y0 = max(int(crop.cy - crop.half_size), 0)
    x1 = min(int(np.ceil(crop.cx + crop.half_size)), labels.shape[1])
    y1 = min(int(np.ceil(crop.cy + crop.half_size)), labels.shape[0])
    min_px = max(4, int(MIN_BLOB_FRACTION * (2 * crop.half_size) ** 2))
    blobs = color_blobs(labels[y0:y1, x0:x1], min_pixels=min_px)
    return [(b.color, np.array(b.centroid) + np.array([x0, y0])) for b in blobs]


def load_searcher(folder: Path, database: Database) -> Searcher:
    """The Hamming index and re-rank store from codes.h5 and features.h5 (memory-mapped when possible)."""
    with art.open_artifact(art.default_path(folder, "colorglove.codes"), "colorglove.codes") as a:
        encoder = BitEncoder.from_arrays(a["encoder/feature_index"], a["encoder/thresholds"])
        codes = a["codes"]
    dts = load_dts(art.default_path(folder, "colorglove.features"))
    return Searcher(codes, database.tiny, dts, encoder)
