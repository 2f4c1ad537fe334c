"""colorglove.runtime.pipelined: two-process tracking equals the single-process tracker, drops under load,
and never leaves a child process behind."""

from __future__ import annotations

import multiprocessing as mp
import os

import cv2
import numpy as np
import pytest

from colorglove.runtime.errors import ConfigError, InputError
from colorglove.runtime.pipelined import SPLITS, PipelinedTracker, run_pipelined
from colorglove.runtime.tracker import Tracker
from colorglove.runtime.video import open_source

#: Seconds stage B sleeps per frame in the dropping test: far slower than the 30 fps source.
SLOW_B_S = 0.15


@pytest.fixture(scope="module")
def clip(tiny_artifacts):
    """A video the tiny database's camera sees: one of the build's training clips (read-only)."""
    videos = sorted(tiny_artifacts.glob("training/*/video.avi"))
    if not videos:
        pytest.fail(f"the tiny build wrote no training video under {tiny_artifacts / 'training'}")
    return videos[0]


def _write_video(path, frames, fps=30.0):
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def _assert_reaped(proc):
    """The child has exited and been waited for: not alive, exit code set, and no zombie left."""
    assert proc is not None
    assert not proc.is_alive()
    assert proc.exitcode is not None
    with pytest.raises(ProcessLookupError):
        os.kill(proc.pid, 0)  # a zombie would still accept signal 0
    assert not [p for p in mp.active_children() if p.name == "colorglove-stage-a"]


@pytest.mark.parametrize("split", SPLITS)
def test_every_frame_mode_equals_the_single_process_tracker(tiny_artifacts, clip, split):
    reference = Tracker.from_artifacts(tiny_artifacts)
    expected = [(i, t, reference.process(f)) for i, t, f in open_source(str(clip))]
    assert sum(r.found for _, _, r in expected) > 0, "the clip should show the hand"
    with PipelinedTracker(tiny_artifacts, split=split) as pt:
        got = list(pt.track(str(clip), drop=False))
        stats = pt.stats
    assert len(got) == len(expected)
    for (i, t, r), (ei, et, er) in zip(got, expected, strict=True):
        assert (i, t) == (ei, et)
        assert r.found == er.found
        assert r.labels is None  # labels never cross the process boundary
        if er.found:
            np.testing.assert_allclose(r.pose, er.pose, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(r.neighbours, er.neighbours)
            assert r.n_correspondences == er.n_correspondences
            assert r.timings_ms["latency"] >= r.timings_ms["queue"] >= 0
    assert (stats.captured, stats.processed, stats.dropped) == (len(expected), len(expected), 0)
    assert stats.found == sum(r.found for _, _, r in expected)
    assert stats.latency_ms_p95 >= stats.latency_ms_median > 0
    assert set(stats.stage_ms) == {"read", "prepare", "queue", "estimate", "blobs"}
    with_hand = sum(r.tiny is not None for _, _, r in expected)
    if split == "prepare":
        assert stats.blobs_in_b == 0
    elif split == "normalize":
        assert stats.blobs_in_b == with_hand > 0


@pytest.mark.parametrize("split", ["prepare", "normalize"])
def test_the_label_refinement_gets_the_labels_across(tiny_artifacts, clip, split):
    """With track.label_refine_rounds on, stage A hands over the crop's labels whoever finds the blobs,
    and the poses equal the single-process tracker's (which refines from the whole frame's labels)."""
    refine = dict(label_refine_rounds=2)
    reference = Tracker.from_artifacts(tiny_artifacts, **refine)
    expected = [reference.process(f) for _, _, f in open_source(str(clip))]
    unrefined = Tracker.from_artifacts(tiny_artifacts)
    plain = [unrefined.process(f) for _, _, f in open_source(str(clip))]
    found = [i for i, r in enumerate(expected) if r.found]
    assert found, "the clip should show the hand"
    assert any(not np.array_equal(expected[i].pose, plain[i].pose) for i in found if plain[i].found)
    with PipelinedTracker(tiny_artifacts, split=split, **refine) as pt:
        got = [r for _, _, r in pt.track(str(clip), drop=False)]
    assert len(got) == len(expected)
    for r, er in zip(got, expected, strict=True):
        assert r.found == er.found and r.labels is None
        if er.found:
            np.testing.assert_allclose(r.pose, er.pose, rtol=0, atol=1e-9)
            assert "refine" in r.timings_ms


def test_max_frames_and_run_pipelined(tiny_artifacts, clip):
    seen = []
    stats = run_pipelined(str(clip), tiny_artifacts, max_frames=5, drop=False,
                          on_result=lambda i, t, r: seen.append(i))
    assert seen == [0, 1, 2, 3, 4]
    assert (stats.captured, stats.processed, stats.dropped) == (5, 5, 0)


def test_slow_stage_b_drops_frames_and_latency_stays_bounded(tiny_artifacts, clip, tmp_path):
    frames = [f for _, _, f in open_source(str(clip))]
    looped = _write_video(tmp_path / "looped.avi", frames * max(1, -(-60 // len(frames))))  # >= 2 s at 30 fps
    with PipelinedTracker(tiny_artifacts, _test_delay_s=SLOW_B_S) as pt:
        got = list(pt.track(str(looped), drop=True))
        stats = pt.stats
    # split="auto": B is the busy stage, so A finds the blobs (B may get the first few, sent before
    # B had measured its first frame)
    assert stats.blobs_in_b <= 3 < stats.processed, stats
    indices = [i for i, _, _ in got]
    assert stats.captured >= 60
    assert 0 < stats.processed < stats.captured
    assert stats.processed + stats.dropped == stats.captured  # every frame accounted for
    assert indices == sorted(set(indices))  # in order, none twice
    assert max(np.diff(indices)) > 1  # frames were skipped, not queued
    # Queued without bound, 60+ frames at SLOW_B_S each behind a 2 s source would end ~7 s late;
    # with the freshest-frame queue a result is at most about two B periods old.
    latencies = [r.timings_ms["latency"] for _, _, r in got]
    assert max(latencies) < 2000.0, latencies
    assert stats.latency_ms_p95 < 2000.0


def test_truncated_video_raises_input_error_after_its_frames_and_reaps_the_child(tiny_artifacts, clip, tmp_path):
    bad = tmp_path / "truncated.avi"
    data = clip.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    got, proc = [], None
    with PipelinedTracker(tiny_artifacts) as pt:
        with pytest.raises(InputError, match="truncated"):
            for item in pt.track(str(bad), drop=False):
                proc = proc or pt._proc
                got.append(item)
        assert pt._proc is None
    assert 0 < len(got) < len(list(open_source(str(clip))))  # the frames before the damage were tracked
    _assert_reaped(proc)


def test_unreadable_video_raises_input_error_and_reaps_the_child(tiny_artifacts, tmp_path, monkeypatch):
    bad = tmp_path / "garbage.avi"
    bad.write_bytes(b"not a video at all" * 300)
    started = []
    original = mp.get_context("spawn").Process.start

    def start(self):
        started.append(self)
        return original(self)

    monkeypatch.setattr(mp.get_context("spawn").Process, "start", start)
    with PipelinedTracker(tiny_artifacts) as pt:
        with pytest.raises(InputError, match="cannot read video"):
            list(pt.track(str(bad), drop=False))
    assert len(started) == 1
    _assert_reaped(started[0])


def test_leaving_the_loop_early_stops_the_child(tiny_artifacts, clip):
    # KeyboardInterrupt in the consumer's loop body: the same path as Ctrl-C during a live run
    with PipelinedTracker(tiny_artifacts) as pt:
        with pytest.raises(KeyboardInterrupt):
            for _ in pt.track(str(clip), drop=False):
                proc = pt._proc
                raise KeyboardInterrupt
        assert pt.stats is not None and pt.stats.processed == 1
    _assert_reaped(proc)


def test_frames_can_travel_with_the_results(tiny_artifacts, clip):
    with PipelinedTracker(tiny_artifacts) as pt:
        got = list(pt.track(str(clip), drop=False, max_frames=3, with_frames=True))
    cam = pt.tracker.camera
    assert [i for i, _, _, _ in got] == [0, 1, 2]
    first = [f for _, _, f in open_source(str(clip))][:3]
    for (_, _, _, frame), f in zip(got, first, strict=True):
        assert frame.shape == (cam.height, cam.width, 3) and frame.dtype == np.uint8
        np.testing.assert_array_equal(frame, f)


def test_bad_arguments_are_config_errors(tiny_artifacts, clip, tmp_path):
    with pytest.raises(ConfigError, match="queue_size"):
        PipelinedTracker(tiny_artifacts, queue_size=0)
    with pytest.raises(ConfigError, match="split must be one of auto, prepare, normalize"):
        PipelinedTracker(tiny_artifacts, split="search")
    with PipelinedTracker(tiny_artifacts) as pt:
        with pytest.raises(ConfigError, match="drop=False needs a file source"):
            pt.track(0, drop=False)
        with pytest.raises(ConfigError, match="max_frames"):
            pt.track(str(clip), max_frames=0)
        with pytest.raises(ConfigError, match="fps"):
            pt.track(str(clip), fps=-1.0)
    with pytest.raises(InputError, match="neither a camera"):
        run_pipelined(str(tmp_path / "missing.avi"), tiny_artifacts, drop=False)
