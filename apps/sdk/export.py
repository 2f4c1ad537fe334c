"""`colorglove export`: a tracked JSONL as animation files for other tools.

- BVH: a right-hand hierarchy with HumanIK/Mixamo finger names (``RightHand`` at the wrist,
  ``RightHandThumb1..3``, ``RightHandIndex1..3``, ``RightHandMiddle1..3``, ``RightHandRing1..3``,
  ``RightHandPinky1..3``, an End Site at each fingertip), centimetres, one frame per JSONL frame.
- glTF binary (.glb): the glove mesh (per-face glove colours) skinned to the same 16 joints,
  the tracked animation, and the 21 keypoints as nodes named as MediaPipe's landmarks
  (``WRIST`` .. ``PINKY_TIP``), metres.

Frame of both: the tracker's camera frame turned to y up, the convention of animation tools
and glTF: x right, y up, z towards the viewer (the camera's OpenGL frame; ``Y_UP`` below is
that 180-degree turn about x).  Every joint's rest orientation is the root's, so a joint's
offset is the rest bone vector of the hand model; a joint's local rotation is its segment's
rotation relative to its parent segment.  A frame without a hand repeats the last frame with
one (the first frames before any hand take the first found pose): BVH has no "missing".
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import N_PARTS, TRANSLATION, Finger, bone_transforms, finger_keypoints
from colorglove.runtime.output import KEYPOINT_NAMES, read_jsonl

#: Camera frame (x right, y down, z forward) -> y-up frame (x right, y up, z towards the viewer).
Y_UP = np.diag([1.0, -1.0, -1.0])
_FINGER_NAMES = {Finger.THUMB: "Thumb", Finger.INDEX: "Index", Finger.MIDDLE: "Middle", Finger.RING: "Ring",
                 Finger.LITTLE: "Pinky"}
#: The 16 joints, in Part order (colorglove.runtime.hand.Part): joint i moves part i.
JOINT_NAMES = ("RightHand",) + tuple(f"RightHand{_FINGER_NAMES[f]}{s + 1}" for f in Finger for s in range(3))
#: (16,) keypoint at each joint's pivot; (16,) parent joint (-1 for the root).
JOINT_KEYPOINT = np.array([0] + [finger_keypoints(f)[s] for f in Finger for s in range(3)])
JOINT_PARENT = np.array([-1] + [0 if s == 0 else 1 + 3 * f + s - 1 for f in Finger for s in range(3)])
#: (5,) fingertip keypoint and the joint it hangs from (the distal segment's).
TIP_KEYPOINT = np.array([finger_keypoints(f)[3] for f in Finger])
TIP_JOINT = np.array([1 + 3 * f + 2 for f in Finger])


@dataclass
class Animation:
    """Per-frame joint motion in the y-up frame.

    times_s: (T,) seconds.  root_position_mm: (T, 3) wrist, mm.  local_rotations: (T, 16, 3, 3) of each
    joint relative to its parent (the root's relative to the world).  offsets_mm: (16, 3) each joint's
    pivot relative to its parent's at rest (root: zeros).  tips_mm: (5, 3) each fingertip relative to
    its distal joint.  found: (T,) bool, frames that had a hand (others hold the previous pose).
    """

    times_s: np.ndarray
    root_position_mm: np.ndarray
    local_rotations: np.ndarray
    offsets_mm: np.ndarray
    tips_mm: np.ndarray
    found: np.ndarray


def animation_from_poses(poses: np.ndarray, times_s: np.ndarray, found: np.ndarray, skeleton) -> Animation:
    """The joint motion of poses (T, 26) (``colorglove.runtime.hand`` layout) on ``skeleton``."""
    q = np.asarray(poses, dtype=np.float64).reshape(-1, 26)
    # The skinning transforms' rotations are each part's rotation, rest to posed, in the camera frame.
    world = Y_UP @ bone_transforms(q, skeleton)[:, :, :3, :3]
    local = world.copy()
    for j in range(1, N_PARTS):
        local[:, j] = np.swapaxes(world[:, JOINT_PARENT[j]], 1, 2) @ world[:, j]
    rest = skeleton.rest_keypoints
    offsets = np.zeros((N_PARTS, 3))
    for j in range(1, N_PARTS):
        offsets[j] = rest[JOINT_KEYPOINT[j]] - rest[JOINT_KEYPOINT[JOINT_PARENT[j]]]
    tips = rest[TIP_KEYPOINT] - rest[JOINT_KEYPOINT[TIP_JOINT]]
    return Animation(np.asarray(times_s, dtype=np.float64), q[:, TRANSLATION] @ Y_UP.T, local, offsets, tips,
                     np.asarray(found, dtype=bool))


def read_track(path: Path | str) -> tuple[dict | None, np.ndarray, np.ndarray, np.ndarray]:
    """(header, poses (T, 26), times (T,) s, found (T,)) of a track JSONL; frames without a hand hold the
    nearest earlier found pose (the first found one before it).  Raises InputError without any hand."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"track file {path} does not exist")
    try:
        header, records = read_jsonl(path)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path} is not a JSONL file of tracking results: {exc}") from exc
    frames = [r for r in records if r.get("type", "frame") == "frame"]
    found = np.array([bool(r.get("found")) and r.get("pose") is not None for r in frames], dtype=bool)
    if not found.any():
        raise InputError(f"{path} has no frame with a hand ({len(frames)} frames): nothing to export")
    first = int(np.argmax(found))
    poses = np.empty((len(frames), 26))
    last = np.asarray(frames[first]["pose"], dtype=np.float64)
    for i, r in enumerate(frames):
        if found[i]:
            last = np.asarray(r["pose"], dtype=np.float64)
            if last.shape != (26,):
                raise InputError(f"{path}: frame {r.get('index', i)} has a pose of shape {last.shape}, expected (26,)")
        poses[i] = last
    times = np.array([float(r.get("timestamp_s", r.get("time_s", i / 30.0))) for i, r in enumerate(frames)])
    return header, poses, times, found


def _euler_zxy_deg(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) degrees (z, x, y) with R = Rz(z) Rx(x) Ry(y) (BVH's Zrotation Xrotation Yrotation)."""
    from scipy.spatial.transform import Rotation

    shape = R.shape[:-2]
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler("ZXY", degrees=True).reshape(shape + (3,))


def write_bvh(anim: Animation, path: Path | str, *, fps: float | None = None) -> Path:
    """Write ``anim`` as BVH (centimetres); returns the path (written to a temporary name, then renamed)."""
    cm = 0.1
    path = Path(path)
    lines = ["HIERARCHY"]

    def vec(v) -> str:
        return " ".join(f"{x:.6f}" for x in v)

    def joint(j: int, depth: int) -> None:
        pad = "\t" * depth
        kind = "ROOT" if j == 0 else "JOINT"
        lines.append(f"{pad}{kind} {JOINT_NAMES[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {vec(anim.offsets_mm[j] * cm)}")
        lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if j == 0
                     else f"{pad}\tCHANNELS 3 Zrotation Xrotation Yrotation")
        children = [c for c in range(N_PARTS) if JOINT_PARENT[c] == j]
        for c in children:
            joint(c, depth + 1)
        if j in TIP_JOINT:
            tip = anim.tips_mm[list(TIP_JOINT).index(j)]
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {vec(tip * cm)}", f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    joint(0, 0)
    order = _bvh_order()
    t = anim.times_s
    frame_time = 1.0 / fps if fps else (float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 30.0)
    lines += ["MOTION", f"Frames: {len(t)}", f"Frame Time: {frame_time:.6f}"]
    euler = _euler_zxy_deg(anim.local_rotations)  # (T, 16, 3)
    for i in range(len(t)):
        values = [*(anim.root_position_mm[i] * cm)]
        for j in order:
            values += list(euler[i, j])
        lines.append(" ".join(f"{v:.6f}" for v in values))
    _write_text(path, "\n".join(lines) + "\n")
    return path


def _bvh_order() -> list[int]:
    """Joints in the depth-first order of the BVH hierarchy (the order of the motion channels)."""
    out: list[int] = []

    def visit(j: int) -> None:
        out.append(j)
        for c in range(N_PARTS):
            if JOINT_PARENT[c] == j:
                visit(c)

    visit(0)
    return out


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(text)
    os.replace(tmp, path)


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    shape = R.shape[:-2]
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(shape + (4,))


def write_gltf(anim: Animation, glove, path: Path | str) -> Path:
    """Write ``anim`` as a binary glTF 2.0 (.glb, metres) with ``glove``'s skinned mesh and the 21
    keypoint nodes; returns the path (written to a temporary name, then renamed)."""
    m = 1e-3
    path = Path(path)
    buf = bytearray()
    views, accessors = [], []

    def add(data: np.ndarray, *, kind: str, component: int, target: int | None = None, minmax: bool = False) -> int:
        raw = np.ascontiguousarray(data).tobytes()
        while len(buf) % 4:
            buf.append(0)
        view = {"buffer": 0, "byteOffset": len(buf), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        views.append(view)
        buf.extend(raw)
        acc = {"bufferView": len(views) - 1, "componentType": component, "count": int(data.shape[0]), "type": kind}
        if minmax:
            acc["min"] = [float(v) for v in np.atleast_1d(data.min(axis=0))]
            acc["max"] = [float(v) for v in np.atleast_1d(data.max(axis=0))]
        accessors.append(acc)
        return len(accessors) - 1

    FLOAT, UBYTE, UINT = 5126, 5121, 5125
    # Mesh: one vertex per face corner so each face keeps its glove colour (no shared-vertex blending).
    faces = np.asarray(glove.faces, dtype=np.int64)
    corners = faces.reshape(-1)
    pos = (np.asarray(glove.rest_vertices, dtype=np.float64)[corners] * m).astype(np.float32)
    rgb = np.asarray(glove.palette_rgb, dtype=np.float64)[np.asarray(glove.face_color)] / 255.0  # uint8 palette
    col = np.repeat(rgb, 3, axis=0).astype(np.float32)
    w = np.asarray(glove.weights, dtype=np.float64)[corners]
    top = np.argsort(-w, axis=1)[:, :4]
    tw = np.take_along_axis(w, top, axis=1)
    tw = (tw / tw.sum(axis=1, keepdims=True)).astype(np.float32)
    a_pos = add(pos, kind="VEC3", component=FLOAT, target=34962, minmax=True)
    a_col = add(col, kind="VEC3", component=FLOAT, target=34962)
    a_jnt = add(top.astype(np.uint8), kind="VEC4", component=UBYTE, target=34962)
    a_wgt = add(tw, kind="VEC4", component=FLOAT, target=34962)
    a_idx = add(np.arange(len(corners), dtype=np.uint32), kind="SCALAR", component=UINT, target=34963)
    # Bind pose: the hand frame is the world and every joint at its rest pivot.
    rest = glove.skeleton.rest_keypoints
    ibm = np.tile(np.eye(4), (N_PARTS, 1, 1))
    ibm[:, :3, 3] = -rest[JOINT_KEYPOINT] * m
    a_ibm = add(np.ascontiguousarray(np.swapaxes(ibm, 1, 2)).reshape(N_PARTS, 16).astype(np.float32),
                kind="MAT4", component=FLOAT)  # glTF matrices are column-major

    nodes = []
    for j in range(N_PARTS):
        nodes.append({"name": JOINT_NAMES[j], "children": []})
    first = 0
    nodes[0]["translation"] = [float(v) for v in anim.root_position_mm[first] * m]
    nodes[0]["rotation"] = [float(v) for v in _quat_xyzw(anim.local_rotations[first, 0])]
    for j in range(1, N_PARTS):
        nodes[j]["translation"] = [float(v) for v in anim.offsets_mm[j] * m]
        nodes[j]["rotation"] = [float(v) for v in _quat_xyzw(anim.local_rotations[first, j])]
        nodes[JOINT_PARENT[j]]["children"].append(j)
    # The 21 keypoints: each a child of the joint that carries it (pivots at zero offset, tips at the end).
    for k, name in enumerate(KEYPOINT_NAMES):
        if k in TIP_KEYPOINT:
            f = list(TIP_KEYPOINT).index(k)
            parent, offset = int(TIP_JOINT[f]), anim.tips_mm[f]
        else:
            parent, offset = int(np.flatnonzero(JOINT_KEYPOINT == k)[0]), np.zeros(3)
        nodes.append({"name": name, "translation": [float(v) for v in offset * m]})
        nodes[parent]["children"].append(len(nodes) - 1)
    for n in nodes:
        if not n.get("children"):
            n.pop("children", None)
    mesh_node = len(nodes)
    nodes.append({"name": "glove", "mesh": 0, "skin": 0})

    t = anim.times_s - anim.times_s[0]
    if len(t) > 1 and np.any(np.diff(t) <= 0):  # glTF requires strictly increasing keyframe times
        bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise InputError(f"frame {bad}'s timestamp is not after the previous frame's: cannot animate in glTF")
    a_time = add(t.astype(np.float32)[:, None], kind="SCALAR", component=FLOAT, minmax=True)
    accessors[a_time]["min"], accessors[a_time]["max"] = [float(t.min())], [float(t.max())]
    samplers, channels = [], []
    a_root = add((anim.root_position_mm * m).astype(np.float32), kind="VEC3", component=FLOAT)
    samplers.append({"input": a_time, "output": a_root, "interpolation": "LINEAR"})
    channels.append({"sampler": 0, "target": {"node": 0, "path": "translation"}})
    quats = _quat_xyzw(anim.local_rotations)  # (T, 16, 4)
    for j in range(N_PARTS):
        a_q = add(quats[:, j].astype(np.float32), kind="VEC4", component=FLOAT)
        samplers.append({"input": a_time, "output": a_q, "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "rotation"}})

    gltf = {
        "asset": {"version": "2.0", "generator": "colorglove export"},
        "scene": 0,
        "scenes": [{"name": "colorglove", "nodes": [0, mesh_node]}],
        "nodes": nodes,
        "meshes": [{"name": "glove", "primitives": [{
            "attributes": {"POSITION": a_pos, "COLOR_0": a_col, "JOINTS_0": a_jnt, "WEIGHTS_0": a_wgt},
            "indices": a_idx, "material": 0}]}],
        "materials": [{"name": "glove", "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0,
                                                                  "roughnessFactor": 0.8}}],
        "skins": [{"name": "hand", "joints": list(range(N_PARTS)), "skeleton": 0, "inverseBindMatrices": a_ibm}],
        "animations": [{"name": "tracked", "samplers": samplers, "channels": channels}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(buf)}],
        "extras": {"units": "metres", "frame": "y up: x right, y up, z towards the viewer (camera frame turned 180 "
                   "degrees about x)", "found": [bool(v) for v in anim.found]},
    }
    text = json.dumps(gltf, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    while len(buf) % 4:
        buf.append(0)
    blob = (struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(text) + 8 + len(buf))
            + struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(buf), 0x004E4942) + bytes(buf))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_bytes(blob)
    os.replace(tmp, path)
    return path


def run_export(track: Path | str, artifacts: Path | str, *, bvh: Path | str | None = None,
               gltf: Path | str | None = None) -> str:
    """Export a track JSONL as BVH and/or glTF using the glove (skeleton, mesh) of ``artifacts``;
    returns a one-line summary."""
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.glove import Glove

    if bvh is None and gltf is None:
        raise InputError("nothing to export: give --bvh OUT.bvh and/or --gltf OUT.glb")
    if gltf is not None and Path(gltf).suffix.lower() != ".glb":
        raise InputError(f"--gltf writes binary glTF: the file name must end in .glb, got {gltf}")
    header, poses, times, found = read_track(track)
    glove = Glove.load(art.default_path(artifacts, "colorglove.glove"))
    anim = animation_from_poses(poses, times, found, glove.skeleton)
    fps = header.get("fps") if header else None
    written = []
    if bvh is not None:
        written.append(str(write_bvh(anim, bvh, fps=fps)))
    if gltf is not None:
        written.append(str(write_gltf(anim, glove, gltf)))
    return f"{len(times)} frames ({int(found.sum())} with a hand) -> {', '.join(written)}"
