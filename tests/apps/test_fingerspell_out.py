"""fingerspell --out: the schema's JSONL, written as letters register, word breaks at pauses (no rendering:
the tracker and the source are stand-ins fed with hand keypoints)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colorglove.apps.fingerspell import build as fb
from colorglove.apps.fingerspell.recognizer import fingerspell_source
from colorglove.pipeline.authoring import pose_library as lib
from colorglove.runtime.camera import Camera
from colorglove.runtime.hand import default_skeleton, forward_kinematics
from colorglove.runtime.output import validator
from colorglove.runtime.tracker import TrackResult

jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (dev extra) validates the records")


def _letter_keypoints(letter: str, rng) -> np.ndarray:
    q = np.zeros(26)
    q[2] = 550.0
    q[3:6] = lib.asl_global_rotation(letter)
    q[6:] = lib.ASL_LETTERS[letter] + np.deg2rad(2.0) * rng.standard_normal(20)
    return forward_kinematics(q, default_skeleton())


def _sequence() -> list[np.ndarray | None]:
    """C, A (a short gap between them), a 1.5 s pause out of view, then B."""
    rng = np.random.default_rng(3)
    return ([_letter_keypoints("C", rng) for _ in range(25)] + [None] * 6
            + [_letter_keypoints("A", rng) for _ in range(25)] + [None] * 45
            + [_letter_keypoints("B", rng) for _ in range(25)])


class _Tracker:
    camera = Camera.default()

    def __init__(self, seq):
        self.seq, self.i = seq, 0

    def camera_for(self, width, height):
        from colorglove.runtime.live_setup import camera_for_size

        return camera_for_size(self.camera, width, height)

    def camera_of(self, size):
        return self.camera if size is None else self.camera_for(*size)

    def process(self, frame):
        kp = self.seq[self.i]
        self.i += 1
        if kp is None:
            return TrackResult(found=False)
        return TrackResult(found=True, pose=np.zeros(26), keypoints_mm=kp, keypoints_px=self.camera.project(kp),
                           confidence=0.75)


@pytest.fixture
def stubbed(monkeypatch):
    from colorglove.runtime import tracker as tracker_mod
    from colorglove.runtime import video

    seq = _sequence()
    monkeypatch.setattr(tracker_mod.Tracker, "from_artifacts", classmethod(lambda cls, *a, **k: _Tracker(seq)))
    frame = np.zeros((480, 640, 3), np.uint8)
    monkeypatch.setattr(video, "open_source", lambda source: ((i, i / 30.0, frame) for i in range(len(seq))))
    return fb.letter_library(default_skeleton())


def _records(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_the_header_gives_the_camera_of_the_frames_own_size(stubbed, monkeypatch, tmp_path):
    from colorglove.runtime import video

    hd = np.zeros((720, 1280, 3), np.uint8)
    monkeypatch.setattr(video, "open_source", lambda source: ((i, i / 30.0, hd) for i in range(len(_sequence()))))
    fingerspell_source("clip", "unused", library=stubbed, out=tmp_path / "l.jsonl", echo=lambda s: None)
    header = _records(tmp_path / "l.jsonl")[0]
    assert header["image_size"] == [1280, 720] and header["camera"]["cx"] == 639.5
    assert header["camera"]["fx"] == pytest.approx(2 * Camera.default().fx)


def test_letters_and_word_breaks_in_the_schema(stubbed, tmp_path):
    printed = []
    text = fingerspell_source("clip", "unused", library=stubbed, out=tmp_path / "l.jsonl", echo=printed.append)
    assert text == "CA B" and "".join(printed) == text
    recs = _records(tmp_path / "l.jsonl")
    assert recs[0]["type"] == "header" and recs[0]["format"] == "colorglove.fingerspell"
    for r in recs:
        validator("record").validate(r)
    assert [(r["type"], r.get("letter"), r["word"]) for r in recs[1:]] == [
        ("letter", "C", 0), ("letter", "A", 0), ("word_break", None, 0), ("letter", "B", 1)]
    assert all(r["confidence"] == 0.75 for r in recs if r["type"] == "letter")
    brk = recs[3]
    assert 56 + 25 <= brk["frame"] <= 56 + 45  # 1 s after A was last held, within the pause


def test_ctrl_c_keeps_what_was_spelled(stubbed, tmp_path):
    def echo(s):
        if s == "A":
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fingerspell_source("clip", "unused", library=stubbed, out=tmp_path / "l.jsonl", echo=echo)
    recs = _records(tmp_path / "l.jsonl")
    assert [r.get("letter") for r in recs[1:]] == ["C", "A"]  # A was written (and flushed) before the echo
