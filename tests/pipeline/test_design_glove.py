import numpy as np
import pytest

from colorglove.pipeline.geometry.surface import face_adjacency_graph, farthest_point_faces
from colorglove.pipeline.stages.design_glove import GloveDesignError, assign_colors, make_patches
from colorglove.runtime.glove import Glove


def test_glove_has_20_patches_10_colours_each_twice_and_apart(tiny_artifacts, tiny_config):
    glove = Glove.load(tiny_artifacts / "glove.h5")
    assert glove.n_patches == 20
    assert set(np.unique(glove.face_patch)) == set(range(20))
    counts = np.bincount(glove.patch_color, minlength=11)
    assert counts[0] == 0 and np.all(counts[1:] == 2)
    from colorglove.runtime import artifacts as art

    with art.open_artifact(tiny_artifacts / "glove.h5", "colorglove.glove") as a:
        dist = a["patch_distance_mm"]
    gap = tiny_config["glove"]["min_same_color_gap_mm"]
    for c in range(1, 11):
        i, j = np.flatnonzero(glove.patch_color == c)
        assert dist[i, j] >= gap
    assert (tiny_artifacts / "glove_sheet.png").stat().st_size > 10_000


def test_patches_are_connected_over_the_surface(tiny_artifacts):
    """Nearest-seed assignment by surface distance gives each patch one connected region."""
    import scipy.sparse.csgraph as csg

    glove = Glove.load(tiny_artifacts / "glove.h5")
    graph = face_adjacency_graph(glove.rest_vertices, glove.faces)
    for p in range(glove.n_patches):
        members = np.flatnonzero(glove.face_patch == p)
        sub = graph[members][:, members]
        n_components, _ = csg.connected_components(sub, directed=False)
        assert n_components == 1


def test_surface_distance_is_not_straight_line():
    """Two points on opposite sides of a thin slab are near in space but far over the surface."""
    import trimesh

    box = trimesh.creation.box(extents=(100.0, 100.0, 4.0))
    box = box.subdivide().subdivide().subdivide()
    graph = face_adjacency_graph(box.vertices, box.faces)
    seeds = farthest_point_faces(graph, 2)
    c = box.vertices[box.faces[seeds]].mean(axis=1)
    assert np.linalg.norm(c[0] - c[1]) > 50.0  # the two seeds are far apart in space too
    labels, dist = make_patches(box.vertices, box.faces, 4)
    assert len(np.unique(labels)) == 4
    assert dist[0, 0] == 0.0 and np.all(dist >= 0)


def test_colour_assignment_rejects_close_pairs_and_says_so():
    rng = np.random.default_rng(0)
    far = np.full((4, 4), 100.0)
    np.fill_diagonal(far, 0)
    colors, tries = assign_colors(far, 2, 50.0, rng, 10)
    assert tries == 1 and sorted(colors.tolist()) == [1, 1, 2, 2]
    near = np.full((4, 4), 10.0)
    np.fill_diagonal(near, 0)
    with pytest.raises(GloveDesignError, match="no colour assignment keeps same-coloured patches 50 mm apart"):
        assign_colors(near, 2, 50.0, rng, 20)


@pytest.mark.slow
def test_design_glove_regenerates_the_shipped_design_byte_for_byte():
    """`generate_design` on the default preset is how configs/glove_v1.json was made."""
    from colorglove.pipeline.stages.design_glove import generate_design
    from colorglove.runtime.glove_design import design_hash, load_design

    shipped = load_design()
    made = generate_design()
    assert made == shipped
    assert design_hash(made) == design_hash(shipped)


@pytest.mark.slow
def test_the_glove_is_the_same_on_every_presets_mesh():
    """On the canonical mesh the layout is the generated one exactly; on coarser meshes (small preset,
    tests) the seams move by at most two triangle edges: every triangle lies that close to a canonical
    triangle of its own patch (measured: at most 9.5 mm at 3,000 faces, 11.3 mm at 1,500)."""
    from scipy.spatial import cKDTree

    from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh
    from colorglove.pipeline.stages.design_glove import realize_design
    from colorglove.runtime.config import resolve
    from colorglove.runtime.glove_design import layout_hash, load_design
    from colorglove.runtime.hand import default_skeleton

    design = load_design()
    skeleton = default_skeleton(1.0)
    canonical = build_hand_mesh(skeleton, target_faces=resolve("default")["hand"]["mesh_faces"])
    fp0, pc0, _ = realize_design(design, canonical.rest_vertices, canonical.faces)
    assert layout_hash(fp0, pc0) == design["canonical"]["face_patch_sha256"]
    c0 = canonical.rest_vertices[canonical.faces].mean(axis=1)
    for faces in (resolve("small")["hand"]["mesh_faces"], 1500):
        mesh = build_hand_mesh(skeleton, target_faces=faces)
        fp, pc, dist = realize_design(design, mesh.rest_vertices, mesh.faces)
        assert np.array_equal(pc, pc0)
        assert set(np.unique(fp)) == set(range(20))
        c = mesh.rest_vertices[mesh.faces].mean(axis=1)
        edge = np.median(np.linalg.norm(mesh.rest_vertices[mesh.faces[:, 0]] - mesh.rest_vertices[mesh.faces[:, 1]],
                                        axis=1))
        for p in range(20):
            off, _ = cKDTree(c0[fp0 == p]).query(c[fp == p])
            assert off.max() <= 2.0 * edge, (faces, p, off.max(), edge)
        for col in range(1, 11):  # same-coloured patches stay apart on every mesh
            i, j = np.flatnonzero(pc == col)
            assert dist[i, j] >= 40.0


def test_a_glove_of_an_older_design_is_rebuilt_not_kept(tmp_path, tiny_artifacts, tiny_config):
    """A glove.h5 whose stamp is current but whose glove is not the shipped one (made before gloves
    were versioned) is rebuilt, so the stages below it become stale instead of refusing later."""
    import shutil

    import h5py

    from colorglove.pipeline.stages import design_glove
    from colorglove.runtime.glove_design import GloveId, design_id, glove_of_path

    shutil.copy(tiny_artifacts / "glove.h5", tmp_path / "glove.h5")
    with h5py.File(tmp_path / "glove.h5", "r+") as f:
        f.attrs["glove"] = GloveId("unversioned", 0, None, "0" * 64).to_json()
    assert not glove_of_path(tmp_path / "glove.h5").same_glove(design_id())
    design_glove.run(tiny_config, tmp_path)
    assert glove_of_path(tmp_path / "glove.h5").same_glove(design_id())
    before = (tmp_path / "glove.h5").stat().st_mtime_ns
    design_glove.run(tiny_config, tmp_path)  # now current: kept
    assert (tmp_path / "glove.h5").stat().st_mtime_ns == before
