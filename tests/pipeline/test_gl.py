"""Offscreen rendering: exact face ids, OpenCV camera agreement, shading, pool, leaks."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from colorglove.pipeline.rendering import gl
from colorglove.pipeline.rendering.camera_effects import color_temperature_rgb

W, H = 128, 128
# Off-centre principal point and non-square pixels: a swapped axis or a
# half-pixel offset shows up as a measurable shift.
FX, FY, CX, CY = 210.0, 190.0, 60.3, 70.8
K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1]], np.float64)
PLATFORM = "osmesa"


def icosphere(radius_mm=60.0, centre=(0.0, 0.0, 500.0), subdivisions=2):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_mm)
    return (m.vertices + np.asarray(centre)).astype(np.float32), m.faces.astype(np.int32)


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def posed(vertices, rng, centre=(0.0, 0.0, 500.0)):
    """Rotate about the centre, squash a little (not a sphere any more) and shift."""
    c = np.asarray(centre, np.float32)
    v = (vertices - c) * np.array([1.0, 0.7, 1.2]) @ random_rotation(rng).T
    return (v + c + rng.uniform(-15, 15, 3) * [1, 1, 0]).astype(np.float32)


def numpy_rasterize(vertices, faces, width, height, k):
    """Independent pixel-centre z-buffer: ids and depth (mm), OpenCV convention."""
    uv = (vertices[:, :2] / vertices[:, 2:3]) * [k[0, 0], k[1, 1]] + [k[0, 2], k[1, 2]]
    ids = np.full((height, width), -1, np.int32)
    zbuf = np.full((height, width), np.inf)
    for f, (a, b, c) in enumerate(faces):
        p = uv[[a, b, c]]
        x0, y0 = np.maximum(np.floor(p.min(0)).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(p.max(0)).astype(int), [width - 1, height - 1])
        if x0 > x1 or y0 > y1:
            continue
        yy, xx = np.mgrid[y0 : y1 + 1, x0 : x1 + 1].astype(np.float64)
        (ax, ay), (bx, by), (cx, cy) = p
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if abs(area) < 1e-12:
            continue
        w0 = ((bx - xx) * (cy - yy) - (by - yy) * (cx - xx)) / area
        w1 = ((cx - xx) * (ay - yy) - (cy - yy) * (ax - xx)) / area
        w2 = 1.0 - w0 - w1
        inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
        inv_z = w0 / vertices[a, 2] + w1 / vertices[b, 2] + w2 / vertices[c, 2]  # 1/z is affine on screen
        z = 1.0 / np.where(inside, inv_z, 1.0)
        sub_z, sub_ids = zbuf[y0 : y1 + 1, x0 : x1 + 1], ids[y0 : y1 + 1, x0 : x1 + 1]
        closer = inside & (z < sub_z)
        sub_z[closer] = z[closer]
        sub_ids[closer] = f
    zbuf[ids < 0] = 0.0
    return ids, zbuf


@pytest.fixture(scope="module")
def sphere():
    return icosphere()


@pytest.fixture(scope="module")
def id_renderer(sphere):
    _, faces = sphere
    r = gl.FaceIdRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM)
    yield r
    r.close()


def test_ids_are_valid_faces_or_background_and_depth_matches(sphere, id_renderer):
    vertices, faces = sphere
    rng = np.random.default_rng(0)
    for _ in range(5):
        v = posed(vertices, rng)
        ids, depth = id_renderer.render(v)
        assert ids.shape == (H, W) and ids.dtype == np.int32
        assert depth.shape == (H, W) and depth.dtype == np.float32
        assert set(np.unique(ids)) <= set(range(-1, len(faces)))
        assert (ids >= 0).sum() > 500
        np.testing.assert_array_equal(depth > 0, ids >= 0)
        assert depth[ids >= 0].min() >= v[:, 2].min() - 0.05
        assert depth.max() <= v[:, 2].max() + 0.05


def test_pixel_centroid_of_a_triangle_matches_cv2_project_points():
    # One big triangle, a tilted plane: its pixel centroid is the mean of its
    # projected corners, which cv2.projectPoints gives in OpenCV's convention.
    tri = np.array([[-100.0, -80.0, 480.0], [110.0, -30.0, 520.0], [-20.0, 110.0, 500.0]], np.float32)
    faces = np.array([[0, 1, 2]], np.int32)
    with gl.FaceIdRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM) as r:
        ids, depth = r.render(tri)
    rows, cols = np.nonzero(ids == 0)
    assert rows.size > 1000
    uv, _ = cv2.projectPoints(tri.astype(np.float64), np.zeros(3), np.zeros(3), K, None)
    expected = uv.reshape(3, 2).mean(0)
    got = np.array([cols.mean(), rows.mean()])
    # Within 1 px is the brief; a half-pixel convention slip would be 0.5.
    np.testing.assert_allclose(got, expected, atol=0.15)


def test_depth_of_a_fronto_parallel_plane():
    quad = np.array([[-50, -50, 500], [50, -50, 500], [50, 50, 500], [-50, 50, 500]], np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    with gl.FaceIdRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM) as r:
        ids, depth = r.render(quad)
    np.testing.assert_allclose(depth[ids >= 0], 500.0, atol=0.02)


def test_agrees_with_numpy_pixel_centre_rasterizer(sphere, id_renderer):
    vertices, faces = sphere
    rng = np.random.default_rng(1)
    same = total = 0
    for _ in range(4):
        v = posed(vertices, rng)
        ids, depth = id_renderer.render(v)
        ref_ids, ref_depth = numpy_rasterize(v, faces, W, H, K)
        same += (ids == ref_ids).sum()
        total += ids.size
        both = (ids == ref_ids) & (ids >= 0)
        np.testing.assert_allclose(depth[both], ref_depth[both], atol=0.05)
    assert same / total >= 0.99, same / total


def test_vertices_are_validated(id_renderer):
    with pytest.raises(gl.RendererInputError, match=r"vertices must be \(162, 3\)"):
        id_renderer.render(np.zeros((10, 3), np.float32))
    bad = np.zeros((162, 3), np.float32)
    bad[3, 1] = np.nan
    with pytest.raises(gl.RendererInputError, match="NaN"):
        id_renderer.render(bad)


def test_constructor_arguments_are_validated(sphere):
    _, faces = sphere
    with pytest.raises(gl.RendererInputError, match="focal"):
        gl.FaceIdRenderer(W, H, -1.0, FY, CX, CY, faces, platform=PLATFORM)
    with pytest.raises(gl.RendererInputError, match="faces must be"):
        gl.FaceIdRenderer(W, H, FX, FY, CX, CY, faces[:, :2], platform=PLATFORM)
    with pytest.raises(gl.RendererInputError, match="unknown GL platform 'vulkan'"):
        gl.FaceIdRenderer(W, H, FX, FY, CX, CY, faces, platform="vulkan")


def test_switching_platform_in_process_is_refused(id_renderer):
    other = "egl" if id_renderer.platform is gl.GLPlatform.OSMESA else "osmesa"
    with pytest.raises(gl.PlatformMismatchError, match=other):
        gl.select_platform(other)


def test_face_id_codes_round_trip():
    codes = gl.encode_face_ids(70000)
    rgba = codes[None, :, :]
    np.testing.assert_array_equal(gl.decode_face_ids(rgba)[0], np.arange(70000))
    assert gl.decode_face_ids(np.zeros((1, 1, 4), np.uint8))[0, 0] == gl.BACKGROUND_ID


def _rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def test_rss_does_not_grow_over_50_renders(sphere):
    vertices, faces = sphere
    rng = np.random.default_rng(2)
    colors = rng.integers(0, 256, (len(faces), 3), dtype=np.uint8)
    ids_r = gl.FaceIdRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM)
    shaded = gl.ShadedRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM)
    poses = [posed(vertices, rng) for _ in range(10)]
    for v in poses[:5]:  # warm up: first-use allocations are not a leak
        ids_r.render(v)
        shaded.render(v, colors, gl.Lighting())
    before = _rss_mb()
    for i in range(50):
        ids_r.render(poses[i % 10])
        shaded.render(poses[i % 10], colors, gl.random_lighting(rng))
    grown = _rss_mb() - before
    ids_r.close()
    shaded.close()
    assert grown < 20.0, f"RSS grew {grown:.1f} MB over 50 renders"


# ---------------------------------------------------------------------------
# Shaded renderer
# ---------------------------------------------------------------------------


def srgb_to_linear(c):
    c = np.asarray(c, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    c = np.clip(c, 0, 1)
    return 255.0 * np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def test_shaded_mask_and_ids_match_the_id_renderer(sphere, id_renderer):
    vertices, faces = sphere
    rng = np.random.default_rng(3)
    colors = rng.integers(0, 256, (len(faces), 3), dtype=np.uint8)
    with gl.ShadedRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM) as r:
        for _ in range(3):
            v = posed(vertices, rng)
            rgb, ids, mask = r.render(v, colors, gl.random_lighting(rng))
            assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
            np.testing.assert_array_equal(mask, ids >= 0)
            np.testing.assert_array_equal(ids, id_renderer.render(v)[0])
            assert (rgb[~mask] == 0).all()
            assert rgb[mask].max() > 50  # lit


@pytest.mark.parametrize("kelvin", [6500.0, 3000.0])
def test_flat_lit_face_is_albedo_times_light(kelvin):
    # A fronto-parallel square of two faces in two colours, lit head-on with
    # no highlight: each pixel is its face's albedo (linear) times
    # (ambient + key) times the light colour, sRGB-encoded.  Also checks that
    # colours are sharp per face and line up with the face ids.
    quad = np.array([[-50, -50, 500], [50, -50, 500], [50, 50, 500], [-50, 50, 500]], np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    albedo = np.array([[200, 60, 30], [40, 150, 220]], np.uint8)
    light = gl.Lighting(
        key_direction=(0, 0, -1), key_intensity=0.6, color_temperature_k=kelvin, ambient=0.25, specular=0.0
    )
    with gl.ShadedRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM) as r:
        rgb, ids, mask = r.render(quad, albedo, light, colors_per=gl.ColorMode.PER_FACE)
    tint = color_temperature_rgb(kelvin)
    for f in range(2):
        expected = linear_to_srgb(srgb_to_linear(albedo[f]) * 0.85 * tint)
        pixels = rgb[ids == f].astype(np.float64)
        assert len(pixels) > 500
        assert np.abs(pixels - expected).max() <= 2.0, (f, pixels.mean(0), expected)


def test_light_from_the_side_darkens_faces_turned_away(sphere):
    vertices, faces = sphere
    colors = np.full((len(faces), 3), 180, np.uint8)
    light = gl.Lighting(
        key_direction=(1, 0, 0), key_intensity=1.0, ambient=0.1, specular=0.0, color_temperature_k=6500
    )
    with gl.ShadedRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM) as r:
        rgb, ids, mask = r.render(vertices, colors, light)
    cols = np.nonzero(mask)[1]
    luma = rgb[mask].mean(1)
    right, left = luma[cols > np.median(cols)].mean(), luma[cols < np.median(cols)].mean()
    assert right > left + 40  # x right is towards the light


def test_vertex_colours_and_ambiguous_counts():
    quad = np.array([[-50, -50, 500], [50, -50, 500], [50, 50, 500], [-50, 50, 500]], np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    with gl.ShadedRenderer(W, H, FX, FY, CX, CY, faces, platform=PLATFORM) as r:
        vcol = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]], np.uint8)
        rgb, ids, mask = r.render(quad, vcol, gl.Lighting(specular=0.0))
        assert len(np.unique(rgb[mask].reshape(-1, 3), axis=0)) > 100  # interpolated, smooth
        with pytest.raises(gl.RendererInputError, match="expected F=2"):
            r.render(quad, vcol[:3], gl.Lighting())
        with pytest.raises(gl.RendererInputError, match="uint8"):
            r.render(quad, vcol.astype(np.float32), gl.Lighting())


def test_split_vertices_by_face_color():
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    same = np.array([[10, 20, 30], [10, 20, 30]], np.uint8)
    new_faces, source, vcol = gl.split_vertices_by_face_color(faces, same)
    assert len(source) == 4
    np.testing.assert_array_equal(source[new_faces], faces)
    differ = np.array([[10, 20, 30], [200, 20, 30]], np.uint8)
    new_faces, source, vcol = gl.split_vertices_by_face_color(faces, differ)
    assert len(source) == 6  # the shared edge's two vertices are doubled
    np.testing.assert_array_equal(source[new_faces], faces)
    for f in range(2):
        np.testing.assert_array_equal(vcol[new_faces[f]], np.repeat(differ[f : f + 1], 3, axis=0))


def test_random_lighting_is_seeded_and_plausible():
    a = [gl.random_lighting(np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(6)
    for _ in range(50):
        light = gl.random_lighting(rng)
        d = light.unit_direction()
        assert abs(np.linalg.norm(d) - 1) < 1e-5 and d[1] < 0 and d[2] < 0  # above, camera side
        assert 2700 <= light.color_temperature_k <= 6500 and 0 < light.ambient < 0.5


def test_lighting_is_validated():
    with pytest.raises(gl.RendererInputError, match="key_direction"):
        gl.Lighting(key_direction=(0, 0, 0))
    with pytest.raises(gl.RendererInputError, match="color_temperature_k"):
        gl.Lighting(color_temperature_k=500.0)
    with pytest.raises(gl.RendererInputError, match="ambient must be >= 0, got -0.1"):
        gl.Lighting(ambient=-0.1)


# ---------------------------------------------------------------------------
# Spawned workers and EGL
# ---------------------------------------------------------------------------


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
def test_spawned_pool_matches_single_process(sphere, id_renderer):
    vertices, faces = sphere
    rng = np.random.default_rng(7)
    poses = [posed(vertices, rng) for _ in range(4)]
    with gl.spawn_render_pool(
        2, gl.init_face_id_worker, (W, H, FX, FY, CX, CY, faces), platform=PLATFORM
    ) as pool:
        results = pool.map(gl.render_face_ids_in_worker, poses)
    for v, (ids, depth) in zip(poses, results, strict=True):
        ref_ids, ref_depth = id_renderer.render(v)
        np.testing.assert_array_equal(ids, ref_ids)
        np.testing.assert_array_equal(depth, ref_depth)


def _worker_env(_):
    return {k: os.environ.get(k) for k in ("LP_NUM_THREADS", "OMP_NUM_THREADS", "PYOPENGL_PLATFORM")}


def test_workers_get_the_render_environment():
    saved = os.environ.get("LP_NUM_THREADS")
    with gl.spawn_render_pool(1, None, platform=PLATFORM) as pool:
        env = pool.map(_worker_env, [0])[0]
    assert env == {"LP_NUM_THREADS": "0", "OMP_NUM_THREADS": "1", "PYOPENGL_PLATFORM": PLATFORM}
    assert os.environ.get("LP_NUM_THREADS") == saved


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
def test_egl_gives_exact_ids_like_osmesa(sphere, id_renderer):
    vertices, faces = sphere
    rng = np.random.default_rng(8)
    poses = [posed(vertices, rng) for _ in range(3)]
    try:
        with gl.spawn_render_pool(
            1, gl.init_face_id_worker, (W, H, FX, FY, CX, CY, faces, {"platform": "egl"}), platform="egl"
        ) as pool:
            results = pool.map(gl.render_face_ids_in_worker, poses)
    except gl.GLRenderError as exc:
        pytest.skip(f"EGL is not available here: {exc}")
    for v, (ids, depth) in zip(poses, results, strict=True):
        assert set(np.unique(ids)) <= set(range(-1, len(faces)))
        ref_ids, ref_depth = id_renderer.render(v)
        assert (ids == ref_ids).mean() >= 0.999
        both = (ids == ref_ids) & (ids >= 0)
        np.testing.assert_allclose(depth[both], ref_depth[both], atol=0.01)
