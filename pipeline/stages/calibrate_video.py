"""Colour calibration from a short video, no masks: `colorglove calibrate-colors --video CLIP`.

The user shows the gloved hand for about ten seconds, moving it, and (optionally) the empty
scene for the last few seconds (``empty_seconds``).  Then:

1. **Glove pixels.**  The background is the per-pixel median of the empty frames (or, with
   none, of every frame: a moving hand leaves each pixel most of the time), scaled per channel
   to each hand frame's exposure (``exposure_matched``: auto exposure hunts).  A pixel of a hand
   frame is foreground when it differs from that background by more than ``FG_THRESHOLD`` code
   values in some channel after the tracker's bilateral filter, and saturated (glove paint is;
   skin and shadows mostly are not: ``MIN_SATURATION``).
2. **Clusters.**  The foreground pixels are clustered (k-means, ``N_CLUSTERS``) in
   ``match_features``: Chong coordinates of the pixels white-balanced by the empty scene
   (``grey_world_gains``: the scene's mean is taken to be grey, which undoes most of a webcam's
   white-balance error and the room light's colour), with the brightness direction weighted by
   ``BRIGHTNESS_WEIGHT`` (shading and exposure move a colour along it, the camera much less).
3. **Matching.**  The clusters are matched to the glove's ten colours (the palette's sRGB in the
   same features): one translation ``t`` is the one under which the most colours find a
   cluster (``match_clusters``); each colour then takes a cluster of its own (Hungarian
   assignment, up to ``ONE_TO_ONE_MAX``), every other cluster joins the colour it is nearest to,
   or the background when it is farther than ``MATCH_MAX`` from every colour; a hue group a
   clipped channel moved together gets a translation of its own; then ``AFFINE_ROUNDS`` times
   the clusters are matched again under an affine map fitted to the matches (a colour matrix
   or gamma stretches the palette).
   **Other cameras**: when these labels lose a colour, or their table tracks fewer than 3 frames
   well (step 5), the clusters are labelled again under camera models fitted to the whole
   palette (``camera_candidates``: a 3x3 colour matrix, a power and a translation; several
   local optima of the fit), and the tracker keeps the one whose table tracks the most frames
   well (without a database to track with: the lowest-cost fit's, unverified).  A colour no
   labelling matches is an error naming it.
4. **Provisional table.**  The matched pixels are label masks; ``fit_color_models`` and
   ``bake_table`` (the same as for painted masks) make the table.
5. **Refinement by the tracker** (with an artifacts folder holding a database), ``REFINE_ROUNDS``
   times: track the hand frames with the last table; on frames where the fit is good (found,
   at least ``REFINE_MIN_CORRESPONDENCES`` patch correspondences, reprojection under
   ``REFINE_MAX_REPROJ_PX``), render the tracked pose's exact labels and retrain on them: inside
   each rendered patch (``REFINE_INTERIOR_PX`` from its edge) the rendered label even where the
   table disagreed, at the seams only where they agree (the tracked pose is a few pixels off),
   and everything more than ``REFINE_BACKGROUND_GAP_PX`` outside the rendered hand as
   background.  Fewer than 3 such frames in the first round (for every labelling tried) is an
   error: the provisional table is not good enough to keep; a round whose table tracks fewer
   frames well than ``REFINE_KEEP_FRACTION`` of its predecessor's is not kept.

Writes colors_user.h5 (``calibration`` = "user", ``method`` = "video") and a review sheet PNG:
frames with their labels, pixel counts per colour, and which colours the refinement found
confused.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np

from colorglove.pipeline.stages.calibrate_colors import IGNORE_LABEL
from colorglove.runtime.colorspace import bgr_to_chong
from colorglove.runtime.errors import InputError
from colorglove.runtime.normalize import N_COLORS, N_LABELS, bilateral

log = logging.getLogger("colorglove")

#: Foreground: largest per-channel difference from the background, 8-bit code values.
FG_THRESHOLD = 40
#: Foreground pixels must be this saturated (OpenCV HSV S, 0..255): glove paint is, skin is not.
MIN_SATURATION = 90
#: Pixels around the foreground left out of the background's training pixels.
RING_PX = 6
#: k-means clusters of the foreground's Chong coordinates.
N_CLUSTERS = 24
#: Chong pixels clustered (subsampled, seeded).
MAX_CLUSTER_PIXELS = 60_000
#: Largest Chong distance from a cluster to its colour (after the illuminant translation).
MATCH_MAX = 7.0
#: Largest Chong distance of a one-to-one (colour, cluster) match (see ``match_clusters``).
ONE_TO_ONE_MAX = 15.0
#: Rounds of matching again under an affine map of the palette (``_affine_rematch``) ...
AFFINE_ROUNDS = 2
#: ... fitted with this ridge towards the translation (feature units squared).
AFFINE_RIDGE = 50.0
#: The camera model (``fit_camera``): random starts besides the default camera, their spread
#: (matrix entries and log power), the ridge towards the default camera, and the darkest linear
#: value a colour is clipped to (the log of the Chong features).
CAMERA_STARTS, CAMERA_START_SPREAD, CAMERA_PRIOR = 8, 0.15, 5.0
#: Most labellings under fitted cameras the tracker tries when the translation's table is refused.
CAMERA_CANDIDATES = 3
CAMERA_MIN_LINEAR = 1e-4
#: Fewest colours that must agree on a second translation (``match_clusters``).
SECOND_GROUP_MIN = 3
#: Weight of the brightness direction in the matching features (``match_features``): shading and
#: exposure move a colour along it, a camera's colour response much less so.
BRIGHTNESS_WEIGHT = 0.3
#: Rounds of refinement by the tracker (each tracks the hand frames with the last round's table).
REFINE_ROUNDS = 2
#: Pixels from a rendered patch's edge beyond which the refinement trusts the tracked label.
REFINE_INTERIOR_PX = 2
#: A round's table is kept when it tracks at least this fraction of its predecessor's well-tracked frames.
REFINE_KEEP_FRACTION = 1.0
#: Pixels beyond the rendered hand's outline from which the refinement trains background.
REFINE_BACKGROUND_GAP_PX = 2
#: Frames whose pixels train the table (spread evenly over the hand frames).
N_TRAIN_FRAMES = 12
#: A tracked frame is good enough to refine on with this many correspondences ...
REFINE_MIN_CORRESPONDENCES = 8
#: ... and a reprojection error under this, px.
REFINE_MAX_REPROJ_PX = 5.0


class VideoCalibrationError(InputError):
    """The video does not show what the calibration needs (the message says what is missing)."""


class TrackRefusedError(VideoCalibrationError):
    """The provisional table tracks too few frames well to refine on (``_refine``'s first round)."""


def _read(source: str, max_frames: int, empty_frames: int = 0) -> tuple[list[np.ndarray], float]:
    """The first ``max_frames`` frames of ``source`` and its frame rate.  From a camera, which records
    exactly that long, the user is told when to show the hand and when to take it out of view
    (the last ``empty_frames``)."""
    from colorglove.runtime.video import open_source

    live = str(source).isdigit()
    if live:
        log.info("recording %.3g s from camera %s: show the gloved hand, turning it, for %.3g s%s", max_frames / 30.0,
                 source, (max_frames - empty_frames) / 30.0,
                 f", then take it out of view for the last {empty_frames / 30.0:.3g} s" if empty_frames else "")
    frames, ts = [], []
    for i, t, frame in open_source(source):
        frames.append(frame)
        ts.append(t)
        if live and empty_frames and i + 1 == max_frames - empty_frames:
            log.info("now take the hand out of view (%.3g s of the empty scene)", empty_frames / 30.0)
        if i + 1 >= max_frames:
            break
    fps = (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else 30.0
    return frames, fps


def exposure_matched(frame: np.ndarray, background: np.ndarray) -> np.ndarray:
    """``background`` (H, W, 3) uint8 scaled per channel to ``frame``'s exposure: by the median
    ratio frame / background over the whole frame (the hand covers a small part of it).

    Why: a webcam's auto exposure hunts (+-0.7 EV under ``exposure``), so a hand frame differs
    from the empty scene's median everywhere; measured on that condition, 34 % of the foreground
    pixels that are not glove were matched to a glove colour before this, 5 % after."""
    f = frame.reshape(-1, 3).astype(np.float32)
    b = background.reshape(-1, 3).astype(np.float32)
    ok = (b > 8).all(axis=1) & (b < 247).all(axis=1) & (f < 250).all(axis=1)  # neither dark nor clipped
    if ok.sum() < 100:
        return background
    ratio = np.median(f[ok] / b[ok], axis=0)
    return np.clip(background.astype(np.float32) * ratio, 0, 255).astype(np.uint8)


def grey_world_gains(background: np.ndarray) -> np.ndarray:
    """(3,) linear-RGB gains (R, G, B; mean 1) of the empty scene's colour cast, grey-world estimate.

    The scene's mean colour in linear light is taken to be grey: dividing a frame's linear RGB by
    these gains undoes most of a white-balance error and the room light's colour together, before
    the glove pixels are matched to the palette (which is sRGB under neutral light).  Under a
    2,800 K cast the gains are about (2.1, 0.7, 0.2)."""
    from colorglove.runtime.colorspace import srgb_to_linear

    lin = srgb_to_linear(np.ascontiguousarray(background[..., ::-1]).reshape(-1, 3)).astype(np.float64)
    g = np.maximum(lin.mean(axis=0), 1e-4)
    return g / g.mean()


def match_features(bgr: np.ndarray, gains: np.ndarray | None = None) -> np.ndarray:
    """(..., 3) features in which glove pixels are clustered and matched to the palette.

    bgr: (..., 3) uint8 BGR pixels; gains: ``grey_world_gains`` (None: none).  Chong coordinates of
    the white-balanced linear RGB, with the component along the brightness direction (``CHONG_A @
    (1, 1, 1)``: a change of exposure or shading moves a colour along it) scaled by
    ``BRIGHTNESS_WEIGHT``: matching is then by chroma mostly (measured on the webcam bench's
    calibration clips, the matched clusters' labels right on glove pixels, plain Chong -> these
    features with the grey-world gains: default 0.78 -> 0.93, warm 0.68 -> 0.89, matrix 0.19 -> 0.73)."""
    from colorglove.runtime.colorspace import srgb_to_linear

    lin = srgb_to_linear(np.ascontiguousarray(np.asarray(bgr)[..., ::-1])).astype(np.float32)
    if gains is not None:
        lin = lin / np.asarray(gains, np.float32)
    return linear_match_features(lin)


def linear_match_features(lin: np.ndarray) -> np.ndarray:
    """``match_features`` of (..., 3) linear RGB in [0, 1] (float; already white-balanced)."""
    from colorglove.runtime.colorspace import CHONG_A, linear_rgb_to_xyz, xyz_to_chong

    c = xyz_to_chong(linear_rgb_to_xyz(np.asarray(lin, np.float32))).astype(np.float64)
    d = CHONG_A @ np.ones(3)
    d /= np.linalg.norm(d)
    return c - (1.0 - BRIGHTNESS_WEIGHT) * (c @ d)[..., None] * d


def glove_pixels(frames: list[np.ndarray], background: np.ndarray) -> list[np.ndarray]:
    """(H, W) bool foreground-and-saturated mask of each (bilateral-filtered) frame.

    The background is matched to each frame's exposure first (``exposure_matched``)."""
    kernel = np.ones((3, 3), np.uint8)
    out = []
    for f in frames:
        bg = exposure_matched(f, background)
        diff = np.abs(f.astype(np.int16) - bg.astype(np.int16)).max(axis=2)
        sat = cv2.cvtColor(f, cv2.COLOR_BGR2HSV)[..., 1]
        m = ((diff > FG_THRESHOLD) & (sat >= MIN_SATURATION)).astype(np.uint8)
        out.append(cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel).astype(bool))
    return out


def palette_chong(palette_rgb: np.ndarray) -> np.ndarray:
    """(10, 3) Chong coordinates of the glove's sRGB colours (rows = labels 1..10)."""
    bgr = np.ascontiguousarray(np.asarray(palette_rgb, dtype=np.uint8)[None, :, ::-1])
    return bgr_to_chong(bgr)[0].astype(np.float64)


def match_clusters(centres: np.ndarray, palette: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Label every cluster centre (K, 3) with a glove colour 1..10 or 0 (background).

    palette: (10, 3) Chong coordinates of the colours.  The illuminant is one unknown translation
    ``t`` in Chong space: every (cluster, colour) pair proposes one, the proposal under which the
    most colours have a cluster within ``MATCH_MAX`` wins (ties: the smaller total distance), and
    ``t`` is then the mean offset of those matches.  Each cluster takes its nearest colour under
    ``t``, or the background if none is within ``MATCH_MAX``.
    Returns (labels (K,) uint8, translation (3,)).
    """
    from scipy.optimize import linear_sum_assignment

    best = (-1, 0.0, np.zeros(3))
    for k in range(len(centres)):
        for j in range(len(palette)):
            t = centres[k] - palette[j]
            d = np.linalg.norm(centres[:, None, :] - (palette[None, :, :] + t), axis=2).min(axis=0)  # (10,)
            inliers = d <= MATCH_MAX
            score = (int(inliers.sum()), -float(d[inliers].sum()))
            if score > best[:2]:
                best = (*score, t)
    t = best[2]
    for _ in range(3):  # refine: mean offset of each matched colour's nearest cluster
        cost = np.linalg.norm(centres[:, None, :] - (palette[None, :, :] + t), axis=2)  # (K, 10)
        nearest = np.argmin(cost, axis=0)
        ok = cost[nearest, np.arange(len(palette))] <= MATCH_MAX
        if ok.any():
            t = np.mean(centres[nearest[ok]] - palette[ok], axis=0)
    cost = np.linalg.norm(centres[:, None, :] - (palette[None, :, :] + t), axis=2)
    labels = (np.argmin(cost, axis=1) + 1).astype(np.uint8)
    labels[cost.min(axis=1) > MATCH_MAX] = 0
    # Each colour then takes a cluster of its own (Hungarian), up to ONE_TO_ONE_MAX away: a camera's
    # colour response is not quite a translation (measured under a warm white balance: lime lands
    # 9.5 from its place, nearer yellow's cluster than its own, so nearest-colour alone lost it).
    rows, cols = linear_sum_assignment(cost)
    close = cost[rows, cols] <= ONE_TO_ONE_MAX
    labels[rows[close]] = (cols[close] + 1).astype(np.uint8)
    # A second group: colours still without a cluster may share a translation of their own.  A camera
    # that clips a channel moves a whole hue group together (measured under a 2,800 K cast: red,
    # orange, yellow and lime all 16-18 from their places under the blue group's translation, but
    # within 2 of one another's); at least SECOND_GROUP_MIN colours must agree, so a lone skin or
    # shadow cluster never becomes a colour.  One-to-one only (Hungarian), within MATCH_MAX.
    missing = np.setdiff1d(np.arange(len(palette)), labels[labels > 0].astype(int) - 1)
    free = np.flatnonzero(labels == 0)
    if len(missing) >= SECOND_GROUP_MIN and len(free) >= SECOND_GROUP_MIN:
        best2 = (-1, 0.0, None)
        for k in free:
            for j in missing:
                t2 = centres[k] - palette[j]
                c2 = np.linalg.norm(centres[free][:, None, :] - (palette[missing][None, :, :] + t2), axis=2)
                r2, k2 = linear_sum_assignment(c2)
                ok2 = c2[r2, k2] <= MATCH_MAX
                score = (int(ok2.sum()), -float(c2[r2, k2][ok2].sum()))
                if score > best2[:2]:
                    best2 = (*score, t2)
        if best2[0] >= SECOND_GROUP_MIN:
            t2 = best2[2]
            c2 = np.linalg.norm(centres[free][:, None, :] - (palette[missing][None, :, :] + t2), axis=2)
            r2, k2 = linear_sum_assignment(c2)
            ok2 = c2[r2, k2] <= MATCH_MAX
            labels[free[r2[ok2]]] = (missing[k2[ok2]] + 1).astype(np.uint8)
    for _ in range(AFFINE_ROUNDS):
        labels = _affine_rematch(centres, palette, labels, t)
    return labels, t


def _labels_by_nearest_colour(centres: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Each cluster centre (K, 3) labelled by the predicted palette (10, 3) as in ``match_clusters``:
    its nearest colour within ``MATCH_MAX`` (else 0, background), then one cluster per colour
    within ``ONE_TO_ONE_MAX``.  Returns (K,) uint8, labels 1-10 or 0."""
    from scipy.optimize import linear_sum_assignment

    cost = np.linalg.norm(centres[:, None, :] - pred[None, :, :], axis=2)
    new = (np.argmin(cost, axis=1) + 1).astype(np.uint8)
    new[cost.min(axis=1) > MATCH_MAX] = 0
    rows, cols = linear_sum_assignment(cost)
    close = cost[rows, cols] <= ONE_TO_ONE_MAX
    new[rows[close]] = (cols[close] + 1).astype(np.uint8)
    return new


def _affine_rematch(centres: np.ndarray, palette: np.ndarray, labels: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Labels again under an affine map of the palette fitted to the current matches.

    A camera's colour matrix and gamma are not a translation of the features: under ``matrix``,
    green lands 8 from where the translation puts it, nearer lime's cluster, and lime took both.
    Each matched colour's nearest labelled cluster gives a (palette, centre) pair; ``centre ~ A
    palette + b`` is fitted by least squares with a ridge towards (identity, ``t``) (10 colours,
    12 unknowns: the ridge keeps a few pairs from bending it), the worst pair is dropped when it
    is off by more than ``MATCH_MAX``, and the clusters are matched again as in ``match_clusters``
    (nearest within ``MATCH_MAX``, then one cluster per colour within ``ONE_TO_ONE_MAX``).  The
    new labels are kept only when at least as many colours have a cluster."""
    js, ks = [], []
    for j in range(len(palette)):
        own = np.flatnonzero(labels == j + 1)
        if len(own):
            js.append(j)
            ks.append(own[np.argmin(np.linalg.norm(centres[own] - (palette[j] + t), axis=1))])
    if len(js) < 6:
        return labels
    js, ks = np.asarray(js), np.asarray(ks)
    prior = np.vstack([np.eye(3), t[None]])  # (4, 3): centre = [p, 1] @ prior
    ridge = AFFINE_RIDGE * np.diag([1.0, 1.0, 1.0, 0.0])
    for _ in range(2):
        x = np.hstack([palette[js], np.ones((len(js), 1))])
        m = np.linalg.solve(x.T @ x + ridge, x.T @ centres[ks] + ridge @ prior)
        res = np.linalg.norm(x @ m - centres[ks], axis=1)
        if res.max() <= MATCH_MAX or len(js) <= 6:
            break
        keep = np.arange(len(js)) != np.argmax(res)
        js, ks = js[keep], ks[keep]
    new = _labels_by_nearest_colour(centres, np.hstack([palette, np.ones((len(palette), 1))]) @ m)
    n_old, n_new = len(np.unique(labels[labels > 0])), len(np.unique(new[new > 0]))
    return new if n_new >= n_old else labels


def camera_palette(theta: np.ndarray, palette_lin: np.ndarray) -> np.ndarray:
    """(10, 3) ``match_features`` of the palette seen through the camera model ``theta`` (10,).

    palette_lin: (10, 3) the glove's colours in linear RGB (0..1, neutral light).  The model is
    what a webcam does after white balance (``grey_world_gains`` has undone that): a 3x3 colour
    matrix in linear RGB whose rows sum to 1 (white stays white; ``theta[:6]`` its off-diagonal
    entries, row by row), clipping to [0, 1], a power ``exp(theta[6])`` (a transfer curve other
    than the sRGB one the frame is decoded with: gamma 1.8 read as sRGB is about a power 1.2),
    and a translation ``theta[7:10]`` of the features (the illuminant, and the shading's mean
    brightness)."""
    m = np.eye(3)
    m[0, 1], m[0, 2], m[1, 0], m[1, 2], m[2, 0], m[2, 1] = theta[:6]
    m -= np.diag(m.sum(axis=1) - 1.0)
    lin = np.clip(palette_lin @ m.T, CAMERA_MIN_LINEAR, 1.0) ** np.exp(theta[6])
    return linear_match_features(lin) + theta[7:10]


def _camera_cost(theta: np.ndarray, centres: np.ndarray, palette_lin: np.ndarray) -> float:
    """The camera fit's objective: one cluster per colour (Hungarian) at distances capped at
    ``MATCH_MAX`` (a colour with no cluster near costs the cap, whatever the clutter), plus a
    ridge ``CAMERA_PRIOR`` on the matrix and the power (towards the default camera)."""
    from scipy.optimize import linear_sum_assignment

    cost = np.minimum(np.linalg.norm(centres[:, None, :] - camera_palette(theta, palette_lin)[None], axis=2).T,
                      MATCH_MAX)  # (10, K)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].sum() + CAMERA_PRIOR * np.sum(theta[:7] ** 2))


def fit_camera(centres: np.ndarray, palette_rgb: np.ndarray, t: np.ndarray, seed: int) -> list[tuple[float, np.ndarray]]:
    """Fit ``camera_palette``'s model to the cluster centres (K, 3), no first track needed.

    palette_rgb: (10, 3) sRGB 0..255; t: the translation ``match_clusters`` found.  Powell's
    method on ``_camera_cost`` from the default camera (identity matrix, power 1, ``t``) and from
    ``CAMERA_STARTS`` seeded random cameras around it (the capped cost has local minima: measured
    under ``matrix``, the default camera's start ends at 28.9, a random start at 16.2).
    Returns [(cost, theta (10,))] of every start, lowest cost first."""
    from scipy.optimize import minimize

    from colorglove.runtime.colorspace import srgb_to_linear

    palette_lin = srgb_to_linear(np.asarray(palette_rgb, np.uint8)).astype(np.float64)
    rng = np.random.default_rng(seed)
    starts = [np.r_[np.zeros(7), t]] + [np.r_[rng.normal(0.0, CAMERA_START_SPREAD, 7), t]
                                        for _ in range(CAMERA_STARTS)]
    fits = [minimize(_camera_cost, s0, args=(centres, palette_lin), method="Powell",
                     options={"maxiter": 20_000, "xtol": 1e-3, "ftol": 1e-4}) for s0 in starts]
    return sorted(((float(r.fun), r.x) for r in fits), key=lambda f: f[0])


def camera_labels(centres: np.ndarray, palette_rgb: np.ndarray, labels: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The clusters (K, 3) labelled under the camera ``theta`` (``camera_palette``): each cluster
    takes its nearest colour of the camera's palette within ``MATCH_MAX``, then one cluster per
    colour within ``ONE_TO_ONE_MAX`` (as in ``match_clusters``); a cluster the camera leaves to
    the background keeps ``labels``' colour (a colour spread over several clusters, blue in a
    channel a warm cast clips, has some beyond ``MATCH_MAX`` of any smooth camera's palette,
    which the translation's second group finds).  Returns (K,) uint8."""
    from colorglove.runtime.colorspace import srgb_to_linear

    new = _labels_by_nearest_colour(
        centres, camera_palette(theta, srgb_to_linear(np.asarray(palette_rgb, np.uint8)).astype(np.float64)))
    return np.where(new > 0, new, labels).astype(np.uint8)


def camera_candidates(centres: np.ndarray, palette_rgb: np.ndarray, labels: np.ndarray, t: np.ndarray,
                      seed: int) -> list[tuple[np.ndarray, dict]]:
    """Other labellings of the clusters, under fitted cameras: up to ``CAMERA_CANDIDATES``
    distinct ones (differing from ``labels`` and from one another), from the lowest-cost fit of
    ``fit_camera`` up.  Returns [(labels (K,), info)].

    Why: under another colour matrix and gamma (the ``matrix`` webcam) the translation puts
    green where lime's cluster is, cyan among the background's and pink on magenta; the affine
    rematch starts from those matches and cannot leave them.  A camera model with 7 parameters
    fitted over the whole palette can, but the clusters alone do not always tell which fit is
    right (measured under ``matrix``: the lowest-cost fit put orange on red's largest cluster;
    the exact labels' own fit costs more).  So these are candidates the tracker judges (``run``:
    the one whose table tracks the most frames well), used only when the translation's labels
    lose a colour or their table tracks too few frames well."""
    out: list[tuple[np.ndarray, dict]] = []
    seen = [labels]
    for cost, theta in fit_camera(centres, palette_rgb, t, seed):
        new = camera_labels(centres, palette_rgb, labels, theta)
        if any(np.array_equal(new, old) for old in seen):
            continue
        seen.append(new)
        out.append((new, {"camera_theta": theta.tolist(), "camera_cost": cost,
                          "camera_relabelled_clusters": int(np.sum(new != labels))}))
        if len(out) >= CAMERA_CANDIDATES:
            break
    return out


class Clusters:
    """The training frames' foreground pixels clustered (``provisional_masks``), so that label
    masks for another labelling of the clusters cost no second k-means."""

    def __init__(self, fg: list[np.ndarray], ids: list[np.ndarray], centres: np.ndarray):
        self.fg, self.ids, self.centres = fg, ids, centres

    def masks(self, labels: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """(label masks (H, W) uint8, pixels per label (11,)) of cluster labels (K,)."""
        masks = []
        counts = np.zeros(N_LABELS, np.int64)
        for m, ids in zip(self.fg, self.ids, strict=True):
            mask = np.zeros(m.shape, np.uint8)
            mask[m] = labels[ids]
            # unmatched foreground (skin, shadows) and a ring around the foreground (glove in shadow, the
            # filter's blur) are not trained as background: they may be glove
            near = cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=RING_PX).astype(bool)
            mask[(near & ~m) | (m & (mask == 0))] = IGNORE_LABEL
            masks.append(mask)
            counts += np.bincount(mask[mask != IGNORE_LABEL].ravel(), minlength=256)[:N_LABELS]
        return masks, counts


def _missing_error(counts: np.ndarray) -> VideoCalibrationError | None:
    from colorglove.runtime.glove import GloveColor

    missing = [c for c in range(1, N_COLORS + 1) if counts[c] < 50]
    if not missing:
        return None
    names = ", ".join(GloveColor(c).name.lower() for c in missing)
    return VideoCalibrationError(f"no pixels of {names} were found: show every side of the glove in the video")


def provisional_masks(filtered: list[np.ndarray], fg: list[np.ndarray], palette_rgb: np.ndarray, seed: int,
                      gains: np.ndarray | None = None, clusters_out: list | None = None) -> tuple[list[np.ndarray], dict]:
    """Cluster the foreground in ``match_features`` (white-balanced by ``gains``), match to the
    colours (``match_clusters``): (label masks, info).  ``clusters_out``: a list the ``Clusters``
    are appended to (for ``camera_candidates``' labellings).  A colour with (almost) no pixels
    is a ``VideoCalibrationError`` naming it (after the ``Clusters`` are appended)."""
    from sklearn.cluster import KMeans

    rng = np.random.default_rng(seed)
    chong = [match_features(f, gains) for f in filtered]
    pool = np.concatenate([c[m] for c, m in zip(chong, fg, strict=True)])
    if len(pool) < 50 * N_COLORS:
        raise VideoCalibrationError(f"only {len(pool)} glove-like pixels in the video: is the gloved hand in view, "
                                    "and does the empty part of the video (if any) come last?")
    sample = pool[rng.choice(len(pool), min(MAX_CLUSTER_PIXELS, len(pool)), replace=False)]
    km = KMeans(n_clusters=N_CLUSTERS, n_init=3, random_state=seed).fit(sample.astype(np.float64))
    palette = match_features(np.asarray(palette_rgb, dtype=np.uint8)[:, ::-1])
    labels, t = match_clusters(km.cluster_centers_, palette)
    ids = [km.predict(c[m].astype(np.float64)) if m.any() else np.zeros(0, np.int64)
           for c, m in zip(chong, fg, strict=True)]
    clusters = Clusters(fg, ids, km.cluster_centers_)
    if clusters_out is not None:
        clusters_out.append(clusters)
    masks, counts = clusters.masks(labels)
    info = {"translation": t.tolist(), "cluster_labels": labels.tolist(), "pixels": counts.tolist()}
    error = _missing_error(counts)
    if error is not None:
        error.info = info
        raise error
    return masks, info


def _fit(images, masks, seed):
    """Table from (filtered) images and masks (``IGNORE_LABEL``: pixels of unknown label)."""
    from colorglove.pipeline.stages.calibrate_colors import bake_table, fit_color_models

    models = fit_color_models(images, masks, random_state=seed, filter=False)
    return bake_table(models), models


def run(cfg, artifacts: Path | str, source: str, *, empty_seconds: float = 0.0, max_seconds: float = 20.0,
        refine: bool = True, review: Path | str | None = None, overwrite: bool = False) -> Path:
    """Calibrate the glove's colours from a video (see the module doc); writes ARTIFACTS/colors_user.h5."""
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.glove import PALETTE_RGB
    from colorglove.runtime.glove_design import design_id, glove_of_path
    from colorglove.runtime.live_setup import USER_COLORS_FILENAME

    artifacts = Path(artifacts)
    out = artifacts / USER_COLORS_FILENAME
    seed = seed_for(cfg, "calibrate-colors-video")
    frames, fps = _read(str(source), int(max_seconds * 30), int(round(empty_seconds * 30)))
    n_empty = int(round(empty_seconds * fps))
    if n_empty >= len(frames) - 4:
        raise VideoCalibrationError(f"the video has {len(frames)} frames, too few for {empty_seconds} s of empty scene")
    filtered = [bilateral(f) for f in frames]
    hand = filtered[: len(filtered) - n_empty] if n_empty else filtered
    empty = filtered[len(filtered) - n_empty:] if n_empty else filtered
    background = np.median(np.stack(empty[:: max(1, len(empty) // 40)]), axis=0).astype(np.uint8)
    pick = np.unique(np.linspace(0, len(hand) - 1, min(N_TRAIN_FRAMES, len(hand))).round().astype(int))
    train = [hand[i] for i in pick]
    fg = glove_pixels(train, background)
    gains = grey_world_gains(background)
    clusters: list[Clusters] = []
    try:
        masks, info = provisional_masks(train, fg, PALETTE_RGB[1:], seed, gains, clusters_out=clusters)
        first_error = None
    except VideoCalibrationError as exc:
        if not clusters:  # too few glove-like pixels: no labelling helps
            raise
        masks, info, first_error = None, exc.info, exc
    info["white_balance_gains"] = gains.tolist()
    empty_masks = []
    if n_empty:  # the empty scene is all background
        for i in np.unique(np.linspace(0, n_empty - 1, min(3, n_empty)).round().astype(int)):
            empty_masks.append((empty[i], np.zeros(empty[i].shape[:2], np.uint8)))
    can_refine = refine and (artifacts / "database.h5").is_file()
    hand_frames = frames[: len(frames) - n_empty] if n_empty else frames
    background_frames = [empty[i] for i in range(0, len(empty), max(1, len(empty) // 3))] if n_empty else []

    def attempt(masks_: list[np.ndarray]):
        """(table, refinement info) from provisional masks; TrackRefusedError when the tracker cannot use it."""
        images = train[: len(pick)] + [im for im, _ in empty_masks]
        table_, _ = _fit(images, list(masks_) + [m for _, m in empty_masks], seed)
        if not can_refine:
            return table_, {"frames": 0}
        return _refine(artifacts, hand_frames, table_, seed, background_frames=background_frames)

    result = None
    if masks is not None:
        log.info("video calibration: provisional table from %d frames (%s glove pixels)", len(pick),
                 f"{sum(info['pixels'][1:]):,}")
        try:
            result = attempt(masks)
        except TrackRefusedError as exc:
            first_error = exc
    if result is None:
        # The translation's labels lost a colour or gave a table the tracker cannot use: label the
        # clusters under fitted camera models (a colour matrix, a gamma); the tracker judges them
        # (the one whose table tracks the most frames well), and without a tracker the fit's cost.
        scored = []
        for labels, cam in camera_candidates(clusters[0].centres, PALETTE_RGB[1:], np.asarray(info["cluster_labels"]),
                                             np.asarray(info["translation"]), seed):
            cand_masks, counts = clusters[0].masks(labels)
            if _missing_error(counts) is not None:
                continue
            images = train[: len(pick)] + [im for im, _ in empty_masks]
            table_, _ = _fit(images, list(cand_masks) + [m for _, m in empty_masks], seed)
            n_good = _count_well_tracked(artifacts, hand_frames, table_) if can_refine else 0
            log.info("video calibration: the clusters under a fitted camera (cost %.1f, %d clusters relabelled)%s",
                     cam["camera_cost"], cam["camera_relabelled_clusters"],
                     f": {n_good} of {len(hand_frames)} frames tracked well" if can_refine else "")
            scored.append((n_good, -cam["camera_cost"], labels, cam, counts, cand_masks))
        if scored:
            n_good, _, labels, cam, counts, cand_masks = max(scored, key=lambda c: c[:2])
            try:
                result = attempt(cand_masks)
                info.update(cam, cluster_labels=labels.tolist(), pixels=counts.tolist())
            except TrackRefusedError:
                pass
        if result is None:
            raise type(first_error)(f"{first_error} (also tried {len(scored)} labellings of the colours under "
                                    "fitted camera models)") from None
    table, refined = result
    gid = glove_of_path(art.default_path(artifacts, "colorglove.glove")) or design_id()
    metrics = {"provisional_pixels": info["pixels"], "illuminant_translation": info["translation"],
               "white_balance_gains": info["white_balance_gains"], "refined_frames": refined["frames"],
               "well_tracked_per_round": refined.get("well_tracked", []),
               "camera_model": None if "camera_theta" not in info else {
                   "theta": info["camera_theta"], "cost": info["camera_cost"],
                   "relabelled_clusters": info["camera_relabelled_clusters"]}}
    p_out = art.write_artifact(
        out, "colorglove.colors", config=cfg, depends=cfg.section("project"),
        datasets={"table": table.table, "confusion": np.asarray(refined.get("confusion", np.zeros((11, 11))),
                                                                  dtype=np.int64)},
        attrs={"metrics": json.dumps(metrics), "calibration": "user", "method": "video",
               "source": str(source), "glove": gid.to_json(), "n_train_frames": int(len(pick))},
    )
    review_sheet(review or artifacts / "colors_user_review.png", train[: len(pick)], table, info, refined)
    return p_out


def _count_well_tracked(artifacts: Path, frames: list[np.ndarray], table) -> int:
    """How many of ``frames`` the tracker, with colour table ``table``, tracks well (found, at least
    ``REFINE_MIN_CORRESPONDENCES`` correspondences, reprojection under ``REFINE_MAX_REPROJ_PX``)."""
    from colorglove.runtime.tracker import Tracker

    tracker = Tracker.from_artifacts(artifacts)
    tracker.table = table
    tracker.reset()
    n = 0
    for f in frames:
        r = tracker.process(f)
        n += bool(r.found and r.n_correspondences >= REFINE_MIN_CORRESPONDENCES
                  and r.reprojection_px < REFINE_MAX_REPROJ_PX)
    return n


def _refine(artifacts: Path, frames: list[np.ndarray], table, seed: int, background_frames: list,
            rounds: int = REFINE_ROUNDS) -> tuple:
    """Track with the provisional table, render the good frames' tracked labels, retrain; ``rounds``
    times, each round tracking with the last round's table (see module doc).  A round that tracks
    fewer frames well than the one before ends the refinement and its table is not kept."""
    from colorglove.runtime.tracker import Tracker

    tracker = Tracker.from_artifacts(artifacts)
    result: dict = {"frames": 0, "well_tracked": []}
    previous = table
    for k in range(max(1, int(rounds))):
        tracker.table = table
        tracker.reset()
        good = []
        for i, f in enumerate(frames):
            r = tracker.process(f)
            if r.found and r.n_correspondences >= REFINE_MIN_CORRESPONDENCES and r.reprojection_px < REFINE_MAX_REPROJ_PX:
                good.append((i, r))
        result["well_tracked"].append(len(good))
        if k == 0 and len(good) < 3:
            # Measured under a 2,800 K cast (docs/webcam.md, before white balancing): the provisional
            # table then tracked 0 frames well and, kept, tracked worse (62.9 mm, found 0.28) than the
            # build's synthetic table (31.2 mm): a table the tracker cannot use is refused, never written.
            raise TrackRefusedError(
                f"the colours found in the video track only {len(good)} of {len(frames)} frames well (found, "
                f">= {REFINE_MIN_CORRESPONDENCES} patches, reprojection under {REFINE_MAX_REPROJ_PX:g} px): the "
                "camera's colour is too far from the glove's for the video route (a strong white-balance cast, or "
                "a colour matrix that makes two of the glove's colours look alike?); set the camera's white balance "
                "to auto or daylight, its saturation / colour enhancement to neutral, and record again, or "
                "calibrate from painted masks (colorglove calibrate-colors FOLDER)")
        if k > 0 and len(good) < REFINE_KEEP_FRACTION * result["well_tracked"][-2]:
            # the last round's table tracks worse than the one it was trained from: keep that one
            log.info("video calibration: round %d's table tracked %d frames well, fewer than before: not kept",
                     k, len(good))
            return previous, result
        previous = table
        new_table, info = _refine_round(tracker, frames, good, seed, background_frames)
        log.info("video calibration: round %d refined on %d of %d well-tracked frames", k + 1, info["frames"],
                 len(good))
        table = new_table
        result.update(info)
    return table, result


def _refine_round(tracker, frames: list[np.ndarray], good: list, seed: int, background_frames: list) -> tuple:
    """One refinement: render the tracked labels of up to ``N_TRAIN_FRAMES`` of the ``good``
    (index, TrackResult) frames, keep the pixels where they agree with the table's, retrain."""
    from colorglove.pipeline.rendering.gl import Lighting, ShadedRenderer

    glove = tracker.glove
    pick = [good[int(k)] for k in np.unique(np.linspace(0, len(good) - 1, min(N_TRAIN_FRAMES, len(good))).round())]
    h, w = frames[0].shape[:2]
    cam = tracker.camera_for(w, h)
    renderer = ShadedRenderer(w, h, cam.fx, cam.fy, cam.cx, cam.cy, glove.faces)
    face_rgb = glove.palette_rgb[glove.face_color]
    images, masks = [], []
    confusion = np.zeros((N_LABELS, N_LABELS), np.int64)
    kernel = np.ones((3, 3), np.uint8)
    try:
        for i, r in pick:
            _, ids, _ = renderer.render(glove.skin(r.pose), face_rgb, Lighting())
            rendered = np.where(ids >= 0, glove.face_color[np.maximum(ids, 0)], 0).astype(np.uint8)
            seen = r.labels
            confusion += np.bincount(rendered.ravel().astype(np.int64) * N_LABELS + seen.ravel(),
                                     minlength=N_LABELS * N_LABELS).reshape(N_LABELS, N_LABELS)
            mask = np.full(rendered.shape, IGNORE_LABEL, np.uint8)
            agree = (rendered == seen) & (rendered > 0)
            mask[agree] = rendered[agree]
            # Inside a rendered patch (REFINE_INTERIOR_PX from its edge) the tracked pose's label is
            # trusted even where the table disagrees: only agreeing pixels would never correct a
            # confusion the provisional table has; at the seams the pose is a few pixels off.
            for c in range(1, N_COLORS + 1):
                inner = cv2.erode((rendered == c).astype(np.uint8), np.ones((3, 3), np.uint8),
                                  iterations=REFINE_INTERIOR_PX).astype(bool)
                mask[inner] = c
            # Beyond the rendered hand is background whatever the table says: one glove is in view,
            # so skin or clutter the table took for a colour is trained out.  Why 2 px, not 6: the
            # masks' table learns the glove's immediate surroundings as background (it trains every
            # pixel off the glove).  Measured on the webcam bench's default footage: with 6 px the
            # refined table tracked fewer frames well than the provisional one (133 against 136) and
            # was dropped; with 2 px it is kept (138), and the test clip's MPJPE went 17.4 -> 15.4 mm
            # (the masks' table: 16.4).
            far = cv2.dilate((rendered > 0).astype(np.uint8), kernel, iterations=REFINE_BACKGROUND_GAP_PX) == 0
            mask[far] = 0
            images.append(bilateral(frames[i]))
            masks.append(mask)
    finally:
        renderer.close()
    for b in background_frames:
        images.append(b)
        masks.append(np.zeros(b.shape[:2], np.uint8))
    new_table, _ = _fit(images, masks, seed)
    return new_table, {"frames": len(pick), "confusion": confusion}


def review_sheet(path: Path | str, frames: list[np.ndarray], table, info: dict, refined: dict) -> Path:
    """Frames with their labels, pixel counts per colour, and the rendered-vs-seen confusion."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from colorglove.runtime.glove import PALETTE_RGB, GloveColor

    names = [GloveColor(c).name.lower() for c in range(N_LABELS)]
    show = frames[:: max(1, len(frames) // 4)][:4]
    fig, axes = plt.subplots(2, 4, figsize=(16, 8))
    for k, ax in enumerate(axes[0]):
        ax.axis("off")
        if k < len(show):
            lab = table.classify(show[k])
            rgb = PALETTE_RGB[lab].copy()
            rgb[lab == 0] = (cv2.cvtColor(show[k], cv2.COLOR_BGR2RGB)[lab == 0] * 0.35).astype(np.uint8)
            ax.imshow(np.concatenate([cv2.cvtColor(show[k], cv2.COLOR_BGR2RGB), rgb], axis=0))
            ax.set_title(f"frame and its labels ({k + 1})")
    counts = np.asarray(info["pixels"][1:])
    ax = axes[1, 0]
    ax.bar(range(1, N_COLORS + 1), counts, color=PALETTE_RGB[1:] / 255.0)
    ax.set_xticks(range(1, N_COLORS + 1), names[1:], rotation=60, fontsize=8)
    ax.set_title("provisional training pixels per colour")
    ax = axes[1, 1]
    conf = np.asarray(refined.get("confusion", np.zeros((N_LABELS, N_LABELS))), dtype=float)
    if conf.sum():
        rows = conf / np.maximum(conf.sum(axis=1, keepdims=True), 1)
        ax.imshow(rows, cmap="viridis", vmin=0, vmax=1)
        ax.set_xticks(range(N_LABELS), names, rotation=60, fontsize=7)
        ax.set_yticks(range(N_LABELS), names, fontsize=7)
        ax.set_xlabel("seen (the table the last round tracked with)")
        ax.set_ylabel("rendered from the tracked pose")
        ax.set_title(f"confusion on {refined['frames']} refined frames (last round)")
        worst = sorted(((rows[i, j], i, j) for i in range(1, N_LABELS) for j in range(1, N_LABELS) if i != j),
                       reverse=True)[:4]
        axes[1, 2].axis("off")
        axes[1, 2].text(0, 0.9, "most confused (rendered -> seen):\n" + "\n".join(
            f"{names[i]} -> {names[j]}: {v:.1%}" for v, i, j in worst), va="top", fontsize=10)
    else:
        ax.axis("off")
        ax.text(0.5, 0.5, "not refined (no database or too few well-tracked frames)", ha="center")
        axes[1, 2].axis("off")
    axes[1, 3].axis("off")
    fig.suptitle("colorglove colour calibration from video: review")
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(path.stem + ".partial.png")
    fig.savefig(tmp, dpi=70)
    plt.close(fig)
    tmp.replace(path)
    return path
