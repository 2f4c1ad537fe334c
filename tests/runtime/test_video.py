"""Frame sources and the track loop on broken input: a clear ``InputError``, and the frames tracked so far kept.

Also the ``colorglove track`` command on the same input: exit code 2, one line, no traceback.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from colorglove.runtime.errors import InputError
from colorglove.runtime.video import open_source

REPO = Path(__file__).resolve().parents[2]

#: Frames of the valid test video; cutting its bytes in half leaves about half of them readable.
N_FRAMES = 12


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """A valid .avi, the same cut in half, random bytes named .avi, and an image folder with one corrupt file."""
    from colorglove.pipeline.rendering.camera_effects import encode_video

    folder = tmp_path_factory.mktemp("sources")
    rng = np.random.default_rng(0)
    frames = []
    for i in range(N_FRAMES):
        f = np.full((480, 640, 3), 40 + 10 * i, np.uint8)
        f[100:300, 200:400] = rng.integers(0, 256, (200, 200, 3), dtype=np.uint8)  # texture: frames of real size
        frames.append(f)
    good = encode_video(frames, folder / "good.avi")
    data = good.read_bytes()
    (folder / "truncated.avi").write_bytes(data[: len(data) // 2])
    (folder / "garbage.avi").write_bytes(rng.integers(0, 256, 64_000, dtype=np.uint8).tobytes())
    images = folder / "images"
    images.mkdir()
    for i in range(3):
        cv2.imwrite(str(images / f"{i:03d}.png"), frames[i])
    (images / "003.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    cv2.imwrite(str(images / "004.png"), frames[4])
    return {"good": good, "truncated": folder / "truncated.avi", "garbage": folder / "garbage.avi",
            "images": images}


def _drain(source) -> tuple[int, Exception | None]:
    n = 0
    try:
        for _ in open_source(source):
            n += 1
    except InputError as exc:
        return n, exc
    return n, None


def test_a_valid_video_reads_every_frame(sources):
    n, err = _drain(str(sources["good"]))
    assert (n, err) == (N_FRAMES, None)


@pytest.mark.parametrize(
    "name, n_expected, message",
    [
        ("truncated", (1, N_FRAMES - 1), rf"ended after \d+ of {N_FRAMES} frames \(truncated\?\)"),
        ("garbage", (0, 0), r"cannot read video .*garbage\.avi: not a video file OpenCV can decode"),
        ("images", (3, 3), r"cannot read image .*003\.png; 3 frames before it were tracked"),
    ],
)
def test_broken_sources_yield_what_they_can_then_raise(sources, name, n_expected, message):
    n, err = _drain(str(sources[name]))
    assert isinstance(err, InputError)
    assert re.search(message, str(err)), str(err)
    assert n_expected[0] <= n <= n_expected[1]


def test_missing_camera_and_missing_path():
    n, err = _drain(99)
    assert n == 0 and isinstance(err, InputError)
    assert "no camera at index 99" in str(err)
    n, err = _drain("/no/such/file.avi")
    assert n == 0 and "is neither a camera index, a video file nor a folder of images" in str(err)


def _lines(path) -> list[dict]:
    """The frame records of a track JSONL (the header, when there is one, checked and skipped)."""
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if records and records[0].get("type") == "header":
        assert records[0]["format"] == "colorglove.track"
        records = records[1:]
    assert all(r["type"] == "frame" for r in records)
    return records


@pytest.mark.parametrize("name", ["truncated", "garbage", "images", "camera"])
def test_track_source_keeps_the_frames_tracked_so_far(name, sources, tiny_artifacts, tmp_path):
    from colorglove.runtime.track_loop import track_source

    source = 99 if name == "camera" else str(sources[name])
    readable, _ = _drain(source)
    out = tmp_path / "track.jsonl"
    out.write_text("previous\n")  # a failure before the first frame must leave it as it was
    kept = r"results so far kept in .*track\.jsonl" if readable else r"nothing tracked; .*track\.jsonl left as it was"
    with pytest.raises(InputError, match=kept):
        track_source(source, tiny_artifacts, out, ik=True, smooth=True)
    if not readable:
        assert out.read_text() == "previous\n"
        return
    lines = _lines(out)
    assert len(lines) == readable
    assert [r["index"] for r in lines] == list(range(readable))
    assert all("timings_ms" in r and "found" in r for r in lines)
    if name in ("truncated", "images"):
        assert readable >= 1


def test_track_source_on_a_good_video_tracks_every_frame(sources, tiny_artifacts, tmp_path):
    from colorglove.runtime.track_loop import track_source

    out = tmp_path / "track.jsonl"
    summary = track_source(str(sources["good"]), tiny_artifacts, out)
    assert summary.startswith(f"{N_FRAMES} frames")
    assert len(_lines(out)) == N_FRAMES


@pytest.mark.parametrize("name", ["truncated", "garbage", "images", "camera"])
def test_cli_track_on_broken_input_exits_2_with_one_line(name, sources, tiny_artifacts, tmp_path):
    source = "99" if name == "camera" else str(sources[name])
    out = tmp_path / "track.jsonl"
    r = subprocess.run(
        [sys.executable, "-m", "colorglove.cli", "track", source, "--artifacts", str(tiny_artifacts), "--out", str(out)],
        capture_output=True, text=True, timeout=180, cwd=REPO,
    )
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("colorglove: error: ")
    assert out.exists() == (name in ("truncated", "images"))  # nothing tracked: no (empty) result written
