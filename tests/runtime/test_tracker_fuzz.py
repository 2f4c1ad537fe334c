"""Property-based fuzz of ``Tracker.process`` (issue 21): any array in, a typed error or a sane result out.

Hypothesis draws dtypes, shapes, strides (slices, transposes, reversed axes)
and contents (constant, random, glove-coloured patches on random noise).
For each frame the tracker must either raise ``InputError`` or return a
result that is JSON-valid and, when it says "found", finite and inside the
plausible depth range.  ``derandomize=True`` keeps the examples seeded.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from colorglove.runtime.errors import InputError  # noqa: E402

_TRACKER = {}


def _tracker(folder):
    from colorglove.runtime.tracker import Tracker

    if folder not in _TRACKER:
        _TRACKER[folder] = Tracker.from_artifacts(folder)
    return _TRACKER[folder]


DTYPES = st.sampled_from([np.uint8, np.int8, np.uint16, np.int32, np.float32, np.float64, np.bool_])


@st.composite
def frames(draw):
    """(array, is_valid_frame): a frame of any dtype, shape and layout."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["valid", "valid", "valid", "shape", "dtype", "layout"]))
    h, w = 480, 640
    if kind == "shape":
        ndim = draw(st.integers(0, 4))
        shape = tuple(draw(st.lists(st.integers(0, 700), min_size=ndim, max_size=ndim)))
        if np.prod(shape, dtype=np.int64) > 2_000_000:
            shape = shape[:1]
        return rng.integers(0, 256, shape).astype(np.uint8), shape == (h, w, 3)
    if kind == "dtype":
        dtype = draw(DTYPES)
        return (rng.random((h, w, 3)) * 255).astype(dtype), dtype == np.uint8
    content = draw(st.sampled_from(["constant", "noise", "patches"]))
    if content == "constant":
        img = np.full((h, w, 3), draw(st.integers(0, 255)), np.uint8)
    else:
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    if content == "patches":  # saturated blobs, the colours a glove table calls "glove"
        for _ in range(draw(st.integers(1, 30))):
            y, x = rng.integers(0, h - 20), rng.integers(0, w - 20)
            s = rng.integers(4, 60)
            img[y:y + s, x:x + s] = rng.integers(0, 256, 3)
    if kind == "layout":  # same content, other strides: transposed-and-back, reversed, sliced from a larger array
        how = draw(st.sampled_from(["reversed", "fortran", "sliced"]))
        if how == "reversed":
            img = img[::-1, ::-1]
        elif how == "fortran":
            img = np.asfortranarray(img)
        else:
            big = np.zeros((2 * h, 2 * w, 3), np.uint8)
            big[::2, ::2] = img
            img = big[::2, ::2]
    return img, True


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow, HealthCheck.data_too_large])
@given(frames())
def test_process_gives_a_typed_error_or_a_sane_result(tiny_artifacts, frame):
    from colorglove.runtime.safe_io import json_line
    from colorglove.runtime.tracker import PLAUSIBLE_DEPTH_MM
    from colorglove.runtime.video import result_record

    img, valid = frame
    tracker = _tracker(str(tiny_artifacts))
    try:
        result = tracker.process(img)
    except InputError:
        assert not valid, "a valid frame was refused"
        return
    assert valid, f"an invalid frame (shape {img.shape}, dtype {img.dtype}) was accepted"
    json.loads(json_line(result_record(0, 0.0, result)))  # valid JSON: raises on NaN
    if result.found:
        assert np.isfinite(result.pose).all() and np.isfinite(result.keypoints_mm).all()
        z = result.keypoints_mm[:, 2]
        assert PLAUSIBLE_DEPTH_MM[0] <= z.min() and z.max() <= PLAUSIBLE_DEPTH_MM[1]
