"""The tracker end to end on the session's ``tiny_artifacts``: no hand, bad input, IK against the blend, timings.

Synthetic frames come from ``colorglove.pipeline.stages.synth`` replaying database poses
(entries whose forearm points away from the camera, so it hides no glove),
each pose held for two frames and the second one used: its motion-blur
sub-frame is then the same pose.
"""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime import artifacts as art
from colorglove.runtime.errors import InputError
from colorglove.runtime.rotations import rotvec_to_matrix

#: Database entries replayed (every 11th entry with the forearm pointing away).
N_POSES = 8
#: Stage timings every found frame reports (ms).
FOUND_STAGES = {"normalize", "search", "blend", "ik", "total"}


@pytest.fixture(scope="module")
def replay(tiny_config, tiny_artifacts, tmp_path_factory):
    """(frames, truth records, label masks) of the chosen entries' synthetic frames."""
    from colorglove.pipeline.stages import synth
    from colorglove.pipeline.stages.calibrate_colors import read_label_png
    from colorglove.runtime.video import read_video

    with art.open_artifact(art.default_path(tiny_artifacts, "colorglove.database_poses"),
                           "colorglove.database_poses") as a:
        poses = a["poses"]
    forearm_z = np.array([(rotvec_to_matrix(q[3:6]) @ np.array([0.0, -1.0, 0.0]))[2] for q in poses])
    chosen = np.flatnonzero(forearm_z > 0.3)[::11][:N_POSES]
    folder = tmp_path_factory.mktemp("tracker")
    np.save(folder / "entries.npy", np.repeat(poses[chosen], 2, axis=0))
    clip = synth.run(tiny_config, tiny_artifacts, folder / "clip", poses_file=folder / "entries.npy")
    frames = read_video(clip / "video.avi")[1::2]
    truth = synth.read_truth(clip)[1::2]
    labels = [read_label_png(clip / "labels" / f"{i:06d}.png") for i in range(1, 2 * len(chosen), 2)]
    return frames, truth, labels


@pytest.fixture(scope="module")
def replay_between(tiny_config, tiny_artifacts, tmp_path_factory):
    """Like ``replay``, but each hand's fingers halfway between two database configurations, so that
    no database entry is the exact answer (on exact labels the search then finds the replayed
    entry itself and the blend is already right to half a pixel: nothing for IK to improve)."""
    from colorglove.pipeline.stages import synth
    from colorglove.pipeline.stages.calibrate_colors import read_label_png
    from colorglove.runtime.video import read_video

    with art.open_artifact(art.default_path(tiny_artifacts, "colorglove.database_poses"),
                           "colorglove.database_poses") as a:
        poses = a["poses"]
    forearm_z = np.array([(rotvec_to_matrix(q[3:6]) @ np.array([0.0, -1.0, 0.0]))[2] for q in poses])
    chosen = np.flatnonzero(forearm_z > 0.3)[::11][:N_POSES]
    other = np.random.default_rng(5).choice(len(poses), len(chosen), replace=False)
    between = poses[chosen].copy()
    between[:, 6:] = 0.5 * (poses[chosen, 6:] + poses[other, 6:])
    folder = tmp_path_factory.mktemp("tracker-between")
    np.save(folder / "between.npy", np.repeat(between, 2, axis=0))
    clip = synth.run(tiny_config, tiny_artifacts, folder / "clip", poses_file=folder / "between.npy")
    frames = read_video(clip / "video.avi")[1::2]
    truth = synth.read_truth(clip)[1::2]
    labels = [read_label_png(clip / "labels" / f"{i:06d}.png") for i in range(1, 2 * len(chosen), 2)]
    return frames, truth, labels


@pytest.fixture(scope="module")
def tracker(tiny_artifacts):
    from colorglove.runtime.tracker import Tracker

    return Tracker.from_artifacts(tiny_artifacts)


def test_plain_background_is_no_hand_and_the_next_glove_frame_is_found(tracker, replay):
    from colorglove.pipeline.rendering.camera_effects import make_background

    frames, _, _ = replay
    background = make_background("plain", np.random.default_rng(3), 640, 480)
    result = tracker.process(background)
    assert result.found is False
    assert result.pose is None and result.keypoints_px is None
    assert set(result.timings_ms) == {"normalize", "total"}
    after = tracker.process(frames[0])
    assert after.found
    assert set(after.timings_ms) >= FOUND_STAGES


def test_random_noise_is_no_hand(tracker, replay):
    frames, _, _ = replay
    noise = np.random.default_rng(4).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    assert tracker.process(noise).found is False
    assert tracker.process(frames[0]).found


@pytest.mark.parametrize(
    "frame, message",
    [
        (np.zeros((480, 640), np.uint8), r"expected an HxWx3 uint8 BGR image, got shape \(480, 640\)"),
        (np.zeros((480, 640, 3), np.float32), r"expected an HxWx3 uint8 BGR image, got shape \(480, 640, 3\) and dtype float32"),
        (np.zeros((480, 640, 4), np.uint8), r"expected an HxWx3 uint8 BGR image, got shape \(480, 640, 4\)"),
        ([[0, 0, 0]], r"expected an HxWx3 uint8 BGR image, got shape None and dtype list"),
    ],
)
def test_bad_frames_raise_input_error(tracker, frame, message):
    with pytest.raises(InputError, match=message):
        tracker.process(frame)


def _errors(result, record) -> tuple[float, float]:
    """(mean 2-D keypoint error px, mean 3-D keypoint error mm) of a result against a truth record."""
    e2 = np.linalg.norm(result.keypoints_px - np.array(record["keypoints_px"]), axis=1).mean()
    e3 = np.linalg.norm(result.keypoints_mm - np.array(record["keypoints_mm"]), axis=1).mean()
    return float(e2), float(e3)


def _track_all(tiny_artifacts, inputs, *, ik: bool, exact: bool, **options):
    from colorglove.runtime.normalize import normalize_labels
    from colorglove.runtime.tracker import Prepared, Tracker, find_blobs

    # min_confidence 0: the confidence model is calibrated on the small preset, not the tiny test one.
    tr = Tracker.from_artifacts(tiny_artifacts, ik=ik, smooth=False, min_confidence=0.0, **options)
    frames, truth, labels = inputs
    out = []
    for frame, rec, lab in zip(frames, truth, labels, strict=True):
        tr.reset()  # each frame on its own: no temporal term
        if exact:
            norm = normalize_labels(lab)
            result = tr.estimate(Prepared(norm.tiny, norm.crop, find_blobs(lab, norm.crop), lab, 0.0))
        else:
            result = tr.process(frame)
        assert result.found
        if ik:
            assert result.n_correspondences >= 4
        out.append(_errors(result, rec))
    return np.array(out)  # (n, 2)


def test_ik_beats_the_blended_neighbours_on_exact_labels(tiny_artifacts, replay_between):
    # The synth's exact label masks stand in for a perfect colour classifier, so this isolates
    # search, blend and IK.  Measured (tiny fixture, anchored database, nearest-distance blend
    # kernel): 2-D 3.6 px -> 3.4 px, 3-D 20.8 mm -> 15.7 mm.  (With the paper's mean-distance
    # kernel the blend alone was at 17.1 px and IK's gain looked far larger.)
    nn = _track_all(tiny_artifacts, replay_between, ik=False, exact=True)
    ik = _track_all(tiny_artifacts, replay_between, ik=True, exact=True)
    print(f"exact labels: 2-D px NN {nn[:, 0].mean():.1f} IK {ik[:, 0].mean():.1f}; "
          f"3-D mm NN {nn[:, 1].mean():.1f} IK {ik[:, 1].mean():.1f}")
    assert ik[:, 0].mean() < nn[:, 0].mean()
    assert ik[:, 1].mean() < 0.85 * nn[:, 1].mean()


def test_ik_beats_the_blended_neighbours_on_camera_frames(tiny_artifacts, replay):
    # Through the colour table, whose misses on the tiny fixture (whole colours under some
    # lightings) make some searches fail.  Measured: 2-D mean 21.7 px (NN) -> 12.7 px (IK),
    # median 22.9 -> 11.0 px; 3-D 72 mm -> 40 mm.
    nn = _track_all(tiny_artifacts, replay, ik=False, exact=False)
    ik = _track_all(tiny_artifacts, replay, ik=True, exact=False)
    print(f"camera frames: 2-D px NN mean {nn[:, 0].mean():.1f} median {np.median(nn[:, 0]):.1f}, "
          f"IK mean {ik[:, 0].mean():.1f} median {np.median(ik[:, 0]):.1f}; "
          f"3-D mm NN {nn[:, 1].mean():.1f} IK {ik[:, 1].mean():.1f}")
    assert ik[:, 0].mean() < 0.8 * nn[:, 0].mean()
    assert np.median(ik[:, 0]) < np.median(nn[:, 0])
    assert ik[:, 1].mean() < nn[:, 1].mean()


def test_label_refinement_lowers_the_error_and_sees_no_hand_where_there_is_none(tiny_artifacts, replay_between):
    """track.label_refine_rounds (colorglove.runtime.refine_labels) on the exact labels of poses between
    database entries: better than the IK alone, the same result twice, and no hand on a glove-free frame.
    Measured (tiny fixture, rounds 2, weight 12): 2-D 7.15 px (IK) -> 4.37 px, 3-D 37.1 mm -> 32.9 mm."""
    from colorglove.pipeline.rendering.camera_effects import make_background
    from colorglove.runtime.tracker import Tracker

    refine = dict(label_refine_rounds=2, label_refine_weight=12.0)
    ik = _track_all(tiny_artifacts, replay_between, ik=True, exact=True)
    refined = _track_all(tiny_artifacts, replay_between, ik=True, exact=True, **refine)
    again = _track_all(tiny_artifacts, replay_between, ik=True, exact=True, **refine)
    print(f"exact labels: 2-D px IK {ik[:, 0].mean():.2f} refined {refined[:, 0].mean():.2f}; "
          f"3-D mm IK {ik[:, 1].mean():.2f} refined {refined[:, 1].mean():.2f}")
    np.testing.assert_array_equal(refined, again)
    assert refined[:, 0].mean() < ik[:, 0].mean()
    assert refined[:, 1].mean() < ik[:, 1].mean()
    tr = Tracker.from_artifacts(tiny_artifacts, **refine)
    frames = replay_between[0]
    first = tr.process(frames[0])
    assert "refine" in first.timings_ms
    # the refined fit is scored by the model fitted on refined tracking, the plain one by the other
    from colorglove.runtime import confidence as conf_model

    assert conf_model.MODEL_REFINED != conf_model.MODEL
    assert first.confidence == pytest.approx(float(conf_model.MODEL_REFINED.predict(first.confidence_features)))
    plain = Tracker.from_artifacts(tiny_artifacts).process(frames[0])
    assert plain.confidence == pytest.approx(float(conf_model.MODEL.predict(plain.confidence_features)))
    assert tr.process(make_background("plain", np.random.default_rng(3), 640, 480)).found is False
    assert tr.process(np.random.default_rng(4).integers(0, 256, (480, 640, 3), dtype=np.uint8)).found is False


def test_every_result_has_per_stage_timings(tracker, replay):
    frames, _, _ = replay
    tracker.reset()
    for frame in frames:
        result = tracker.process(frame)
        assert set(result.timings_ms) >= (FOUND_STAGES if result.found else {"normalize", "total"})
        assert all(np.isfinite(v) and v >= 0 for v in result.timings_ms.values())
        parts = sum(v for k, v in result.timings_ms.items() if k != "total")
        assert result.timings_ms["total"] >= 0.99 * parts - 1e-3  # the stages add up to no more than the total


def test_a_loaded_tracker_gives_back_the_compiler_and_imports_no_scipy_rotation(replay, tiny_artifacts, tmp_path):
    """Tracker.from_artifacts gives LLVM's code pages back after loading (issue 18's memory), and
    tracking is bit for bit the same as with them kept; nothing it runs per frame imports
    ``scipy.spatial.transform`` (24 MB resident)."""
    import subprocess
    import sys
    import textwrap

    frames, _, _ = replay
    np.save(tmp_path / "frames.npy", np.stack(frames))
    script = textwrap.dedent(f"""
        import sys, numpy as np
        from colorglove.runtime.tracker import Tracker
        frames = np.load({str(tmp_path / "frames.npy")!r})

        def track(tracker):
            tracker.reset()
            return [tracker.process(f) for f in frames]

        def equal(u, v):
            return (u is None and v is None) or (u is not None and v is not None and np.array_equal(u, v, equal_nan=True))

        def same(a, b):
            return all(x.found == y.found and equal(x.pose, y.pose) and equal(x.keypoints_mm, y.keypoints_mm)
                       for x, y in zip(a, b))

        kept = Tracker.from_artifacts({str(tiny_artifacts)!r}, keep_compiler_pages=True)
        released = Tracker.from_artifacts({str(tiny_artifacts)!r})
        a, b = track(kept), track(released)
        assert sum(r.found for r in a) > 0
        assert same(a, b), "tracking changed with the compiler's pages released"
        assert "scipy.spatial.transform" not in sys.modules, "tracking imported scipy's Rotation"
        print("ok")
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("ok")
