"""Stage `sample-poses`: low-dispersion finger configurations x orientations -> database poses.

Finger configurations: greedy farthest-point selection (docs/method.md section 2) under
the RMS distance between corresponding skinned vertices, computed on a fixed
subset of ``poses.n_vertices`` well-spread mesh vertices (the RMS over such a
subset is within 3% of the all-vertex RMS at the median, and keeps
18,000 x 2,000 distance updates in memory and in seconds).

Orientations (the hand at a fixed point ``render.distance_mm`` in front of the
virtual camera, rotating about its palm centre): what a desk user's hand does
in front of a webcam.  Starting from the hand upright with the palm towards
the camera, the range is

- yaw about the hand's long axis: the full circle (palm-facing, side-on and
  back-facing views all occur);
- roll about the viewing axis: -90..+90 degrees (fingers up to fingers
  sideways either way; hanging-down hands are rare at a desk);
- pitch (tilt towards or away from the camera): -60..+60 degrees.

A low-dispersion set of ``poses.n_orientations`` rotations is chosen from a
dense uniform sample of that range by farthest-point selection under the
rotation angle.  Every selected configuration is combined with every
orientation, each jittered by a random rotation of up to a third of the
orientation set's dispersion so that the union of all entries covers the
range more densely than the set alone; the first ``poses.n_database`` entries
in configuration-major order are kept.

Anchors (``poses.anchors = "asl"``, the default): before any farthest-point
pick, the selection takes the canonical shape of every ASL letter and the
relaxed hand, and the orientation set takes the letters' distinct signing
orientations (palm to the camera, side-on, sideways, hanging down).  Without
them the upright palm-facing hand, the commonest of all, was 15 degrees from
every orientation of the set, P and Q 50 and 90 degrees, and each letter
shape 3-9 mm from its nearest pick.  The anchors leave the dispersion where
it was (10.7 against 10.8 mm, 26.9 against 27.2 degrees) and, measured side
by side on the full preset, bring the medley from 14.6 to 12.3 mm MPJPE and
the alphabet clip from 29.1 to 20.1 mm.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from colorglove.pipeline import stages

# The conversions the database was sampled with, frozen (see that module): not runtime.rotations.
from colorglove.pipeline.geometry.database_rotations import (
    matrix_to_rotvec,
    quat_multiply,
    quat_to_matrix,
    random_quaternions,
    rotvec_to_matrix,
    rotvec_to_quat,
)
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config, seed_for
from colorglove.runtime.errors import InputError
from colorglove.runtime.sampling import farthest_point_sampling

log = logging.getLogger("colorglove")

YAW_RANGE_DEG = (-180.0, 180.0)
ROLL_RANGE_DEG = (-90.0, 90.0)
PITCH_RANGE_DEG = (-60.0, 60.0)

#: Rotation taking the hand frame (+y fingers, +z palm normal) to the camera
#: frame (x right, y down, z forward) for an upright hand whose palm faces the
#: camera: fingers point up (-y camera), palm normal towards the camera (-z).
#: The thumb (+x) then points to the camera's right (+x): a right hand held
#: up with its palm away from the user shows its thumb on the user's left.
UPRIGHT_PALM_TO_CAMERA = np.diag([1.0, -1.0, -1.0])


def farthest_point_selection(
    points: np.ndarray, k: int, *, first: int = 0, seeds: Sequence[int] = (), progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy farthest-point (low-dispersion) selection under Euclidean distance.

    points: (N, D) float.  Returns (indices (k,) int64, dispersion (k,) float):
    dispersion[l] is the largest distance from any point to the first l+1
    chosen ones (the covering radius after step l), which never increases.
    Ties go to the lowest index (np.argmax), so the result is deterministic.
    ``seeds``: indices chosen first, in order (the anchors); the greedy
    selection continues from them (``first`` is used only without seeds).
    """
    points = np.asarray(points, dtype=np.float32)
    sq = np.einsum("nd,nd->n", points, points)

    def squared_from(i: int) -> np.ndarray:
        # |a|^2 + |b|^2 - 2 a.b: one matrix-vector product per step, float32 like the points
        return np.maximum(sq + sq[i] - 2.0 * (points @ points[i]), 0.0)

    chosen, disp_sq = farthest_point_sampling(
        squared_from, len(points), k, first=first, seeds=seeds,
        progress="farthest-point selection" if progress else None,
    )
    return chosen, np.sqrt(disp_sq)


def orientation_candidates(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 4) unit quaternions (w, x, y, z), hand -> camera, uniform over the desk range.

    Rejection sampling of uniformly distributed rotations: a rotation is kept
    when, relative to the upright palm-facing pose, its yaw-roll-pitch
    decomposition lies in the documented range.
    """
    out = []
    base = UPRIGHT_PALM_TO_CAMERA
    while sum(len(o) for o in out) < n:
        q = random_quaternions(4 * n, rng)
        rel = np.einsum("ij,njk->nik", base.T, quat_to_matrix(q))  # rotation relative to upright
        yaw, roll, pitch = _yaw_roll_pitch(rel)
        ok = (
            (roll >= np.deg2rad(ROLL_RANGE_DEG[0])) & (roll <= np.deg2rad(ROLL_RANGE_DEG[1]))
            & (pitch >= np.deg2rad(PITCH_RANGE_DEG[0])) & (pitch <= np.deg2rad(PITCH_RANGE_DEG[1]))
        )
        out.append(q[ok])
    return np.concatenate(out)[:n]


def _yaw_roll_pitch(rel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decompose hand-frame rotations rel = Rz(roll) Rx(pitch) Ry(yaw) (angles in radians).

    In the upright hand's frame: y is the long axis (yaw spins the hand about
    it), x the lateral axis (pitch tilts the fingers towards/away from the
    camera), z the viewing axis (roll).  Where the fingers point is
    rel @ (0,1,0) = (-sin(roll) cos(pitch), cos(roll) cos(pitch), sin(pitch)).
    """
    fy = rel[:, :, 1]
    pitch = np.arcsin(np.clip(fy[:, 2], -1, 1))
    roll = np.arctan2(-fy[:, 0], fy[:, 1])
    # yaw: the remaining spin about the finger axis, from the palm normal's direction
    yaw = np.arctan2(rel[:, 2, 0], rel[:, 2, 2])
    return yaw, roll, pitch


def quaternion_fps(quats: np.ndarray, k: int, *, n_seeds: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Farthest-point selection of rotations under the rotation angle (radians).

    quats: (N, 4) unit; the first ``n_seeds`` are chosen first (the anchors).
    Returns (indices (k,), dispersion (k,) radians).
    """

    def angle_from(i: int) -> np.ndarray:
        return 2.0 * np.arccos(np.clip(np.abs(quats @ quats[i]), 0.0, 1.0))

    return farthest_point_sampling(angle_from, len(quats), k, seeds=range(n_seeds))


def anchor_configs(configs: np.ndarray, sources: Sequence[str], anchors: str) -> np.ndarray:
    """Indices into the collection of the configurations ``poses.anchors`` puts in the
    database before any farthest-point pick: "asl", the canonical shape of every ASL
    letter and the relaxed hand (what finger spelling must tell apart: FPS alone
    leaves each 3-9 mm from its nearest pick); "none", nothing."""
    if anchors == "none":
        return np.zeros(0, dtype=np.int64)
    from colorglove.pipeline.authoring import pose_library as lib

    named = [(f"asl:{x}", lib.ASL_LETTERS[x]) for x in sorted(lib.ASL_LETTERS)] + [("gesture:rest", lib.GESTURES["rest"])]
    src = np.asarray(sources, dtype=str)  # the artifact reader already decodes stored strings
    out = []
    for name, shape in named:
        hit = np.flatnonzero((src == name) & np.all(np.abs(configs - shape) < 1e-6, axis=1))
        if hit.size == 0:
            raise InputError(f"the pose collection lacks the canonical {name} shape; rebuild it: colorglove collect-poses --overwrite")
        out.append(int(hit[0]))
    return np.array(out, dtype=np.int64)


def anchor_orientations(anchors: str) -> np.ndarray:
    """(M, 4) quaternions the orientation set holds before any farthest-point pick: for
    "asl", the distinct signing orientations of the letters (palm to the camera, side-on
    for C and O, sideways for G and H, hanging down for P and Q: the last two lie outside
    the desk range and would otherwise be 50-90 degrees from every database entry)."""
    if anchors == "none":
        return np.zeros((0, 4))
    from colorglove.pipeline.authoring import pose_library as lib
    quats: list[np.ndarray] = []
    for x in sorted(lib.ASL_LETTERS):
        q = rotvec_to_quat(lib.asl_global_rotation(x)[None])[0]
        if all(2.0 * np.arccos(min(1.0, abs(float(q @ p)))) > np.deg2rad(1.0) for p in quats):
            quats.append(q)
    return np.stack(quats)


def palm_centre(rest_keypoints: np.ndarray) -> np.ndarray:
    """(3,) mm, hand frame: the mean of the wrist and the four finger MCP joints."""
    from colorglove.runtime.hand import Keypoint as K

    idx = [K.WRIST, K.INDEX_MCP, K.MIDDLE_MCP, K.RING_MCP, K.LITTLE_MCP]
    return np.asarray(rest_keypoints)[idx].mean(axis=0)


def combine(
    finger_configs: np.ndarray,
    orientations: np.ndarray,
    jitter_rad: float,
    n_database: int,
    centre_hand: np.ndarray,
    distance_mm: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """(n_database, 26) poses: each configuration at each (jittered) orientation.

    The translation puts ``centre_hand`` (hand frame, mm) at (0, 0, distance_mm)
    in the camera frame whatever the rotation.
    """
    k, o = len(finger_configs), len(orientations)
    cfg_idx = np.repeat(np.arange(k), o)[:n_database]
    ori_idx = np.tile(np.arange(o), k)[:n_database]
    jitter = random_quaternions(n_database, rng, max_angle=jitter_rad)
    quats = quat_multiply(jitter, orientations[ori_idx])
    rot = quat_to_matrix(quats)
    poses = np.zeros((n_database, 26))
    poses[:, 0:3] = np.array([0.0, 0.0, distance_mm]) - rot @ centre_hand
    poses[:, 3:6] = matrix_to_rotvec(rot)
    poses[:, 6:26] = finger_configs[cfg_idx]
    return poses


def finger_vertices_flat(configs: np.ndarray, glove, vertex_subset: np.ndarray) -> np.ndarray:
    """(M, 3*V') skinned vertex coordinates of finger configurations (global pose identity),
    scaled by 1/sqrt(V') so that the Euclidean distance between two rows is the RMS vertex distance in mm."""
    from colorglove.runtime.hand import skinned_finger_vertices

    out = []
    for start in range(0, len(configs), 2000):
        v = skinned_finger_vertices(
            configs[start : start + 2000], glove.rest_vertices[vertex_subset], glove.weights[vertex_subset],
            glove.skeleton,
        )
        out.append(v.reshape(len(v), -1).astype(np.float32))
    return np.concatenate(out) / np.sqrt(len(vertex_subset))


def run(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Select configurations and orientations; write database_poses.h5."""
    p = stages.plan(
        cfg, artifacts, "colorglove.database_poses",
        inputs={"glove": "colorglove.glove", "collection": "colorglove.pose_collection"},
        sections=("poses", "render"), overwrite=overwrite,
    )
    if p.current:
        return p.out
    from colorglove.runtime.glove import Glove

    pc = cfg["poses"]
    glove = Glove.load(p.inputs["glove"])
    with art.open_artifact(p.inputs["collection"], "colorglove.pose_collection") as a:
        configs = a["finger_configs"].astype(np.float64)
        sources = a["source"]
    seeds = anchor_configs(configs, sources, pc["anchors"])
    rng = np.random.default_rng(seed_for(cfg, "sample-poses"))
    from colorglove.runtime.hand import select_vertex_subset

    vsub = select_vertex_subset(glove.rest_vertices, min(pc["n_vertices"], len(glove.rest_vertices)))
    flat = finger_vertices_flat(configs, glove, vsub)  # (M, 3*n_vertices) scaled so Euclidean = RMS mm
    chosen, dispersion = farthest_point_selection(flat, pc["n_configs"], seeds=seeds, progress=True)
    log.info("selected %d configurations (%d anchors); dispersion %.1f mm -> %.1f mm", len(chosen),
             min(len(seeds), len(chosen)), dispersion[0], dispersion[-1])
    anchor_q = anchor_orientations(pc["anchors"])
    cands = np.concatenate([anchor_q, orientation_candidates(max(20 * pc["n_orientations"], 2000), rng)])
    o_idx, o_disp = quaternion_fps(cands, pc["n_orientations"], n_seeds=min(len(anchor_q), pc["n_orientations"]))
    orientations = cands[o_idx]
    jitter = o_disp[-1] / 3.0
    poses = combine(
        configs[chosen], orientations, jitter, pc["n_database"], palm_centre(glove.rest_keypoints),
        cfg["render"]["distance_mm"], rng,
    )
    art.write_artifact(
        p.out, "colorglove.database_poses", config=cfg, inputs=p.inputs, depends=p.depends,
        datasets={
            "poses": poses.astype(np.float64),
            "config_index": chosen,
            "config_of_entry": np.repeat(np.arange(len(chosen)), len(orientations))[: pc["n_database"]],
            "dispersion_mm": dispersion,
            "orientations": orientations,
            "orientation_dispersion_rad": o_disp,
            "vertex_subset": vsub,
        },
        attrs={"jitter_rad": jitter},
    )
    try:  # pictures for people (matplotlib is a build extra)
        from colorglove.pipeline.rendering.pictures import dispersion_plot, pose_contact_sheet

        folder = Path(artifacts)
        dispersion_plot(dispersion, folder / "dispersion.png")
        pick = np.linspace(0, len(chosen) - 1, min(40, len(chosen))).astype(int)
        pose_contact_sheet(glove, configs[chosen[pick]], folder / "selected_configurations.png",
                           titles=[f"#{i} {sources[chosen[i]]}" for i in pick])
    except ImportError:
        log.warning("matplotlib is missing: no dispersion.png / selected_configurations.png")
    return p.out


def posed_vertices_centred(poses: np.ndarray, glove, vertex_subset: np.ndarray, chunk: int = 5000) -> np.ndarray:
    """(N, 3V') float32: vertices of full poses with the palm centre moved to the origin,
    scaled by 1/sqrt(V') so that Euclidean row distances are RMS vertex distances (mm)."""
    from colorglove.runtime.hand import bone_transforms, skin
    pc = palm_centre(glove.rest_keypoints)
    rv, w = glove.rest_vertices[vertex_subset], glove.weights[vertex_subset]
    out = np.empty((len(poses), 3 * len(vertex_subset)), np.float32)
    for s in range(0, len(poses), chunk):
        q = np.array(poses[s : s + chunk], dtype=np.float64)
        q[:, 0:3] = -(rotvec_to_matrix(q[:, 3:6]) @ pc)
        out[s : s + chunk] = skin(rv, w, bone_transforms(q, glove.skeleton)).reshape(len(q), -1)
    return out / np.sqrt(len(vertex_subset))


def nearest_distances(queries: np.ndarray, database: np.ndarray, chunk: int = 20000) -> np.ndarray:
    """(Q,) Euclidean distance from each query row to its nearest database row."""
    qq = np.einsum("qd,qd->q", queries, queries).astype(np.float64)
    best = np.full(len(queries), np.inf)
    for s in range(0, len(database), chunk):
        d = database[s : s + chunk]
        d2 = qq[:, None] + np.einsum("nd,nd->n", d, d)[None] - 2.0 * (queries @ d.T)
        best = np.minimum(best, d2.min(axis=1))
    return np.sqrt(np.maximum(best, 0.0))


def split_coverage(
    configs: np.ndarray,
    glove,
    n_database: int,
    splits: list[tuple[int, int]],
    rng: np.random.Generator,
    *,
    n_held_out: int = 500,
    n_vertices: int = 100,
) -> list[dict]:
    """Coverage of held-out full poses for several (configurations x orientations) splits of one N.

    ``n_held_out`` configurations are drawn at random from the collection (so
    from every source in proportion) and removed from it; each gets a random
    orientation from the desk range.  For each split the database is built as
    ``run`` builds it; the figure is the RMS vertex distance (mm, palm centres
    aligned) from each held-out pose to its nearest database pose.
    """
    held = rng.choice(len(configs), size=n_held_out, replace=False)
    rest = np.setdiff1d(np.arange(len(configs)), held)
    from colorglove.runtime.hand import select_vertex_subset

    vsub = select_vertex_subset(glove.rest_vertices, n_vertices)
    flat = finger_vertices_flat(configs[rest], glove, select_vertex_subset(glove.rest_vertices, 300))
    order, _ = farthest_point_selection(flat, max(k for k, _ in splits))
    q_held = np.zeros((n_held_out, 26))
    q_held[:, 6:] = configs[held]
    q_held[:, 3:6] = matrix_to_rotvec(quat_to_matrix(orientation_candidates(n_held_out, rng)))
    held_v = posed_vertices_centred(q_held, glove, vsub)
    pc = palm_centre(glove.rest_keypoints)
    out = []
    cands = orientation_candidates(20000, rng)
    for k, o in splits:
        o_idx, o_disp = quaternion_fps(cands, o)
        poses = combine(configs[rest][order[:k]], cands[o_idx], o_disp[-1] / 3.0, n_database, pc, 0.0, rng)
        d = nearest_distances(held_v, posed_vertices_centred(poses, glove, vsub))
        out.append({"n_configs": k, "n_orientations": o, "database_size": n_database,
                    "mean_mm": float(d.mean()), "p95_mm": float(np.percentile(d, 95)),
                    "orientation_dispersion_deg": float(np.rad2deg(o_disp[-1]))})
    return out
