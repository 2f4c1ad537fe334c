"""Tracking accuracy against synthetic ground truth: the figures the paper could not measure.

Metrics (per clip and tracker variant), over frames where the tracker found
the hand (``found_rate`` says how many that is):

- ``mpjpe_mm``: root-relative mean per-joint position error: keypoints minus
  the wrist, predicted against true, mean Euclidean distance over the 21
  joints (the wrist itself contributes 0) and frames;
- ``wrist_mm``: mean 3-D distance of the wrist (absolute position);
- ``depth_mm``: mean absolute error of the wrist's depth (z), the known
  weakness of one camera;
- ``jitter_mm``: RMS distance of the predicted keypoints to their 5-frame
  local average (window -2..2), over windows where all five frames were
  found (the paper's jitter uses mesh vertices; keypoints are the user's
  output);
- ``reprojection_px``: mean RMS image distance between observed patch
  centroids and the fitted model's corresponding vertices (NaN for ``nn``,
  which fits nothing);
- ``found_rate``: fraction of frames with a hand found;
- ``fingertip_mm``, ``joint_angle_deg``, ``per_joint_mm``: when the run kept its poses and the
  true poses are given (``colorglove.pipeline.bench.accuracy`` defines them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colorglove.runtime.video import open_source

#: Issue 19's label refinement (``colorglove.runtime.refine_labels``) measured beside the paper's
#: variants, not yet on by default: rounds of the ICP against the label image after the IK.
REFINE_ROUNDS = 2
#: Tracker options of each variant the bench measures (``Tracker.with_options``); nn, ik and
#: ik_smooth are the paper's Figure 11, ``refined`` adds the label refinement to ik_smooth.
VARIANTS = {"nn": dict(ik=False, smooth=False), "ik": dict(ik=True, smooth=False),
            "ik_smooth": dict(ik=True, smooth=True),
            "refined": dict(ik=True, smooth=True, label_refine_rounds=REFINE_ROUNDS)}
#: The paper's three (what the slower sections, such as the 1M scale runs, measure).
PAPER_VARIANTS = ("nn", "ik", "ik_smooth")


@dataclass
class ClipRun:
    found: np.ndarray  # (T,) bool
    keypoints: np.ndarray  # (T, 21, 3) mm, nan where not found
    reprojection: np.ndarray  # (T,) px
    timings: list[dict]
    results: list  # TrackResult per frame (kept for pictures)
    confidence: np.ndarray | None = None  # (T,) TrackResult.confidence (0 where no glove was seen)
    poses: np.ndarray | None = None  # (T, 26) TrackResult.pose, nan where not found


def track_clip(tracker, clip: Path | str, *, keep_results: bool = False, max_frames: int | None = None) -> ClipRun:
    """Run a tracker over a synth clip's video from its first frame."""
    tracker.reset()
    found, kps, rep, tim, res, conf, poses = [], [], [], [], [], [], []
    for i, _, frame in open_source(str(Path(clip) / "video.avi")):
        if max_frames is not None and i >= max_frames:
            break
        r = tracker.process(frame)
        found.append(r.found)
        kps.append(r.keypoints_mm if r.found else np.full((21, 3), np.nan))
        rep.append(r.reprojection_px)
        tim.append(r.timings_ms)
        conf.append(r.confidence)
        poses.append(r.pose if r.found else np.full(26, np.nan))
        if keep_results:
            res.append(r)
    return ClipRun(np.array(found), np.array(kps), np.array(rep), tim, res, np.array(conf, dtype=np.float64),
                   np.array(poses, dtype=np.float64).reshape(-1, 26))


def read_truth_keypoints(clip: Path | str) -> np.ndarray:
    """(T, 21, 3) mm true keypoints of a synth clip."""
    from colorglove.runtime.output import read_jsonl

    return np.array([r["keypoints_mm"] for r in read_jsonl(Path(clip) / "truth.jsonl")[1]])


def read_truth_poses(clip: Path | str) -> np.ndarray:
    """(T, 26) true poses of a synth clip (``colorglove.runtime.hand`` layout, mm and radians)."""
    from colorglove.runtime.output import read_jsonl

    return np.array([r["pose"] for r in read_jsonl(Path(clip) / "truth.jsonl")[1]], dtype=np.float64).reshape(-1, 26)


def local_average(x: np.ndarray, radius: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Centred moving average over frames (window -radius..radius) of (T, ...) data with NaNs.

    Returns (average, valid) where valid marks frames whose whole window is finite.
    """
    t = len(x)
    avg = np.full_like(x, np.nan)
    valid = np.zeros(t, bool)
    for i in range(radius, t - radius):
        win = x[i - radius : i + radius + 1]
        if np.all(np.isfinite(win)):
            avg[i] = win.mean(axis=0)
            valid[i] = True
    return avg, valid


def clip_metrics(run: ClipRun, truth: np.ndarray, true_poses: np.ndarray | None = None) -> dict[str, float]:
    """The metrics of the module docstring for one run against (T, 21, 3) truth (and, given,
    (T, 26) true poses: the fingertip, joint-angle and per-joint errors too)."""
    n = min(len(run.found), len(truth))
    f = run.found[:n]
    pred, true = run.keypoints[:n], truth[:n]
    out = {"found_rate": float(f.mean()) if n else 0.0, "frames": int(n)}
    if true_poses is not None:
        from colorglove.pipeline.bench.accuracy import accuracy_metrics

        out |= accuracy_metrics(f, pred, None if run.poses is None else run.poses[:n], true, true_poses[:n])
    if not f.any():
        return out | {k: float("nan") for k in ("mpjpe_mm", "wrist_mm", "depth_mm", "jitter_mm", "reprojection_px")}
    p, t = pred[f], true[f]
    rel_err = np.linalg.norm((p - p[:, :1]) - (t - t[:, :1]), axis=2)
    out["mpjpe_mm"] = float(rel_err.mean())
    out["wrist_mm"] = float(np.linalg.norm(p[:, 0] - t[:, 0], axis=1).mean())
    out["depth_mm"] = float(np.abs(p[:, 0, 2] - t[:, 0, 2]).mean())
    avg, valid = local_average(pred)
    out["jitter_mm"] = float(np.sqrt(np.mean(np.sum((pred[valid] - avg[valid]) ** 2, axis=2)))) if valid.any() else float("nan")
    rep = run.reprojection[:n][f]
    out["reprojection_px"] = float(np.nanmean(rep)) if np.isfinite(rep).any() else float("nan")
    return out


def evaluate_clip(artifacts: Path | str, clip: Path | str, variants=PAPER_VARIANTS, max_frames=None) -> dict:
    """{variant: metrics} for one clip."""
    from colorglove.runtime.tracker import Tracker

    truth = read_truth_keypoints(clip)
    base = Tracker.from_artifacts(artifacts)
    out = {}
    for v in variants:
        tracker = base.with_options(**VARIANTS[v])
        out[v] = clip_metrics(track_clip(tracker, clip, max_frames=max_frames), truth)
    return out


#: A camera-frame crop is *off* when its centre is further than CROP_OFF_CENTRE of the true
#: crop's half side from the true centre, or its size differs from it by more than a factor
#: CROP_OFF_SIZE: the tiny image then shows a hand the database never holds at that place or
#: scale, whatever the search does.
CROP_OFF_CENTRE = 0.25
CROP_OFF_SIZE = 1.25


def crop_agreement(clips: list[Path], table, *, step: int = 5) -> dict:
    """How well the crop of camera frames matches the crop of the true labels (``colorglove.runtime.normalize``).

    clips: synth clip folders (``video.avi`` and ``labels/``); every ``step``-th frame is used.
    table: the ``ColorTable`` the tracker classifies with.
    Returns ``frames``, ``off_rate`` (no crop at all counts as off), and the median and 90th
    percentile of the centre error (fraction of the true half side) and of |log size ratio|.
    """
    from colorglove.pipeline.stages.calibrate_colors import read_label_png
    from colorglove.runtime.normalize import frame_to_tiny, mean_shift_crop

    centre, size, off = [], [], []
    for clip in clips:
        clip = Path(clip)
        for i, _, frame in open_source(str(clip / "video.avi")):
            if i % step:
                continue
            truth = mean_shift_crop(read_label_png(clip / "labels" / f"{i:06d}.png"))
            if truth is None:
                continue  # no hand in view: nothing to agree with
            normalized, _ = frame_to_tiny(frame, table)
            if normalized is None:
                off.append(True)
                continue
            crop = normalized.crop
            c = float(np.hypot(crop.cx - truth.cx, crop.cy - truth.cy) / truth.half_size)
            s = float(abs(np.log(crop.half_size / truth.half_size)))
            centre.append(c)
            size.append(s)
            off.append(c > CROP_OFF_CENTRE or s > np.log(CROP_OFF_SIZE))

    def pct(values: list[float], q: float) -> float | None:
        return float(np.percentile(values, q)) if values else None

    return {"frames": len(off), "off_rate": float(np.mean(off)) if off else None,
            "centre_error_median": pct(centre, 50), "centre_error_p90": pct(centre, 90),
            "size_error_median": pct(size, 50), "size_error_p90": pct(size, 90)}
