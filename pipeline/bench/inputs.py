"""Inputs several bench sections share, computed once per run and kept in ``ctx.cache``: the glove,
the database, held-out poses and their renders, synth clips, the tracker, skinned pose points.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.context import (
    Context,
)
from colorglove.runtime.config import Config, seed_for


def artifact_path(ctx: Context, schema: str) -> Path:
    from colorglove.runtime import artifacts as art

    return art.default_path(ctx.artifacts, schema)


def glove_of(ctx: Context):
    if "glove" not in ctx.cache:
        from colorglove.runtime.glove import Glove

        ctx.cache["glove"] = Glove.load(artifact_path(ctx, "colorglove.glove"))
    return ctx.cache["glove"]


def database_of(ctx: Context) -> dict:
    """tiny (N, 40, 40) uint8, poses (N, 26), dts (N, 10, 40, 40) uint8 memmap."""
    if "db" not in ctx.cache:
        from colorglove.runtime import artifacts as art
        from colorglove.runtime.database import load_dts

        with art.open_artifact(artifact_path(ctx, "colorglove.database"), "colorglove.database") as a:
            db = {"tiny": a["tiny"], "poses": a["poses"].astype(np.float64)}
        db["dts"] = load_dts(artifact_path(ctx, "colorglove.features"))
        ctx.cache["db"] = db
    return ctx.cache["db"]


def render_camera_of(ctx: Context):
    from colorglove.pipeline.stages.render import RenderCamera

    return RenderCamera.for_config(ctx.cfg["render"]["size"], ctx.cfg["render"]["distance_mm"])


def heldout_poses(cfg: Config, glove, n: int) -> np.ndarray:
    """(n, 26) poses held out from the database: a fresh collection's configurations at random orientations.

    Seeded apart from ``collect-poses`` and ``sample-poses``; the palm centre
    sits at (0, 0, render.distance_mm) like every database entry.
    """
    from colorglove.pipeline.authoring.pose_library import collect
    from colorglove.pipeline.stages.sample_poses import orientation_candidates, palm_centre
    from colorglove.runtime.rotations import matrix_to_rotvec, quat_to_matrix

    rng = np.random.default_rng(seed_for(cfg, "bench:heldout"))
    pc = collect(rng, n_total=n, skeleton=glove.skeleton)
    pick = rng.permutation(len(pc.finger_configs))[:n]
    rot = quat_to_matrix(orientation_candidates(n, rng))
    poses = np.zeros((n, 26))
    poses[:, 0:3] = np.array([0.0, 0.0, cfg["render"]["distance_mm"]]) - rot @ palm_centre(glove.rest_keypoints)
    poses[:, 3:6] = matrix_to_rotvec(rot)
    poses[:, 6:26] = pc.finger_configs[pick]
    return poses


def heldout_of(ctx: Context) -> dict:
    """Held-out poses and their renders: poses (n, 26), tiny (n, 40, 40), found (n,)."""
    if "heldout" not in ctx.cache:
        from colorglove.pipeline.rendering.gl import FaceIdRenderer
        from colorglove.pipeline.stages.render import render_entry

        glove = glove_of(ctx)
        poses = heldout_poses(ctx.cfg, glove, ctx.sizes.n_heldout)
        cam = render_camera_of(ctx)
        tiny, found = [], []
        with FaceIdRenderer(*cam.intrinsics, glove.faces, platform=ctx.cfg["render"]["platform"]) as r:
            for q in poses:
                t, _, ok, *_ = render_entry(r, glove, cam, q, ctx.cfg["tiny"]["size"])
                tiny.append(t)
                found.append(ok)
        ctx.cache["heldout"] = {"poses": poses, "tiny": np.stack(tiny), "found": np.array(found)}
    return ctx.cache["heldout"]


def clip_of(ctx: Context, motion: str, background: str = "plain", poses_file: Path | None = None, *,
            name: str | None = None, artifacts: Path | None = None, seed_name: str | None = None) -> Path:
    """A synth clip in DIR/clips/ (rendered once per run; skipped when current).

    name: the clip's folder (default ``motion`` or ``motion-background``).  artifacts: where
    ``synth`` reads the glove (default the bench's artifacts).  seed_name: ``synth.run``'s.
    """
    from colorglove.pipeline.stages import synth

    name = name or (motion if background == "plain" else f"{motion}-{background}")
    if name not in ctx.cache.setdefault("clips", {}):
        out = ctx.out / "clips" / name
        ctx.cache["clips"][name] = synth.run(ctx.cfg, artifacts or ctx.artifacts, out, motion=motion,
                                            background=background, poses_file=poses_file,
                                            seconds=ctx.sizes.clip_seconds, seed_name=seed_name)
    return ctx.cache["clips"][name]


def shared_tracker(ctx: Context):
    """The tracker of the bench's artifacts, loaded once per run (settings as stored with them)."""
    if "tracker" not in ctx.cache:
        from colorglove.runtime.tracker import Tracker

        ctx.cache["tracker"] = Tracker.from_artifacts(ctx.artifacts)
    return ctx.cache["tracker"]


def pose_points(poses: np.ndarray, glove, vsub: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """(N, 3 * V') float32 skinned vertex subset minus the palm centre, / sqrt(V'): Euclidean = RMS mm."""
    from colorglove.pipeline.stages.sample_poses import palm_centre
    from colorglove.runtime.hand import bone_transforms, rotvec_to_matrix, skin

    pc_hand = palm_centre(glove.rest_keypoints)
    rest, w = glove.rest_vertices[vsub], glove.weights[vsub]
    out = np.empty((len(poses), 3 * len(vsub)), np.float32)
    for s in range(0, len(poses), chunk):
        q = poses[s : s + chunk]
        v = skin(rest, w, bone_transforms(q, glove.skeleton))
        centre = np.einsum("nij,j->ni", rotvec_to_matrix(q[:, 3:6]), pc_hand) + q[:, 0:3]
        out[s : s + chunk] = (v - centre[:, None, :]).reshape(len(q), -1)
    return out / np.float32(np.sqrt(len(vsub)))
