"""Distance transforms of tiny label images and the tiny-image distance.

Tiny image: ``(40, 40)`` uint8 label image, pixel ``(y, x)`` (row, column),
``BACKGROUND = 0``, glove colours ``1..N_COLORS``.

Distance transform (docs/method.md section 6, the features ``D(r)``): for colour label ``c``
channel ``c - 1`` holds, at every pixel, the squared Euclidean distance in
pixels^2 to the nearest pixel of colour ``c``.  Layout ``(10, 40, 40)``
(channel, y, x); the flattened feature index is
``k = (c - 1) * 1600 + y * 40 + x``.

Clipping and missing colours.  Every value is clipped at ``MISSING_SQ =
40^2 = 1600`` pixels^2, and a colour absent from the image has its whole
channel at ``MISSING_SQ``: as if the nearest pixel of that colour were a full
image width away.  Clipping keeps "missing" the most expensive outcome (an
unclipped present colour could cost up to 39^2 + 39^2 = 3042, more than a
missing one) and bounds every directed distance by ``sqrt(MISSING_SQ) = 40``
pixels, so ``image_distance`` lies in ``[0, 80]`` pixels.  The values are
integers in ``[0, MISSING_SQ]`` (exact EDT): ``squared_distance_transforms``
returns them as uint16.

Image distance (docs/method.md section 4)::

    d~(a, b) = sqrt( mean over glove pixels p of a of  DT_b[a[p] - 1, p] )
    d(a, b)  = d~(a, b) + d~(b, a)                                  (pixels)

Empty images (no glove pixel): ``d~(a, b)`` for an empty ``a`` is 0 when
``b`` is empty too and ``sqrt(MISSING_SQ)`` otherwise, so that an empty image
is at the maximum distance 80 from every non-empty one (the other direction
then costs ``sqrt(MISSING_SQ)`` as well, all colours being missing) and at 0
from another empty image.

Stored form for the runtime (``quantize_dt``).  The re-rank needs the DT of
every candidate; precomputing them costs 10 * 40 * 40 values per database
entry.  They are stored as uint8 codes ``round(DT_SCALE * sqrt(d2))``
(``DT_SCALE = 6`` per pixel, so ``sqrt(MISSING_SQ) = 40`` maps to 240):
16,000 bytes per entry (1.6 GB at 100,000 entries), half of exact uint16.
The error is at most 1/12 pixel in distance, i.e. small relative to the
typical distances, unlike ``min(d2, 255)`` which clips everything beyond 16
pixels.  Every distance function here accepts either form and tells them
apart by dtype: **uint8 means quantized codes**, any other dtype means
squared pixels^2.
"""

from __future__ import annotations

import numba
import numpy as np

from colorglove.runtime.errors import InputError

TINY_SIZE = 40  # pixels, side of a tiny image
N_PIXELS = TINY_SIZE * TINY_SIZE  # 1600 pixels per tiny image
N_COLORS = 10  # glove colours, labels 1..N_COLORS
BACKGROUND = 0  # label of non-glove pixels
N_FEATURES = N_COLORS * N_PIXELS  # 16000, length of the flattened DT feature vector
MISSING_SQ = TINY_SIZE * TINY_SIZE  # pixels^2, cost of a missing colour, and clip of every DT value
DT_SCALE = 6  # quantization steps per pixel of (unsquared) distance: 40 px -> code 240

# uint8 code -> squared distance, pixels^2.  Codes above 240 never occur.
DEQUANT_LUT = ((np.arange(256, dtype=np.float64) / DT_SCALE) ** 2).astype(np.float32)
DEQUANT_LUT.setflags(write=False)
# uint16 squared distance -> itself as float32, clipped at MISSING_SQ, for the same kernel.  Full
# 65536 entries (256 KB) so that no uint16 value can read outside the table.
_IDENTITY_LUT = np.minimum(np.arange(65536), MISSING_SQ).astype(np.float32)
_IDENTITY_LUT.setflags(write=False)

_ROOT_MISSING = float(np.sqrt(MISSING_SQ))  # pixels, cost of one direction against an empty image
_BIG = 1 << 30  # "no pixel of this colour in the row", larger than any real squared distance


class TinyImageError(InputError):
    """A tiny image or distance-transform array has the wrong shape, dtype or values."""


# --------------------------------------------------------------------------- validation


def check_tiny(tiny: np.ndarray, *, name: str = "tiny", batched: bool | None = None) -> np.ndarray:
    """Validate tiny label images and return them as a C-contiguous uint8 array.

    tiny: ``(40, 40)`` or ``(N, 40, 40)`` uint8 labels in ``0..N_COLORS``.
    batched: ``True`` requires 3-D, ``False`` requires 2-D, ``None`` allows both.
    """
    tiny = np.asarray(tiny)
    ndims = {True: (3,), False: (2,), None: (2, 3)}[batched]
    if tiny.ndim not in ndims or tiny.shape[-2:] != (TINY_SIZE, TINY_SIZE):
        want = " or ".join({2: "(40, 40)", 3: "(N, 40, 40)"}[n] for n in ndims)
        raise TinyImageError(f"{name}: expected {want} labels, got shape {tiny.shape}")
    if tiny.dtype != np.uint8:
        raise TinyImageError(f"{name}: expected uint8 labels, got dtype {tiny.dtype}")
    if tiny.size and int(tiny.max()) > N_COLORS:
        raise TinyImageError(f"{name}: labels must be in 0..{N_COLORS}, found {int(tiny.max())}")
    return np.ascontiguousarray(tiny)


def check_dt(dt: np.ndarray, *, name: str = "dt", batched: bool | None = None) -> np.ndarray:
    """Validate distance transforms (squared pixels^2, or uint8 quantized codes).

    dt: ``(10, 40, 40)`` or ``(N, 10, 40, 40)``, uint8 (quantized) or any real
    dtype (squared distance, pixels^2).
    """
    dt = np.asarray(dt)
    ndims = {True: (4,), False: (3,), None: (3, 4)}[batched]
    if dt.ndim not in ndims or dt.shape[-3:] != (N_COLORS, TINY_SIZE, TINY_SIZE):
        raise TinyImageError(f"{name}: expected (..., 10, 40, 40) distance transforms, got shape {dt.shape}")
    if not (np.issubdtype(dt.dtype, np.integer) or np.issubdtype(dt.dtype, np.floating)):
        raise TinyImageError(f"{name}: expected a real dtype, got {dt.dtype}")
    return dt


def to_squared(dt: np.ndarray) -> np.ndarray:
    """Any stored DT form -> float32 squared distance, pixels^2, clipped at MISSING_SQ (same shape)."""
    if dt.dtype == np.uint8:
        return DEQUANT_LUT[dt]
    return np.minimum(dt, MISSING_SQ).astype(np.float32, copy=False)


# --------------------------------------------------------------------------- distance transforms


@numba.njit(cache=True)
def _edt_batch(tiny: np.ndarray, out: np.ndarray) -> None:
    """Exact squared EDT per colour, clipped at MISSING_SQ (Felzenszwalb-Huttenlocher).

    tiny: (N, 40, 40) uint8; out: (N, 10, 40, 40) uint16, written in place.
    Pass 1 finds, per row, the distance along x to the nearest pixel of the
    colour; pass 2 takes the lower envelope of parabolas along y.
    """
    n_img = tiny.shape[0]
    s = TINY_SIZE
    g = np.empty((s, s), np.int64)  # squared row distances, (y, x)
    v = np.empty(s, np.int64)  # envelope parabola apexes
    zb = np.empty(s + 1, np.float64)  # envelope boundaries
    present = np.zeros(N_COLORS + 1, np.bool_)
    for i in range(n_img):
        present[:] = False
        for y in range(s):
            for x in range(s):
                present[tiny[i, y, x]] = True
        for c in range(1, N_COLORS + 1):
            ch = c - 1
            if not present[c]:
                out[i, ch, :, :] = MISSING_SQ
                continue
            for y in range(s):
                last = -_BIG
                for x in range(s):  # left-to-right sweep
                    if tiny[i, y, x] == c:
                        last = x
                    g[y, x] = x - last if last > -_BIG else _BIG
                last = _BIG
                for x in range(s - 1, -1, -1):  # right-to-left sweep
                    if tiny[i, y, x] == c:
                        last = x
                    if last < _BIG and last - x < g[y, x]:
                        g[y, x] = last - x
                for x in range(s):
                    if g[y, x] < _BIG:
                        g[y, x] = g[y, x] * g[y, x]
            for x in range(s):
                k = -1
                for q in range(s):  # lower envelope over rows that hold the colour
                    fq = g[q, x]
                    if fq >= _BIG:
                        continue
                    if k < 0:
                        k = 0
                        v[0] = q
                        zb[0] = -1e18
                        zb[1] = 1e18
                        continue
                    p = v[k]
                    sx = ((fq + q * q) - (g[p, x] + p * p)) / (2.0 * (q - p))
                    while sx <= zb[k]:  # the new parabola hides v[k]; zb[0] = -inf stops this
                        k -= 1
                        p = v[k]
                        sx = ((fq + q * q) - (g[p, x] + p * p)) / (2.0 * (q - p))
                    k += 1
                    v[k] = q
                    zb[k] = sx
                    zb[k + 1] = 1e18
                k2 = 0
                for y in range(s):
                    while zb[k2 + 1] < y:
                        k2 += 1
                    p = v[k2]
                    d = (y - p) * (y - p) + g[p, x]
                    out[i, ch, y, x] = MISSING_SQ if d > MISSING_SQ else d


def squared_distance_transforms(tiny: np.ndarray) -> np.ndarray:
    """Per-colour squared distance transforms (the features D(r) of docs/method.md section 6).

    tiny: ``(N, 40, 40)`` (or ``(40, 40)``) uint8 labels.
    Returns ``(N, 10, 40, 40)`` (or ``(10, 40, 40)``) uint16, pixels^2: exact
    squared Euclidean distance from each pixel to the nearest pixel of colour
    ``channel + 1``, clipped at ``MISSING_SQ``; a missing colour's channel is
    all ``MISSING_SQ``.  About 0.2 ms per image, one thread (half of cv2).
    """
    tiny = check_tiny(tiny)
    single = tiny.ndim == 2
    batch = tiny[None] if single else tiny
    out = np.empty((batch.shape[0], N_COLORS, TINY_SIZE, TINY_SIZE), np.uint16)
    _edt_batch(batch, out)
    return out[0] if single else out


def quantize_dt(dt_sq: np.ndarray) -> np.ndarray:
    """Squared DTs (pixels^2, any shape) -> uint8 codes ``round(DT_SCALE * sqrt(min(d2, MISSING_SQ)))``.

    The stored form of the runtime database: 1 byte per value, at most 1/12
    pixel of error in (unsquared) distance.  ``DEQUANT_LUT[code]`` is the
    squared distance the code stands for.
    """
    dt_sq = np.asarray(dt_sq)
    if dt_sq.dtype == np.uint8:
        raise TinyImageError("quantize_dt: input is already uint8 (quantized codes); pass squared distances")
    root = np.sqrt(np.minimum(dt_sq.astype(np.float32), np.float32(MISSING_SQ)))
    return np.rint(root * np.float32(DT_SCALE)).astype(np.uint8)


def dequantize_dt(codes: np.ndarray) -> np.ndarray:
    """uint8 codes from ``quantize_dt`` -> float32 squared distance, pixels^2."""
    codes = np.asarray(codes)
    if codes.dtype != np.uint8:
        raise TinyImageError(f"dequantize_dt: expected uint8 codes, got dtype {codes.dtype}")
    return DEQUANT_LUT[codes]


# --------------------------------------------------------------------------- image distance (numpy)


def _combine(fwd_sum, n_fwd, bwd_sum, n_bwd):
    """Both directed means -> d, with the empty-image rules of the module docstring."""
    fwd_sum, n_fwd = np.asarray(fwd_sum, np.float64), np.asarray(n_fwd)
    bwd_sum, n_bwd = np.asarray(bwd_sum, np.float64), np.asarray(n_bwd)
    with np.errstate(invalid="ignore", divide="ignore"):
        fwd = np.where(
            n_fwd > 0, np.sqrt(fwd_sum / np.maximum(n_fwd, 1)), np.where(n_bwd > 0, _ROOT_MISSING, 0.0)
        )
        bwd = np.where(
            n_bwd > 0, np.sqrt(bwd_sum / np.maximum(n_bwd, 1)), np.where(n_fwd > 0, _ROOT_MISSING, 0.0)
        )
    return fwd, bwd


def _feature_index(tiny2d: np.ndarray) -> np.ndarray:
    """(40, 40) labels -> (n_glove,) int64 flat feature indices (c - 1) * 1600 + y * 40 + x."""
    flat = tiny2d.ravel()
    pix = np.flatnonzero(flat)
    return (flat[pix].astype(np.int64) - 1) * N_PIXELS + pix


def directed_distance(
    a: np.ndarray, dt_b: np.ndarray, *, b_is_empty: bool | np.ndarray | None = None
) -> np.ndarray:
    """d~(a, b) of docs/method.md section 4 in pixels, for one ``a`` against M images ``b``.

    a: ``(40, 40)`` uint8 labels.  dt_b: ``(10, 40, 40)`` or ``(M, 10, 40, 40)``
    DTs of the b's (squared, or uint8 quantized).  b_is_empty: ``(M,)`` bool,
    only used when ``a`` is empty (0 against an empty ``b``, else
    ``sqrt(MISSING_SQ)``); if None it is read off the DTs (every channel at
    the missing value).  Returns float64, shape ``()`` or ``(M,)``.
    """
    a = check_tiny(a, name="a", batched=False)
    dt_b = check_dt(dt_b, name="dt_b")
    single = dt_b.ndim == 3
    dtb = dt_b[None] if single else dt_b
    idx = _feature_index(a)
    if idx.size:
        vals = to_squared(dtb.reshape(dtb.shape[0], N_FEATURES)[:, idx])
        out = np.sqrt(vals.astype(np.float64).mean(axis=1))
    else:
        if b_is_empty is None:  # a non-empty b has DT 0 on its own glove pixels
            b_is_empty = to_squared(dtb.reshape(dtb.shape[0], -1)).min(axis=1) >= MISSING_SQ - 0.5
        out = np.where(np.asarray(b_is_empty, bool), 0.0, _ROOT_MISSING) * np.ones(dtb.shape[0])
    return out[0] if single else out


def image_distance(
    query_tiny: np.ndarray, query_dt: np.ndarray, cand_tiny: np.ndarray, cand_dt: np.ndarray
) -> np.ndarray:
    """Tiny-image distance d(query, cand) of docs/method.md section 4, pixels, vectorized over M candidates.

    query_tiny: ``(40, 40)`` uint8.  query_dt: ``(10, 40, 40)`` DT of the query
    (squared, or quantized uint8).  cand_tiny: ``(M, 40, 40)`` uint8.
    cand_dt: ``(M, 10, 40, 40)`` DTs of the candidates (squared or quantized).
    Returns ``(M,)`` float64 ``d~(q, c) + d~(c, q)``; see the module docstring
    for the empty-image rule.
    """
    query_tiny = check_tiny(query_tiny, name="query_tiny", batched=False)
    query_dt = check_dt(query_dt, name="query_dt", batched=False)
    cand_tiny = check_tiny(cand_tiny, name="cand_tiny", batched=True)
    cand_dt = check_dt(cand_dt, name="cand_dt", batched=True)
    m = cand_tiny.shape[0]
    if cand_dt.shape[0] != m:
        raise TinyImageError(f"cand_dt has {cand_dt.shape[0]} entries, cand_tiny has {m}")
    # query -> candidates: look the query's glove pixels up in every candidate DT
    idx = _feature_index(query_tiny)
    fwd_sum = to_squared(cand_dt.reshape(m, N_FEATURES)[:, idx]).astype(np.float64).sum(axis=1)
    # candidates -> query: a (11 * 1600,) table whose first 1600 entries (background) are 0
    q_ext = np.concatenate([np.zeros(N_PIXELS, np.float32), to_squared(query_dt).ravel()])
    flat = cand_tiny.reshape(m, N_PIXELS)
    lookup = flat.astype(np.int64) * N_PIXELS + np.arange(N_PIXELS)
    bwd_sum = q_ext[lookup].astype(np.float64).sum(axis=1)
    n_bwd = np.count_nonzero(flat, axis=1)
    fwd, bwd = _combine(fwd_sum, np.full(m, idx.size), bwd_sum, n_bwd)
    return fwd + bwd


def image_distance_reference(a: np.ndarray, b: np.ndarray) -> float:
    """d(a, b) of docs/method.md section 4 straight from the definition, by loops over pixels (slow; for tests).

    a, b: ``(40, 40)`` uint8 labels.  No distance transform: for every glove
    pixel of one image it searches the other image for the nearest pixel of
    the same colour, clips the squared distance at ``MISSING_SQ`` (also the
    cost of a missing colour), and applies the empty-image rule.  Pixels.
    """
    a = check_tiny(a, name="a", batched=False)
    b = check_tiny(b, name="b", batched=False)

    def one_way(src, dst):
        pixels_of = {c: np.argwhere(dst == c) for c in range(1, N_COLORS + 1)}  # (n, 2) (v, u)
        total, count = 0.0, 0
        for y in range(TINY_SIZE):
            for x in range(TINY_SIZE):
                c = int(src[y, x])
                if c == BACKGROUND:
                    continue
                same = pixels_of[c]
                best = MISSING_SQ
                if same.size:
                    best = min(best, int(((same - (y, x)) ** 2).sum(axis=1).min()))
                total += best
                count += 1
        return total, count

    fs, fn = one_way(a, b)
    bs, bn = one_way(b, a)
    fwd, bwd = _combine(fs, fn, bs, bn)
    return float(fwd + bwd)


# --------------------------------------------------------------------------- image distance (numba, stored DTs)


@numba.njit(cache=True)
def _distance_kernel(q_idx, q_ext, db_tiny, db_dt, lut, cand, out):
    """d(query, db[cand[m]]) for every m; see ``distances_to``.

    q_idx: (nq,) int64 feature indices of the query's glove pixels.
    q_ext: (11 * 1600,) float32 query squared DT with a zero background block.
    db_tiny: (N, 1600) uint8.  db_dt: (N, 16000) uint8 or uint16 codes.
    lut: code -> squared distance (float32).  cand: (M,) int64.  out: (M,) float64.
    """
    nq = q_idx.shape[0]
    root_missing = np.sqrt(np.float64(MISSING_SQ))
    for m in range(cand.shape[0]):
        i = cand[m]
        s_fwd = 0.0
        for j in range(nq):
            s_fwd += lut[db_dt[i, q_idx[j]]]
        s_bwd = 0.0
        n_bwd = 0
        for p in range(N_PIXELS):
            lab = db_tiny[i, p]
            if lab != 0:
                s_bwd += q_ext[lab * N_PIXELS + p]
                n_bwd += 1
        if nq > 0:
            fwd = np.sqrt(s_fwd / nq)
        else:
            fwd = root_missing if n_bwd > 0 else 0.0
        if n_bwd > 0:
            bwd = np.sqrt(s_bwd / n_bwd)
        else:
            bwd = root_missing if nq > 0 else 0.0
        out[m] = fwd + bwd


def _kernel_lut(dt: np.ndarray) -> np.ndarray:
    if dt.dtype == np.uint8:
        return DEQUANT_LUT
    if dt.dtype == np.uint16:
        return _IDENTITY_LUT
    raise TinyImageError(
        f"stored DTs must be uint8 (quantize_dt) or uint16 (squared_distance_transforms), got {dt.dtype}"
    )


def distances_to(
    query_tiny: np.ndarray,
    query_dt: np.ndarray,
    db_tiny: np.ndarray,
    db_dt: np.ndarray,
    candidates: np.ndarray | None = None,
) -> np.ndarray:
    """Image distance from one query to database entries, compiled (the re-rank).

    query_tiny: ``(40, 40)`` uint8.  query_dt: ``(10, 40, 40)`` squared or uint8.
    db_tiny: ``(N, 40, 40)`` uint8.  db_dt: ``(N, 10, 40, 40)`` uint8 quantized
    or uint16 squared (values <= MISSING_SQ; not re-checked here, for speed).
    candidates: ``(M,)`` int indices into the database, all of it if None.
    Returns ``(M,)`` float64 pixels, equal to ``image_distance`` on the same inputs.
    """
    query_tiny = check_tiny(query_tiny, name="query_tiny", batched=False)
    query_dt = check_dt(query_dt, name="query_dt", batched=False)
    n = db_tiny.shape[0]
    if db_tiny.shape[1:] != (TINY_SIZE, TINY_SIZE) or db_dt.shape != (n, N_COLORS, TINY_SIZE, TINY_SIZE):
        raise TinyImageError(
            f"db_tiny {db_tiny.shape} and db_dt {db_dt.shape} must be (N, 40, 40) and (N, 10, 40, 40)"
        )
    lut = _kernel_lut(db_dt)
    cand = np.arange(n, dtype=np.int64) if candidates is None else np.asarray(candidates, np.int64)
    if cand.size and (cand.min() < 0 or cand.max() >= n):
        raise TinyImageError(f"candidate indices must be in [0, {n}), got range [{cand.min()}, {cand.max()}]")
    q_ext = np.concatenate([np.zeros(N_PIXELS, np.float32), to_squared(query_dt).ravel()])
    out = np.empty(cand.shape[0], np.float64)
    _distance_kernel(
        _feature_index(query_tiny),
        q_ext,
        db_tiny.reshape(n, N_PIXELS),
        db_dt.reshape(n, N_FEATURES),
        lut,
        cand,
        out,
    )
    return out


def bruteforce_knn(
    query_tiny: np.ndarray,
    db_tiny: np.ndarray,
    db_dt: np.ndarray,
    k: int,
    *,
    query_dt: np.ndarray | None = None,
    chunk: int = 4096,
) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest database entries under the exact image distance (reference path).

    query_tiny: ``(40, 40)`` uint8.  db_tiny: ``(N, 40, 40)`` uint8.
    db_dt: ``(N, 10, 40, 40)`` uint8 quantized or uint16 squared (the distance
    is computed against this stored form).  query_dt: the query's DT if
    already known (computed exactly otherwise).  Scans the database in chunks
    of ``chunk`` entries (compiled kernel; about 0.3 s per 100,000 entries).
    Returns ``(idx (k,) int64, dist (k,) float64 pixels)`` sorted by distance
    (ties by index); fewer than k if the database is smaller.
    """
    if int(k) < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if query_dt is None:
        query_dt = squared_distance_transforms(query_tiny)
    n = db_tiny.shape[0]
    k = min(int(k), n)
    best_idx = np.empty(0, np.int64)
    best_d = np.empty(0, np.float64)
    for start in range(0, n, chunk):
        cand = np.arange(start, min(start + chunk, n), dtype=np.int64)
        d = distances_to(query_tiny, query_dt, db_tiny, db_dt, cand)
        best_idx = np.concatenate([best_idx, cand])
        best_d = np.concatenate([best_d, d])
        keep = np.lexsort((best_idx, best_d))[:k]  # deterministic: ties go to the lower index
        best_idx, best_d = best_idx[keep], best_d[keep]
    return best_idx, best_d
