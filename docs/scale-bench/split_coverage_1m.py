"""Figure 8 from sample-poses alone: held-out pose coverage of (configurations x orientations) splits.

The measurement behind configs/large.toml's split (docs/scale.md).  It is
``colorglove.pipeline.stages.sample_poses.split_coverage`` with the nearest-pose search done in
chunks (a million posed entries at 100 vertices would be 1.2 GB at once) and the orientation
candidates scaled with the number drawn (20x, as the ``sample-poses`` stage draws them).  No rendering.

Usage: python split_coverage_1m.py ARTIFACTS OUT.json N:KxO [N:KxO ...] [--seed S]
  ARTIFACTS: a built folder (glove.h5, pose_collection.h5), e.g. the 100k one.
"""
import argparse
import json
import time

import numpy as np

from colorglove.pipeline.geometry.database_rotations import matrix_to_rotvec, quat_to_matrix
from colorglove.pipeline.stages.sample_poses import (
    combine,
    farthest_point_selection,
    finger_vertices_flat,
    orientation_candidates,
    palm_centre,
    posed_vertices_centred,
    quaternion_fps,
)
from colorglove.runtime import artifacts as art
from colorglove.runtime.glove import Glove
from colorglove.runtime.hand import select_vertex_subset

ap = argparse.ArgumentParser()
ap.add_argument("artifacts")
ap.add_argument("out")
ap.add_argument("splits", nargs="+")
ap.add_argument("--seed", type=int, default=20)
ap.add_argument("--held-out", type=int, default=500)
a = ap.parse_args()
splits = []
for s in a.splits:
    n, ko = s.split(":")
    k, o = ko.split("x")
    splits.append((int(n), int(k), int(o)))
glove = Glove.load(f"{a.artifacts}/glove.h5")
with art.open_artifact(f"{a.artifacts}/pose_collection.h5", "colorglove.pose_collection") as f:
    configs = f["finger_configs"].astype(np.float64)
rng = np.random.default_rng(a.seed)
held = rng.choice(len(configs), size=a.held_out, replace=False)
rest = np.setdiff1d(np.arange(len(configs)), held)
vsub = select_vertex_subset(glove.rest_vertices, 100)
t0 = time.perf_counter()
flat = finger_vertices_flat(configs[rest], glove, select_vertex_subset(glove.rest_vertices, 300))
order, disp = farthest_point_selection(flat, max(k for _, k, _ in splits))
print(f"fps of {len(order)} configurations in {time.perf_counter() - t0:.0f} s", flush=True)
q_held = np.zeros((a.held_out, 26))
q_held[:, 6:] = configs[held]
q_held[:, 3:6] = matrix_to_rotvec(quat_to_matrix(orientation_candidates(a.held_out, rng)))
held_v = posed_vertices_centred(q_held, glove, vsub).astype(np.float64)
hv2 = (held_v * held_v).sum(1)
flat_held = finger_vertices_flat(configs[held], glove, select_vertex_subset(glove.rest_vertices, 300))
pc = palm_centre(glove.rest_keypoints)
out = []
for n, k, o in splits:
    t0 = time.perf_counter()
    cands = orientation_candidates(max(20000, 20 * o), rng)
    o_idx, o_disp = quaternion_fps(cands, o)
    poses = combine(configs[rest][order[:k]], cands[o_idx], o_disp[-1] / 3.0, n, pc, 0.0, rng)
    best = np.full(a.held_out, np.inf)
    for s in range(0, n, 50000):
        d = posed_vertices_centred(poses[s : s + 50000], glove, vsub).astype(np.float64)
        d2 = hv2[:, None] + (d * d).sum(1)[None] - 2.0 * held_v @ d.T
        best = np.minimum(best, d2.min(axis=1))
    dist = np.sqrt(np.maximum(best, 0.0))
    fk = flat[order[:k]].astype(np.float64)
    fh = flat_held.astype(np.float64)
    f2 = (fh * fh).sum(1)[:, None] + (fk * fk).sum(1)[None] - 2.0 * fh @ fk.T
    fingers = np.sqrt(np.maximum(f2.min(axis=1), 0.0))
    row = {"database_size": n, "n_configs": k, "n_orientations": o, "mean_mm": float(dist.mean()),
           "p95_mm": float(np.percentile(dist, 95)), "orientation_dispersion_deg": float(np.rad2deg(o_disp[-1])),
           "fingers_mean_mm": float(fingers.mean()), "seconds": time.perf_counter() - t0}
    print(json.dumps(row), flush=True)
    out.append(row)
with open(a.out + ".partial", "w") as f:
    json.dump(out, f, indent=1)
import os  # noqa: E402

os.replace(a.out + ".partial", a.out)
