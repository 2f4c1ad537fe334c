"""A glove's patch vertices stand-in for IK tests: points on the default skeleton's bones and palm."""

from __future__ import annotations

import numpy as np

from colorglove.runtime.hand import N_PARTS, default_skeleton, finger_keypoints


def bone_points(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) float32 rest points, hand frame, mm, and (n, 16) float32 weights: point i lies on part
    i % 16 (the palm: scattered about its centre; a finger segment: between its two joints)."""
    rng = np.random.default_rng(seed)
    kp = default_skeleton().rest_keypoints
    v, w = np.empty((n, 3)), np.zeros((n, N_PARTS))
    for i in range(n):
        part = i % N_PARTS
        if part == 0:
            v[i] = kp[[0, 5, 9, 13, 17]].mean(0) + rng.normal(0, 15, 3) * [1, 1, 0]
        else:
            f, s = divmod(part - 1, 3)
            a, b = finger_keypoints(f)[s], finger_keypoints(f)[s + 1]
            v[i] = kp[a] + rng.uniform(0.3, 0.7) * (kp[b] - kp[a])
        w[i, part] = 1.0
    return v.astype(np.float32), w.astype(np.float32)
