"""Stage `learn-priors`: the covariances R, Q and P of the IK (SPEC section 7) from training footage.

The paper estimated them as covariances about a 5-frame local average on a
training sequence, having no ground truth.  Synthetic training clips come
with the true pose, so each is measured against the truth instead (diagonal
covariances):

- Q: the blended-neighbour pose minus the true pose, per degree of freedom
  (rotation as the rotation vector of the relative rotation);
- P: the true pose's change from one frame to the next (the temporal term
  weighs the last frame's pose by how far a hand really moves in a frame);
- R: the observed patch centroids minus the projections of their
  corresponding vertices at the true pose (pixels^2, a robust variance), i.e.
  the error of the centroid-vertex correspondence itself.

Floors keep any variance from collapsing to zero on a short clip.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from pipeline import stages
from runtime import artifacts as art
from runtime.config import Config
from runtime.ik import Priors, project_vertices
from runtime.rotations import matrix_to_rotvec, rotvec_to_matrix

log = logging.getLogger("colorglove")

#: Smallest variances: 2 mm, 1 degree, 1 px.
FLOOR_MM2 = 4.0
FLOOR_RAD2 = np.deg2rad(1.0) ** 2
FLOOR_PX2 = 1.0


def pose_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 26) a - b with the rotation part as the rotation vector of R_b^T R_a."""
    d = a - b
    d[:, 3:6] = matrix_to_rotvec(np.swapaxes(rotvec_to_matrix(b[:, 3:6]), 1, 2) @ rotvec_to_matrix(a[:, 3:6]))
    return d


def run(cfg: Config, artifacts: Path | str, clips: list[Path | str], *, overwrite: bool = False) -> Path:
    """Measure R, Q, P on synth clips; write priors.h5."""
    from pipeline.synth import read_truth
    from runtime.tracker import Tracker
    from runtime.video import open_source

    clip_key = {str(Path(c).resolve()): json.loads((Path(c) / "meta.json").read_text()) for c in clips}
    p = stages.plan(
        cfg, artifacts, "colorglove.tracking_priors",
        inputs={"glove": "colorglove.glove", "database": "colorglove.database", "codes": "colorglove.codes",
                "colors": "colorglove.colors"},
        sections=("search",), extra={"clips": clip_key}, overwrite=overwrite,
    )
    if p.current:
        return p.out
    tracker = Tracker.from_artifacts(artifacts, priors=Priors.default(), ik=False, smooth=False)
    q_err, motion, resid = [], [], []
    for clip in clips:
        truth = np.array([r["pose"] for r in read_truth(clip)])
        motion.append(pose_difference(truth[1:], truth[:-1]))
        tracker.reset()
        for i, _, frame in open_source(str(Path(clip) / "video.avi")):
            if i >= len(truth):
                break
            r = tracker.process(frame)
            if not r.found:
                continue
            q_err.append(pose_difference(r.pose_nn[None], truth[i : i + 1])[0])
            vids, targets = tracker.correspondences(r.labels, r.crop, int(r.neighbours[0]))
            if len(vids):
                proj = project_vertices(truth[i : i + 1], tracker.glove.rest_vertices[vids],
                                        tracker.glove.weights[vids], tracker.glove.skeleton, tracker.camera)[0]
                resid.append(targets - proj)
    if not q_err:
        from runtime.errors import ColorgloveError

        raise ColorgloveError("no hand was found in any training clip: check colors.h5 and the clips")
    q_err = np.array(q_err)
    motion = np.concatenate(motion)
    floor = np.r_[np.full(3, FLOOR_MM2), np.full(23, FLOOR_RAD2)]
    q_var = np.maximum(np.mean(q_err**2, axis=0), floor)
    p_var = np.maximum(np.mean(motion**2, axis=0), floor)
    res = np.concatenate(resid) if resid else np.zeros((0, 2))
    # robust variance per coordinate: (1.4826 * median absolute deviation)^2, averaged over x and y
    r_px2 = float(max(FLOOR_PX2, np.mean((1.4826 * np.median(np.abs(res), axis=0)) ** 2))) if len(res) else 9.0
    log.info("priors: R %.1f px^2; Q sd %.0f mm / %.1f deg (global), %.1f deg (fingers); P sd %.1f mm, %.1f deg",
             r_px2, np.sqrt(q_var[:3].mean()), np.rad2deg(np.sqrt(q_var[3:6].mean())),
             np.rad2deg(np.sqrt(q_var[6:].mean())), np.sqrt(p_var[:3].mean()), np.rad2deg(np.sqrt(p_var[6:].mean())))
    art.write_artifact(
        p.out, "colorglove.tracking_priors", config=cfg, inputs=p.inputs, depends=p.depends,
        datasets={"r_px2": np.float64(r_px2), "q_var": q_var, "p_var": p_var},
        attrs={"frames": int(len(q_err)), "correspondences": int(len(res))},
    )
    return p.out
