"""``Tracker.with_hand_length`` tracks another hand size in a copy and leaves the tracker it came from alone."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime.errors import InputError
from colorglove.runtime.tracker import Tracker


def test_with_hand_length_returns_a_scaled_copy(tiny_artifacts):
    base = Tracker.from_artifacts(tiny_artifacts)
    kp = base.glove.rest_keypoints
    length = float(np.linalg.norm(kp[12] - kp[0]))
    told = base.with_hand_length(1.1 * length)
    assert told is not base
    assert told.hand_scale == pytest.approx(1.1)
    assert np.allclose(told.glove.rest_keypoints, 1.1 * kp)
    assert base.hand_scale == 1.0 and base.glove.rest_keypoints is kp  # the original is untouched
    assert told.database is base.database  # shared, not reloaded
    assert told.with_hand_length(None).hand_scale == 1.0
    with pytest.raises(InputError):
        base.with_hand_length(19.0)
