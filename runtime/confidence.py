"""Per-frame confidence: the chance that a tracked frame's MPJPE is under 20 mm.

The tracker knows, per frame, how well the database explained the image and
how well the fit explains the observed patches; ``frame_features`` collects
those numbers and a logistic model turns them into a probability:

    p = 1 / (1 + exp(-(b + sum_i w_i * (f_i - mean_i) / scale_i)))

The model (``MODEL``: feature means, scales, weights and intercept) is fit
offline on seeded synthetic clips with ground truth by
``colorglove.pipeline.bench.confidence.fit`` and pasted below with the preset
and clips that made it; ``confidence-fit`` in docs/confidence.md gives the
command.  It is calibrated *for that preset*: the image distances grow as a
database gets sparser, so a much smaller database (the tests' tiny one)
reports lower confidence for the same error.

Features (all finite; see ``FEATURES``; the first five enter as ``log(1 + x)``):

- ``d1``: image distance of the nearest neighbour (tiny-image distance units);
- ``d_gap``: mean distance of the k neighbours minus the nearest's (a clear
  nearest neighbour is more trustworthy than one among many equals);
- ``spread_mm``: disagreement of the k neighbours' poses: RMS distance, mm, of
  their root-relative keypoints (camera frame) to the blend's, weighted by the
  blend's weights;
- ``ik_shift_mm``: mean distance, mm, between the root-relative keypoints of the
  blended neighbours and of the final IK pose (IK that had to move far fought
  the prior);
- ``reprojection_px``: RMS patch reprojection error after IK (``REPROJ_MISSING``
  when there were no correspondences);
- ``matched``: fraction of the query's patch blobs that found a patch to pair with;
- ``crop_fill``: fraction of the crop's pixels the colour table calls glove (measured in
  ``Tracker.prepare``, so the pipelined tracker has it too; ``CROP_FILL_MISSING`` if unknown).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

#: MPJPE, mm, below which a frame counts as good: what the confidence predicts.
GOOD_MPJPE_MM = 20.0
FEATURES = ("d1", "d_gap", "spread_mm", "ik_shift_mm", "reprojection_px", "matched", "crop_fill")
#: A glove seen with a lower confidence is reported as "no hand" (``Tracker.min_confidence``).  On six
#: held-out clips of the small preset (docs/confidence.md) it rejects 2 of 276 frames under 20 mm, 23% of
#: the frames with a glove seen (their MPJPE 28.3 mm -> 15.7 mm over the rest) and 204 of 207 frames
#: fed RGB-as-BGR.  0.1 would reject 8 good frames for 2 more RGB ones; 0.02 lets 24 RGB frames through.
FOUND_MIN_CONFIDENCE = 0.05
#: Stand-in reprojection error, px, for a frame without correspondences (worse than any fitted frame).
REPROJ_MISSING = 8.0
#: Stand-in crop fill when labels were not kept: a typical value, so the feature says nothing.
CROP_FILL_MISSING = 0.3


@dataclass(frozen=True)
class ConfidenceModel:
    """A logistic model over ``FEATURES``: standardised by ``mean``/``scale``, then ``weights``, ``intercept``."""

    mean: tuple[float, ...]
    scale: tuple[float, ...]
    weights: tuple[float, ...]
    intercept: float
    made_with: str = ""

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(..., len(FEATURES)) features -> (...,) probabilities in [0, 1]."""
        f = np.asarray(features, dtype=np.float64)
        mean, scale, weights = self._arrays
        z = ((f - mean) / scale) @ weights + self.intercept
        return 1.0 / (1.0 + np.exp(-np.clip(z, -40.0, 40.0)))

    @functools.cached_property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mean, scale, weights) as float64 arrays, made once (``predict`` runs every frame)."""
        return tuple(np.asarray(v, dtype=np.float64) for v in (self.mean, self.scale, self.weights))

    def to_dict(self) -> dict:
        return {"features": list(FEATURES), "mean": list(self.mean), "scale": list(self.scale),
                "weights": list(self.weights), "intercept": self.intercept, "made_with": self.made_with,
                "good_mpjpe_mm": GOOD_MPJPE_MM}


#: Fitted by ``colorglove.pipeline.bench.confidence.fit`` (see ``made_with``; docs/confidence.md has the
#: held-out calibration).  2,183 frames with the glove seen, 1,011 of them under 20 mm.
MODEL = ConfidenceModel(
    mean=(1.888065, 0.62872, 3.61522, 3.163787, 2.04671, 0.829991, 0.192737),
    scale=(0.852262, 0.286698, 0.598101, 0.698776, 0.806111, 0.218484, 0.04467),
    weights=(-0.217506, -0.175902, -0.421428, -1.286369, -0.462511, 1.010677, -0.212553),
    intercept=-0.98809,
    made_with="preset small (4,000 entries; artifacts/small built from main d24d861), IK + smoothing, MPJPE < 20 mm, "
              "C=0.1; 14 seeded synth clips of 3-6 s: the build's training clips (medley plain and cluttered, letters "
              "t00-t02 plain and cluttered, t03 plain) and seed names confidence:<motion>:<background> for alphabet/cluttered, "
              "free/cluttered, free/plain, jiggle/plain, open-close/cluttered, rigid/plain; plus the two medleys, "
              "alphabet/cluttered and free/cluttered fed RGB-as-BGR",
)


#: The same model fitted on tracking with the label refinement on (``track.label_refine_rounds`` > 0):
#: the refinement fits the labels, not the patch centroids, so its centroid reprojection is larger and
#: ``MODEL`` under-rates its frames (expected calibration error 0.235 against 0.085 on the bench's
#: confidence clips; docs/accuracy-levers.md).  Fitted by docs/accuracy/fit_confidence_refined.py on
#: 2,049 frames with the glove seen, 1,640 of them under 20 mm.
MODEL_REFINED = ConfidenceModel(
    mean=(1.410223, 0.500501, 3.233535, 2.85266, 1.841887, 0.937258, 0.166409),
    scale=(0.710025, 0.386058, 0.487509, 0.588166, 0.594147, 0.130356, 0.035572),
    weights=(-0.629568, -0.160403, -0.080605, -0.482543, -0.856581, 0.683273, 0.09601),
    intercept=2.148924,
    made_with="preset default (100,000 entries), IK + label refinement (2 rounds) + smoothing, MPJPE < 20 mm, "
              "C=0.1; 15 seeded synth clips: the build's training clips (medley plain and cluttered, letters "
              "t00-t02 plain and cluttered, t03 plain) and seed names confidence:<motion>:<background> (4 s) for "
              "alphabet/cluttered, free/cluttered, free/plain, jiggle/plain, open-close/cluttered, rigid/plain; "
              "plus the two medleys, alphabet/cluttered and free/cluttered fed RGB-as-BGR",
)


def model_for(*, refined: bool) -> ConfidenceModel:
    """The confidence model of a tracker with (``refined``) or without the label refinement."""
    return MODEL_REFINED if refined else MODEL


def frame_features(
    *,
    distances: np.ndarray,
    weights: np.ndarray,
    neighbour_keypoints: np.ndarray,
    blend_keypoints: np.ndarray,
    final_keypoints: np.ndarray,
    reprojection_px: float,
    n_blobs: int,
    n_matched: int,
    crop_fill: float | None,
) -> np.ndarray:
    """The ``FEATURES`` vector (7,) float64 of one frame.

    distances, weights: (k,) image distances of the neighbours and their blend weights (sum 1).
    neighbour_keypoints: (k, 21, 3) mm, camera frame, of the neighbours' poses carried into the
    query camera; blend_keypoints, final_keypoints: (21, 3) mm of the blend and of the final pose.
    reprojection_px: RMS after IK (NaN: none).  n_blobs, n_matched: query blobs and those paired.
    crop_fill: glove fraction of the crop, or None when unknown.
    """
    d = np.asarray(distances, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    nk = np.asarray(neighbour_keypoints, dtype=np.float64)
    nk = nk - nk[:, :1]
    bk = np.asarray(blend_keypoints, dtype=np.float64)
    bk = bk - bk[:1]
    fk = np.asarray(final_keypoints, dtype=np.float64)
    fk = fk - fk[:1]
    spread = math.sqrt(float((w[:, None] * np.sum((nk - bk) ** 2, axis=2)).sum() / nk.shape[1]))
    shift = float(np.linalg.norm(fk - bk, axis=1).mean())
    reproj = float(reprojection_px) if math.isfinite(reprojection_px) else REPROJ_MISSING
    matched = n_matched / n_blobs if n_blobs else 0.0
    fill = CROP_FILL_MISSING if crop_fill is None or not math.isfinite(crop_fill) else float(crop_fill)
    # Distances and errors enter as log(1 + x): their effect on the odds flattens as they grow
    # (held out across clip sets this gave a slightly better ranking than the raw values).
    raw = np.array([float(d[0]), float(d.mean() - d[0]), spread, shift, min(reproj, 3 * REPROJ_MISSING)])
    return np.concatenate([np.log1p(np.maximum(raw, 0.0)), [matched, fill]])


def crop_fill(labels: np.ndarray | None, crop) -> float | None:
    """Fraction of the crop's (in-image) pixels that ``labels`` (H, W) uint8 calls glove (> 0); None without labels."""
    if labels is None or crop is None:
        return None
    x0 = max(int(crop.cx - crop.half_size), 0)
    y0 = max(int(crop.cy - crop.half_size), 0)
    x1 = min(int(math.ceil(crop.cx + crop.half_size)), labels.shape[1])
    y1 = min(int(math.ceil(crop.cy + crop.half_size)), labels.shape[0])
    if x1 <= x0 or y1 <= y0:
        return 0.0
    return float(np.count_nonzero(labels[y0:y1, x0:x1])) / float((x1 - x0) * (y1 - y0))
