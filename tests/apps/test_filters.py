"""The one-euro filter the applications smooth tracked hands with."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.apps.filters import OneEuro

FPS = 30.0


def test_it_smooths_jitter_at_rest_and_follows_fast_motion():
    rng = np.random.default_rng(0)
    t = np.arange(300) / FPS
    jitter = rng.normal(0.0, 0.05, 300)  # iid, 0.05 units a frame (1.5 units/s of apparent speed)
    f = OneEuro(1.5, 0.0)
    rest = np.array([f(x, ti) for x, ti in zip(jitter, t, strict=True)])
    assert rest[30:].std() < 0.45 * 0.05  # at the rest cutoff: most of it gone
    f = OneEuro(1.5, 2.0)
    adaptive = np.array([f(x, ti) for x, ti in zip(jitter, t, strict=True)])
    # the jitter's apparent speed opens the cutoff a little: less smoothing, but still some
    assert rest[30:].std() < adaptive[30:].std() < 0.7 * 0.05
    # a fast ramp (10 units/s): followed within a few frames' worth of travel
    f = OneEuro(1.5, 2.0)
    ramp = 10.0 * t
    out = np.array([f(x, ti) for x, ti in zip(ramp, t, strict=True)])
    lag_frames = (ramp[60:] - out[60:]).mean() / (10.0 / FPS)
    assert 0.0 < lag_frames < 1.0
    # the same ramp with no speed term lags by the rest cutoff's time constant (3.2 frames)
    f = OneEuro(1.5, 0.0)
    slow = np.array([f(x, ti) for x, ti in zip(ramp, t, strict=True)])
    assert (ramp[60:] - slow[60:]).mean() / (10.0 / FPS) == pytest.approx(FPS / (2 * np.pi * 1.5), rel=0.1)


def test_arrays_first_sample_reset_and_repeated_stamps():
    f = OneEuro(1.0, 0.0)
    x0 = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert np.array_equal(f(x0, 0.0), x0)  # the first sample passes
    y = f(x0 + 1.0, 1 / FPS)
    assert y.shape == (2, 2) and np.all((y > x0) & (y < x0 + 1.0))
    assert np.array_equal(f(x0 + 5.0, 1 / FPS), y)  # a repeated stamp changes nothing
    f.reset()
    assert np.array_equal(f(x0 + 5.0, 2 / FPS), x0 + 5.0)
    with pytest.raises(ValueError, match="cutoffs"):
        OneEuro(0.0, 1.0)
