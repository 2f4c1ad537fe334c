"""The IK's rotation prior when the palm faces the camera (issue 19, lever 1: why IK hurts on real motion).

Patch centroids pin down where the hand is and how it turns about the line of sight, but not
how it tilts when the palm (or the back of the hand) faces the camera: a tilt by t changes the
projected palm only by 1 - cos(t), second order.  At such a pose the centroid term of the IK has
almost no gradient along the two tilts, and Gauss-Newton spends that freedom on fitting the
centroids' own noise (a patch's visible part is not centred on the one vertex that stands for
it) by tilting the palm and compensating with the MCP flexions.  Measured on the small preset's
``stb-real`` clip (STB B1Counting, palm within 10 degrees of frontal in every frame): the true
pose fits the observed centroids to 4.6 px RMS, the IK reaches 3.8 px by tilting the palm about
its lateral (hand-frame x) axis twice as far as the blend's own error (abs 13.7 against 6.3
degrees), and the root-relative MPJPE goes from the blend's 22.6 mm to 29.6 mm.

The remedy here: when the blended pose's palm normal is within ``cone_deg`` of the line of
sight, the IK's prior variances of the three global rotation DOFs (the Q term) are multiplied
by ``factor`` (< 1), so the rotation stays near the blend's, which the image (the tiny-image
search) does constrain; translation and finger DOFs keep their learnt priors.  The test uses the
prior (the blend), not the IK's result, so it costs a 3x3 rotation per frame.
"""

from __future__ import annotations

import math

import numpy as np

from colorglove.runtime.hand import ROTATION
from colorglove.runtime.ik import Priors
from colorglove.runtime.ik_fast import palm_cosine_fast


def palm_cosine(pose: np.ndarray, palm_centre: np.ndarray) -> float:
    """|cos| of the angle between the palm normal and the line of sight to the palm centre.

    pose: (26,) camera-frame pose (mm, radians; ``colorglove.runtime.hand`` layout).
    palm_centre: (3,) mm, hand frame (``Database.palm_centre``).  1: the palm (or the back of
    the hand) faces the camera squarely; 0: the palm is seen edge-on.  NaN for a non-finite pose
    or a palm centre at the camera centre.
    """
    # hand-frame +z is the palm normal (hand_layout); compiled: the tracker asks this on every frame
    # with the tilt search on, and scipy's rotation cost ~0.1 ms a call
    return palm_cosine_fast(pose, palm_centre)


def is_frontal(pose: np.ndarray, palm_centre: np.ndarray, cone_deg: float) -> bool:
    """The palm normal of ``pose`` lies within ``cone_deg`` degrees of the line of sight (either way);
    always False for cone_deg <= 0 (the lever off) or a non-finite pose."""
    if cone_deg <= 0.0:
        return False
    c = palm_cosine(pose, palm_centre)
    return bool(c >= math.cos(math.radians(cone_deg)))  # NaN compares False


def frontal_priors(priors: Priors, factor: float) -> Priors:
    """``priors`` with the Q variances of the global rotation (DOFs 3..5) times ``factor``; the rest unchanged."""
    q = np.array(priors.q_var, dtype=np.float64)
    q[ROTATION] *= factor
    return Priors(priors.r_px2, q, priors.p_var)
