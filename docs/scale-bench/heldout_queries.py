"""Held-out query tiny images for the scale measurements: the bench's held-out poses, rendered, with camera noise.

Usage: python heldout_queries.py ARTIFACTS OUT.npy [-c PRESET] [-n N]
The same queries the bench's ``scale`` section uses (``heldout_poses``, ``perturb_tiny``), seeded.
"""
import argparse

import numpy as np

from colorglove.pipeline.bench.inputs import heldout_poses
from colorglove.pipeline.bench.scale import camera_queries
from colorglove.pipeline.rendering.gl import FaceIdRenderer
from colorglove.pipeline.stages.render import RenderCamera, render_entry
from colorglove.runtime.config import resolve, seed_for
from colorglove.runtime.glove import Glove

ap = argparse.ArgumentParser()
ap.add_argument("artifacts")
ap.add_argument("out")
ap.add_argument("-c", default="default")
ap.add_argument("-n", type=int, default=200)
a = ap.parse_args()
cfg = resolve(a.c)
glove = Glove.load(f"{a.artifacts}/glove.h5")
poses = heldout_poses(cfg, glove, a.n)
cam = RenderCamera.for_config(cfg["render"]["size"], cfg["render"]["distance_mm"])
tiny = []
with FaceIdRenderer(*cam.intrinsics, glove.faces, platform=cfg["render"]["platform"]) as r:
    for q in poses:
        t, _, ok, *_ = render_entry(r, glove, cam, q, cfg["tiny"]["size"])
        if ok:
            tiny.append(t)
q = camera_queries(np.stack(tiny), np.random.default_rng(seed_for(cfg, "bench:scale")))
np.save(a.out, q)
print(len(q), "queries")
