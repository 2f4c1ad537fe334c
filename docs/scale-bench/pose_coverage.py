"""The pose half of Figure 8 from database_poses.h5 alone (no render needed), as the bench computes it.

    python docs/scale-bench/pose_coverage.py OUT.json NAME=ARTIFACTS [NAME=ARTIFACTS ...]

The held-out poses of the default configuration (``heldout_poses``, the full bench's 500), nested
random subsets of each database (``coverage_sizes``, the permutation seeded as the coverage and
scale sections seed it), ``coverage.pose_nn`` (RMS over ``POSE_VERTICES`` vertices, orientation included): the
numbers of the bench's ``coverage`` (and ``scale.<N>.coverage``) pose columns, before a large build
has rendered.
"""

from __future__ import annotations

import json
import sys
import time

import h5py
import numpy as np

from colorglove.pipeline.bench.context import BenchSizes
from colorglove.pipeline.bench.coverage import coverage_sizes, pose_nn
from colorglove.pipeline.bench.inputs import heldout_poses
from colorglove.runtime.config import resolve, seed_for
from colorglove.runtime.glove import Glove


def pose_rows(cfg, folder: str) -> list[dict]:
    sizes_cfg = BenchSizes.for_run(cfg, False)
    glove = Glove.load(f"{folder}/glove.h5")
    with h5py.File(f"{folder}/database_poses.h5", "r") as f:
        poses = f["poses"][:].astype(np.float64)
    sizes = coverage_sizes(len(poses), sizes_cfg.n_coverage_sizes)
    perm = np.random.default_rng(seed_for(cfg, "bench:coverage")).permutation(len(poses))
    nn = pose_nn(glove, heldout_poses(cfg, glove, sizes_cfg.n_heldout), poses, sizes, perm)
    return [{"database_size": int(z), "pose_nn_mm": float(nn[:, j].mean()),
             "pose_nn_mm_p95": float(np.percentile(nn[:, j], 95))} for j, z in enumerate(sizes)]


def main() -> None:
    cfg = resolve("default")
    out = {}
    for arg in sys.argv[2:]:
        name, _, folder = arg.partition("=")
        t0 = time.perf_counter()
        out[name] = pose_rows(cfg, folder)
        print(name, f"{time.perf_counter() - t0:.0f} s", json.dumps(out[name]), flush=True)
    with open(sys.argv[1], "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
