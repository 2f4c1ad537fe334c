"""Every JSON and JSONL file the project writes, validated against runtime/output.schema.json
(the track JSONL, a synth clip's truth.jsonl and meta.json, the demo's accuracy.json)."""

from __future__ import annotations

import json

import pytest

from colorglove.runtime.output import validator

jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (dev extra) validates the outputs")


def _strict_json(text: str):
    """json.loads that refuses NaN and Infinity (Python's parser accepts them; JSON does not)."""
    def refuse(token):
        raise ValueError(f"not JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def _jsonl(path) -> list[dict]:
    return [_strict_json(line) for line in path.read_text().splitlines() if line.strip()]


def test_demo_outputs_validate(tiny_config, tiny_artifacts, tmp_path):
    from colorglove.apps.demo import run_demo

    out = tmp_path / "demo"
    run_demo(tiny_config, tiny_artifacts, out)
    track = _jsonl(out / "track.jsonl")
    assert track[0]["type"] == "header" and track[0]["format"] == "colorglove.track"
    assert len(track) > 1
    rec = validator("record")
    for r in track:
        rec.validate(r)
    assert {r["type"] for r in track[1:]} == {"frame"}
    clip = out / "clip-medley-plain"
    truth = _jsonl(clip / "truth.jsonl")
    assert truth[0]["format"] == "colorglove.truth" and len(truth) == len(track)
    for r in truth:
        rec.validate(r)
    validator("clip_meta").validate(_strict_json((clip / "meta.json").read_text()))
    accuracy = _strict_json((out / "accuracy.json").read_text())
    validator("accuracy").validate(accuracy)
    assert accuracy["nn"]["reprojection_px"] is None  # was NaN: nn fits nothing
    # The same field names in the tracker's and the truth's frames.
    assert set(truth[1]) - {"patch_pixels", "patch_visible"} <= set(track[1])
