"""The output schema: records, NaN handling, and every JSON file the project writes validated."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from colorglove.runtime import output
from colorglove.runtime.camera import Camera
from colorglove.runtime.hand import N_DOF, N_KEYPOINTS, Keypoint
from colorglove.runtime.tracker import TrackResult

jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (dev extra) validates the outputs")


def _found_result() -> TrackResult:
    rng = np.random.default_rng(0)
    kp = rng.normal(0, 30, (21, 3)) + [0, 0, 450]
    return TrackResult(found=True, pose=rng.normal(0, 0.3, 26), keypoints_mm=kp, keypoints_px=kp[:, :2] + 300,
                       reprojection_px=float("nan"), n_correspondences=0, confidence=0.8,
                       timings_ms={"normalize": 1.5, "total": float("nan")})


def test_names_tables_match_the_hand_model():
    assert len(output.KEYPOINT_NAMES) == N_KEYPOINTS and len(output.POSE_NAMES) == N_DOF
    # MediaPipe calls the little finger PINKY; the index of every name is the Keypoint enum's.
    for k in Keypoint:
        assert output.KEYPOINT_NAMES[k].replace("PINKY", "LITTLE").replace("_FINGER", "") == k.name


def test_header_and_frames_validate_and_nan_becomes_null():
    header = output.header_record(Camera.default(), source="clip.avi", fps=30.0)
    output.validator("header").validate(header)
    found = output.frame_record(3, 0.1, _found_result())
    lost = output.frame_record(4, 0.133, TrackResult(found=False, timings_ms={"normalize": 2.0}))
    for rec in (found, lost):
        output.validator("frame").validate(rec)
        output.validator("record").validate(json.loads(output.dumps(rec)))
    assert found["reprojection_px"] is None and found["timings_ms"]["total"] is None
    assert lost["pose"] is None and lost["keypoints_mm"] is None and lost["found"] is False
    assert set(found) == set(lost)  # every key in every record


def test_schema_rejects_what_it_should():
    rec = output.frame_record(0, 0.0, _found_result())
    v = output.validator("frame")
    for bad in ({**rec, "keypoints_mm": rec["keypoints_mm"][:20]}, {**rec, "confidence": 1.5},
                {**rec, "found": False}, {**rec, "keypointz_mm": []}):
        with pytest.raises(jsonschema.ValidationError):
            v.validate(bad)


def test_dumps_never_writes_nan():
    text = output.dumps({"a": float("nan"), "b": [np.float32(np.inf), np.int64(2)], "c": np.array([1.0, np.nan])})
    assert json.loads(text) == {"a": None, "b": [None, 2], "c": [1.0, None]}
    assert "NaN" not in text and "Infinity" not in text
    assert math.isfinite(json.loads(output.dumps({"x": 1.25}))["x"])


def test_schema_ships_as_package_data():
    s = output.schema()
    assert {"header", "frame", "letter", "word_break", "accuracy", "clip_meta"} <= set(s["$defs"])
    jsonschema.Draft202012Validator.check_schema(s)
