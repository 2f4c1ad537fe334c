"""Section 2 of the bench, coverage (Figure 8): held-out poses = finger configurations of a freshly
collected, differently seeded ``pose_library.collect`` (every source) at
uniformly random orientations of the database's range
(``sample_poses.orientation_candidates``), the palm centre where the
database puts it.  Database sizes: nested random subsets (prefixes of one
seeded permutation) of the built database, 4x apart; rebuilding
``sample-poses`` at smaller K would sample each size more evenly, so these
curves are an upper bound on what a smaller build would reach.  Pose
distance: RMS over ``POSE_VERTICES`` well-spread vertices of the full
skinned pose (orientation included) after subtracting the palm centre,
mm.  Image distance: the exact tiny-image distance against the stored DTs.
"""

from __future__ import annotations

import numpy as np

from colorglove.pipeline.bench.context import (
    COVERAGE_RATIO,
    POSE_VERTICES,
    Context,
)
from colorglove.pipeline.bench.inputs import (
    database_of,
    glove_of,
    heldout_of,
    pose_points,
)
from colorglove.runtime.config import seed_for


def coverage_sizes(n_database: int, n_sizes: int) -> list[int]:
    """Database sizes on a log scale (factor ``COVERAGE_RATIO`` apart) ending at the full database, each >= 10."""
    sizes = {max(10, int(round(n_database / COVERAGE_RATIO**k))) for k in range(n_sizes)}
    return sorted(s for s in sizes if s <= n_database)


def prefix_minima(d: np.ndarray, sizes: list[int]) -> np.ndarray:
    """(Q, len(sizes)): min over the first s columns of ``d (Q, N)`` for every size s."""
    run = np.minimum.accumulate(d, axis=1)
    return run[:, np.asarray(sizes) - 1]


def pose_nn(glove, held_poses: np.ndarray, poses: np.ndarray, sizes: list[int], perm: np.ndarray) -> np.ndarray:
    """(Q, len(sizes)): each held-out pose's distance (RMS over ``POSE_VERTICES`` vertices, palm centre
    subtracted, mm) to its nearest among the database's first ``size`` entries in ``perm`` order."""
    from colorglove.runtime.hand import select_vertex_subset

    vsub = select_vertex_subset(glove.rest_vertices, min(POSE_VERTICES, len(glove.rest_vertices)))
    qp = pose_points(held_poses, glove, vsub).astype(np.float64)
    best_sq = np.full((len(qp), len(sizes)), np.inf)
    chunk = 8192
    for s in range(0, len(perm), chunk):  # permuted order: column j of the permutation is "entry j of every prefix"
        idx = perm[s : s + chunk]
        dp = pose_points(poses[idx], glove, vsub).astype(np.float64)
        d2 = (qp * qp).sum(1)[:, None] + (dp * dp).sum(1)[None] - 2.0 * qp @ dp.T
        for j, size in enumerate(sizes):
            if size > s:
                best_sq[:, j] = np.minimum(best_sq[:, j], d2[:, : size - s].min(axis=1))
    return np.sqrt(np.maximum(best_sq, 0.0))


def coverage_rows(glove, held: dict, poses: np.ndarray, image_distances, sizes: list[int], perm: np.ndarray) -> list[dict]:
    """Figure 8's points: per size, the mean (and p95) pose and image distance of the held-out poses to
    their nearest neighbour among the database's first ``size`` entries in ``perm`` order.

    poses: (N, 26) the database's poses; image_distances(q) -> (N,) the exact tiny-image distances of
    the held-out render ``q`` to every entry, in ``perm`` order."""
    pose = pose_nn(glove, held["poses"], poses, sizes, perm)
    found = np.flatnonzero(held["found"])
    img_nn = np.empty((len(found), len(sizes)))
    for row, i in enumerate(found):
        img_nn[row] = prefix_minima(image_distances(held["tiny"][i])[None], sizes)[0]
    return [
        {"database_size": int(size), "pose_nn_mm": float(pose[:, j].mean()),
         "pose_nn_mm_p95": float(np.percentile(pose[:, j], 95)),
         "image_nn": float(img_nn[:, j].mean()) if len(found) else None,
         "image_nn_p95": float(np.percentile(img_nn[:, j], 95)) if len(found) else None}
        for j, size in enumerate(sizes)
    ]


def section_coverage(ctx: Context) -> None:
    """Figure 8: nearest-neighbour pose and image distance of held-out poses against database size."""
    from colorglove.runtime.distance import distances_to, squared_distance_transforms

    glove, db, held = glove_of(ctx), database_of(ctx), heldout_of(ctx)
    n = len(db["tiny"])
    sizes = coverage_sizes(n, ctx.sizes.n_coverage_sizes)
    perm = np.random.default_rng(seed_for(ctx.cfg, "bench:coverage")).permutation(n)
    ctx.report["coverage"] = coverage_rows(
        glove, held, db["poses"],
        lambda q: distances_to(q, squared_distance_transforms(q), db["tiny"], db["dts"], perm), sizes, perm)
    found, n_vertices = int(held["found"].sum()), min(POSE_VERTICES, len(glove.rest_vertices))
    ctx.report["notes"]["coverage"] = (
        f"{len(held['poses'])} held-out poses ({found} rendered with a crop); sizes are nested random subsets of "
        f"the built database; pose distance over {n_vertices} vertices, orientation included")
    from colorglove.pipeline.bench import plots as bench_plots

    ctx.plots.append(bench_plots.coverage(ctx.report["coverage"], ctx.out / "coverage.png"))
