"""Fitting and checking the per-frame confidence (``colorglove.runtime.confidence``).

- ``collect``: track synthetic clips (ground truth known) and return, per frame
  where a glove was seen, the confidence features and the frame's MPJPE;
- ``fit``: a logistic regression of "MPJPE < 20 mm" on those features (seeded,
  standardised; scikit-learn) -> ``ConfidenceModel``;
- ``reliability`` / ``reliability_plot``: predicted probability against the
  observed rate of MPJPE < 20 mm, in bins (the calibration the bench reports).

``python -m colorglove.pipeline.bench.confidence --artifacts A CLIP...`` fits on
the clips and prints the model as the Python literal to paste into
``colorglove/runtime/confidence.py``, with the reliability of the fit.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colorglove.runtime.confidence import FEATURES, GOOD_MPJPE_MM, ConfidenceModel
from colorglove.runtime.video import open_source


@dataclass
class ConfidenceData:
    """Per frame with a glove seen: features (N, 7), MPJPE (N,) mm, the confidence the tracker gave (N,),
    and the clip index (N,) of each frame (into ``clips``)."""

    features: np.ndarray
    mpjpe_mm: np.ndarray
    confidence: np.ndarray
    clip: np.ndarray
    clips: list[str]

    @property
    def good(self) -> np.ndarray:
        """(N,) bool: MPJPE under GOOD_MPJPE_MM."""
        return self.mpjpe_mm < GOOD_MPJPE_MM


def frame_mpjpe(pred: np.ndarray, true: np.ndarray) -> float:
    """Root-relative MPJPE, mm, of one frame's (21, 3) keypoints (as ``evaluate.clip_metrics``)."""
    return float(np.linalg.norm((pred - pred[:1]) - (true - true[:1]), axis=1).mean())


def collect(tracker, clips: list[Path | str], *, swap_channels: bool = False, max_frames: int | None = None) -> ConfidenceData:
    """Track every clip from its first frame (with a copy of ``tracker`` whose ``min_confidence`` is 0, so
    every frame with a glove is kept).  swap_channels: feed each frame RGB where BGR is expected (the mistake
    the confidence must catch); the truth is the same, so those frames come out with large errors."""
    from colorglove.pipeline.bench.evaluate import read_truth_keypoints

    tracker = tracker.with_options(min_confidence=0.0)
    feats, err, conf, which = [], [], [], []
    for c, clip in enumerate(clips):
        truth = read_truth_keypoints(clip)
        tracker.reset()
        for i, _, frame in open_source(str(Path(clip) / "video.avi")):
            if (max_frames is not None and i >= max_frames) or i >= len(truth):
                break
            r = tracker.process(np.ascontiguousarray(frame[..., ::-1]) if swap_channels else frame)
            if r.confidence_features is None or r.keypoints_mm is None:
                continue  # no glove seen, or a pose the plausibility checks rejected: nothing to score
            feats.append(r.confidence_features)
            err.append(frame_mpjpe(r.keypoints_mm, truth[i]))
            conf.append(r.confidence)
            which.append(c)
    n = len(FEATURES)
    return ConfidenceData(np.array(feats).reshape(-1, n), np.array(err), np.array(conf), np.array(which, np.int64),
                          [str(c) for c in clips])


def runs_reliability_data(runs: list, truths: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(predicted (N,), good (N,)) over the found frames of bench runs (``evaluate.ClipRun``, tracked with
    ``evaluate.track_clip``) against their clips' true keypoints (T, 21, 3) mm: what ``reliability_plot``
    takes.  Frames the tracker rejected (confidence under ``Tracker.min_confidence``) have no keypoints
    and are left out."""
    pred, good = [], []
    for run, truth in zip(runs, truths, strict=True):
        n = min(len(run.found), len(truth))
        for i in np.flatnonzero(run.found[:n]):
            pred.append(float(run.confidence[i]))
            good.append(frame_mpjpe(run.keypoints[i], truth[i]) < GOOD_MPJPE_MM)
    return np.array(pred, dtype=np.float64), np.array(good, dtype=bool)


def concatenate(parts: list[ConfidenceData]) -> ConfidenceData:
    offset, clip = 0, []
    for p in parts:
        clip.append(p.clip + offset)
        offset += len(p.clips)
    return ConfidenceData(np.concatenate([p.features for p in parts]), np.concatenate([p.mpjpe_mm for p in parts]),
                          np.concatenate([p.confidence for p in parts]), np.concatenate(clip),
                          [c for p in parts for c in p.clips])


def fit(data: ConfidenceData, *, made_with: str = "", c: float = 1.0) -> ConfidenceModel:
    """Logistic regression of ``data.good`` on the standardised features (L2, ``C=c``, lbfgs: deterministic)."""
    from sklearn.linear_model import LogisticRegression

    x, y = data.features, data.good
    if len(np.unique(y)) < 2:
        raise ValueError(f"need both good and bad frames to fit, got {int(y.sum())} good of {len(y)}")
    mean = x.mean(axis=0)
    scale = np.where(x.std(axis=0) > 1e-9, x.std(axis=0), 1.0)
    lr = LogisticRegression(C=c, max_iter=1000).fit((x - mean) / scale, y)
    return ConfidenceModel(mean=tuple(round(float(v), 6) for v in mean), scale=tuple(round(float(v), 6) for v in scale),
                           weights=tuple(round(float(v), 6) for v in lr.coef_[0]),
                           intercept=round(float(lr.intercept_[0]), 6), made_with=made_with)


def reliability(predicted: np.ndarray, good: np.ndarray, *, bins: int = 10) -> dict:
    """Calibration table: per equal-width bin of predicted probability, the mean prediction, the observed
    rate of good frames and the count (None in empty bins); plus the share of frames above 0.5 that are
    good (``good_rate_above_half``) and the expected calibration error ``ece`` (count-weighted |gap|)."""
    p = np.asarray(predicted, dtype=np.float64)
    g = np.asarray(good, dtype=bool)
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    rows, ece = [], 0.0
    for b in range(bins):
        m = which == b
        n = int(m.sum())
        if n:
            ece += n * abs(float(p[m].mean()) - float(g[m].mean()))
        rows.append({"lo": float(edges[b]), "hi": float(edges[b + 1]), "count": n,
                     "predicted": float(p[m].mean()) if n else None, "observed": float(g[m].mean()) if n else None})
    above = p > 0.5
    return {"bins": rows, "frames": int(len(p)), "good_rate": float(g.mean()) if len(g) else None,
            "frames_above_half": int(above.sum()),
            "good_rate_above_half": float(g[above].mean()) if above.any() else None,
            "ece": ece / len(p) if len(p) else None}


def reliability_plot(predicted: np.ndarray, good: np.ndarray, path: Path | str, *, bins: int = 10,
                     title: str = "confidence reliability") -> Path:
    """Write a reliability diagram (predicted against observed rate of MPJPE < 20 mm, with the count per
    bin) to ``path`` (PNG); returns the path.  The bench calls this with its clips' frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = reliability(predicted, good, bins=bins)
    rows = [r for r in table["bins"] if r["count"]]
    fig, (ax, axh) = plt.subplots(2, 1, figsize=(4.6, 5.6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfect calibration")
    ax.plot([r["predicted"] for r in rows], [r["observed"] for r in rows], "o-", color="C0", label="observed")
    ax.set_ylabel(f"observed rate of MPJPE < {GOOD_MPJPE_MM:.0f} mm")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title(title, fontsize=10)
    above = table["good_rate_above_half"]
    ax.text(0.03, 0.93, f"{table['frames']} frames, ECE {table['ece']:.3f}\n"
            + (f"above 0.5: {above:.0%} good ({table['frames_above_half']} frames)" if above is not None else ""),
            transform=ax.transAxes, va="top", fontsize=8)
    ax.legend(loc="lower right", fontsize=8)
    axh.bar([(r["lo"] + r["hi"]) / 2 for r in table["bins"]], [r["count"] for r in table["bins"]],
            width=1.0 / bins * 0.9, color="C0", alpha=0.6)
    axh.set_xlabel("predicted confidence")
    axh.set_ylabel("frames")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def model_literal(model: ConfidenceModel) -> str:
    """The model as the Python source to paste into colorglove/runtime/confidence.py."""
    return (f"MODEL = ConfidenceModel(\n    mean={model.mean},\n    scale={model.scale},\n"
            f"    weights={model.weights},\n    intercept={model.intercept},\n    made_with={model.made_with!r},\n)")


def main(argv: list[str] | None = None) -> None:
    from colorglove.runtime.tracker import Tracker

    ap = argparse.ArgumentParser(description="Fit the confidence model on synth clips; prints the model literal.")
    ap.add_argument("clips", nargs="+", type=Path, help="synth clip folders (video.avi + truth.jsonl)")
    ap.add_argument("--artifacts", "-a", type=Path, required=True)
    ap.add_argument("--swapped", type=int, default=2, help="also feed the first N clips RGB-as-BGR (negatives)")
    ap.add_argument("--plot", type=Path, default=None, help="reliability plot of the fit (PNG)")
    ap.add_argument("--made-with", default="", help="what to record in made_with (preset, clips)")
    a = ap.parse_args(argv)
    tracker = Tracker.from_artifacts(a.artifacts)
    parts = [collect(tracker, a.clips)]
    if a.swapped:
        parts.append(collect(tracker, a.clips[: a.swapped], swap_channels=True))
    data = concatenate(parts)
    model = fit(data, made_with=a.made_with)
    pred = model.predict(data.features)
    print(model_literal(model))
    print(reliability(pred, data.good))
    if a.plot:
        print(reliability_plot(pred, data.good, a.plot, title="confidence on its training clips"))


if __name__ == "__main__":
    main()


def section(ctx) -> None:
    """The bench report's ``confidence`` section: the reliability of the per-frame confidence
    (predicted against observed rate of MPJPE < 20 mm) over the bench's clips, and its plot."""
    from colorglove.pipeline.bench.inputs import clip_of, shared_tracker

    clips = [clip_of(ctx, m) for m in ("medley", "free", "alphabet")] + [clip_of(ctx, "medley", "cluttered")]
    data = collect(shared_tracker(ctx), clips)
    table = reliability(data.confidence, data.good)
    table["clips"] = [Path(c).name for c in clips]
    # The same clips with the label refinement on (the bench's ``refined`` variant), which reads
    # ``confidence.MODEL_REFINED``: is that one calibrated too?
    from colorglove.pipeline.bench.evaluate import VARIANTS

    refined = collect(shared_tracker(ctx).with_options(**VARIANTS["refined"]), clips)
    table["refined"] = reliability(refined.confidence, refined.good)
    table["min_confidence"] = float(shared_tracker(ctx).min_confidence)
    ctx.report["confidence"] = table
    ctx.plots.append(reliability_plot(data.confidence, data.good, ctx.out / "confidence_reliability.png",
                                      title=f"confidence reliability, preset {ctx.cfg.preset}"))
