"""IK from several tilts of the blended pose, the best fit kept (issue 19, levers 1 and 4).

The blend's rotation is where the IK's errors on real motion start: on the STB clip replayed
with its true motion (100k database) the blend tilts the palm by a steady -15 / +9 degrees about
the hand's x / y axes and the IK, started there, keeps it (centroids barely see the tilt of a
palm that faces the camera); started from the true pose the same IK gives 7.9 mm instead of 21.8
(docs/accuracy-levers.md).  So the IK is started from a 3 x 3 grid of tilts of the blend, by
-d, 0, +d degrees about the hand-frame x and y axes through the palm centre (so the palm stays
where the crop put it), each with the Q prior centred on its own start, and the solution kept
is the one with the smallest

    RMS reprojection (px)  +  temporal_weight * angle(rotation, previous frame's rotation) / 10 degrees

(the second term only when the previous frame was tracked: the centroid residual alone picks
the wrong tilt often enough to lose on the random-trajectory ``stb`` clip; the previous frame's
rotation breaks those ties).  Each start runs ``start_iterations`` Gauss-Newton steps and only
the chosen one goes on to the full count: with all 10 the IK costs nine times the single solve;
with 3, 9 x 3 + 7 = 34 iterations, at some accuracy (docs/accuracy-levers.md).

The cheap search of 2026-12-15 (``from_fit``, ``track.tilt_from_fit``; the search itself stays off
until a full bench measures it on): the single solve from the
blend first (the fingers fitted once, as without the search), then the nine tilts of that fit,
``track.tilt_fit_iterations`` (1) Gauss-Newton iterations each, with the Q prior on the same tilt of the blend; the best by the
same score is kept.  19 iterations instead of 90, all of them in one compiled call
(``colorglove.runtime.ik_fast.solve_starts_fast``); at 100k no clip of eight is worse than
without the search (docs/accuracy-levers.md, "Making it cheap").
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from colorglove.runtime.hand import ROTATION, TRANSLATION, matrix_to_rotvec, rotvec_to_matrix
from colorglove.runtime.ik import IKResult
from colorglove.runtime.ik_fast import solve_from_fit_fast, solve_starts_fast, tilted_poses_fast

#: The grid's tilts in units of the step d, (tx, ty), in the order ``solve_tilts`` tries them (the
#: untilted blend first, so that it wins every tie).
GRID = tuple((tx, ty) for tx in (0.0, -1.0, 1.0) for ty in (0.0, -1.0, 1.0))


def tilted(pose: np.ndarray, palm_centre: np.ndarray, tilt_x_deg: float, tilt_y_deg: float) -> np.ndarray:
    """(26,) ``pose`` turned about the palm centre by ``tilt_x_deg`` about the hand-frame x axis, then
    ``tilt_y_deg`` about y (one rotation vector (x, y, 0) in the hand frame); fingers unchanged.

    pose: (26,) camera frame, mm and radians.  palm_centre: (3,) mm, hand frame.
    """
    q = np.array(pose, dtype=np.float64)
    R = rotvec_to_matrix(q[ROTATION])
    pc = np.asarray(palm_centre, dtype=np.float64)
    centre = q[TRANSLATION] + R @ pc
    R2 = R @ rotvec_to_matrix(np.deg2rad([tilt_x_deg, tilt_y_deg, 0.0]))
    q[ROTATION] = matrix_to_rotvec(R2)
    q[TRANSLATION] = centre - R2 @ pc
    return q


def rotation_angle_deg(rotvec_a: np.ndarray, rotvec_b: np.ndarray) -> float:
    """Angle, degrees, of the rotation between two axis-angle rotations (3,)."""
    R = rotvec_to_matrix(np.asarray(rotvec_a, np.float64)).T @ rotvec_to_matrix(np.asarray(rotvec_b, np.float64))
    return math.degrees(math.acos(min(1.0, max(-1.0, (float(np.trace(R)) - 1.0) / 2.0))))


def solve_tilts(
    solve: Callable[..., IKResult],
    pose_nn: np.ndarray,
    palm_centre: np.ndarray,
    *,
    tilt_deg: float,
    temporal_weight: float,
    q_previous: np.ndarray | None,
    start_iterations: int = 10,
    **solve_kwargs,
) -> IKResult:
    """The IK result of the best of nine starts (module docstring).

    solve: ``colorglove.runtime.ik_fast.solve_fast`` (or ``ik.solve``), called as
    ``solve(q0, q_prior=q0, q_previous=q_previous, **solve_kwargs)`` with ``solve_kwargs`` holding
    ``vertex_ids``, ``targets_px``, mesh, camera, priors and ``iterations`` (the total).  Every
    start runs ``start_iterations`` of them; the chosen one goes on for the rest.  pose_nn: (26,) the
    blend.  tilt_deg: the grid's step, degrees (> 0).  temporal_weight: px per 10 degrees of
    rotation from ``q_previous`` (0: the residual alone).  A start whose residual is NaN (no
    correspondence) never wins over one that has a residual; with no correspondences at all the
    untilted start is returned.
    """
    total = int(solve_kwargs.pop("iterations"))
    first = max(1, min(int(start_iterations), total)) if total > 0 else 0
    best, best_q0, best_score = None, None, math.inf
    for tx in (0.0, -tilt_deg, tilt_deg):
        for ty in (0.0, -tilt_deg, tilt_deg):
            q0 = pose_nn if tx == 0.0 and ty == 0.0 else tilted(pose_nn, palm_centre, tx, ty)
            res = solve(q0, q_prior=q0, q_previous=q_previous, iterations=first, **solve_kwargs)
            score = res.residual_px
            if q_previous is not None and temporal_weight > 0.0:
                score += temporal_weight * rotation_angle_deg(res.pose[ROTATION], q_previous[ROTATION]) / 10.0
            if best is None or score < best_score:  # NaN < x is False: the untilted start stays
                best, best_q0, best_score = res, q0, score
    # A Gauss-Newton step depends only on the current pose, so going on from the chosen start's
    # pose is the same as having run it for ``total`` iterations (when it had not converged yet).
    if total > first and best.iterations >= first:
        more = solve(best.pose, q_prior=best_q0, q_previous=q_previous, iterations=total - first, **solve_kwargs)
        best = IKResult(more.pose, more.residual_px, best.iterations + more.iterations)
    return best


def tilted_starts(pose: np.ndarray, palm_centre: np.ndarray, tilts_deg: np.ndarray) -> np.ndarray:
    """``tilted`` for several (tx, ty) at once, compiled (``ik_fast.tilted_poses_fast``; scipy's
    conversions cost more than a Gauss-Newton iteration here): (S, 26) from ``pose`` (26,) and
    ``tilts_deg`` (S, 2) degrees; a (0, 0) row is ``pose`` itself."""
    return tilted_poses_fast(pose, palm_centre, tilts_deg)


def solve_tilts_fast(
    pose_nn: np.ndarray,
    palm_centre: np.ndarray,
    *,
    tilt_deg: float,
    temporal_weight: float,
    q_previous: np.ndarray | None,
    start_iterations: int = 10,
    keep: int = 1,
    from_fit: bool = False,
    **solve_kwargs,
) -> IKResult:
    """``solve_tilts(solve_fast, ...)`` in one compiled call (``ik_fast.solve_starts_fast``): the same
    nine starts in the same order, the same choice; ``keep`` (>= 1) of the screened starts go on to
    the full count and the best of them is kept (1: exactly ``solve_tilts``).  The tracker's solver.

    from_fit: first the single solve from the blend (``iterations``, as without the search), then
    the nine tilts of that fit (the fit itself first), each with the Q prior on the same tilt of
    the blend, for ``start_iterations`` more; the best by the same score is kept (``keep`` unused).
    The fingers are fitted once instead of nine times, so a few iterations per tilt compare fits
    that have (nearly) converged.  solve_kwargs: ``vertex_ids``, ``targets_px``, mesh, camera,
    priors and ``iterations`` as for ``solve_tilts``.
    """
    grid = np.asarray(GRID) * tilt_deg
    common = dict(q_previous=q_previous, temporal_weight=temporal_weight)
    if not from_fit:
        blends = tilted_starts(pose_nn, palm_centre, grid)
        res, _ = solve_starts_fast(blends, start_iterations=start_iterations, keep=keep, **common, **solve_kwargs)
        return res
    kw = dict(solve_kwargs)
    return solve_from_fit_fast(pose_nn, palm_centre, grid, kw.pop("vertex_ids"), kw.pop("targets_px"),
                               tilt_iterations=int(start_iterations), **common, **kw)
