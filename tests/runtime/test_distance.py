"""Distance transforms and the tiny-image distance (runtime/distance.py)."""

import numpy as np
import pytest

from colorglove.runtime import distance as D


def _random_tiny(rng, n, density):
    """Noise label images: each pixel glove with probability ``density``, random colour."""
    tiny = np.zeros((n, 40, 40), np.uint8)
    mask = rng.random((n, 40, 40)) < density
    tiny[mask] = rng.integers(1, D.N_COLORS + 1, mask.sum())
    return tiny


def _blob_tiny(rng, n):
    """Structured label images: a dozen discs of random colours."""
    yy, xx = np.mgrid[:40, :40]
    tiny = np.zeros((n, 40, 40), np.uint8)
    for i in range(n):
        for _ in range(12):
            cy, cx = rng.uniform(6, 34, 2)
            r = rng.uniform(2, 6)
            tiny[i][(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = rng.integers(1, D.N_COLORS + 1)
    return tiny


def _brute_dt(tiny):
    """(40, 40) -> (10, 40, 40) int, clipped squared distances by exhaustive search."""
    yy, xx = np.mgrid[:40, :40]
    out = np.empty((D.N_COLORS, 40, 40), np.int64)
    for c in range(1, D.N_COLORS + 1):
        ys, xs = np.nonzero(tiny == c)
        if ys.size == 0:
            out[c - 1] = D.MISSING_SQ
        else:
            d2 = ((yy[..., None] - ys) ** 2 + (xx[..., None] - xs) ** 2).min(axis=-1)
            out[c - 1] = np.minimum(d2, D.MISSING_SQ)
    return out


@pytest.fixture
def mixed_images():
    """Sparse (most colours missing), medium, dense, structured, one empty and one single-pixel image."""
    rng = np.random.default_rng(0)
    tiny = np.concatenate(
        [
            _random_tiny(rng, 4, 0.002),
            _random_tiny(rng, 4, 0.05),
            _random_tiny(rng, 3, 0.9),
            _blob_tiny(rng, 4),
            np.zeros((1, 40, 40), np.uint8),
        ]
    )
    single = np.zeros((1, 40, 40), np.uint8)
    single[0, 39, 0] = 7  # far corner: distances past MISSING_SQ get clipped
    return np.concatenate([tiny, single])


def test_edt_matches_exhaustive_search(mixed_images):
    dt = D.squared_distance_transforms(mixed_images)
    assert dt.shape == (len(mixed_images), 10, 40, 40) and dt.dtype == np.uint16
    for img, got in zip(mixed_images, dt, strict=True):
        np.testing.assert_array_equal(got, _brute_dt(img))


def test_edt_missing_colour_and_empty_image_are_missing_sq(mixed_images):
    dt = D.squared_distance_transforms(mixed_images)
    empty = dt[-2]
    assert np.all(empty == D.MISSING_SQ)
    single = dt[-1]
    assert np.all(np.delete(single, 6, axis=0) == D.MISSING_SQ)
    assert single[6, 39, 0] == 0 and single[6, 0, 39] == D.MISSING_SQ  # 39^2 + 39^2 > 1600: clipped


def test_edt_single_image_shape():
    rng = np.random.default_rng(1)
    img = _blob_tiny(rng, 1)[0]
    dt = D.squared_distance_transforms(img)
    assert dt.shape == (10, 40, 40)
    np.testing.assert_array_equal(dt, _brute_dt(img))


def test_vectorized_distance_equals_reference(mixed_images):
    dt = D.squared_distance_transforms(mixed_images)
    n = len(mixed_images)
    for qi in [0, 5, 9, 12, n - 2]:
        got = D.image_distance(mixed_images[qi], dt[qi], mixed_images, dt)
        ref = np.array([D.image_distance_reference(mixed_images[qi], b) for b in mixed_images])
        np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-6)


def test_compiled_distance_equals_vectorized(mixed_images):
    dt = D.squared_distance_transforms(mixed_images)
    q8 = D.quantize_dt(dt)
    for qi in range(len(mixed_images)):
        for stored in (dt, q8):
            np.testing.assert_allclose(
                D.distances_to(mixed_images[qi], dt[qi], mixed_images, stored),
                D.image_distance(mixed_images[qi], dt[qi], mixed_images, stored),
                rtol=1e-6,
                atol=1e-6,
            )


def test_directed_distances_sum_to_image_distance(mixed_images):
    dt = D.squared_distance_transforms(mixed_images)
    a, b = 6, 13
    fwd = D.directed_distance(mixed_images[a], dt[b])
    bwd = D.directed_distance(mixed_images[b], dt[a])
    total = D.image_distance(mixed_images[a], dt[a], mixed_images[b : b + 1], dt[b : b + 1])[0]
    assert fwd > 0 and bwd > 0
    assert total == pytest.approx(fwd + bwd, rel=1e-9)


def test_distance_symmetric_and_zero_on_identical(mixed_images):
    dt = D.squared_distance_transforms(mixed_images)
    full = np.stack([D.image_distance(q, d, mixed_images, dt) for q, d in zip(mixed_images, dt, strict=True)])
    np.testing.assert_allclose(full, full.T, rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(np.diag(full), 0.0)
    off = full[~np.eye(len(full), dtype=bool)]
    assert np.all(off > 0) and np.all(off <= 2 * np.sqrt(D.MISSING_SQ) + 1e-9)


def test_empty_image_rules():
    empty = np.zeros((40, 40), np.uint8)
    blob = np.zeros((40, 40), np.uint8)
    blob[10:15, 10:15] = 3
    imgs = np.stack([empty, blob])
    dt = D.squared_distance_transforms(imgs)
    d = D.image_distance(empty, dt[0], imgs, dt)
    np.testing.assert_allclose(d, [0.0, 2 * np.sqrt(D.MISSING_SQ)])
    assert D.image_distance_reference(empty, blob) == pytest.approx(80.0)
    assert D.image_distance_reference(empty, empty) == 0.0
    np.testing.assert_allclose(D.directed_distance(empty, dt), [0.0, 40.0])
    np.testing.assert_allclose(D.directed_distance(empty, D.quantize_dt(dt)), [0.0, 40.0])


def test_quantization_error_bounded():
    d2 = np.arange(0, 3100, dtype=np.uint16)
    back = D.dequantize_dt(D.quantize_dt(d2))
    err = np.abs(np.sqrt(back) - np.sqrt(np.minimum(d2, D.MISSING_SQ)))
    assert err.max() <= 0.5 / D.DT_SCALE + 1e-6
    assert D.quantize_dt(np.array([D.MISSING_SQ])).item() == D.DT_SCALE * 40
    with pytest.raises(D.TinyImageError, match="already uint8"):
        D.quantize_dt(np.zeros(3, np.uint8))


def test_quantized_distance_close_to_exact():
    rng = np.random.default_rng(2)
    tiny = _blob_tiny(rng, 30)
    dt = D.squared_distance_transforms(tiny)
    exact = D.distances_to(tiny[0], dt[0], tiny, dt)
    quant = D.distances_to(tiny[0], dt[0], tiny, D.quantize_dt(dt))
    assert np.abs(exact - quant).max() < 0.1  # pixels


def test_bruteforce_knn_matches_full_sort():
    rng = np.random.default_rng(3)
    db = _blob_tiny(rng, 60)
    dt = D.squared_distance_transforms(db)
    query = _blob_tiny(rng, 1)[0]
    qdt = D.squared_distance_transforms(query)
    full = D.image_distance(query, qdt, db, dt)
    idx, dist = D.bruteforce_knn(query, db, dt, 7, chunk=16)  # several chunks
    np.testing.assert_array_equal(idx, np.argsort(full, kind="stable")[:7])
    np.testing.assert_allclose(dist, np.sort(full)[:7], rtol=1e-9)
    idx_all, _ = D.bruteforce_knn(query, db, dt, 100)
    assert idx_all.shape == (60,)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros((40, 41), np.uint8), "shape"),
        (np.zeros((40, 40), np.int32), "dtype"),
        (np.full((40, 40), 11, np.uint8), "labels must be in 0..10"),
    ],
)
def test_bad_tiny_images_raise(bad, match):
    with pytest.raises(D.TinyImageError, match=match):
        D.squared_distance_transforms(bad)


def test_stored_dt_dtype_checked():
    tiny = np.zeros((2, 40, 40), np.uint8)
    dt = np.zeros((2, 10, 40, 40), np.float32)
    with pytest.raises(D.TinyImageError, match="float32"):
        D.distances_to(tiny[0], dt[0], tiny, dt)
