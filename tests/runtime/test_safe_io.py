"""Safe outputs (issue 21): atomic replace, streaming temp files, locks, outputs equal to inputs."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from colorglove.runtime import safe_io
from colorglove.runtime.errors import ColorgloveError, OutputError


def test_atomic_output_replaces_only_on_success(tmp_path):
    out = tmp_path / "report.md"
    out.write_text("old")
    with pytest.raises(RuntimeError), safe_io.atomic_output(out) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed midway")
    assert out.read_text() == "old"
    with safe_io.atomic_output(out) as tmp:
        tmp.write_text("new")
    assert out.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]  # no temp, no lock left


def test_streaming_output_keeps_the_previous_file_when_nothing_was_written(tmp_path):
    out = tmp_path / "track.jsonl"
    out.write_text("previous\n")
    with pytest.raises(ValueError), safe_io.StreamingOutput(out):
        raise ValueError("bad source")
    assert out.read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["track.jsonl"]


def test_streaming_output_keeps_every_complete_record_after_a_failure(tmp_path):
    out = tmp_path / "track.jsonl"
    out.write_text("previous\n")
    w = safe_io.StreamingOutput(out)
    w.write_line('{"a": 1}')
    w.write_line('{"a": 2}')
    assert out.read_text() == "previous\n"  # not replaced while running
    assert w.tmp.read_text() == '{"a": 1}\n{"a": 2}\n'  # but flushed: a kill -9 keeps these
    w._f.write('{"a": 3')  # a record cut short (a full disk mid-write)
    w.abort()
    assert out.read_text() == '{"a": 1}\n{"a": 2}\n'


def test_check_distinct_refuses_the_same_file_under_another_name(tmp_path):
    video = tmp_path / "clip.avi"
    video.write_bytes(b"frames")
    link = tmp_path / "link.avi"
    link.symlink_to(video)
    hard = tmp_path / "hard.avi"
    os.link(video, hard)
    for out in (video, link, hard, tmp_path / "." / "clip.avi"):
        with pytest.raises(OutputError, match="same file"):
            safe_io.check_distinct({"--out": out}, {"source": video})
    with pytest.raises(OutputError, match="same file"):
        safe_io.check_distinct({"--out": tmp_path / "x", "--overlay": tmp_path / "x"}, {})
    safe_io.check_distinct({"--out": tmp_path / "track.jsonl"}, {"source": video})
    assert video.read_bytes() == b"frames"


HOLD = "import sys, time; from colorglove.runtime.safe_io import FileLock; FileLock(sys.argv[1]).acquire(); " \
       "print('locked', flush=True); time.sleep(60)"


def test_a_second_writer_is_refused_with_the_owner_pid(tmp_path):
    out = tmp_path / "track.jsonl"
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        with pytest.raises(safe_io.LockedError, match=f"process {p.pid}"):
            safe_io.StreamingOutput(out)
    finally:
        p.kill()
        p.wait()
    # the holder is dead: its lock file stays behind but the kernel dropped the flock, so it is stale
    with safe_io.locked(out):
        assert (tmp_path / "track.jsonl.lock").read_text().strip() == str(os.getpid())
    assert not (tmp_path / "track.jsonl.lock").exists()


def test_a_stale_lock_file_is_taken_over(tmp_path):
    (tmp_path / "out.jsonl.lock").write_text("999999\n")
    with safe_io.StreamingOutput(tmp_path / "out.jsonl") as w:
        w.write_line("{}")
    assert (tmp_path / "out.jsonl").read_text() == "{}\n"


def test_json_line_writes_null_for_nan():
    assert json.loads(safe_io.json_line({"x": float("nan"), "y": [1.0, float("inf")]})) == {"x": None, "y": [1.0, None]}


def test_os_errors_become_one_line_output_errors(tmp_path):
    err = safe_io.output_error(OSError(28, "No space left on device"), tmp_path / "x")
    assert isinstance(err, ColorgloveError) and "disk full" in str(err) and "\n" not in str(err)
