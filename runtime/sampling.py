"""Greedy farthest-point sampling: the one implementation behind every low-dispersion pick.

The database's finger configurations (Euclidean over finger-vertex positions),
its orientations (rotation angle), the glove's patch seeds (surface distance
over the triangle graph) and the pose distance's vertex subset (Euclidean over
rest vertices) are all chosen by this loop; each caller only says how far every
point is from one point.  The loop is exact, not approximate: at every step it
adds the point whose distance to the chosen set is largest, ties to the lowest
index (``np.argmax``), so a result depends only on the distances given.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from colorglove.runtime.errors import InputError


def farthest_point_sampling(
    distances_from: Callable[[int], np.ndarray],
    n: int,
    k: int,
    *,
    first: int = 0,
    seeds: Sequence[int] = (),
    progress: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pick ``k`` of ``n`` points, each the farthest from those picked before it.

    distances_from: ``i -> (n,)`` distances (any monotone measure: squared
        distances work and are cheaper) from point ``i`` to every point; ``inf``
        marks a point unreachable from ``i`` (a disconnected surface patch), which
        is never picked while a reachable one is left.
    first: the first pick when there are no ``seeds``.
    seeds: indices picked first, in this order (the anchors); the greedy picks
        continue from them.
    progress: a tqdm description to show a progress bar under, or None.

    Returns ``(chosen (k,) int64, dispersion (k,) float64)``: ``dispersion[l]``
    is the largest distance (in the units of ``distances_from``) from any point to
    the first ``l + 1`` picks, the covering radius after step ``l``; it never
    increases.
    """
    if not 1 <= k <= n:
        raise InputError(f"k must be in [1, {n}], got {k}")
    seeds = [int(i) for i in seeds][:k]
    if any(not 0 <= i < n for i in seeds) or len(set(seeds)) != len(seeds):
        raise InputError(f"seeds must be distinct indices in [0, {n}), got {seeds}")
    chosen = np.empty(k, dtype=np.int64)
    dispersion = np.empty(k, dtype=np.float64)
    nearest = np.full(n, np.inf, dtype=np.float64)  # distance of every point to the chosen set
    nxt = seeds[0] if seeds else int(first)
    steps: Sequence[int] = range(k)
    if progress:
        from colorglove.runtime.progress import progress as progress_bar

        steps = progress_bar(steps, desc=progress, unit="pick", leave=False)
    for step in steps:
        if step < len(seeds):
            nxt = seeds[step]
        chosen[step] = nxt
        np.minimum(nearest, distances_from(nxt), out=nearest)
        # A chosen point is at distance 0 from the set even where rounding says
        # otherwise (|q . q| a hair below 1, a squared distance expanded as
        # |a|^2 + |b|^2 - 2 a.b), so it is never picked twice.
        nearest[nxt] = 0.0
        nxt = int(np.argmax(nearest))
        if np.isinf(nearest[nxt]):  # points unreachable from every pick so far: pick among the rest
            nxt = int(np.argmax(np.where(np.isfinite(nearest), nearest, -1.0)))
        dispersion[step] = nearest[nxt]
    return chosen, dispersion
