"""Boosted binary codes for tiny images: GentleBoost similarity-sensitive coding (docs/method.md section 6).

``BoostSSC`` learns B bits ``h_n(r) = D(r)[k_n] > T_n`` on the squared
distance-transform features of ``colorglove.runtime.distance`` (16,000 integers in
``[0, MISSING_SQ]`` pixels^2) from pairs labelled ``z = +1`` (image-space
nearest neighbours) or ``-1`` (random pairs), and hands back a runtime
``BitEncoder``.  ``make_training_pairs`` draws those pairs,
``rank_of_true_neighbour`` evaluates codes as in the paper's Figure 9, and
``synthetic_tiny_images`` makes structured stand-in tiny images (a 2-D stick
hand with 20 patches) for tests and benchmarks before renders exist.

One boosting round, for every candidate feature k at once (no loop over
thresholds): features are integers, so thresholds only matter at the
distinct values ("levels") present in the data.  Map every value to its
level; a pair is on different sides of ``T_j`` exactly when
``lev(lo) <= j < lev(hi)`` with ``lo, hi = min, max(xa_k, xb_k)``.  A
difference array (``+w`` at ``lev(lo)``, ``-w`` at ``lev(hi)``) and its prefix
sum give the different-side weight ``W_d(j)`` and weighted label sum
``S_d(j)`` for all j; the same side has ``W_s = 1 - W_d``, ``S_s = S - S_d``.
With ``a + b = S_s / W_s`` and ``b = S_d / W_d`` the weighted squared error
is ``1 - S_s^2 / W_s - S_d^2 / W_d`` (weights sum to one, ``z^2 = 1``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from enum import IntEnum
from typing import NamedTuple

import cv2
import faiss
import numba
import numpy as np

from colorglove.runtime.distance import (
    BACKGROUND,
    MISSING_SQ,
    N_COLORS,
    N_FEATURES,
    TINY_SIZE,
    bruteforce_knn,
    check_tiny,
    distances_to,
    squared_distance_transforms,
)
from colorglove.runtime.errors import InputError
from colorglove.runtime.search import BitEncoder, Searcher, hamming_distances

_EPS_WEIGHT = 1e-12  # a side with less total weight than this has no say in the error


class TrainingError(InputError):
    """Bad training pairs or boosting parameters."""


class TieRule(IntEnum):
    """How ``rank_of_true_neighbour`` ranks the true neighbour among equal Hamming distances."""

    MEAN = 0  # average of the optimistic and pessimistic ranks
    PESSIMISTIC = 1  # after every entry at the same Hamming distance


# --------------------------------------------------------------------------- threshold scoring


def feature_levels(*features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct values in the features and a value -> level table.

    features: arrays of integer squared DTs in ``[0, MISSING_SQ]``.
    Returns ``(levels (L,) int64 sorted, level_of (MISSING_SQ + 1,) int64)``
    with ``levels[level_of[v]] == v`` for every value v present.
    """
    count = np.zeros(MISSING_SQ + 1, np.int64)
    for f in features:
        f = np.asarray(f)
        if not np.issubdtype(f.dtype, np.integer):
            if not np.array_equal(f, np.rint(f)):
                raise TrainingError("features must be integer squared distances (colorglove.runtime.distance)")
            f = f.astype(np.int64)
        if f.size and (f.min() < 0 or f.max() > MISSING_SQ):
            raise TrainingError(f"features must lie in [0, {MISSING_SQ}], got [{f.min()}, {f.max()}]")
        count += np.bincount(f.ravel(), minlength=MISSING_SQ + 1)
    levels = np.flatnonzero(count)
    level_of = np.searchsorted(levels, np.arange(MISSING_SQ + 1))
    return levels.astype(np.int64), level_of.astype(np.int64)


def _errors_from_cumsums(w_diff, s_diff, s_total):
    """Weighted squared error of the best (a, b) for given different-side sums (any shape)."""
    w_same = 1.0 - w_diff
    s_same = s_total - s_diff
    with np.errstate(divide="ignore", invalid="ignore"):
        t_same = np.where(w_same > _EPS_WEIGHT, s_same**2 / w_same, 0.0)
        t_diff = np.where(w_diff > _EPS_WEIGHT, s_diff**2 / w_diff, 0.0)
    return 1.0 - t_same - t_diff


def score_thresholds(
    lev_lo: np.ndarray, lev_hi: np.ndarray, w: np.ndarray, z: np.ndarray, n_levels: int
) -> np.ndarray:
    """Weighted squared error of every (feature, threshold), vectorized (numpy).

    lev_lo, lev_hi: ``(F, P)`` int level indices of ``min`` and ``max`` of the
    pair's two feature values.  w: ``(P,)`` float64 weights summing to 1.
    z: ``(P,)`` labels +-1.  Returns ``(F, n_levels - 1)`` float64: entry
    ``[f, j]`` is the error of the split ``x > levels[j]`` on feature f.
    """
    lev_lo = np.asarray(lev_lo, np.int64)
    lev_hi = np.asarray(lev_hi, np.int64)
    n_f, n_p = lev_lo.shape
    w = np.asarray(w, np.float64)
    wz = w * np.asarray(z, np.float64)
    base = (np.arange(n_f, dtype=np.int64) * n_levels)[:, None]
    idx = np.concatenate([(lev_lo + base).ravel(), (lev_hi + base).ravel()])

    def cum(v):
        signed = np.concatenate(
            [np.broadcast_to(v, (n_f, n_p)).ravel(), -np.broadcast_to(v, (n_f, n_p)).ravel()]
        )
        diff = np.bincount(idx, weights=signed, minlength=n_f * n_levels).reshape(n_f, n_levels)
        return np.cumsum(diff, axis=1)[:, : n_levels - 1]

    return _errors_from_cumsums(cum(w), cum(wz), wz.sum())


def score_thresholds_naive(
    xa: np.ndarray, xb: np.ndarray, w: np.ndarray, z: np.ndarray, thresholds: np.ndarray
) -> np.ndarray:
    """Reference for one feature: loops over thresholds and fits (a, b) directly.

    xa, xb: ``(P,)`` the feature's values on both images of each pair.
    w: ``(P,)`` weights summing to 1; z: ``(P,)`` +-1; thresholds: ``(J,)``.
    Returns ``(J,)`` weighted squared error ``sum w (z - a [h(xa) == h(xb)] - b)^2``.
    """
    xa, xb = np.asarray(xa, np.float64), np.asarray(xb, np.float64)
    w, z = np.asarray(w, np.float64), np.asarray(z, np.float64)
    out = np.empty(len(thresholds))
    for j, t in enumerate(thresholds):
        same = (xa > t) == (xb > t)
        ws, wd = w[same].sum(), w[~same].sum()
        f_same = (w[same] * z[same]).sum() / ws if ws > _EPS_WEIGHT else 0.0
        f_diff = (w[~same] * z[~same]).sum() / wd if wd > _EPS_WEIGHT else 0.0
        f = np.where(same, f_same, f_diff)
        out[j] = (w * (z - f) ** 2).sum()
    return out


@numba.njit(cache=True)
def _best_splits(lev_lo, lev_hi, feats, w, wz, s_total, n_levels, best_err, best_level):
    """Compiled ``score_thresholds`` + argmin per feature, for the features ``feats``.

    lev_lo, lev_hi: (F_all, P) uint16, feature-major.  Writes best_err[i],
    best_level[i] for feature feats[i].
    """
    n_p = lev_lo.shape[1]
    dw = np.empty(n_levels, np.float64)
    ds = np.empty(n_levels, np.float64)
    for i in range(feats.shape[0]):
        f = feats[i]
        dw[:] = 0.0
        ds[:] = 0.0
        for p in range(n_p):
            lo = lev_lo[f, p]
            hi = lev_hi[f, p]
            if lo != hi:
                dw[lo] += w[p]
                dw[hi] -= w[p]
                ds[lo] += wz[p]
                ds[hi] -= wz[p]
        cw = 0.0
        cs = 0.0
        err_best = 2.0
        j_best = 0
        for j in range(n_levels - 1):
            cw += dw[j]
            cs += ds[j]
            w_same = 1.0 - cw
            s_same = s_total - cs
            e = 1.0
            if w_same > _EPS_WEIGHT:
                e -= s_same * s_same / w_same
            if cw > _EPS_WEIGHT:
                e -= cs * cs / cw
            if e < err_best:
                err_best = e
                j_best = j
        best_err[i] = err_best
        best_level[i] = j_best


# --------------------------------------------------------------------------- the learner


class BoostSSC:
    """GentleBoost similarity-sensitive coding (Shakhnarovich 2003; Torralba et al. 2008).

    Parameters (keyword-only, stored as given):
        n_bits: code length B, a positive multiple of 8 (192 in the paper).
        random_state: seed for the per-round feature subsample.
        feature_subsample: if set, each round scores only this many features
            drawn at random (None: all 16,000).
        verbose: print one line per round.

    Learned attributes (``fit``):
        feature_index_ ``(B,)`` int64, thresholds_ ``(B,)`` float32 pixels^2,
        a_, b_ ``(B,)`` float64 (weak learner ``f = a [h(xa) == h(xb)] + b``),
        loss_ ``(B,)`` weighted squared error of each round's weak learner,
        exp_loss_ ``(B,)`` exponential loss ``mean exp(-z F)`` of the strong
        classifier after each round (never increases), levels_ the distinct
        feature values seen, fit_seconds_, encoder_ a runtime ``BitEncoder``.
    """

    def __init__(
        self,
        *,
        n_bits: int = 192,
        random_state: int = 0,
        feature_subsample: int | None = None,
        verbose: bool = False,
    ):
        self.n_bits = n_bits
        self.random_state = random_state
        self.feature_subsample = feature_subsample
        self.verbose = verbose

    def _validate(self, features_a, features_b, z):
        if not isinstance(self.n_bits, (int, np.integer)) or self.n_bits <= 0 or self.n_bits % 8:
            raise TrainingError(f"n_bits must be a positive multiple of 8, got {self.n_bits!r}")
        fa, fb = np.asarray(features_a), np.asarray(features_b)
        if fa.ndim > 2:
            fa = fa.reshape(fa.shape[0], -1)
        if fb.ndim > 2:
            fb = fb.reshape(fb.shape[0], -1)
        if fa.ndim != 2 or fa.shape != fb.shape:
            raise TrainingError(f"features_a {fa.shape} and features_b {fb.shape} must both be (P, F)")
        z = np.asarray(z)
        if z.shape != (fa.shape[0],) or not np.all(np.isin(z, (-1, 1))):
            raise TrainingError(f"z must be ({fa.shape[0]},) with values +1/-1, got shape {z.shape}")
        if len(np.unique(z)) < 2:
            raise TrainingError("z must hold both positive (+1) and negative (-1) pairs")
        fs = self.feature_subsample
        if fs is not None and not (isinstance(fs, (int, np.integer)) and 1 <= fs <= fa.shape[1]):
            raise TrainingError(f"feature_subsample must be None or an int in [1, {fa.shape[1]}], got {fs!r}")
        return fa, fb, z.astype(np.float64)

    def fit(self, features_a: np.ndarray, features_b: np.ndarray, z: np.ndarray) -> BoostSSC:
        """Learn the bits.

        features_a, features_b: ``(P, 16000)`` (or ``(P, 10, 40, 40)``) integer
        squared DTs, pixels^2, of the two images of each pair.  z: ``(P,)``
        +1 (neighbours) / -1.  Returns self.
        """
        t0 = time.perf_counter()
        fa, fb, z = self._validate(features_a, features_b, z)
        rng = np.random.default_rng(self.random_state)
        n_p, n_f = fa.shape
        levels, level_of = feature_levels(fa, fb)
        n_levels = int(levels.size)
        # feature-major level indices, computed once: every round reads them all
        lev_lo = np.empty((n_f, n_p), np.uint16)
        lev_hi = np.empty((n_f, n_p), np.uint16)
        for s in range(0, n_f, 1024):
            la = level_of[fa[:, s : s + 1024]].T
            lb = level_of[fb[:, s : s + 1024]].T
            lev_lo[s : s + 1024] = np.minimum(la, lb)
            lev_hi[s : s + 1024] = np.maximum(la, lb)
        w = np.full(n_p, 1.0 / n_p)
        strong = np.zeros(n_p)
        b_count = int(self.n_bits)
        k_sel = np.empty(b_count, np.int64)
        t_sel = np.empty(b_count, np.float32)
        a_sel, b_sel = np.empty(b_count), np.empty(b_count)
        loss, exp_loss = np.empty(b_count), np.empty(b_count)
        all_feats = np.arange(n_f, dtype=np.int64)
        for n in range(b_count):
            if self.feature_subsample is None:
                feats = all_feats
            else:
                feats = np.sort(rng.choice(n_f, size=self.feature_subsample, replace=False)).astype(np.int64)
            wz = w * z
            errs = np.empty(feats.size)
            lv = np.empty(feats.size, np.int64)
            _best_splits(lev_lo, lev_hi, feats, w, wz, float(wz.sum()), n_levels, errs, lv)
            i = int(np.argmin(errs))  # first minimum: deterministic
            k, j = int(feats[i]), int(lv[i])
            same = (lev_lo[k] > j) == (lev_hi[k] > j)  # x > levels[j]  <=>  level(x) > j
            ws, wd = w[same].sum(), w[~same].sum()
            a_plus_b = wz[same].sum() / ws if ws > _EPS_WEIGHT else 0.0
            b = wz[~same].sum() / wd if wd > _EPS_WEIGHT else 0.0
            f = np.where(same, a_plus_b, b)
            k_sel[n], t_sel[n] = k, levels[j]
            a_sel[n], b_sel[n] = a_plus_b - b, b
            loss[n] = float((w * (z - f) ** 2).sum())
            strong += f
            w = w * np.exp(-z * f)
            w /= w.sum()
            exp_loss[n] = float(np.mean(np.exp(-z * strong)))
            if self.verbose:
                print(
                    f"bit {n:4d}: feature {k:5d} T={levels[j]:5d} a={a_sel[n]:+.3f} b={b:+.3f} "
                    f"wsq={loss[n]:.4f} exp_loss={exp_loss[n]:.4f}",
                    flush=True,
                )
        self.feature_index_, self.thresholds_ = k_sel, t_sel
        self.a_, self.b_ = a_sel, b_sel
        self.loss_, self.exp_loss_ = loss, exp_loss
        self.levels_ = levels
        self.encoder_ = BitEncoder.from_arrays(k_sel, t_sel, n_features=n_f)
        self.fit_seconds_ = time.perf_counter() - t0
        return self


# --------------------------------------------------------------------------- training pairs


class TrainingPairs(NamedTuple):
    """Pairs for ``BoostSSC.fit(pairs.features_a, pairs.features_b, pairs.z)``.

    features_a, features_b: ``(P, 16000)`` uint16 exact squared DTs, pixels^2.
    z: ``(P,)`` int8, +1 neighbours / -1 random.
    source_a: ``(P,)`` int64 database entry the first image was made from
        (itself, or a perturbed copy of it).
    idx_b: ``(P,)`` int64 database entry of the second image.
    """

    features_a: np.ndarray
    features_b: np.ndarray
    z: np.ndarray
    source_a: np.ndarray
    idx_b: np.ndarray


def _shift(tiny: np.ndarray, dy: int, dx: int) -> np.ndarray:
    out = np.zeros_like(tiny)
    h, w = tiny.shape
    out[max(dy, 0) : h + min(dy, 0), max(dx, 0) : w + min(dx, 0)] = tiny[
        max(-dy, 0) : h + min(-dy, 0), max(-dx, 0) : w + min(-dx, 0)
    ]
    return out


_KERNEL3 = np.ones((3, 3), np.uint8)


def perturb_tiny(tiny: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A camera-like variant of a tiny image ``(40, 40)`` uint8 -> ``(40, 40)`` uint8.

    Shift by up to one pixel each way; with probability 1/3 each, dilate the
    glove into the background by one pixel or erode its border by one pixel
    (segmentation and crop-scale errors); then relabel 2% of the glove pixels
    to a random colour (colour classification noise).
    """
    tiny = check_tiny(tiny, name="tiny", batched=False)
    out = _shift(tiny, int(rng.integers(-1, 2)), int(rng.integers(-1, 2)))
    op = int(rng.integers(0, 3))
    if op == 1:  # dilate: background pixels take a neighbouring label
        grown = cv2.dilate(out, _KERNEL3)
        out = np.where(out == BACKGROUND, grown, out)
    elif op == 2:  # erode the glove silhouette
        keep = cv2.erode((out != BACKGROUND).astype(np.uint8), _KERNEL3)
        if keep.any():
            out = out * keep
    glove = np.flatnonzero(out.ravel() != BACKGROUND)
    n_noise = int(round(0.02 * glove.size))
    if n_noise:
        flat = out.ravel().copy()
        flat[rng.choice(glove, size=n_noise, replace=False)] = rng.integers(1, N_COLORS + 1, size=n_noise)
        out = flat.reshape(out.shape)
    return out.astype(np.uint8)


def make_training_pairs(
    db_tiny: np.ndarray,
    db_dt: np.ndarray,
    pose_vertices: np.ndarray | None = None,
    *,
    n_pairs: int,
    rng: np.random.Generator,
    perturb: Callable[[np.ndarray, np.random.Generator], np.ndarray] | None = None,
    positive_fraction: float = 0.5,
    subset_size: int = 5000,
    pose_shortlist: int = 200,
) -> TrainingPairs:
    """Positive (image-space nearest neighbour) and negative (random) pairs.

    db_tiny: ``(N, 40, 40)`` uint8.  db_dt: ``(N, 10, 40, 40)`` DTs in a form
    ``colorglove.runtime.distance.distances_to`` takes (uint16 exact squared, or uint8
    quantized); the neighbour search uses them.  pose_vertices: ``(N, V, 3)``
    float mm skinned vertices of each entry's pose (a subsample of vertices is
    enough) or None.

    Each pair's first image is a query made from a database entry i: entry i
    itself (``perturb`` None; i is then excluded from its own search) or
    ``perturb(db_tiny[i], rng)`` (a camera-like copy; i may be its own
    neighbour).  Positives (``round(positive_fraction * n_pairs)`` of them)
    pair it with its exact nearest neighbour under the image distance;
    negatives with a random other entry (the same kind of query, so that the
    codes cannot tell positives from negatives by the query alone).

    Cost control: an exact search of the whole database for every positive
    is out of reach (0.3 s per query at 100,000).  Without pose vertices the
    queries and their candidates come from one random subset of
    ``subset_size`` entries (brute force costs ~3 us per candidate, so 5,000
    positives against 5,000 entries take about a minute).  With pose vertices
    the candidates of query i are its ``pose_shortlist`` nearest entries in
    pose distance (RMS vertex distance, exact faiss L2 search over the whole
    database), confirmed by the exact image distance.

    Returns ``TrainingPairs`` with features computed exactly from the tiny
    images (never from a quantized db_dt).
    """
    db_tiny = check_tiny(db_tiny, name="db_tiny", batched=True)
    n = db_tiny.shape[0]
    if n < 2:
        raise TrainingError(f"need at least 2 database entries, got {n}")
    if int(n_pairs) < 2:
        raise TrainingError(f"n_pairs must be >= 2, got {n_pairs}")
    if not 0.0 < positive_fraction < 1.0:
        raise TrainingError(f"positive_fraction must be in (0, 1), got {positive_fraction}")
    if pose_vertices is not None:
        pose_vertices = np.asarray(pose_vertices)
        if pose_vertices.ndim != 3 or pose_vertices.shape[0] != n or pose_vertices.shape[2] != 3:
            raise TrainingError(f"pose_vertices: expected ({n}, V, 3), got {pose_vertices.shape}")
    n_pos = int(round(positive_fraction * int(n_pairs)))
    n_pos = min(max(n_pos, 1), int(n_pairs) - 1)
    n_neg = int(n_pairs) - n_pos

    subset = np.sort(rng.choice(n, size=min(int(subset_size), n), replace=False)).astype(np.int64)
    if pose_vertices is None and subset.size < 2:
        raise TrainingError("subset_size must be >= 2")
    sources = rng.choice(subset, size=int(n_pairs), replace=True).astype(np.int64)

    def make_query(i):
        return (
            db_tiny[i]
            if perturb is None
            else check_tiny(perturb(db_tiny[i], rng), name="perturb(...)", batched=False)
        )

    queries = np.stack([make_query(i) for i in sources])
    idx_b = np.empty(int(n_pairs), np.int64)

    # positives
    if pose_vertices is not None:
        flat = np.ascontiguousarray(pose_vertices.reshape(n, -1), dtype=np.float32)
        faiss.omp_set_num_threads(1)
        index = faiss.IndexFlatL2(flat.shape[1])
        index.add(flat)
        m = min(int(pose_shortlist) + 1, n)
        _, pose_nn = index.search(flat[sources[:n_pos]], m)
    for p in range(n_pos):
        i = sources[p]
        if pose_vertices is not None:
            cand = pose_nn[p].astype(np.int64)
            cand = np.union1d(cand[cand >= 0], [i])
        else:
            cand = subset
        if perturb is None:
            cand = cand[cand != i]
        q = queries[p]
        d = distances_to(q, squared_distance_transforms(q), db_tiny, db_dt, cand)
        idx_b[p] = cand[np.lexsort((cand, d))[0]]
    # negatives: a random other entry
    others = rng.integers(0, n - 1, size=n_neg)
    idx_b[n_pos:] = others + (others >= sources[n_pos:])
    z = np.concatenate([np.ones(n_pos, np.int8), -np.ones(n_neg, np.int8)])
    features_a = squared_distance_transforms(queries).reshape(int(n_pairs), N_FEATURES)
    features_b = squared_distance_transforms(db_tiny[idx_b]).reshape(int(n_pairs), N_FEATURES)
    return TrainingPairs(features_a, features_b, z, sources, idx_b)


# --------------------------------------------------------------------------- evaluation


def true_neighbours(
    queries_tiny: np.ndarray, db_tiny: np.ndarray, db_dt: np.ndarray, *, exclude: np.ndarray | None = None
) -> np.ndarray:
    """Exact nearest neighbour of each query by brute force: ``(Q,)`` int64 database indices.

    queries_tiny: ``(Q, 40, 40)`` uint8.  db_tiny / db_dt as for
    ``bruteforce_knn``.  exclude: ``(Q,)`` int database index to skip per
    query (the query's own entry), -1 for none.
    """
    queries_tiny = check_tiny(queries_tiny, name="queries_tiny", batched=True)
    out = np.empty(queries_tiny.shape[0], np.int64)
    for qi, q in enumerate(queries_tiny):
        idx, _ = bruteforce_knn(q, db_tiny, db_dt, 2)
        if exclude is not None and idx[0] == exclude[qi]:
            out[qi] = idx[1] if idx.size > 1 else -1
        else:
            out[qi] = idx[0]
    return out


def rank_of_true_neighbour(
    queries_tiny: np.ndarray,
    index: Searcher | tuple[np.ndarray, BitEncoder],
    true_idx: np.ndarray,
    *,
    tie: TieRule = TieRule.MEAN,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """Rank of each query's true neighbour in Hamming order (Figure 9): ``(Q,)`` float64, 1 = first.

    queries_tiny: ``(Q, 40, 40)`` uint8.  index: a ``Searcher`` or
    ``(codes (N, B // 8) uint8, encoder)``.  true_idx: ``(Q,)`` database index
    of the true nearest neighbour (``true_neighbours``).  Ties at the true
    neighbour's Hamming distance h: ``TieRule.PESSIMISTIC`` ranks it after
    all of them (rank = #{d <= h}); ``TieRule.MEAN`` takes the mean of that and
    the optimistic rank #{d < h} + 1.  exclude: ``(Q,)`` database index left
    out of the ranking (the query's own entry), -1 for none.
    """
    queries_tiny = check_tiny(queries_tiny, name="queries_tiny", batched=True)
    if isinstance(index, Searcher):
        codes, encoder = index.codes, index.encoder
    else:
        codes, encoder = index
    tie = TieRule(tie)
    true_idx = np.asarray(true_idx, np.int64)
    if true_idx.shape != (queries_tiny.shape[0],):
        raise TrainingError(f"true_idx must be ({queries_tiny.shape[0]},), got {true_idx.shape}")
    q_codes = encoder.encode(squared_distance_transforms(queries_tiny).reshape(-1, N_FEATURES))
    ranks = np.empty(true_idx.size)
    for qi in range(true_idx.size):
        h = hamming_distances(q_codes[qi], codes)
        if exclude is not None and exclude[qi] >= 0:
            h[exclude[qi]] = np.iinfo(np.int64).max  # never ahead of the true neighbour
        ht = h[true_idx[qi]]
        below = int(np.count_nonzero(h < ht))
        at_or_below = int(np.count_nonzero(h <= ht))
        ranks[qi] = at_or_below if tie == TieRule.PESSIMISTIC else 0.5 * (below + 1 + at_or_below)
    return ranks


# --------------------------------------------------------------------------- synthetic data


def synthetic_tiny_images(
    n: int,
    *,
    rng: np.random.Generator,
    glove_seed: int = 0,
    params: np.ndarray | None = None,
    noise: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Structured stand-in tiny images: a 2-D stick hand in 20 patches of 10 colours.

    A palm (5 patches by angle) and five three-segment fingers (15 patches),
    colours fixed by ``glove_seed``, each colour on two patches.  Pose
    parameters ``(n, 23)`` float64: in-plane rotation (radians), 15 segment
    flexions (radians; a segment shortens by cos and folds back past pi/2),
    5 abductions (radians), side (< 0.5 palm, else back: a second colouring),
    scale jitter.  ``params`` None draws them from ``rng``; ``noise`` adds
    Gaussian noise of that many radians to given params (nearby poses).  The
    hand is centred and scaled to the 40 x 40 frame, as the crop does.
    Returns ``(tiny (n, 40, 40) uint8, params (n, 23) float64)``.
    """
    grng = np.random.default_rng(glove_seed)
    colours = np.stack([grng.permutation(np.repeat(np.arange(1, N_COLORS + 1), 2)) for _ in range(2)])
    if params is None:
        params = np.column_stack(
            [
                rng.uniform(-np.pi, np.pi, n),
                rng.uniform(0.0, 1.6, (n, 15)),
                rng.uniform(-0.3, 0.3, (n, 5)),
                rng.uniform(0.0, 1.0, n),
                rng.uniform(0.9, 1.1, n),
            ]
        )
    else:
        params = np.array(params, np.float64, copy=True)
        if noise:
            params[:, :21] += rng.normal(0.0, noise, (params.shape[0], 21))
    n = params.shape[0]
    base_x = np.array([-4.5, -2.4, -0.6, 1.2, 2.9])  # finger roots on the palm, hand units
    base_y = np.array([-1.0, 4.5, 5.0, 4.7, 4.0])
    base_ang = np.array([2.3, 1.75, 1.6, 1.45, 1.3])  # radians from +x
    seg_len = np.array([[2.2, 1.8, 1.5], [2.6, 1.7, 1.3], [2.9, 1.9, 1.4], [2.7, 1.8, 1.3], [2.1, 1.4, 1.1]])
    radius = 0.9  # finger half-width, hand units
    yy, xx = np.mgrid[0:TINY_SIZE, 0:TINY_SIZE].astype(np.float64) + 0.5
    out = np.zeros((n, TINY_SIZE, TINY_SIZE), np.uint8)
    for i in range(n):
        p = params[i]
        side = int(p[21] >= 0.5)
        segs = []  # (x0, y0, x1, y1, patch)
        for f in range(5):
            x, y, ang, cum = base_x[f], base_y[f], base_ang[f] + p[16 + f], 0.0
            for s in range(3):
                cum += p[1 + 3 * f + s]
                length = seg_len[f, s] * np.cos(cum)  # foreshortened; negative folds back
                x1, y1 = x + length * np.cos(ang), y + length * np.sin(ang)
                segs.append((x, y, x1, y1, 5 + 3 * f + s))
                x, y = x1, y1
        pts = np.array(
            [[s[0], s[1]] for s in segs] + [[s[2], s[3]] for s in segs] + [[-4, -5], [4, -5], [-4, 5], [4, 5]]
        )
        c, s_ = np.cos(p[0]), np.sin(p[0])
        rot = np.array([[c, -s_], [s_, c]])
        pts_r = pts @ rot.T
        lo, hi = pts_r.min(0) - radius, pts_r.max(0) + radius
        centre = (lo + hi) / 2
        scale = (TINY_SIZE - 2) / max(hi - lo) * p[22]  # pixels per hand unit
        # pixel centres back into hand units
        px = (xx - TINY_SIZE / 2) / scale + centre[0]
        py = (yy - TINY_SIZE / 2) / scale + centre[1]
        hx, hy = c * px + s_ * py, -s_ * px + c * py
        img = np.zeros((TINY_SIZE, TINY_SIZE), np.uint8)
        palm = (hx / 3.8) ** 2 + (hy / 4.8) ** 2 <= 1.0
        sector = np.clip(((np.arctan2(hy, hx) + np.pi) / (2 * np.pi) * 5).astype(int), 0, 4)
        img[palm] = colours[side][sector[palm]]
        for x0, y0, x1, y1, patch in segs:
            dx, dy = x1 - x0, y1 - y0
            t = np.clip(((hx - x0) * dx + (hy - y0) * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
            inside = (hx - x0 - t * dx) ** 2 + (hy - y0 - t * dy) ** 2 <= radius**2
            img[inside] = colours[side][patch]
        out[i] = img
    return out, params


# ---------------------------------------------------------------------------
# Stage `train-codes`
# ---------------------------------------------------------------------------


def stage_training_pairs(cfg, tiny: np.ndarray, dts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs the `train-codes` stage trains on (seeded by the config): (features_a, features_b, z).

    Half from database entries as they are, half from ``perturb_tiny`` copies;
    the benchmark calls this too, to train longer codes on exactly these pairs.
    """
    c = cfg["codes"]
    from colorglove.runtime.config import seed_for

    rng = np.random.default_rng(seed_for(cfg, "train-codes"))
    subset = min(len(tiny), c["pair_subset"])
    half = c["n_pairs"] // 2
    plain = make_training_pairs(tiny, dts, n_pairs=c["n_pairs"] - half, rng=rng, perturb=None,
                                positive_fraction=c["positive_fraction"], subset_size=subset)
    noisy = make_training_pairs(tiny, dts, n_pairs=half, rng=rng, perturb=perturb_tiny,
                                positive_fraction=c["positive_fraction"], subset_size=subset)
    return (np.concatenate([plain.features_a, noisy.features_a]),
            np.concatenate([plain.features_b, noisy.features_b]), np.concatenate([plain.z, noisy.z]))


def run(cfg, artifacts, *, overwrite: bool = False):
    """Learn the codes from database.h5 + features.h5 and encode the whole database; writes codes.h5.

    Training pairs: half from database entries as they are, half from
    perturbed copies (``perturb_tiny``: the shifts, label noise and patch
    erosion a camera adds), each paired with its exact nearest neighbour
    (positives) or a random entry (negatives), neighbours searched by brute
    force within a random subset of ``codes.pair_subset`` entries (see
    ``make_training_pairs``).  The database is encoded from exact (not
    quantized) distance transforms, like the queries are at run time.
    """
    import json
    import logging
    from pathlib import Path

    from colorglove.pipeline import stages
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.database import load_dts
    from colorglove.runtime.progress import progress

    log = logging.getLogger("colorglove")
    p = stages.plan(cfg, artifacts, "colorglove.codes",
                    inputs={"database": "colorglove.database", "features": "colorglove.features"},
                    sections=("codes",), overwrite=overwrite)
    if p.current:
        return p.out
    c = cfg["codes"]
    with art.open_artifact(p.inputs["database"], "colorglove.database") as a:
        tiny = a["tiny"]
    dts = load_dts(p.inputs["features"])
    t0 = time.perf_counter()
    fa, fb, z = stage_training_pairs(cfg, tiny, dts)
    pair_seconds = time.perf_counter() - t0
    model = BoostSSC(n_bits=c["n_bits"], random_state=seed_for(cfg, "boost"),
                     feature_subsample=c["feature_subsample"] or None).fit(fa, fb, z)
    del fa, fb
    log.info("boosting: %d bits from %d pairs in %.0f s (pairs %.0f s); exponential loss %.3f -> %.3f",
             c["n_bits"], len(z), model.fit_seconds_, pair_seconds, model.exp_loss_[0], model.exp_loss_[-1])
    enc = model.encoder_
    codes = np.empty((len(tiny), enc.n_bytes), np.uint8)
    for s in progress(range(0, len(tiny), 2000), desc="encode", unit="chunk", leave=False):
        chunk = squared_distance_transforms(tiny[s : s + 2000])
        codes[s : s + 2000] = enc.encode(chunk.reshape(len(chunk), -1))
    art.write_artifact(
        p.out, "colorglove.codes", config=cfg, inputs=p.inputs, depends=p.depends,
        datasets={
            "encoder": {"feature_index": enc.feature_index_, "thresholds": enc.thresholds_},
            "codes": codes,
            "training": {"loss": model.loss_, "exp_loss": model.exp_loss_, "a": model.a_, "b": model.b_,
                         "z": z},
        },
        attrs={"fit_seconds": float(model.fit_seconds_), "pair_seconds": float(pair_seconds),
               "n_pairs": int(len(z)), "summary": json.dumps({"n_bits": int(enc.n_bits)})},
    )
    return Path(p.out)
