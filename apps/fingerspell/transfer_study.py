"""Why letter models do not transfer between the two real-signer sources (issue 22; build side).

A measurement, not a stage: ``python -m colorglove.apps.fingerspell.transfer_study OUT
[--fitted artifacts/training/real/fitted.pkl] [--glove artifacts/glove.h5]`` reads the real
signers' landmarks (``real_data.DATA_DIR``) and, when given, the build's fitted frames, and
writes ``OUT/transfer_study.json`` and ``OUT/median_hands.png``.  Every classifier here is the
letter model's kind (scikit-learn MLP, one hidden layer of 64, on ``hand_features``), seeded.

Groups of people: csci218's two recording sessions (``real_data.recording_sessions``) and
the realtime signer.  Scoring is on the 23 letters both sources hold still (not P, J, Z).

* ``learning_curve``: leave one group out, trained on one or both other groups: accuracy
  against the number of people in training (raw landmarks, all frames; and the fitted
  frames when given).
* ``learning_curve_raw_per_signer_standardised``: the same with each group's features
  standardised by its own statistics (``per_group_standardised``).
* ``features``: cross-source accuracy with feature blocks removed: the palm orientation in
  camera coordinates (camera-dependent), the hand-frame keypoints, the bend angles.
* ``fit_effect``: the same frames' features from the raw landmarks and from the fitted hand
  model (what the fit itself costs).
* ``letters``: per letter, the mean absolute difference of the 15 bend angles (degrees)
  between each two groups, and the hand proportions of each group.
* ``median_hands.png``: per letter, each group's medoid hand in the palm frame, front and side.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import pickle
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.apps.fingerspell import real_data as rd
from colorglove.apps.fingerspell.letter_model import hand_features
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import hand_frames

log = logging.getLogger("colorglove")

SHARED = tuple(chr(ord("A") + i) for i in range(26) if chr(ord("A") + i) not in "PJZ")
#: ``hand_features`` column blocks (see ``letter_model``): 20 hand-frame keypoints x 3, 15 bend
#: angles, 18 distances, 9 orientation terms.
BLOCKS = {"keypoints": slice(0, 60), "angles": slice(60, 75), "distances": slice(75, 93), "orientation": slice(93, 102)}
#: Frames at most per training set (the MLP's cost; 8,000 is within 0.01 of all frames here).
MAX_TRAIN = 8000
#: The aspect ratio, depth scale and mirror of each source as the build estimates them (``real_data``).
CONVERSION = {"csci218": (1.5, 1.6, True), "realtime": (1.85, 1.6, False)}


def _mlp_accuracy(Xtr: np.ndarray, ytr: np.ndarray, Xte: np.ndarray, yte: np.ndarray, seed: int = 0) -> float:
    from sklearn.neural_network import MLPClassifier

    rng = np.random.default_rng(seed)
    if len(ytr) > MAX_TRAIN:
        i = rng.choice(len(ytr), MAX_TRAIN, replace=False)
        Xtr, ytr = Xtr[i], ytr[i]
    mu, sd = Xtr.mean(0), Xtr.std(0) + 1e-6
    with warnings.catch_warnings():  # 300 iterations do not always meet sklearn's tolerance; enough here
        warnings.simplefilter("ignore")
        clf = MLPClassifier((64,), alpha=1e-2, max_iter=300, random_state=seed).fit((Xtr - mu) / sd, ytr)
    return round(float((clf.predict((Xte - mu) / sd) == yte).mean()), 4)


def _groups(feats: dict[str, np.ndarray], labels: dict[str, np.ndarray], session: np.ndarray) -> dict:
    c, r = labels["csci218"], labels["realtime"]
    keep = np.isin(r, SHARED)
    return {"csci218-session1": (feats["csci218"][session == 0], c[session == 0]),
            "csci218-session2": (feats["csci218"][session == 1], c[session == 1]),
            "realtime": (feats["realtime"][keep], r[keep])}


def per_group_standardised(groups: dict) -> dict:
    """Each group's features standardised by its own mean and spread over all its frames (no
    labels used): a per-signer normalisation, which at run time would need a running estimate
    over the user's own hands."""
    return {g: ((X - X.mean(0)) / (X.std(0) + 1e-6), y) for g, (X, y) in groups.items()}


def learning_curve(groups: dict) -> dict[str, Any]:
    """Leave one group out: {test: {train groups: accuracy}}, and the mean per number of groups."""
    out: dict[str, Any] = {}
    by: dict[int, list[float]] = {}
    for test in groups:
        others = [g for g in groups if g != test]
        res = {}
        for k in (1, 2):
            for train in itertools.combinations(others, k):
                X = np.concatenate([groups[g][0] for g in train])
                y = np.concatenate([groups[g][1] for g in train])
                acc = _mlp_accuracy(X, y, *groups[test])
                res["+".join(train)] = acc
                by.setdefault(k, []).append(acc)
        out[test] = res
    out["mean_by_count"] = {str(k): round(float(np.mean(v)), 4) for k, v in by.items()}
    return out


def feature_ablation(F: dict, L: dict, final: dict) -> dict[str, Any]:
    """Cross-source accuracy (train: one source's tuning part; test: the other's final split)
    per feature set."""
    sets = {"all": list(BLOCKS), "no orientation": ["keypoints", "angles", "distances"],
            "orientation only": ["orientation"], "angles only": ["angles"],
            "angles + distances": ["angles", "distances"]}
    out = {}
    for name, blocks in sets.items():
        cols = np.concatenate([np.arange(102)[BLOCKS[b]] for b in blocks])
        row = {}
        for a, b in (("csci218", "realtime"), ("realtime", "csci218")):
            tr = ~final[a] & np.isin(L[a], SHARED)
            te = final[b] & np.isin(L[b], SHARED)
            row[f"{a}->{b}"] = _mlp_accuracy(F[a][tr][:, cols], L[a][tr], F[b][te][:, cols], L[b][te])
        out[name] = row
    return out


def _local(kp: np.ndarray) -> np.ndarray:
    T = hand_frames(kp)
    loc = np.einsum("tji,tkj->tki", T[:, :3, :3], kp - T[:, None, :3, 3])
    return loc / np.linalg.norm(loc[:, [5, 9, 13, 17]], axis=-1).mean(axis=1)[:, None, None]


def _proportions(kp: np.ndarray) -> np.ndarray:
    """(5,) median over letters of finger lengths (index, middle, little, thumb) and palm length,
    each over the palm width (index MCP to little MCP)."""
    def b(i, j):
        return np.linalg.norm(kp[:, i] - kp[:, j], axis=-1)
    w = b(5, 17)
    return np.stack([(b(5, 6) + b(6, 7) + b(7, 8)) / w, (b(9, 10) + b(10, 11) + b(11, 12)) / w,
                     (b(17, 18) + b(18, 19) + b(19, 20)) / w, (b(1, 2) + b(2, 3) + b(3, 4)) / w, b(0, 9) / w], 1)


def letter_differences(groups_kp: dict) -> dict[str, Any]:
    """Per letter, mean |difference| of the mean bend angles (degrees) between each two groups;
    and each group's hand proportions (medians over letters of per-letter medians)."""
    ang = {g: {x: np.degrees(hand_features(kp[lab == x])[:, BLOCKS["angles"]]).mean(0)
               for x in SHARED if (lab == x).any()} for g, (kp, lab) in groups_kp.items()}
    pairs = list(itertools.combinations(groups_kp, 2))
    out: dict[str, Any] = {"bend_angle_difference_deg": {}}
    for x in SHARED:
        out["bend_angle_difference_deg"][x] = {f"{a} vs {b}": round(float(np.abs(ang[a][x] - ang[b][x]).mean()), 1)
                                               for a, b in pairs if x in ang[a] and x in ang[b]}
    out["mean_over_letters_deg"] = {f"{a} vs {b}": round(float(np.mean(
        [v[f"{a} vs {b}"] for v in out["bend_angle_difference_deg"].values() if f"{a} vs {b}" in v])), 1) for a, b in pairs}
    out["proportions"] = {
        "columns": ["index/palm width", "middle/palm width", "little/palm width", "thumb/palm width",
                    "palm length/palm width"],
        **{g: np.round(np.median([np.median(_proportions(kp[lab == x]), 0) for x in SHARED if (lab == x).any()], 0),
                       3).tolist() for g, (kp, lab) in groups_kp.items()}}
    return out


def median_hands_png(groups_kp: dict, path: Path) -> None:
    """Per letter (all 26), each group's medoid hand in the palm frame: front (x, y) and side (z, y)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chains = [(0, 1, 2, 3, 4), (0, 5, 6, 7, 8), (0, 9, 10, 11, 12), (0, 13, 14, 15, 16), (0, 17, 18, 19, 20),
              (5, 9, 13, 17)]
    colours = dict(zip(groups_kp, ("tab:blue", "tab:orange", "tab:green"), strict=False))
    fig, axes = plt.subplots(5, 12, figsize=(24, 11.5))
    for li in range(26):
        x = chr(ord("A") + li)
        r, c = divmod(li, 6)
        front, side = axes[r, 2 * c], axes[r, 2 * c + 1]
        for g, (kp, lab) in groups_kp.items():
            m = lab == x
            if not m.any():
                continue
            loc = _local(kp[m])
            flat = loc.reshape(len(loc), -1)
            # The medoid (least total distance to the others) rather than a mean: a mean of
            # bent and straight fingers would draw a hand nobody held.
            med = loc[int(np.argmin(np.sqrt(((flat[:, None] - flat[None]) ** 2).sum(-1)).sum(1)))]
            for ch in chains:
                front.plot(med[list(ch), 0], med[list(ch), 1], "-", color=colours[g], lw=1.6)
                side.plot(med[list(ch), 2], med[list(ch), 1], "-", color=colours[g], lw=1.6)
        for a, t in ((front, f"{x} front (x, y)"), (side, f"{x} side (z, y)")):
            a.set_title(t, fontsize=10)
            a.set_aspect("equal")
            a.set_xlim(-1.6, 1.6)
            a.set_ylim(-0.4, 2.4)
            a.set_xticks([])
            a.set_yticks([])
    for a in axes.flat[52:]:
        a.axis("off")
    fig.legend([plt.Line2D([0], [0], color=v) for v in colours.values()], list(colours), loc="lower right", fontsize=13)
    fig.suptitle("Medoid hand per letter in the palm frame (wrist at the origin, y to the middle MCP, x to the index "
                 "side, z out of the palm; unit: palm size)", fontsize=13)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=70)
    plt.close(fig)
    tmp.replace(path)


def run(out_dir: Path, fitted: Path | None, glove_path: Path | None, root: Path = rd.DATA_DIR) -> dict[str, Any]:
    """The study (see the module notes); returns what it writes to ``transfer_study.json``."""
    from colorglove.runtime.glove import Glove

    if not rd.available(root):
        raise InputError(f"real-signer data not found under {root}")
    if glove_path is None or not Path(glove_path).is_file():
        raise InputError(f"glove artifact {glove_path} does not exist (give --glove artifacts/glove.h5)")
    skeleton = Glove.load(glove_path).skeleton
    samples = {k: rd.load_source(k, root) for k in CONVERSION}
    kp = {k: rd.to_camera_mm(s.landmarks, *CONVERSION[k], skeleton) for k, s in samples.items()}
    F = {k: hand_features(v) for k, v in kp.items()}
    L = {k: s.labels for k, s in samples.items()}
    final = {k: s.final for k, s in samples.items()}
    sess = samples["csci218"].session
    report: dict[str, Any] = {
        "sessions": {"csci218 frames per session": [int((sess == 0).sum()), int((sess == 1).sum())],
                     "csci218 final split in session 2": round(float(sess[final["csci218"]].mean()), 4)},
        "learning_curve_raw": learning_curve(_groups(F, L, sess)),
        "learning_curve_raw_per_signer_standardised": learning_curve(per_group_standardised(_groups(F, L, sess))),
        "features_raw": feature_ablation(F, L, final)}
    groups_kp = _groups(kp, L, sess)
    if fitted is not None:
        if not Path(fitted).is_file():
            raise InputError(f"fitted frames {fitted} do not exist")
        from colorglove.apps.fingerspell.real_signers import true_keypoints

        with Path(fitted).open("rb") as f:
            src = pickle.load(f)["sources"]
        fkp = {k: true_keypoints(src[k], skeleton) for k in CONVERSION}
        fF = {k: hand_features(v) for k, v in fkp.items()}
        fL = {k: src[k].labels for k in CONVERSION}
        fsess = rd.session_of(samples["csci218"], src["csci218"].labels, src["csci218"].order)
        report["learning_curve_fitted"] = learning_curve(_groups(fF, fL, fsess))
        report["features_fitted"] = feature_ablation(fF, fL, {k: src[k].final for k in CONVERSION})
        # The same frames, raw landmarks against the fitted model: what the fit costs.
        rawF = {}
        for k in CONVERSION:
            look = {(str(a), int(b)): i for i, (a, b) in enumerate(zip(samples[k].labels, samples[k].order, strict=True))}
            rawF[k] = F[k][[look[(str(a), int(b))] for a, b in zip(src[k].labels, src[k].order, strict=True)]]
        report["fit_effect"] = {"raw landmarks, the fitted frames": feature_ablation(rawF, fL, {k: src[k].final for k in CONVERSION})["all"],
                                "fitted hand model, the same frames": report["features_fitted"]["all"]}
        groups_kp = _groups(fkp, fL, fsess)
    report["letters"] = letter_differences(groups_kp)
    out_dir.mkdir(parents=True, exist_ok=True)
    median_hands_png(groups_kp, out_dir / "median_hands.png")
    tmp = out_dir / "transfer_study.json.tmp"
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out_dir / "transfer_study.json")
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[1], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Reads the real-signer data, the glove artifact and (optional) the fitted "
                                        "frames; writes OUT/transfer_study.json and OUT/median_hands.png.")
    ap.add_argument("out", type=Path, help="output folder")
    ap.add_argument("--fitted", type=Path, default=None, help="the build's training/real/fitted.pkl")
    ap.add_argument("--glove", type=Path, required=True, help="the glove artifact (artifacts/glove.h5)")
    a = ap.parse_args(argv)
    try:
        run(a.out, a.fitted, a.glove)
    except InputError as e:
        print(f"error: {e}")
        return 2
    print(f"wrote {a.out / 'transfer_study.json'} and {a.out / 'median_hands.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
