"""Stage `synth`: ground truth consistent with its camera, label masks on the glove, determinism, every motion.

Clips are rendered from the session's ``tiny_artifacts`` glove into temporary folders.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from colorglove.pipeline.authoring.motions import MOTIONS
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import LOWER_LIMITS, N_KEYPOINTS, UPPER_LIMITS

#: Length of the shared test clip, s (15 frames at 30 fps).
CLIP_SECONDS = 0.5
#: Length of each per-motion clip, s.
MOTION_CLIP_SECONDS = 0.2
#: HSV saturation (0..255) above which a pixel looks like a fully saturated glove colour;
#: the plain background and the skin-coloured forearm stay well below it.
GLOVE_SATURATION = 100
#: Smallest fraction of frames whose 21 keypoints all project inside the image.
MIN_IN_FRAME = 0.9


@pytest.fixture(scope="module")
def clip(tiny_config, tiny_artifacts, tmp_path_factory):
    from colorglove.pipeline.stages import synth

    out = tmp_path_factory.mktemp("synth") / "medley"
    return synth.run(tiny_config, tiny_artifacts, out, motion="medley", background="plain", seconds=CLIP_SECONDS)


def _in_image(px: np.ndarray, width: int, height: int) -> np.ndarray:
    """(..., 21, 2) pixels -> (...,) bool: every keypoint inside the image."""
    return ((px[..., 0] >= 0) & (px[..., 0] <= width - 1) & (px[..., 1] >= 0) & (px[..., 1] <= height - 1)).all(-1)


def test_clip_files_and_frame_count(clip):
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.video import read_video

    meta = json.loads((clip / "meta.json").read_text())
    n = int(round(CLIP_SECONDS * meta["fps"]))
    assert meta["frames"] == n
    truth = synth.read_truth(clip)
    assert [r["index"] for r in truth] == list(range(n))
    assert len(sorted((clip / "labels").glob("*.png"))) == n
    frames = read_video(clip / "video.avi")
    assert len(frames) == n
    assert frames[0].shape == (meta["camera"]["height"], meta["camera"]["width"], 3)
    assert not (clip.parent / (clip.name + ".partial")).exists()


def test_truth_2d_keypoints_are_projections_of_the_3d_keypoints(clip):
    from colorglove.pipeline.stages import synth

    meta = json.loads((clip / "meta.json").read_text())
    c = meta["camera"]
    k = np.array([[c["fx"], 0.0, c["cx"]], [0.0, c["fy"], c["cy"]], [0.0, 0.0, 1.0]])
    for rec in synth.read_truth(clip):
        mm = np.array(rec["keypoints_mm"], dtype=np.float64)
        px = np.array(rec["keypoints_px"], dtype=np.float64)
        assert mm.shape == (N_KEYPOINTS, 3) and px.shape == (N_KEYPOINTS, 2)
        assert (mm[:, 2] > 100).all()  # in front of the camera
        projected, _ = cv2.projectPoints(mm, np.zeros(3), np.zeros(3), k, np.zeros(5))
        # both are rounded to 3 decimals in the file: 1e-3 mm is ~1e-3 px at these depths
        np.testing.assert_allclose(px, projected[:, 0, :], atol=5e-3)


def test_label_masks_lie_on_the_glove_colours_of_the_frame(clip):
    from colorglove.pipeline.stages.calibrate_colors import read_label_png
    from colorglove.runtime.video import read_video

    frames = read_video(clip / "video.avi")
    kernel = np.ones((5, 5), np.uint8)
    on_glove = on_glove_n = off_glove = off_glove_n = 0
    for i, frame in enumerate(frames):
        labels = read_label_png(clip / "labels" / f"{i:06d}.png")
        glove = labels > 0
        assert glove.sum() > 500, f"frame {i}: hardly any glove in the label mask"
        saturated = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)[..., 1] > GLOVE_SATURATION
        # away from the edges, where blur, feathering and MJPG mix glove and background
        inner = cv2.erode(glove.astype(np.uint8), kernel) > 0
        outer = cv2.dilate(glove.astype(np.uint8), kernel, iterations=2) == 0
        on_glove += int(saturated[inner].sum())
        on_glove_n += int(inner.sum())
        off_glove += int(saturated[outer].sum())
        off_glove_n += int(outer.sum())
    # measured on this clip: 0.98 on the glove, 0.02 off it (the forearm's shaded edge)
    assert on_glove / on_glove_n >= 0.9
    assert off_glove / off_glove_n <= 0.05


def test_same_seed_gives_the_same_clip(clip, tiny_config, tiny_artifacts, tmp_path, tiny_overrides):
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.video import read_video

    again = synth.run(tiny_config, tiny_artifacts, tmp_path / "again", motion="medley", background="plain",
                      seconds=CLIP_SECONDS)
    assert (again / "truth.jsonl").read_bytes() == (clip / "truth.jsonl").read_bytes()
    assert (again / "meta.json").read_text() == (clip / "meta.json").read_text()
    names = sorted(p.name for p in (clip / "labels").glob("*.png"))
    assert names == sorted(p.name for p in (again / "labels").glob("*.png"))
    for name in names:
        assert (again / "labels" / name).read_bytes() == (clip / "labels" / name).read_bytes()
    for a, b in zip(read_video(clip / "video.avi"), read_video(again / "video.avi"), strict=True):
        np.testing.assert_array_equal(a, b)
    # and another seed gives another clip
    from colorglove.runtime.config import resolve

    other = resolve("small", [*tiny_overrides, "project.seed=1"])
    third = synth.run(other, tiny_artifacts, tmp_path / "other", motion="medley", background="plain",
                      seconds=CLIP_SECONDS)
    assert (third / "truth.jsonl").read_bytes() != (clip / "truth.jsonl").read_bytes()


@pytest.mark.parametrize("motion", MOTIONS)
def test_every_motion_stays_in_limits_and_in_frame(motion, tiny_config, tiny_artifacts, tmp_path):
    from colorglove.pipeline.authoring.motions import make_motion
    from colorglove.pipeline.stages import synth
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.glove import Glove
    from colorglove.runtime.hand import forward_kinematics

    out = synth.run(tiny_config, tiny_artifacts, tmp_path / motion, motion=motion, background="plain",
                    seconds=MOTION_CLIP_SECONDS)
    meta = json.loads((out / "meta.json").read_text())
    w, h = meta["camera"]["width"], meta["camera"]["height"]
    truth = synth.read_truth(out)
    assert len(truth) == int(round(MOTION_CLIP_SECONDS * meta["fps"]))
    poses = np.array([r["pose"] for r in truth])
    assert ((poses >= LOWER_LIMITS - 1e-6) & (poses <= UPPER_LIMITS + 1e-6)).all()
    assert _in_image(np.array([r["keypoints_px"] for r in truth]), w, h).mean() >= MIN_IN_FRAME
    assert all(sum(r["patch_visible"]) >= 4 for r in truth)  # the glove is seen, not just its keypoints
    # the whole default-length motion (10 s, no rendering needed) for the same seed as the clip
    glove = Glove.load(art.default_path(tiny_artifacts, "colorglove.glove"))
    rng = np.random.default_rng(seed_for(tiny_config, f"synth:{motion}:plain"))
    fps = tiny_config["synth"]["fps"]
    q = make_motion(motion, int(10 * fps), fps, rng, glove.rest_keypoints)
    assert ((q >= LOWER_LIMITS - 1e-9) & (q <= UPPER_LIMITS + 1e-9)).all()
    camera = synth.camera_for(tiny_config)
    px = np.stack([camera.project(forward_kinematics(x, glove.skeleton)) for x in q])
    assert _in_image(px, w, h).mean() >= MIN_IN_FRAME


def test_a_replayed_pose_file_is_current_until_its_content_changes(tiny_config, tiny_artifacts, tmp_path):
    """Clips replayed from a pose file are reused (the letter library and the finger-spelling
    bench replay dozens): current for the same file content, rendered again when it changes."""
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.glove import Glove
    from colorglove.runtime.hand import N_DOF

    glove = Glove.load(tiny_artifacts / "glove.h5")
    q = np.zeros((4, N_DOF))
    q[:, 2] = 550.0
    q[:, 3:6] = [np.pi, 0.0, 0.0]  # palm to the camera, fingers up
    q[:, 0:3] -= glove.rest_keypoints[[0, 5, 9, 13, 17]].mean(axis=0) * [1, -1, -1]
    np.save(tmp_path / "held.npy", q)
    clip = synth.run(tiny_config, tiny_artifacts, tmp_path / "held", poses_file=tmp_path / "held.npy")
    assert json.loads((clip / "meta.json").read_text())["frames"] == 4
    stamp = (clip / "video.avi").stat().st_mtime_ns
    synth.run(tiny_config, tiny_artifacts, tmp_path / "held", poses_file=tmp_path / "held.npy")
    assert (clip / "video.avi").stat().st_mtime_ns == stamp  # current: skipped
    np.save(tmp_path / "held.npy", q[:3])
    synth.run(tiny_config, tiny_artifacts, tmp_path / "held", poses_file=tmp_path / "held.npy")
    assert json.loads((clip / "meta.json").read_text())["frames"] == 3
    # The clip's stamp.json (colorglove.runtime.stamps) decides; one made before clips had stamps
    # is kept when its meta.json is what this run would write, and gets its stamp.
    from colorglove.runtime.stamps import Stamp, read_stamp, write_stamp

    stamp = read_stamp(clip)
    assert stamp is not None and stamp.inputs["poses"] == json.loads((clip / "meta.json").read_text())["poses_sha256"]
    (clip / "stamp.json").unlink()
    mtime = (clip / "video.avi").stat().st_mtime_ns
    synth.run(tiny_config, tiny_artifacts, tmp_path / "held", poses_file=tmp_path / "held.npy")
    assert (clip / "video.avi").stat().st_mtime_ns == mtime and read_stamp(clip) == stamp
    write_stamp(clip, Stamp(stamp.depends, stamp.inputs, "older synth code"))
    synth.run(tiny_config, tiny_artifacts, tmp_path / "held", poses_file=tmp_path / "held.npy")
    assert (clip / "video.avi").stat().st_mtime_ns != mtime and read_stamp(clip) == stamp


def test_a_clip_holding_the_letter_librarys_tracked_cache_is_replaceable(tmp_path):
    """The letter library keeps tracked.npz in its clip folders; synth may replace such a clip."""
    from colorglove.pipeline.stages.synth import _refuse_foreign

    clip = tmp_path / "t00-abc-plain"
    (clip / "labels").mkdir(parents=True)
    for name in ("video.avi", "truth.jsonl", "meta.json", "stamp.json", "tracked.npz"):
        (clip / name).write_bytes(b"x")
    _refuse_foreign(clip)  # no error
    (clip / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="notes.txt"):
        _refuse_foreign(clip)
