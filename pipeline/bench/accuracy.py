"""The accuracy figures issue 19 states its goals in: fingertip and joint-angle errors, per-joint and
per-letter errors, a goals table, and the two new kinds of clip (real STB motion, hands of another size).

Metrics (per clip and variant, over the frames where the tracker found the hand, like
``colorglove.pipeline.bench.evaluate.clip_metrics``):

- ``fingertip_mm``: mean Euclidean distance of the five fingertips (MediaPipe keypoints 4, 8, 12,
  16, 20), root-relative like ``mpjpe_mm``: each hand's keypoints minus its own wrist, predicted
  against true, camera frame, mm;
- ``joint_angle_deg``: mean absolute difference, degrees, of the 20 finger joint angles of the
  26-DOF pose (``colorglove.runtime.hand``: indices 6..25; for each finger FLEX1, ABDUCT, FLEX2,
  FLEX3; for the thumb the CMC flexion and abduction, MCP and IP flexion).  The six global
  DOFs (translation, rotation) are left out: they are in ``wrist_mm`` / ``depth_mm``, and
  the headset trackers' "degrees per joint" is a finger-joint figure too;
- ``per_joint_mm``: (21,) the root-relative error of each keypoint (the wrist's is 0 by
  construction), MediaPipe order;
- ``per_letter_mm`` (the alphabet clip only): root-relative MPJPE over the frames where each
  letter is held (``alphabet_letter_frames``; transitions left out), null for a letter
  the clip holds in no found frame (a quick run's short clip shows only some letters).

The hand-size clips are rendered by ``synth.run`` from a folder holding only a scaled copy of the
glove artifact (``write_scaled_glove``), and the letter frames are recomputed here rather than
added to ``motions``: a change to ``synth`` or ``motions`` would change every clip's code stamp
and re-render the build's training clips and letter library.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from colorglove.runtime.hand import FINGER_SLICE, Finger, FingerDof, Keypoint
from colorglove.runtime.rotations import matrix_to_rotvec, rotvec_to_matrix

#: MediaPipe indices of the five fingertips.
FINGERTIPS = (Keypoint.THUMB_TIP, Keypoint.INDEX_TIP, Keypoint.MIDDLE_TIP, Keypoint.RING_TIP, Keypoint.LITTLE_TIP)
#: Names of the 20 finger DOFs ``joint_angle_deg`` averages over, in pose order (6..25).
ANGLE_DOFS = tuple(f"{f.name.lower()}_{d.name.lower()}" for f in Finger for d in FingerDof)

#: Hands of another size than the database's model: (clip suffix, length over the model's).
HAND_SIZES = (("hand90", 0.9), ("hand110", 1.1))
#: The motion the hand-size clips play (same seed as the model-size clip of that motion).
HAND_SIZE_MOTION = "medley"

#: Issue 19's goals, mm or degrees, IK + smoothing.
GOAL_EVERY_CLIP_MM = 10.0
GOAL_MEDLEY_MM = 8.0
GOAL_STB_MM = 10.0
GOAL_FINGERTIP_MM = 10.0
GOAL_JOINT_ANGLE_DEG = 8.0
GOAL_DEPTH_OFF_SIZE_MM = 15.0
GOAL_VARIANT = "ik_smooth"
#: The variant that adds the label refinement (``evaluate.VARIANTS``), judged against the same goals.
REFINED_VARIANT = "refined"


def root_relative(keypoints: np.ndarray) -> np.ndarray:
    """(..., 21, 3) keypoints minus their own wrist (keypoint 0), same units."""
    return keypoints - keypoints[..., :1, :]


def per_joint_errors(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(F, 21) root-relative Euclidean error of each keypoint, mm, for (F, 21, 3) mm keypoints."""
    return np.linalg.norm(root_relative(pred) - root_relative(true), axis=-1)


def fingertip_errors(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(F, 5) root-relative fingertip errors, mm (thumb, index, middle, ring, little)."""
    return per_joint_errors(pred, true)[:, list(FINGERTIPS)]


def joint_angle_errors(pred_poses: np.ndarray, true_poses: np.ndarray) -> np.ndarray:
    """(F, 20) absolute differences, degrees, of the finger DOFs (``ANGLE_DOFS``) of (F, 26) poses (radians).

    Differences are wrapped to [-180, 180) degrees, so a full turn counts as none (no joint
    limit comes near it, but a pose from elsewhere may carry one).
    """
    d = np.asarray(pred_poses)[..., FINGER_SLICE] - np.asarray(true_poses)[..., FINGER_SLICE]
    d = (d + np.pi) % (2 * np.pi) - np.pi
    return np.rad2deg(np.abs(d))


def accuracy_metrics(found: np.ndarray, keypoints: np.ndarray, poses: np.ndarray | None,
                     true_keypoints: np.ndarray, true_poses: np.ndarray) -> dict:
    """``fingertip_mm``, ``joint_angle_deg`` and ``per_joint_mm`` of one run (module docstring).

    found: (T,) bool.  keypoints: (T, 21, 3) mm, camera frame.  poses: (T, 26) (None: no
    joint-angle error).  true_*: the clip's truth, same layout; only the first
    min(T, T_true) frames count.  Values are NaN (None in the JSON) without a found frame.
    """
    n = min(len(found), len(true_keypoints))
    f = np.asarray(found[:n], bool)
    nan = float("nan")
    if not f.any():
        return {"fingertip_mm": nan, "joint_angle_deg": nan, "per_joint_mm": [nan] * len(Keypoint)}
    joints = per_joint_errors(keypoints[:n][f], true_keypoints[:n][f])
    out = {"fingertip_mm": float(joints[:, list(FINGERTIPS)].mean()),
           "per_joint_mm": [float(x) for x in joints.mean(axis=0)]}
    out["joint_angle_deg"] = nan if poses is None else float(joint_angle_errors(poses[:n][f], true_poses[:n][f]).mean())
    return out


def per_letter_errors(found: np.ndarray, keypoints: np.ndarray, true_keypoints: np.ndarray,
                      letters: list[str | None]) -> dict[str, float]:
    """{letter: root-relative MPJPE (mm) over its held, found frames} (NaN where there is none).

    letters: (T,) the letter held at each frame, None in transitions
    (``alphabet_letter_frames``).
    """
    n = min(len(found), len(true_keypoints), len(letters))
    err = np.full(n, np.nan)
    f = np.asarray(found[:n], bool)
    if f.any():
        err[f] = per_joint_errors(keypoints[:n][f], true_keypoints[:n][f]).mean(axis=1)
    out: dict[str, float] = {}
    for letter in sorted({x for x in letters if x is not None}):
        sel = np.array([letters[i] == letter for i in range(n)], bool) & f
        out[letter] = float(err[sel].mean()) if sel.any() else float("nan")
    return out


#: Share of each letter's slot the ``alphabet`` motion holds the letter (``motions.make_motion``
#: passes hold=0.6 to ``key_pose_sequence``; tests check the frames against the motion itself).
ALPHABET_HOLD = 0.6


def alphabet_letter_frames(n: int) -> list[str | None]:
    """(n,) the letter the ``alphabet`` motion of n frames holds at each frame, None in transitions.

    The motion visits the letters in alphabetical order, one slot of n/26 frames each, holding
    the letter for ``ALPHABET_HOLD`` of the slot, then blending into the next (the last letter
    has no next one and is held throughout its slot).
    """
    from colorglove.pipeline.authoring.pose_library import ASL_LETTERS

    letters = sorted(ASL_LETTERS)
    u = np.arange(n) / n * len(letters)
    i = np.minimum(u.astype(int), len(letters) - 1)
    # At frac == hold the smoothstep is still 0 (held); 1e-9 absorbs the rounding of u.
    held = ((u - i) <= ALPHABET_HOLD + 1e-9) | (i == len(letters) - 1)
    return [letters[k] if h else None for k, h in zip(i, held, strict=True)]


def write_scaled_glove(glove_path: Path | str, scale: float, out: Path | str) -> Path:
    """Write ``out`` (a glove.h5): the glove artifact ``glove_path`` on a hand ``scale`` times as long.

    Mesh, skeleton and patch distances are scaled about the wrist (the hand frame's origin), as
    ``Glove.scaled`` does; colours, patches and weights are unchanged.  The content hash depends
    only on the source's content and the scale, so writing it again leaves clips made from it current.
    """
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.errors import InputError

    if not (np.isfinite(scale) and 0.5 <= scale <= 2.0):
        raise InputError(f"hand scale must be 0.5..2 times the glove's, got {scale!r}")
    with art.open_artifact(glove_path, "colorglove.glove") as a:
        data = {k: a[k] for k in a.file}
        config = a.config
        attrs = {k: a.attrs[k] for k in ("glove", "color_tries") if k in a.attrs}
    s = float(scale)
    data["mesh"]["rest_vertices"] = (data["mesh"]["rest_vertices"] * s).astype(np.float32)
    data["skeleton"]["rest_keypoints"] = data["skeleton"]["rest_keypoints"] * s
    data["patch_distance_mm"] = (data["patch_distance_mm"] * s).astype(data["patch_distance_mm"].dtype)
    return art.write_artifact(out, "colorglove.glove", config=config, datasets=data, attrs=attrs,
                              depends={"scaled_from": art.read_content_hash(glove_path), "hand_scale": s})


def model_hand_length(glove) -> float:
    """The database model's hand length, mm: wrist to middle fingertip at rest (what
    ``Tracker.set_hand_length`` measures against)."""
    kp = glove.rest_keypoints
    return float(np.linalg.norm(kp[Keypoint.MIDDLE_TIP] - kp[Keypoint.WRIST]))


# --------------------------------------------------------------------------- STB real motion


def stb_real_motion(fitted_poses: np.ndarray, n: int | None = None) -> np.ndarray:
    """(T, 26) poses replaying STB's fitted motion with its true global part.

    fitted_poses: (T, 26) from ``fit_keypoints.run`` (the STB camera's frame, x mirrored for
    the left hand, mm).  The STB camera is taken as our webcam: its depth range (about 660-700
    mm at the palm) sits inside our capture volume and the palm stays in view, so translation and
    rotation are replayed unchanged; only the first ``n`` frames are kept (the STB sequence is
    taken to run at our frame rate).  The glove's own skeleton is longer than the signer's (the
    fit calibrates bones; replay uses the glove's), so the fingers reach further from the same
    wrist.  Finger angles are clipped to the joint limits (the fit keeps them inside already).
    """
    from colorglove.runtime.hand import clip_to_limits

    q = np.array(fitted_poses[:n] if n else fitted_poses, dtype=np.float64)
    # Re-normalise the rotation vectors (an h5 round trip may leave them at a 2*pi alias).
    q[:, 3:6] = matrix_to_rotvec(rotvec_to_matrix(q[:, 3:6]))
    return clip_to_limits(q)


# --------------------------------------------------------------------------- goals


def _worst(tracking: dict, clips: list[str], metric: str, variant: str) -> tuple[str | None, float | None]:
    vals = [(c, ((tracking.get(c) or {}).get(variant) or {}).get(metric)) for c in clips]
    vals = [(c, v) for c, v in vals if v is not None and np.isfinite(v)]
    if not vals:
        return None, None
    return max(vals, key=lambda cv: cv[1])


def standard_clips(tracking: dict) -> list[str]:
    """The clips "every clip" goals judge: all tracked clips but the hand-size ones."""
    size_names = {f"{HAND_SIZE_MOTION}-{s}" for s, _ in HAND_SIZES}
    size_names |= {f"{n}-told" for n in size_names}
    return [k for k, v in tracking.items() if isinstance(v, dict) and k not in size_names]


def goals(tracking: dict, variant: str = GOAL_VARIANT) -> list[dict]:
    """Issue 19's goals beside the figures ``variant`` measured (default IK + smoothing): a list of
    rows {goal, target, measured, clip, met}; ``met`` is None when the figure was not measured."""
    rows = []

    def row(goal: str, target: float, clip: str | None, value: float | None) -> None:
        ok = None if value is None else bool(value < target)
        rows.append({"goal": goal, "target": target, "clip": clip, "measured": value, "met": ok})

    def worst(clips: list[str], metric: str) -> tuple[str | None, float | None]:
        return _worst(tracking, clips, metric, variant)

    every = standard_clips(tracking)
    row("every clip: root-relative MPJPE < 10 mm (worst clip)", GOAL_EVERY_CLIP_MM, *worst(every, "mpjpe_mm"))
    row("medley: MPJPE < 8 mm", GOAL_MEDLEY_MM, *worst(["medley"], "mpjpe_mm"))
    for clip in ("stb-real", "stb-real-cluttered"):
        row(f"STB real motion ({clip}): MPJPE < 10 mm", GOAL_STB_MM, *worst([clip], "mpjpe_mm"))
    row("fingertip error < 10 mm (worst clip)", GOAL_FINGERTIP_MM, *worst(every, "fingertip_mm"))
    row("fingertip error < 10 mm (medley)", GOAL_FINGERTIP_MM, *worst(["medley"], "fingertip_mm"))
    row("joint angles < 8 deg (worst clip)", GOAL_JOINT_ANGLE_DEG, *worst(every, "joint_angle_deg"))
    row("joint angles < 8 deg (medley)", GOAL_JOINT_ANGLE_DEG, *worst(["medley"], "joint_angle_deg"))
    for suffix, scale in HAND_SIZES:
        for told in ("", "-told"):
            clip = f"{HAND_SIZE_MOTION}-{suffix}{told}"
            how = "size told" if told else "size not told"
            row(f"hand {scale:.0%} of the model, {how}: depth error < 15 mm", GOAL_DEPTH_OFF_SIZE_MM,
                *worst([clip], "depth_mm"))
    return rows


# --------------------------------------------------------------------------- report


def refinement_summary(tracking: dict) -> dict:
    """The label refinement's lever over the standard clips: mean MPJPE, fingertip and depth error of
    IK + smoothing and of the refined variant over the clips both measured, and the refinement's
    median ms per frame (the median of the clips' medians); empty before any refined run."""
    clips = [c for c in standard_clips(tracking)
             if (tracking[c].get(REFINED_VARIANT) or {}).get("mpjpe_mm") is not None
             and (tracking[c].get(GOAL_VARIANT) or {}).get("mpjpe_mm") is not None]
    if not clips:
        return {}

    def mean(variant: str, metric: str) -> float | None:
        vals = [tracking[c][variant].get(metric) for c in clips]
        vals = [v for v in vals if v is not None and np.isfinite(v)]
        return float(np.mean(vals)) if vals else None

    refine_ms = [tracking[c][REFINED_VARIANT].get("refine_ms") for c in clips]
    refine_ms = [v for v in refine_ms if v is not None]
    out = {"clips": clips, "refine_ms_median": float(np.median(refine_ms)) if refine_ms else None}
    for metric in ("mpjpe_mm", "fingertip_mm", "joint_angle_deg", "depth_mm"):
        out[metric] = {GOAL_VARIANT: mean(GOAL_VARIANT, metric), REFINED_VARIANT: mean(REFINED_VARIANT, metric)}
    better = [c for c in clips if tracking[c][REFINED_VARIANT]["mpjpe_mm"] < tracking[c][GOAL_VARIANT]["mpjpe_mm"]]
    out["clips_mpjpe_lower"] = better
    return out


def per_joint_figure(tracking: dict, path: Path) -> Path | None:
    """One bar per keypoint: root-relative error (mm), IK + smoothing, mean over the standard clips
    (each clip weighted alike), with the spread over clips as whiskers; None without data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [tracking[c][GOAL_VARIANT].get("per_joint_mm") for c in standard_clips(tracking)]
    rows = [np.array([np.nan if x is None else x for x in r], float) for r in rows if r]
    rows = [r for r in rows if np.isfinite(r).any()]
    if not rows:
        return None
    a = np.stack(rows)
    mean = np.nanmean(a, axis=0)
    lo, hi = np.nanmin(a, axis=0), np.nanmax(a, axis=0)
    names = [k.name.lower().replace("_", " ") for k in Keypoint]
    fig, ax = plt.subplots(figsize=(11, 3.8))
    x = np.arange(len(names))
    colours = ["tab:orange" if k in FINGERTIPS else "tab:green" for k in Keypoint]
    ax.bar(x, mean, 0.7, color=colours, yerr=[mean - lo, hi - mean], capsize=2, ecolor="0.4")
    ax.axhline(GOAL_FINGERTIP_MM, color="r", ls=":", lw=1, label=f"fingertip goal ({GOAL_FINGERTIP_MM:.0f} mm)")
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("root-relative error (mm)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Per-keypoint error, IK + smoothing, mean over {len(rows)} clips (whiskers: best and worst "
                 "clip; orange: fingertips)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _f(x, fmt: str = ".1f") -> str:
    return "n/a" if x is None else format(x, fmt)


def markdown(r: dict) -> list[str]:
    """The report's accuracy part: the goals table, the new metrics per clip, per-letter errors."""
    tr = r.get("tracking") or {}
    acc = r.get("accuracy") or {}
    L = ["## Accuracy goals (issue 19)", "",
         "IK + smoothing.  MPJPE and fingertip error are root-relative (keypoints minus the wrist); joint "
         "angles: mean absolute error of the 20 finger DOFs, degrees; depth: the wrist's |z| error.  "
         "Hand-size clips replay the medley on a glove scaled about the wrist; *told* tracks after "
         "`Tracker.with_hand_length` with the true length.  *Refined*: the same clips with the label "
         "refinement on (`track.label_refine_rounds` = 2; off by default).", "",
         "| goal | target | measured | clip | met | refined | clip | met |", "|---|---|---|---|---|---|---|---|"]

    def met(g: dict) -> str:
        return "not measured" if g.get("met") is None else ("met" if g["met"] else "**not met**")

    refined = acc.get("goals_refined") or []
    for i, g in enumerate(acc.get("goals") or []):
        h = refined[i] if i < len(refined) else {"met": None}
        L.append(f"| {g['goal']} | < {g['target']:g} | {_f(g.get('measured'))} | {g.get('clip') or '-'} | {met(g)} "
                 f"| {_f(h.get('measured'))} | {h.get('clip') or '-'} | {met(h)} |")
    L += ["", "| clip | variant | MPJPE (mm) | fingertip (mm) | joint angles (deg) | depth (mm) | found |",
          "|---|---|---|---|---|---|---|"]
    for name, res in tr.items():
        if not isinstance(res, dict):
            continue
        for v in [v for v in ("nn", "ik", "ik_smooth", REFINED_VARIANT) if v in res]:
            x = res[v]
            L.append(f"| {name} | {v} | {_f(x.get('mpjpe_mm'))} | {_f(x.get('fingertip_mm'))} | "
                     f"{_f(x.get('joint_angle_deg'))} | {_f(x.get('depth_mm'))} | {_f(x.get('found_rate'), '.2f')} |")
    s = acc.get("refinement") or {}
    if s:
        L += ["", f"Label refinement over {len(s['clips'])} clips (mean; IK + smoothing -> refined): "
              + "; ".join(f"{label} {_f(s[m][GOAL_VARIANT])} -> {_f(s[m][REFINED_VARIANT])}"
                          for m, label in (("mpjpe_mm", "MPJPE (mm)"), ("fingertip_mm", "fingertip (mm)"),
                                           ("joint_angle_deg", "joint angles (deg)"), ("depth_mm", "depth (mm)")))
              + f"; MPJPE lower on {len(s['clips_mpjpe_lower'])} of {len(s['clips'])} clips; the refinement "
              f"costs {_f(s.get('refine_ms_median'), '.2f')} ms per frame (median)."]
    letters = ((tr.get("alphabet") or {}).get(GOAL_VARIANT) or {}).get("per_letter_mm") or {}
    if letters:
        L += ["", "Alphabet clip, MPJPE per held letter (mm, IK + smoothing; n/a: not held in a found frame):", "",
              "| " + " | ".join(letters) + " |", "|" + "---|" * len(letters),
              "| " + " | ".join(_f(v) for v in letters.values()) + " |"]
    for note in ("stb_real", "hand_sizes"):
        if (r.get("notes") or {}).get(note):
            L += ["", f"{note}: {r['notes'][note]}"]
    L += ["", "![per-keypoint error](tracking_per_joint.png)", ""]
    return L
