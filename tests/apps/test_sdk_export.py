"""colorglove export: BVH and glTF read back with independent libraries (bvhio, pygltflib) and forward
kinematics on what they hold give the tracker's keypoints within 1 mm."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from colorglove.apps.sdk import export
from colorglove.runtime.camera import Camera
from colorglove.runtime.errors import InputError
from colorglove.runtime.glove import Glove
from colorglove.runtime.hand import N_PARTS, Part, clip_to_limits, default_skeleton, forward_kinematics
from colorglove.runtime.output import dumps, frame_record, header_record
from colorglove.runtime.tracker import TrackResult

bvhio = pytest.importorskip("bvhio", reason="bvhio reads the BVH back (dev extra)")
pygltflib = pytest.importorskip("pygltflib", reason="pygltflib reads the glTF back (dev extra)")

REPO = Path(__file__).resolve().parents[2]


def _tiny_glove() -> Glove:
    """A stand-in glove: one small triangle per part, rigid with it (no mesh build needed)."""
    sk = default_skeleton()
    kp = sk.rest_keypoints
    verts, faces, weights = [], [], []
    pivot = [0] + [1 + 4 * f + s for f in range(5) for s in range(3)]
    for p in range(N_PARTS):
        c = kp[pivot[p]] + (kp[pivot[p] + 1] - kp[pivot[p]]) * 0.5 if p else kp[9] * 0.5
        base = len(verts)
        verts += [c + [3, 0, 0], c + [-3, 0, 0], c + [0, 3, 1]]
        faces.append([base, base + 1, base + 2])
        w = np.zeros(N_PARTS)
        w[p] = 1.0
        weights += [w] * 3
    n = len(faces)
    return Glove(rest_vertices=np.array(verts, np.float32), faces=np.array(faces, np.int32),
                 weights=np.array(weights, np.float32), face_patch=np.arange(n, dtype=np.int16),
                 patch_color=(np.arange(n) % 10 + 1).astype(np.uint8), rest_keypoints=kp, joint_axes=sk.axes)


def _poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 26))
    q[:, :3] = rng.normal(0, 40, (n, 3)) + [0, 0, 500]
    q[:, 3:6] = rng.normal(0, 1.2, (n, 3))  # wide global rotations, past 90 degrees
    q[:, 6:] = rng.uniform(-0.3, 1.4, (n, 20))
    return clip_to_limits(q)


def _write_track(path: Path, poses: np.ndarray, found: np.ndarray, sk) -> np.ndarray:
    cam = Camera.default()
    kp = forward_kinematics(poses, sk)
    with path.open("w") as f:
        f.write(dumps(header_record(cam, source="test")) + "\n")
        for i, (q, k, ok) in enumerate(zip(poses, kp, found, strict=True)):
            r = TrackResult(found=bool(ok), pose=q, keypoints_mm=k, keypoints_px=cam.project(k), confidence=0.9)
            f.write(dumps(frame_record(i, i / 30.0, r)) + "\n")
    return kp


def _bvh_keypoints(path: Path) -> np.ndarray:
    """(T, 21, 3) mm, y-up, by forward kinematics over what bvhio parsed (offsets, channels, end sites)."""
    bvh = bvhio.readAsBvh(str(path))
    out = np.zeros((bvh.FrameCount, 21, 3))
    pivots = dict(zip(export.JOINT_NAMES, export.JOINT_KEYPOINT, strict=True))
    tips = {export.JOINT_NAMES[j]: int(k) for j, k in zip(export.TIP_JOINT, export.TIP_KEYPOINT, strict=True)}

    def visit(joint, parent_R, parent_t, frame):
        key = joint.Keyframes[frame]
        local_t = np.array([key.Position.x, key.Position.y, key.Position.z])
        q = key.Rotation
        local_R = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        R, t = parent_R @ local_R, parent_R @ local_t + parent_t
        out[frame, pivots[joint.Name]] = t * 10.0  # cm -> mm
        if not joint.Children:
            e = joint.EndSite
            out[frame, tips[joint.Name]] = (R @ np.array([e.x, e.y, e.z]) + t) * 10.0
        for c in joint.Children:
            visit(c, R, t, frame)

    for i in range(bvh.FrameCount):
        visit(bvh.Root, np.eye(3), np.zeros(3), i)
    return out


def _gltf_keypoints(path: Path) -> tuple[np.ndarray, pygltflib.GLTF2]:
    """(T, 21, 3) mm, y-up: the keypoint nodes' world positions at each keyframe time, from pygltflib."""
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()

    def read(i):
        a = g.accessors[i]
        v = g.bufferViews[a.bufferView]
        dtype = {5126: np.float32, 5121: np.uint8, 5125: np.uint32}[a.componentType]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a.type]
        off = v.byteOffset + (a.byteOffset or 0)
        return np.frombuffer(blob, dtype, a.count * width, off).reshape(a.count, width)

    anim = g.animations[0]
    times = read(anim.samplers[0].input)[:, 0]
    tracks = {(c.target.node, c.target.path): read(anim.samplers[c.sampler].output) for c in anim.channels}
    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    names = [n.name for n in g.nodes]
    out = np.zeros((len(times), 21, 3))
    for f in range(len(times)):
        world = {}

        def matrix(i, f=f, world=world):
            if i in world:
                return world[i]
            n = g.nodes[i]
            t = tracks.get((i, "translation"), [n.translation or [0, 0, 0]] * len(times))[f]
            q = tracks.get((i, "rotation"), [n.rotation or [0, 0, 0, 1]] * len(times))[f]
            m = np.eye(4)
            m[:3, :3] = Rotation.from_quat(q).as_matrix()
            m[:3, 3] = t
            world[i] = (matrix(parent[i]) @ m) if i in parent else m
            return world[i]

        for k, name in enumerate(export.KEYPOINT_NAMES):
            out[f, k] = matrix(names.index(name))[:3, 3] * 1000.0
    return out, g


def test_bvh_and_gltf_round_trip_within_1_mm(tmp_path):
    glove = _tiny_glove()
    sk = glove.skeleton
    poses = _poses(12)
    found = np.ones(12, bool)
    found[[0, 5]] = False  # missing frames hold the pose before (the first: the first found)
    kp = _write_track(tmp_path / "t.jsonl", poses, found, sk)
    header, q, times, f = export.read_track(tmp_path / "t.jsonl")
    anim = export.animation_from_poses(q, times, f, sk)
    export.write_bvh(anim, tmp_path / "t.bvh")
    export.write_gltf(anim, glove, tmp_path / "t.glb")
    expected = kp @ export.Y_UP.T
    held = np.array([1, 1, 2, 3, 4, 4, 6, 7, 8, 9, 10, 11])
    for got in (_bvh_keypoints(tmp_path / "t.bvh"), _gltf_keypoints(tmp_path / "t.glb")[0]):
        assert got.shape == expected.shape
        err = np.linalg.norm(got - expected[held], axis=2)
        assert err.max() < 1.0, err.max()


def test_gltf_is_a_skinned_mesh_that_follows_the_keypoints(tmp_path):
    """Skinning the mesh as glTF defines it (joint world x inverse bind matrix) puts each part's triangle
    where the tracker's skinning puts it."""
    glove = _tiny_glove()
    poses = _poses(3, seed=1)
    _write_track(tmp_path / "t.jsonl", poses, np.ones(3, bool), glove.skeleton)
    _, q, times, f = export.read_track(tmp_path / "t.jsonl")
    export.write_gltf(export.animation_from_poses(q, times, f, glove.skeleton), glove, tmp_path / "t.glb")
    _, g = _gltf_keypoints(tmp_path / "t.glb")
    assert len(g.skins) == 1 and len(g.skins[0].joints) == N_PARTS
    assert g.nodes[g.skins[0].joints[Part.INDEX_PROXIMAL]].name == "RightHandIndex1"
    assert {n.name for n in g.nodes} >= set(export.KEYPOINT_NAMES)
    prim = g.meshes[0].primitives[0]
    assert prim.attributes.JOINTS_0 is not None and prim.attributes.WEIGHTS_0 is not None
    # glTF skinning at the last keyframe, with the numbers read back.
    blob = g.binary_blob()

    def read(i, width, dtype=np.float32):
        a = g.accessors[i]
        v = g.bufferViews[a.bufferView]
        return np.frombuffer(blob, dtype, a.count * width, v.byteOffset).reshape(a.count, width)

    pos = read(prim.attributes.POSITION, 3).astype(np.float64)
    joints = read(prim.attributes.JOINTS_0, 4, np.uint8)
    weights = read(prim.attributes.WEIGHTS_0, 4).astype(np.float64)
    ibm = read(g.skins[0].inverseBindMatrices, 16).reshape(-1, 4, 4).transpose(0, 2, 1)
    anim = g.animations[0]
    tracks = {(c.target.node, c.target.path): read(anim.samplers[c.sampler].output,
                                                    3 if c.target.path == "translation" else 4)
              for c in anim.channels}
    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}

    def world(i):
        n = g.nodes[i]
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(tracks.get((i, "rotation"), [n.rotation])[-1]).as_matrix()
        m[:3, 3] = tracks.get((i, "translation"), [n.translation])[-1]
        return world(parent[i]) @ m if i in parent else m

    J = np.array([world(j) @ ibm[k] for k, j in enumerate(g.skins[0].joints)])
    skinned = np.einsum("vk,vkij,vj->vi", weights, J[joints], np.c_[pos, np.ones(len(pos))])[:, :3] * 1000.0
    expected = glove.skin(poses[-1])[glove.faces.reshape(-1)] @ export.Y_UP.T
    assert np.abs(skinned - expected).max() < 0.5


def test_bvh_names_are_humanik_mixamo():
    assert export.JOINT_NAMES[0] == "RightHand"
    for finger in ("Thumb", "Index", "Middle", "Ring", "Pinky"):
        assert all(f"RightHand{finger}{s}" in export.JOINT_NAMES for s in (1, 2, 3))


def test_track_without_a_hand_and_bad_names_are_user_errors(tmp_path):
    path = tmp_path / "empty.jsonl"
    path.write_text(json.dumps(frame_record(0, 0.0, TrackResult(found=False))) + "\n")
    with pytest.raises(InputError, match="no frame with a hand"):
        export.read_track(path)
    with pytest.raises(InputError, match="does not exist"):
        export.read_track(tmp_path / "missing.jsonl")
    r = subprocess.run([sys.executable, "-m", "colorglove.cli", "export", str(path), "--gltf", str(tmp_path / "x.gltf")],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 2 and r.stderr.strip().startswith("colorglove: error:") and "Traceback" not in r.stderr
    assert ".glb" in r.stderr
