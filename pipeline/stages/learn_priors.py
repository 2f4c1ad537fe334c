"""Stage `learn-priors`: the covariances R, Q and P of the IK (docs/method.md section 7) from training footage.

The paper estimated them as covariances about a 5-frame local average on a
training sequence, having no ground truth.  Synthetic training clips come
with the true pose, so each is measured against the truth instead (diagonal
covariances):

- Q: the blended-neighbour pose minus the true pose, per degree of freedom
  (rotation as the rotation vector of the relative rotation);
- P: the temporal term compares the pose with the last frame's *estimate*,
  which differs from the current true pose by the hand's motion in one
  frame plus the last estimate's own error; so P is the sum of the true
  pose's frame-to-frame change and, as in the paper, the covariance of the
  IK pose (without the temporal term) about its own 5-frame local average.
  (The paper's term alone made the smoothed pose lag: on the full preset's
  medley it raised MPJPE from 12.4 to 15.6 mm.)  That sum is then scaled by
  the smallest of ``P_SCALES`` whose smoothed root-relative joint error on
  the training clips stays within ``P_ACCURACY_TOLERANCE`` of the unsmoothed
  IK's: as much smoothing as costs no accuracy, chosen on training footage;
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

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config
from colorglove.runtime.errors import InputError
from colorglove.runtime.ik import Priors, project_vertices
from colorglove.runtime.rotations import matrix_to_rotvec, rotvec_to_matrix

log = logging.getLogger("colorglove")

#: Candidate scales of P, and how much accuracy (relative MPJPE) smoothing may cost.
P_SCALES = (1.0, 2.0, 4.0, 8.0, 16.0)
P_ACCURACY_TOLERANCE = 0.03

#: Smallest variances: 2 mm, 1 degree, 1 px.
FLOOR_MM2 = 4.0
FLOOR_RAD2 = np.deg2rad(1.0) ** 2
FLOOR_PX2 = 1.0


def pose_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 26) a - b with the rotation part as the rotation vector of R_b^T R_a."""
    d = a - b
    d[:, 3:6] = matrix_to_rotvec(np.swapaxes(rotvec_to_matrix(b[:, 3:6]), 1, 2) @ rotvec_to_matrix(a[:, 3:6]))
    return d


def r_px2_of(resid: list[np.ndarray]) -> float:
    """Robust variance per image coordinate, px^2: (1.4826 * median absolute residual)^2, mean of x and y."""
    if not resid:
        return 9.0
    res = np.concatenate(resid)
    return float(np.mean((1.4826 * np.median(np.abs(res), axis=0)) ** 2))


def choose_p_scale(artifacts, clips, frames, priors: Priors, settings=None) -> float:
    """The smallest scale of P in P_SCALES whose smoothed MPJPE on the training clips is within
    P_ACCURACY_TOLERANCE of unsmoothed IK (the largest scale when none is).  ``settings``: the
    ``TrackerSettings`` to track with (default: ``build_settings`` of the defaults)."""
    from colorglove.pipeline.bench.evaluate import ClipRun, clip_metrics, read_truth_keypoints
    from colorglove.runtime.tracker import Tracker, TrackerSettings

    def mpjpe(tracker) -> float:
        errs = []
        for clip in clips:
            tracker.reset()
            kps, found = [], []
            for c, _, f in frames:
                if c != clip:
                    continue
                r = tracker.process(f) if f is not None else None
                found.append(r is not None and r.found)
                kps.append(r.keypoints_mm if found[-1] else np.full((21, 3), np.nan))
            run = ClipRun(np.array(found), np.array(kps), np.zeros(len(found)), [], [])
            errs.append(clip_metrics(run, read_truth_keypoints(clip))["mpjpe_mm"])
        return float(np.nanmean(errs))

    tracker = Tracker.from_artifacts(artifacts, colors="synthetic", priors=priors,
                                     settings=settings or TrackerSettings(), ik=True, smooth=False)
    reference = mpjpe(tracker)
    for scale in P_SCALES:
        err = mpjpe(tracker.with_options(smooth=True, priors=Priors(priors.r_px2, priors.q_var, priors.p_var * scale)))
        log.info("P x %g: training MPJPE %.2f mm (unsmoothed %.2f mm)", scale, err, reference)
        if err <= reference * (1 + P_ACCURACY_TOLERANCE):
            return scale
    return P_SCALES[-1]


def build_settings(cfg: Config):
    """The ``TrackerSettings`` the build tracks its training footage with: ``[search]`` from ``cfg``,
    the IK at the schema's defaults.  ``[track]`` is how a user runs the tracker (``track
    --no-ik``), not what the priors or the letter library are measured with, so editing it
    rebuilds neither."""
    from colorglove.runtime.tracker import TrackerSettings

    return TrackerSettings.from_config(cfg, sections=("search",))


def plan(cfg: Config, artifacts: Path | str, clips: list[Path | str], *, overwrite: bool = False) -> stages.Plan:
    """priors.h5's plan: inputs, the ``[search]`` section (``build_settings``) and the clips' meta.json."""
    clip_key = {str(Path(c).resolve()): json.loads((Path(c) / "meta.json").read_text()) for c in clips}
    return stages.plan(
        cfg, artifacts, "colorglove.tracking_priors",
        inputs={"glove": "colorglove.glove", "database": "colorglove.database", "codes": "colorglove.codes",
                "colors": "colorglove.colors"},
        sections=("search",), extra={"clips": clip_key}, overwrite=overwrite,
    )


def run(cfg: Config, artifacts: Path | str, clips: list[Path | str], *, overwrite: bool = False) -> Path:
    """Measure R, Q, P on synth clips; write priors.h5."""
    from colorglove.pipeline.stages.synth import read_truth
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import open_source

    for c in clips:
        if not (Path(c) / "meta.json").is_file() or not (Path(c) / "video.avi").is_file():
            raise InputError(f"{c}: not a synth clip (expected video.avi and meta.json; make one with `colorglove synth`)")
    p = plan(cfg, artifacts, clips, overwrite=overwrite)
    if p.current:
        return p.out
    settings = build_settings(cfg)
    tracker = Tracker.from_artifacts(artifacts, colors="synthetic", priors=Priors.default(), settings=settings,
                                     ik=False, smooth=False)
    q_err, resid, frames, motion = [], [], [], []
    for clip in clips:
        truth = np.array([r["pose"] for r in read_truth(clip)])
        motion.append(pose_difference(truth[1:], truth[:-1]))
        tracker.reset()
        for i, _, frame in open_source(str(Path(clip) / "video.avi")):
            if i >= len(truth):
                break
            r = tracker.process(frame)
            frames.append((clip, i, frame if r.found else None))
            if not r.found:
                continue
            q_err.append(pose_difference(r.pose_nn[None], truth[i : i + 1])[0])
            from colorglove.runtime.tracker import find_blobs

            vids, targets = tracker.correspondences(find_blobs(r.labels, r.crop), r.crop, int(r.neighbours[0]))
            if len(vids):
                proj = project_vertices(truth[i : i + 1], tracker.glove.rest_vertices[vids],
                                        tracker.glove.weights[vids], tracker.glove.skeleton, tracker.camera)[0]
                resid.append(targets - proj)
    if not q_err:
        from colorglove.runtime.errors import ColorgloveError

        raise ColorgloveError("no hand was found in any training clip: check colors.h5 and the clips")
    q_err = np.array(q_err)
    floor = np.r_[np.full(3, FLOOR_MM2), np.full(23, FLOOR_RAD2)]
    q_var = np.maximum(np.mean(q_err**2, axis=0), floor)
    # P: jitter of the IK estimate (measured Q and R, no temporal term) about its local average
    ik = tracker.with_options(priors=Priors(max(r_px2_of(resid), FLOOR_PX2), q_var, q_var), ik=True)
    jitter = []
    for clip in clips:
        ik.reset()
        poses = [ik.process(f).pose if f is not None else None for c, _, f in frames if c == clip]
        for t in range(2, len(poses) - 2):
            win = poses[t - 2 : t + 3]
            if all(p is not None for p in win):
                w = np.array(win)
                avg = w.mean(axis=0)
                jitter.append(pose_difference(w[2:3], avg[None])[0])
    jitter_var = np.mean(np.array(jitter) ** 2, axis=0) if jitter else q_var
    p_var = np.maximum(jitter_var + np.mean(np.concatenate(motion) ** 2, axis=0), floor)
    p_scale = choose_p_scale(artifacts, clips, frames, Priors(r_px2_of(resid), q_var, p_var), settings)
    p_var = p_var * p_scale
    res = np.concatenate(resid) if resid else np.zeros((0, 2))
    r_px2 = float(max(FLOOR_PX2, r_px2_of(resid)))
    log.info("priors: R %.1f px^2; Q sd %.0f mm / %.1f deg (global), %.1f deg (fingers); P sd %.1f mm, %.1f deg",
             r_px2, np.sqrt(q_var[:3].mean()), np.rad2deg(np.sqrt(q_var[3:6].mean())),
             np.rad2deg(np.sqrt(q_var[6:].mean())), np.sqrt(p_var[:3].mean()), np.rad2deg(np.sqrt(p_var[6:].mean())))
    art.write_artifact(
        p.out, "colorglove.tracking_priors", config=cfg, inputs=p.inputs, depends=p.depends,
        datasets={"r_px2": np.float64(r_px2), "q_var": q_var, "p_var": p_var},
        attrs={"frames": int(len(q_err)), "correspondences": int(len(res)), "jitter_windows": int(len(jitter)),
               "p_scale": float(p_scale)},
    )
    return p.out
