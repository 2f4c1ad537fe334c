"""Why issue 19's lever 2 (the user's size from the image) was not built: one camera cannot see it.

A hand s times as long at s times the distance projects to the very same pixels as the model's
hand (docs/accuracy-levers.md).  This guards the claim the documentation makes, with the same
kernels the tracker projects with; if a change to projection or skinning ever made size visible
(e.g. a depth-dependent term), this test would say so and the lever would become possible.
"""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime.camera import Camera
from colorglove.runtime.hand import LOWER_LIMITS, N_DOF, N_PARTS, UPPER_LIMITS, default_skeleton
from colorglove.runtime.ik_fast import project_vertices_fast


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_a_scaled_hand_farther_away_gives_the_same_pixels(scale):
    rng = np.random.default_rng(5)
    sk = default_skeleton()
    big = default_skeleton(scale)
    rv = rng.normal([0.0, 80.0, 0.0], [30.0, 50.0, 10.0], (200, 3))
    w = np.zeros((200, N_PARTS))
    w[np.arange(200), rng.integers(0, N_PARTS, 200)] = 1.0
    q = np.zeros(N_DOF)
    q[:3] = [20.0, -30.0, 600.0]
    q[3:6] = [0.4, -0.3, 0.2]
    q[6:] = rng.uniform(LOWER_LIMITS[6:], UPPER_LIMITS[6:])
    qs = q.copy()
    qs[:3] *= scale  # the same pose, the whole scene scaled about the camera centre
    cam = Camera.default()
    model = project_vertices_fast(q, rv.astype(np.float32), w.astype(np.float32), sk, cam)[0]
    scaled = project_vertices_fast(qs, (rv * scale).astype(np.float32), w.astype(np.float32), big, cam)[0]
    np.testing.assert_allclose(scaled, model, atol=1e-3)  # pixels; float32 vertices round at ~1e-5 px
    # ... while the hand itself is 10% off in depth: what the image cannot tell
    assert abs(qs[2] - q[2]) == pytest.approx(abs(scale - 1.0) * 600.0)
