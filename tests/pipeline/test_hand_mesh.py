"""The glove mesh: closed, sized like a gloved hand, deterministic, skinnable."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh, example_poses, save_mesh_preview
from colorglove.runtime.hand import N_DOF, N_PARTS, Part, bone_transforms, default_skeleton, skin


@pytest.fixture(scope="module")
def mesh():
    return build_hand_mesh(default_skeleton())


def test_watertight_manifold_and_sized(mesh):
    tm = trimesh.Trimesh(mesh.rest_vertices, mesh.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.euler_number == 2  # one closed sphere-like surface
    assert tm.volume > 0  # outward-facing
    assert 2000 <= len(mesh.faces) <= 6000
    length = mesh.rest_vertices[:, 1].max() - mesh.rest_vertices[:, 1].min()
    assert 225 <= length <= 255  # cuff end to middle tip: the 24 cm glove


def test_arrays_and_weights(mesh):
    assert mesh.rest_vertices.dtype == np.float32 and mesh.faces.dtype == np.int32
    assert mesh.weights.shape == (len(mesh.rest_vertices), N_PARTS)
    np.testing.assert_allclose(mesh.weights.sum(1), 1.0, atol=1e-5)
    assert (np.count_nonzero(mesh.weights, axis=1) <= 4).all()
    assert (mesh.weights.max(0) > 0.9).all()  # every part owns some vertices outright
    np.testing.assert_allclose(np.linalg.norm(mesh.vertex_normals, axis=1), 1.0, atol=1e-4)
    # Fingertip vertices belong to the distal segment.
    top = np.argmax(mesh.rest_vertices[:, 1])
    assert np.argmax(mesh.weights[top]) == Part.MIDDLE_DISTAL


def test_rest_pose_skinning_is_identity(mesh):
    sk = default_skeleton()
    out = skin(mesh.rest_vertices, mesh.weights, bone_transforms(np.zeros(N_DOF), sk))
    np.testing.assert_allclose(out, mesh.rest_vertices, atol=1e-3)


def test_posed_mesh_stays_attached(mesh):
    """Bending a fist moves fingertips far but keeps every edge from tearing apart."""
    sk = default_skeleton()
    q = example_poses()["asl_s"]
    posed = skin(mesh.rest_vertices, mesh.weights, bone_transforms(q, sk))
    e = mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    rest_len = np.linalg.norm(np.diff(mesh.rest_vertices[e], axis=1), axis=-1)
    posed_len = np.linalg.norm(np.diff(posed[e], axis=1), axis=-1)
    assert np.max(posed_len) < 4.0 * np.max(rest_len)
    assert np.abs(posed - mesh.rest_vertices).max() > 50.0


def test_deterministic(mesh):
    again = build_hand_mesh(default_skeleton())
    assert again.rest_vertices.tobytes() == mesh.rest_vertices.tobytes()
    assert again.faces.tobytes() == mesh.faces.tobytes()
    assert again.weights.tobytes() == mesh.weights.tobytes()


def test_scales_with_skeleton_and_rejects_bad_budget():
    small = build_hand_mesh(default_skeleton(0.8), target_faces=2500)
    length = np.ptp(small.rest_vertices[:, 1])
    assert 0.8 * 225 <= length <= 0.8 * 255
    assert 2000 <= len(small.faces) <= 3200
    with pytest.raises(ValueError, match="target_faces"):
        build_hand_mesh(default_skeleton(), target_faces=10)


def test_preview_png(mesh, tmp_path):
    poses = {k: v for k, v in example_poses().items() if k in ("rest", "asl_s")}
    path = save_mesh_preview(mesh, default_skeleton(), tmp_path / "preview.png", poses)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
