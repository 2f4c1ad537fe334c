"""The one farthest-point sampler, and proof that it picks what the four loops it replaced picked.

The ``_old_*`` functions are the four loops as they stood before (commit d24d861), kept
here verbatim as the reference: the database the lead builds must not change.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from colorglove.runtime.errors import InputError
from colorglove.runtime.sampling import farthest_point_sampling

# --------------------------------------------------------------------------- the old loops


def _old_farthest_point_selection(points, k, *, first=0, seeds=()):
    points = np.asarray(points, dtype=np.float32)
    n = len(points)
    seeds = [int(i) for i in seeds][:k]
    sq = np.einsum("nd,nd->n", points, points)
    chosen = np.empty(k, dtype=np.int64)
    dispersion = np.empty(k, dtype=np.float64)
    nearest = np.full(n, np.inf, dtype=np.float64)
    nxt = seeds[0] if seeds else int(first)
    for step in range(k):
        if step < len(seeds):
            nxt = seeds[step]
        chosen[step] = nxt
        d2 = sq + sq[nxt] - 2.0 * (points @ points[nxt])
        np.minimum(nearest, np.maximum(d2, 0.0), out=nearest)
        nearest[nxt] = 0.0
        nxt = int(np.argmax(nearest))
        dispersion[step] = np.sqrt(nearest[nxt])
    return chosen, dispersion


def _old_quaternion_fps(quats, k, *, n_seeds=0):
    n = len(quats)
    chosen = np.empty(k, dtype=np.int64)
    disp = np.empty(k)
    nearest = np.full(n, np.inf)
    nxt = 0
    for step in range(k):
        if step < n_seeds:
            nxt = step
        chosen[step] = nxt
        ang = 2.0 * np.arccos(np.clip(np.abs(quats @ quats[nxt]), 0.0, 1.0))
        np.minimum(nearest, ang, out=nearest)
        nxt = int(np.argmax(nearest))
        disp[step] = nearest[nxt]
    return chosen, disp


def _old_farthest_point_faces(graph, k, *, start=0):
    d = dijkstra(graph, indices=start)
    first = int(np.argmax(np.where(np.isfinite(d), d, -1)))
    chosen = [first]
    nearest = dijkstra(graph, indices=first)
    for _ in range(1, k):
        nxt = int(np.argmax(np.where(np.isfinite(nearest), nearest, -1)))
        chosen.append(nxt)
        nearest = np.minimum(nearest, dijkstra(graph, indices=nxt))
    return np.asarray(chosen, dtype=np.int64)


def _old_select_vertex_subset(rest_vertices, n):
    v = np.asarray(rest_vertices, dtype=np.float64)
    start = int(np.argmin(v[:, 1]))
    chosen = np.empty(n, dtype=np.int64)
    chosen[0] = start
    d = np.linalg.norm(v - v[start], axis=1)
    for i in range(1, n):
        chosen[i] = int(np.argmax(d))
        d = np.minimum(d, np.linalg.norm(v - v[chosen[i]], axis=1))
    return chosen


# --------------------------------------------------------------------------- the sampler itself


def test_each_pick_is_the_farthest_and_dispersion_never_grows():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(300, 3))
    idx, disp = farthest_point_sampling(lambda i: np.linalg.norm(pts - pts[i], axis=1), len(pts), 25, first=7)
    assert idx[0] == 7 and len(set(idx.tolist())) == 25
    for step in range(1, 25):
        to_set = np.linalg.norm(pts[:, None] - pts[idx[:step]][None], axis=2).min(axis=1)
        assert idx[step] == int(np.argmax(to_set))
        assert disp[step - 1] == pytest.approx(to_set.max())
    assert np.all(np.diff(disp) <= 1e-12)


def test_seeds_come_first_and_unreachable_points_wait():
    # two components: 0-1-2 and 3-4; from 0, points 3 and 4 are unreachable (inf)
    g = sp.csr_matrix(([1.0, 1.0, 1.0, 1.0, 5.0, 5.0], ([0, 1, 1, 2, 3, 4], [1, 0, 2, 1, 4, 3])), shape=(5, 5))
    idx, _ = farthest_point_sampling(lambda i: dijkstra(g, indices=i), 5, 3, first=0)
    assert idx.tolist() == [0, 2, 1]  # the component of the first pick, never an unreachable point
    idx, _ = farthest_point_sampling(lambda i: dijkstra(g, indices=i), 5, 2, seeds=[4, 0])
    assert idx.tolist() == [4, 0]


@pytest.mark.parametrize("k, seeds", [(0, ()), (6, ()), (2, (1, 1)), (2, (9,))])
def test_bad_arguments_are_input_errors(k, seeds):
    with pytest.raises(InputError):
        farthest_point_sampling(lambda i: np.zeros(5), 5, k, seeds=seeds)


# --------------------------------------------------------------------------- same picks as the old loops


def test_the_wrappers_pick_exactly_what_the_old_loops_picked():
    from colorglove.pipeline.geometry.surface import farthest_point_faces
    from colorglove.pipeline.stages.sample_poses import farthest_point_selection, quaternion_fps
    from colorglove.runtime.hand import select_vertex_subset
    from colorglove.runtime.rotations import random_quaternions

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(2000, 60)).astype(np.float32)
    for kwargs in ({}, {"first": 11}, {"seeds": [5, 17, 3]}):
        new, old = farthest_point_selection(pts, 200, **kwargs), _old_farthest_point_selection(pts, 200, **kwargs)
        assert np.array_equal(new[0], old[0]) and np.array_equal(new[1], old[1])
    q = random_quaternions(3000, rng)
    for n_seeds in (0, 4):
        new, old = quaternion_fps(q, 150, n_seeds=n_seeds), _old_quaternion_fps(q, 150, n_seeds=n_seeds)
        assert np.array_equal(new[0], old[0]) and np.array_equal(new[1], old[1])
    v = rng.normal(size=(1500, 3)) * [20.0, 90.0, 15.0]
    assert np.array_equal(select_vertex_subset(v, 300), _old_select_vertex_subset(v, 300))
    rows = rng.integers(0, 400, 1600)
    cols = rng.integers(0, 400, 1600)
    g = sp.csr_matrix((rng.uniform(0.5, 2.0, 1600), (rows, cols)), shape=(400, 400))
    g = g.maximum(g.T)
    for start in (0, 123):
        assert np.array_equal(farthest_point_faces(g, 20, start=start), _old_farthest_point_faces(g, 20, start=start))


@pytest.mark.slow
def test_tiny_preset_glove_and_database_poses_are_bit_identical(tmp_path, tiny_config, monkeypatch):
    """design-glove and sample-poses on the tiny preset, once with the old loops patched in, once as
    they are: every dataset of glove.h5 and database_poses.h5 is the same to the bit."""
    from colorglove.pipeline.geometry import surface
    from colorglove.pipeline.stages import collect_poses, design_glove, sample_poses
    from colorglove.runtime import hand

    def build(folder):
        design_glove.run(tiny_config, folder)
        collect_poses.run(tiny_config, folder)
        sample_poses.run(tiny_config, folder)

    build(tmp_path / "new")
    with monkeypatch.context() as m:
        m.setattr(design_glove, "farthest_point_faces", _old_farthest_point_faces)
        m.setattr(surface, "farthest_point_faces", _old_farthest_point_faces)
        m.setattr(sample_poses, "farthest_point_selection",
                  lambda pts, k, *, first=0, seeds=(), progress=False: _old_farthest_point_selection(
                      pts, k, first=first, seeds=seeds))
        m.setattr(sample_poses, "quaternion_fps", _old_quaternion_fps)
        m.setattr(hand, "select_vertex_subset", _old_select_vertex_subset)
        build(tmp_path / "old")
    for name in ("glove.h5", "database_poses.h5"):
        with h5py.File(tmp_path / "old" / name) as a, h5py.File(tmp_path / "new" / name) as b:
            names: list[str] = []
            a.visit(lambda k, a=a, names=names: names.append(k) if isinstance(a[k], h5py.Dataset) else None)
            assert names
            for k in names:
                assert a[k].dtype == b[k].dtype and np.array_equal(a[k][()], b[k][()]), f"{name}:{k} changed"
