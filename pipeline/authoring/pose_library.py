"""The natural hand-pose library: the finger configurations the database covers.

The paper recorded 18,000 finger configurations with a data glove: the sign
language alphabet, common gestures and random jiggling of the fingers
(Wang & Popovic 2009, section 4.2).  We have no data glove, so the modules
beside this one author them, one job each:

* ``fingers``: limits, the degrees-per-finger notation (``ang``), checks.
* ``letters``: ``ASL_LETTERS``, one canonical configuration per letter of the
  American Sign Language finger-spelling alphabet (right hand), with the
  intended palm orientation in ``ASL_ORIENTATION`` (several letters differ
  mainly by it).
* ``gestures``: ``GESTURES``, common gestures, grasps at several apertures, counting.
* ``jiggle``: ``variations`` (natural, coupled noise around one configuration)
  and ``jiggle_trajectories`` (smooth random finger motion with physiological
  coupling: DIP follows PIP, neighbours flex together, abduction narrows as
  the fingers flex).
* ``intersection``: ``self_intersects``, a cheap capsule test on the FK skeleton.
* ``sheets``: ``letter_sheet`` / ``gesture_sheet``, pictures to check the poses by eye.

This module is the collection (``collect``: the whole mix, filtered, labelled
by source) and re-exports the parts' public names, so ``pose_library.ASL_LETTERS``
and the like keep working.

A finger configuration is ``(20,)`` float64, radians: ``q[6:26]`` of the
26-vector of ``colorglove.runtime.hand`` (``FINGER_SLICE``), thumb first, four angles per
finger in ``FingerDof`` order.  Index ``4 * finger + dof`` into it.

Sign conventions (from ``colorglove.runtime.hand``): positive flexion curls towards the
palm (+z of the hand frame), positive abduction swings a finger towards the
thumb (+x).  So for a spread hand the index abducts positively and the ring
and little fingers negatively.  The thumb's slots are CMC flexion, CMC
abduction, MCP flexion and IP flexion; their axes are documented in
``colorglove.runtime.hand``: the thumb angles were checked against pictures of
``forward_kinematics`` (``letter_sheet``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from colorglove.pipeline.authoring.fingers import (
    FINGER_LOWER,
    FINGER_UPPER,
    PoseLibraryError,
    check_configs,
    check_rng,
    clip_fingers,
    finger_slot,
    within_limits,
)
from colorglove.pipeline.authoring.gestures import CYLINDER_DIAMETERS_MM, GESTURES, SPHERE_DIAMETERS_MM
from colorglove.pipeline.authoring.intersection import (
    CAPSULE_OVERLAP_FRACTION,
    CAPSULE_RADIUS_MM,
    PALM_PENETRATION_MM,
    intersection_margins,
    segment_distances,
    self_intersects,
)
from colorglove.pipeline.authoring.jiggle import (
    JIGGLE_FPS,
    JIGGLE_SECONDS,
    VARIATION_SIGMA_DEG,
    jiggle_trajectories,
    trajectory_boundaries,
    variations,
)
from colorglove.pipeline.authoring.letters import (
    ASL_LETTERS,
    ASL_ORIENTATION,
    MOTION_LETTERS,
    PALM_FACING_CAMERA,
    PALM_FACING_CAMERA_ROTVEC,
    asl_global_rotation,
)
from colorglove.pipeline.authoring.sheets import gesture_sheet, letter_sheet
from colorglove.runtime.hand import (
    N_FINGER_DOF,
)

#: Fraction of ``collect``'s ``n_total`` per generated source (documented choice):
#: letters dominate the paper's list; the jiggle covers what no author thought of;
#: transitions (random blends of two library poses) fill the space between letters
#: and gestures that finger-spelling and gesturing pass through.
COLLECT_FRACTIONS = {"asl": 0.30, "gesture": 0.25, "jiggle": 0.40, "transition": 0.05}
#: Real frames out of limits by less than this are clipped, beyond it rejected, radians.
REAL_LIMIT_TOLERANCE = math.radians(2.0)

REJECT_NON_FINITE = "non_finite"
REJECT_OUT_OF_LIMITS = "out_of_limits"
REJECT_SELF_INTERSECTION = "self_intersection"
REJECT_REASONS = (REJECT_NON_FINITE, REJECT_OUT_OF_LIMITS, REJECT_SELF_INTERSECTION)




@dataclass(frozen=True)
class PoseCollection:
    """The natural finger configurations the database is sampled from.

    finger_configs: (M, 20) float32, radians.  source: (M,) str, one label per
    row: ``"asl:A"``, ``"gesture:fist"``, ``"jiggle"``, ``"transition"``,
    ``"real:<name>"``.  rejected: poses dropped, per reason
    (``REJECT_REASONS``); rejected_by_source: the same per source kind
    (the label before the colon).
    """

    finger_configs: np.ndarray
    source: np.ndarray
    rejected: dict[str, int]
    rejected_by_source: dict[str, int] = field(default_factory=dict)

    def composition(self) -> dict[str, int]:
        """Number of rows per source kind (``asl``, ``gesture``, ``jiggle``, ...)."""
        kinds = np.array([s.split(":", 1)[0] for s in self.source.tolist()])
        names, counts = np.unique(kinds, return_counts=True)
        return {str(k): int(c) for k, c in zip(names, counts, strict=True)}


class _Filter:
    """Drops bad poses and counts why."""

    def __init__(self, skeleton: object) -> None:
        self.skeleton = skeleton
        self.rejected = {r: 0 for r in REJECT_REASONS}
        self.by_source: dict[str, int] = {}

    def __call__(self, configs: np.ndarray, kind: str, *, tolerance: float = 1e-9) -> np.ndarray:
        configs = np.asarray(configs, dtype=np.float64).reshape(-1, N_FINGER_DOF)
        finite = np.all(np.isfinite(configs), axis=1)
        inside = np.zeros(len(configs), dtype=bool)
        inside[finite] = within_limits(configs[finite], tolerance=tolerance)
        ok = finite & inside
        good = clip_fingers(configs[ok])  # within tolerance: clip the last bit
        hits = self_intersects(good, self.skeleton) if len(good) else np.zeros(0, dtype=bool)
        n_bad = {
            REJECT_NON_FINITE: int((~finite).sum()),
            REJECT_OUT_OF_LIMITS: int((finite & ~inside).sum()),
            REJECT_SELF_INTERSECTION: int(hits.sum()),
        }
        for reason, count in n_bad.items():
            self.rejected[reason] += count
        self.by_source[kind] = self.by_source.get(kind, 0) + sum(n_bad.values())
        return good[~hits]

    def fill(self, generate: Callable[[int], np.ndarray], n: int, kind: str, *, max_rounds: int = 30) -> np.ndarray:
        """Generate until ``n`` poses pass, oversampling by the acceptance rate seen so far."""
        parts: list[np.ndarray] = []
        have = tried = 0
        for _ in range(max_rounds):
            if have >= n:
                break
            need = n - have
            rate = max(have / tried, 0.05) if tried else 0.8
            m = int(math.ceil(1.1 * need / rate)) + 2
            kept = self(generate(m), kind)
            tried += m
            parts.append(kept)
            have += len(kept)
        got = np.concatenate(parts, axis=0) if parts else np.zeros((0, N_FINGER_DOF))
        return got[:n]


def _split(total: int, n_parts: int) -> list[int]:
    base = [total // n_parts] * n_parts
    for i in range(total % n_parts):
        base[i] += 1
    return base


def collect(
    rng: np.random.Generator,
    *,
    n_total: int = 18000,
    extra_sequences: Mapping[str, np.ndarray] | None = None,
    skeleton: object | None = None,
    sigma_deg: float = VARIATION_SIGMA_DEG,
) -> PoseCollection:
    """The collection of natural finger configurations (the paper's 18,000).

    ``n_total`` generated poses split by ``COLLECT_FRACTIONS``: ASL letters
    (each canonical pose plus its ``variations``), gestures (likewise),
    ``jiggle_trajectories``, and transitions (a random blend of two library
    poses).  Then every frame of each ``extra_sequences[name]`` ((T, 20)
    radians, e.g. a fitted real sequence), labelled ``"real:<name>"``.  Poses
    that are not finite, out of limits (real frames: by more than
    ``REAL_LIMIT_TOLERANCE``; within it they are clipped) or self-intersecting
    on ``skeleton`` (default ``default_skeleton(1.0)``) are dropped and
    counted; generated sources are topped up so at least ``n_total`` remain.
    Deterministic for a given ``rng`` state.
    """
    check_rng(rng)
    if int(n_total) != n_total or n_total < 0:
        raise PoseLibraryError(f"n_total must be a non-negative integer, got {n_total!r}")
    n_total = int(n_total)
    if skeleton is None:
        from colorglove.runtime.hand import default_skeleton

        skeleton = default_skeleton(1.0)
    extra = dict(extra_sequences or {})
    for name, seq in extra.items():
        shape = np.shape(seq)
        if len(shape) != 2 or shape[1] != N_FINGER_DOF:
            raise PoseLibraryError(f"extra_sequences[{name!r}] must be (T, {N_FINGER_DOF}) radians, got shape {shape}")

    filt = _Filter(skeleton)
    configs: list[np.ndarray] = []
    labels: list[np.ndarray] = []

    def add(rows: np.ndarray, label: str) -> None:
        configs.append(rows)
        labels.append(np.full(len(rows), label, dtype=object))

    n_asl = int(round(COLLECT_FRACTIONS["asl"] * n_total))
    n_gesture = int(round(COLLECT_FRACTIONS["gesture"] * n_total))
    n_jiggle = int(round(COLLECT_FRACTIONS["jiggle"] * n_total))
    n_transition = max(0, n_total - n_asl - n_gesture - n_jiggle)

    for kind, table, n_kind in (("asl", ASL_LETTERS, n_asl), ("gesture", GESTURES, n_gesture)):
        for (name, base), n_one in zip(table.items(), _split(n_kind, len(table)), strict=True):
            if n_one == 0:
                continue
            canonical = filt(base[None, :], kind)
            rest = filt.fill(lambda m, b=base: variations(b, m, rng, sigma_deg=sigma_deg), n_one - len(canonical), kind)
            add(np.concatenate([canonical, rest], axis=0), f"{kind}:{name}")

    add(filt.fill(lambda m: jiggle_trajectories(m, rng), n_jiggle, "jiggle"), "jiggle")

    library = np.stack([*ASL_LETTERS.values(), *GESTURES.values()])

    def blends(m: int) -> np.ndarray:
        i = rng.integers(0, len(library), size=m)
        j = rng.integers(0, len(library), size=m)
        w = rng.uniform(0.0, 1.0, size=(m, 1))
        return (1.0 - w) * library[i] + w * library[j]

    add(filt.fill(blends, n_transition, "transition"), "transition")

    for name, seq in extra.items():
        add(filt(np.asarray(seq, dtype=np.float64), "real", tolerance=REAL_LIMIT_TOLERANCE), f"real:{name}")

    all_configs = np.concatenate(configs, axis=0).astype(np.float32) if configs else np.zeros((0, N_FINGER_DOF), np.float32)
    all_labels = np.concatenate(labels).astype(str) if labels else np.zeros(0, dtype=str)
    return PoseCollection(
        finger_configs=all_configs,
        source=all_labels,
        rejected=dict(filt.rejected),
        rejected_by_source=dict(filt.by_source),
    )


# The parts' public names are re-exported (``__all__``): callers import the library as one module.
__all__ = [
    "ASL_LETTERS", "ASL_ORIENTATION", "CAPSULE_OVERLAP_FRACTION", "CAPSULE_RADIUS_MM", "COLLECT_FRACTIONS",
    "CYLINDER_DIAMETERS_MM", "FINGER_LOWER", "FINGER_UPPER", "GESTURES", "JIGGLE_FPS", "JIGGLE_SECONDS",
    "MOTION_LETTERS", "PALM_FACING_CAMERA", "PALM_FACING_CAMERA_ROTVEC", "PALM_PENETRATION_MM",
    "REAL_LIMIT_TOLERANCE", "REJECT_NON_FINITE", "REJECT_OUT_OF_LIMITS", "REJECT_REASONS",
    "REJECT_SELF_INTERSECTION", "SPHERE_DIAMETERS_MM", "VARIATION_SIGMA_DEG", "PoseCollection", "PoseLibraryError",
    "asl_global_rotation", "check_configs", "clip_fingers", "collect", "finger_slot", "gesture_sheet",
    "intersection_margins", "jiggle_trajectories", "letter_sheet", "segment_distances", "self_intersects",
    "trajectory_boundaries", "variations", "within_limits",
]
