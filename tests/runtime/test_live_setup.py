"""The first live run: finding the database, a user's colour calibration that stands, any frame size."""

from __future__ import annotations

import logging
import shutil

import numpy as np
import pytest

from colorglove.runtime import artifacts as art
from colorglove.runtime.camera import Camera
from colorglove.runtime.live_setup import (
    USER_COLORS_FILENAME,
    NoDatabaseError,
    camera_for_size,
    color_table_file,
    find_artifacts,
)

TRACKER_FILES = ("glove.h5", "database.h5", "codes.h5", "colors.h5")  # what has_database asks for


def test_track_without_artifacts_finds_the_small_database_or_says_how_to_build_one(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(NoDatabaseError, match=r"`make demo` .*builds the small one .*about 5 minutes.*"
                       r"`make build-database` .*the full one .*about 30 minutes"):
        find_artifacts(None)
    (tmp_path / "artifacts" / "small").mkdir(parents=True)
    for name in TRACKER_FILES:
        (tmp_path / "artifacts" / "small" / name).touch()
    assert str(find_artifacts(None)) == "artifacts/small"
    for name in TRACKER_FILES:
        (tmp_path / "artifacts" / name).touch()
    assert str(find_artifacts(None)) == "artifacts"  # the full database wins once it is built
    assert str(find_artifacts(tmp_path / "elsewhere")) == str(tmp_path / "elsewhere")  # named: taken as is


def test_a_user_calibration_is_preferred_to_the_synthetic_one(tmp_path):
    assert color_table_file(tmp_path) == (tmp_path / "colors.h5", "synthetic")
    (tmp_path / USER_COLORS_FILENAME).touch()
    assert color_table_file(tmp_path) == (tmp_path / USER_COLORS_FILENAME, "user")


def test_a_frame_size_without_calibration_gets_the_default_webcam_scaled_with_a_warning(caplog, monkeypatch):
    from colorglove.runtime import live_setup

    monkeypatch.setattr(live_setup, "_warned", set())  # warned once per size and process: another test may have
    calibrated = Camera(640, 480, 600.0, 601.0, 320.0, 240.0)
    assert camera_for_size(calibrated, 640, 480) is calibrated
    with caplog.at_level(logging.WARNING, logger="colorglove"):
        hd = camera_for_size(calibrated, 1280, 720)
    assert (hd.width, hd.height) == (1280, 720)
    assert hd.fx == pytest.approx(2 * Camera.default().fx) and hd.fx == hd.fy  # same field of view, square pixels
    assert (hd.cx, hd.cy) == (639.5, 359.5)
    assert "no camera calibration for 1280x720 frames" in caplog.text


@pytest.fixture
def user_folder(tiny_artifacts, tmp_path):
    """A copy of the tiny artifacts that a user may write into."""
    folder = tmp_path / "art"
    shutil.copytree(tiny_artifacts, folder)
    return folder


def test_track_works_straight_after_calibrate_colors_and_a_build_keeps_the_calibration(
        user_folder, tiny_config, tmp_path):
    from colorglove.apps.build import build_all
    from colorglove.pipeline.stages import calibrate_colors
    from colorglove.runtime.track_loop import track_source
    from colorglove.runtime.tracker import Tracker

    clip = user_folder / "training" / "medley-cluttered"
    synthetic = art.read_content_hash(user_folder / "colors.h5")
    out = calibrate_colors.run(tiny_config, user_folder, [clip], n_train=4, n_test=2, user=True)
    assert out == user_folder / USER_COLORS_FILENAME
    assert art.read_content_hash(user_folder / "colors.h5") == synthetic  # the build's table is untouched
    with art.open_artifact(out, "colorglove.colors") as a:
        assert a.attrs["calibration"] == "user" and "colorglove" in a.attrs["glove"]
        user_hash = a.attrs["content_hash"]
    tracker = Tracker.from_artifacts(user_folder)  # priors.h5 and letters.h5 are not stale
    assert tracker.colors_source == "user"
    summary = track_source(str(clip / "video.avi"), user_folder, tmp_path / "t.jsonl", max_frames=10,
                           pipelined=False)
    assert "10 frames" in summary and "hand found in 0" not in summary
    build_all(tiny_config, user_folder)
    assert art.read_content_hash(user_folder / USER_COLORS_FILENAME) == user_hash
    assert Tracker.from_artifacts(user_folder).colors_source == "user"


def test_the_tracker_refuses_a_database_built_for_another_glove(user_folder):
    import h5py

    from colorglove.runtime.glove_design import GloveId, GloveMismatchError
    from colorglove.runtime.tracker import Tracker

    with h5py.File(user_folder / "glove.h5", "a") as f:  # not in the content hash: nothing goes stale
        f.attrs["glove"] = GloveId("colorglove", 0, "a" * 64).to_json()
    with pytest.raises(GloveMismatchError, match=r"was built for glove colorglove v0 \(design aaaaaaaaaaaa\)"):
        Tracker.from_artifacts(user_folder)


def test_a_1280x720_clip_tracks_as_well_as_the_same_motion_at_640x480(tiny_artifacts, tiny_config, tiny_overrides,
                                                                     tmp_path):
    """The same poses (camera frame, mm) rendered at both sizes with the same field of view: the HD clip,
    tracked with the default webcam scaled to 1280x720, is as accurate, depth included."""
    from colorglove.pipeline.bench.evaluate import evaluate_clip
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.config import resolve
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import open_source

    vga = synth.run(tiny_config, tiny_artifacts, tmp_path / "vga", motion="medley", background="plain")
    poses = np.array([r["pose"] for r in synth.read_truth(vga)])
    np.save(tmp_path / "medley.npy", poses)
    hd_cfg = resolve("small", [*tiny_overrides, "synth.width=1280", "synth.height=720"])
    hd = synth.run(hd_cfg, tiny_artifacts, tmp_path / "hd", poses_file=tmp_path / "medley.npy", background="plain")
    assert np.allclose([r["pose"] for r in synth.read_truth(hd)], poses)
    _, _, frame = next(iter(open_source(str(hd / "video.avi"))))
    assert frame.shape == (720, 1280, 3)
    m_vga = evaluate_clip(tiny_artifacts, vga, variants=("ik_smooth",))["ik_smooth"]
    m_hd = evaluate_clip(tiny_artifacts, hd, variants=("ik_smooth",))["ik_smooth"]
    assert m_hd["found_rate"] >= m_vga["found_rate"] - 0.05
    assert m_hd["mpjpe_mm"] <= m_vga["mpjpe_mm"] * 1.15 + 1.0, (m_hd, m_vga)
    assert m_hd["wrist_mm"] <= m_vga["wrist_mm"] * 1.25 + 5.0, (m_hd, m_vga)  # depth: the right focal length
    r = Tracker.from_artifacts(tiny_artifacts).process(frame)
    assert r.found and np.all(r.keypoints_px.max(axis=0) <= (1280 * 1.2, 720 * 1.2))
    assert r.image_size == (1280, 720)  # what track's header takes its camera from


class _SizeTracker:
    """Stands in for Tracker in track_source: no hand, and the frame's size, as Tracker.process reports it."""

    camera = Camera.default()
    colors_source = "user"

    def camera_for(self, width, height):
        return camera_for_size(self.camera, width, height)

    def camera_of(self, size):
        return self.camera if size is None else self.camera_for(*size)

    def set_hand_length(self, mm):
        pass

    def process(self, frame):
        from colorglove.runtime.tracker import TrackResult

        return TrackResult(found=False, image_size=(frame.shape[1], frame.shape[0]))


@pytest.mark.parametrize("hand", ["right", "left"])
def test_the_track_header_gives_the_camera_of_the_frames_own_size(monkeypatch, tmp_path, hand):
    """A 1280x720 clip's JSONL says 1280x720 and the scaled webcam's intrinsics, not the 640x480
    calibration's: its keypoints_px are pixels of the 1280x720 frame."""
    import json

    import cv2

    from colorglove.runtime import track_loop

    clip = tmp_path / "hd"
    clip.mkdir()
    for i in range(3):
        cv2.imwrite(str(clip / f"{i:03d}.png"), np.full((720, 1280, 3), 40 * i, np.uint8))
    monkeypatch.setattr(track_loop.Tracker, "from_artifacts", staticmethod(lambda folder, **kw: _SizeTracker()))
    track_loop.track_source(str(clip), tmp_path, tmp_path / "t.jsonl", pipelined=False, hand=hand)
    header = json.loads((tmp_path / "t.jsonl").read_text().splitlines()[0])
    assert header["image_size"] == [1280, 720]
    cam = header["camera"]
    assert (cam["width"], cam["height"], cam["cx"], cam["cy"]) == (1280, 720, 639.5, 359.5)
    assert cam["fx"] == pytest.approx(2 * Camera.default().fx)



def test_a_hand_length_scales_the_tracked_hand_and_its_distance(tiny_artifacts):
    """One measurement: the same image of a hand 10% longer is a hand 10% farther away, with 10% longer bones."""
    from colorglove.runtime.errors import InputError
    from colorglove.runtime.hand import Keypoint
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import open_source

    _, _, frame = next(iter(open_source(str(tiny_artifacts / "training" / "medley-plain" / "video.avi"))))
    tracker = Tracker.from_artifacts(tiny_artifacts, ik=False)
    base = tracker.process(frame)
    tracker.set_hand_length(209.0)
    kp = tracker.glove.rest_keypoints
    assert np.linalg.norm(kp[Keypoint.MIDDLE_TIP] - kp[Keypoint.WRIST]) == pytest.approx(209.0)
    tracker.reset()
    big = tracker.process(frame)
    assert np.allclose(big.pose_nn[:3], 1.1 * base.pose_nn[:3])
    assert np.allclose(big.pose_nn[3:], base.pose_nn[3:])  # the same shape and orientation
    assert np.allclose(big.keypoints_px, base.keypoints_px, atol=0.5)  # and the same picture
    with pytest.raises(InputError, match="hand length must be 100..300 mm"):
        tracker.set_hand_length(19.0)
    tracker.set_hand_length(None)
    assert tracker.hand_scale == 1.0


def test_glove_scaled_keeps_the_patches():
    from colorglove.runtime.glove import Glove

    g = Glove(rest_vertices=np.ones((3, 3), np.float32), faces=np.array([[0, 1, 2]], np.int32),
              weights=np.ones((3, 16), np.float32) / 16, face_patch=np.zeros(1, np.int16),
              patch_color=np.array([1, 1], np.uint8), rest_keypoints=np.ones((21, 3)), joint_axes=np.zeros((5, 4, 3)))
    s = g.scaled(0.9)
    assert np.allclose(s.rest_vertices, 0.9) and np.allclose(s.rest_keypoints, 0.9)
    assert s.face_patch is g.face_patch and s.patch_color is g.patch_color


def test_track_set_takes_the_trackers_own_keys_checked_and_refuses_the_builds():
    from colorglove.runtime.errors import ConfigError
    from colorglove.runtime.tracker import TrackerSettings

    got = TrackerSettings.overrides(["track.label_refine_rounds=2", "search.k=5", "track.label_refine_weight=12"])
    assert got == {"label_refine_rounds": 2, "k": 5, "label_refine_weight": 12.0}
    assert isinstance(got["label_refine_weight"], float)  # an int where a float is wanted
    assert TrackerSettings().replace(**got).label_refine_rounds == 2
    with pytest.raises(ConfigError, match="the build's"):
        TrackerSettings.overrides(["poses.n_database=5000"])
    with pytest.raises(ConfigError, match="out of range"):
        TrackerSettings.overrides(["track.label_refine_rounds=99"])
    with pytest.raises(ConfigError, match="must be bool"):
        TrackerSettings.overrides(["track.ik=3"])
    with pytest.raises(ConfigError, match="section.key=value"):
        TrackerSettings.overrides(["refine"])


def test_track_set_runs_the_tracker_with_the_setting(tiny_artifacts, tmp_path):
    """`colorglove track --set track.label_refine_rounds=2`: the run refines (other poses than without)."""
    import json

    from colorglove.runtime.track_loop import track_source

    clip = str(tiny_artifacts / "training" / "medley-plain" / "video.avi")
    track_source(clip, tiny_artifacts, tmp_path / "plain.jsonl", pipelined=False, max_frames=6)
    track_source(clip, tiny_artifacts, tmp_path / "refined.jsonl", pipelined=False, max_frames=6,
                 options={"label_refine_rounds": 2})

    def poses(name):
        return [json.loads(line).get("pose") for line in (tmp_path / name).read_text().splitlines()[1:]]

    plain, refined = poses("plain.jsonl"), poses("refined.jsonl")
    assert len(plain) == len(refined) == 6 and any(p is not None for p in plain)
    assert any(p != r for p, r in zip(plain, refined, strict=True))
