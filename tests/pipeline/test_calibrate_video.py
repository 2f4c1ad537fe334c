"""colorglove.pipeline.stages.calibrate_video: colour calibration from a video without masks."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.pipeline.stages.calibrate_video import (
    VideoCalibrationError,
    glove_pixels,
    match_clusters,
    palette_chong,
    provisional_masks,
)
from colorglove.runtime.glove import PALETTE_RGB


def test_clusters_match_the_glove_colours_under_an_unknown_illuminant():
    """The ten colours seen through one Chong translation (a brightness and white-balance change), plus
    clusters of skin-like clutter far from every colour: each colour finds its cluster, the clutter is
    background."""
    rng = np.random.default_rng(0)
    palette = palette_chong(PALETTE_RGB[1:])
    t = np.array([25.0, -15.0, 10.0])
    order = rng.permutation(10)
    centres = palette[order] + t + rng.normal(0, 2.0, (10, 3))
    far = palette.mean(axis=0) + t + np.array([[0, 0, 40.0], [0, 40.0, 0]])
    labels, found_t = match_clusters(np.concatenate([centres, far]), palette)
    assert labels[:10].tolist() == (order + 1).tolist()
    assert labels[10:].tolist() == [0, 0]
    assert np.allclose(found_t, t, atol=3.0)


def test_a_clipped_hue_group_finds_its_clusters_by_a_translation_of_its_own():
    """Under a strong cast a camera clips one channel and a whole hue group moves together, away from
    the others' translation (measured: red..lime 16-18 off under 2,800 K): with at least three colours
    agreeing, the group is matched by its own translation; a lone stray cluster is not."""
    from colorglove.pipeline.stages.calibrate_video import SECOND_GROUP_MIN

    rng = np.random.default_rng(1)
    palette = palette_chong(PALETTE_RGB[1:])
    t = np.array([0.0, -13.0, 18.0])
    shift = np.zeros((10, 3))
    warm = [0, 1, 2, 3]  # red, orange, yellow, lime
    shift[warm] = [14.0, -8.0, -10.0]  # 19 away: beyond ONE_TO_ONE_MAX
    centres = palette + t + shift + rng.normal(0, 1.0, (10, 3))
    skin = palette.mean(axis=0) + t + np.array([0.0, 40.0, 0.0])
    labels, _ = match_clusters(np.concatenate([centres, skin[None]]), palette)
    assert labels.tolist() == [*range(1, 11), 0]
    # only two colours shifted: too few to trust a translation of their own
    assert SECOND_GROUP_MIN == 3
    two = palette + t + rng.normal(0, 1.0, (10, 3))
    two[[0, 1]] += [14.0, -8.0, -10.0]
    labels, _ = match_clusters(two, palette)
    assert labels[2:].tolist() == list(range(3, 11)) and labels[:2].tolist() == [0, 0]


def test_glove_pixels_differ_from_the_background_and_are_saturated():
    bg = np.full((20, 20, 3), 120, np.uint8)
    frame = bg.copy()
    frame[5:12, 5:12] = (20, 50, 230)  # a saturated blue patch (BGR)
    frame[14:18, 14:18] = (150, 160, 170)  # a grey object: moved, but not glove paint
    fg = glove_pixels([frame], bg)[0]
    assert fg[6:11, 6:11].all() and not fg[14:18, 14:18].any() and not fg[0:4, 0:4].any()


def test_a_video_without_some_colour_says_which():
    frame = np.zeros((40, 40, 3), np.uint8)
    frame[:, :20] = PALETTE_RGB[1][::-1]  # red only
    frame[:, 20:] = PALETTE_RGB[6][::-1]  # and cyan
    frame = np.clip(frame + np.random.default_rng(1).integers(-8, 9, frame.shape), 0, 255).astype(np.uint8)
    with pytest.raises(VideoCalibrationError, match="no pixels of .*yellow.*violet.*were found"):
        provisional_masks([frame] * 3, [np.ones((40, 40), bool)] * 3, PALETTE_RGB[1:], seed=0)


def test_a_table_that_tracks_no_frame_well_is_refused(monkeypatch, tmp_path):
    """The refinement's gates: when the provisional table tracks fewer than 3 frames well, the
    calibration fails with what to do instead of writing a table the tracker cannot use."""
    from types import SimpleNamespace

    from colorglove.pipeline.stages import calibrate_video
    from colorglove.runtime import tracker as tracker_mod

    lost = SimpleNamespace(found=False, n_correspondences=0, reprojection_px=float("nan"))
    fake = SimpleNamespace(process=lambda frame: lost, table=None, glove=None, reset=lambda: None)
    monkeypatch.setattr(tracker_mod.Tracker, "from_artifacts", classmethod(lambda cls, folder: fake))
    frames = [np.zeros((8, 8, 3), np.uint8)] * 5
    with pytest.raises(VideoCalibrationError, match=r"track only 0 of 5 frames well .*white balance to auto"):
        calibrate_video._refine(tmp_path, frames, table=None, seed=0, background_frames=[])


def test_a_brighter_frame_does_not_make_the_whole_background_foreground():
    """Auto exposure hunting: a hand frame 0.5 EV brighter than the empty scene is foreground only
    where the glove is (the background is matched to the frame's exposure first)."""
    rng = np.random.default_rng(2)
    bg = rng.integers(60, 160, (30, 30, 3)).astype(np.uint8)
    frame = np.clip(bg.astype(np.float32) * 1.41, 0, 255).astype(np.uint8)
    frame[10:20, 10:20] = (30, 40, 220)  # a saturated red patch (BGR)
    fg = glove_pixels([frame], bg)[0]
    assert fg[11:19, 11:19].all()
    assert fg.sum() <= 100


def test_grey_world_gains_measure_the_cast_of_the_empty_scene():
    from colorglove.pipeline.rendering.camera_effects import linear_to_srgb, srgb_to_linear
    from colorglove.pipeline.stages.calibrate_video import grey_world_gains

    rng = np.random.default_rng(3)
    grey = rng.integers(40, 200, (20, 20, 1)).repeat(3, axis=2).astype(np.uint8)
    cast = np.array([1.4, 0.95, 0.5])  # R, G, B: a warm cast in linear light
    lin = srgb_to_linear(grey[..., ::-1].astype(np.float32) / 255.0) * cast
    warm = (linear_to_srgb(np.clip(lin, 0, 1)) * 255).round().astype(np.uint8)[..., ::-1]
    g = grey_world_gains(warm)
    assert np.allclose(g, cast / cast.mean(), rtol=0.03)
    assert np.allclose(grey_world_gains(grey), 1.0, atol=0.01)


def test_match_features_are_mostly_blind_to_brightness():
    """Exposure and shading move a colour along the brightness direction, which the matching
    features weigh by BRIGHTNESS_WEIGHT: the same paint at two exposures is closer in them than
    in plain Chong coordinates, by about that factor, and two hues stay apart."""
    from colorglove.pipeline.stages.calibrate_video import BRIGHTNESS_WEIGHT, match_features
    from colorglove.runtime.colorspace import bgr_to_chong

    dark, bright, other = np.array([[40, 60, 150], [80, 120, 255], [150, 60, 40]], np.uint8)
    px = np.stack([dark, bright, other])
    f, c = match_features(px), bgr_to_chong(px).astype(np.float64)
    assert np.linalg.norm(f[0] - f[1]) < 0.6 * np.linalg.norm(c[0] - c[1])
    assert np.linalg.norm(f[0] - f[2]) > 3 * np.linalg.norm(f[0] - f[1])
    assert 0.0 < BRIGHTNESS_WEIGHT < 1.0


def test_an_affine_camera_response_is_matched_again_under_a_fitted_map():
    """A colour matrix and gamma are not a translation of the features: with the palette's
    saturation stretched 1.4 times (about its mean, plus a translation) blue and violet land too
    far from where the translation puts them and are lost without the affine rematch; with it
    every colour finds its cluster and a grey clutter cluster stays background.  (At 1.5 times
    the translation's first guess is too wrong for the rematch to recover.)"""
    from colorglove.pipeline.stages import calibrate_video
    from colorglove.pipeline.stages.calibrate_video import match_features

    rng = np.random.default_rng(4)
    palette = match_features(np.asarray(PALETTE_RGB[1:], np.uint8)[:, ::-1])
    centre = palette.mean(axis=0)
    seen = centre + 1.4 * (palette - centre) + np.array([2.0, -3.0, 1.0]) + rng.normal(0, 0.5, (10, 3))
    clusters = np.concatenate([seen, centre[None] + [0.0, 0.0, 3.0]])
    labels, _ = match_clusters(clusters, palette)
    assert labels.tolist() == [*range(1, 11), 0]
    assert calibrate_video.AFFINE_ROUNDS > 0


def test_the_refinement_keeps_the_table_that_tracked_best(monkeypatch, tmp_path):
    """Round 2 tracks with round 1's table; when that tracks fewer frames well than the
    provisional table did, the provisional table is kept (never a table that got worse)."""
    from types import SimpleNamespace

    from colorglove.pipeline.stages import calibrate_video
    from colorglove.runtime import tracker as tracker_mod

    good = SimpleNamespace(found=True, n_correspondences=20, reprojection_px=1.0)
    lost = SimpleNamespace(found=False, n_correspondences=0, reprojection_px=float("nan"))
    fake = SimpleNamespace(table=None, glove=None, reset=lambda: None)
    fake.process = lambda frame: good if fake.table == "provisional" else lost
    monkeypatch.setattr(tracker_mod.Tracker, "from_artifacts", classmethod(lambda cls, folder: fake))
    monkeypatch.setattr(calibrate_video, "_refine_round",
                        lambda tracker, frames, good, seed, bg: ("refined", {"frames": len(good)}))
    frames = [np.zeros((8, 8, 3), np.uint8)] * 5
    table, info = calibrate_video._refine(tmp_path, frames, table="provisional", seed=0, background_frames=[],
                                          rounds=3)
    assert table == "provisional" and info["well_tracked"] == [5, 0]


def test_a_warm_webcam_clip_calibrates_from_video_about_as_well_as_from_masks(tiny_artifacts, tiny_config, tmp_path):
    """Under a 2,800 K cast the video route used to refuse (its provisional table tracked no frame;
    glove-pixel accuracy 0.44 where masks reached 0.81, docs/webcam.md).  Now its table, without
    the tracker's refinement (the tiny database tracks too poorly to refine on), labels the
    clip's glove pixels within 0.1 of the table calibrated from 8 painted masks of the same clip."""
    from colorglove.pipeline.bench import webcam
    from colorglove.pipeline.stages import calibrate_colors, calibrate_video
    from colorglove.pipeline.stages.calibrate_colors import evaluate, labelled_frames
    from colorglove.runtime.tracker import Tracker

    _scene, base, n_hand = webcam.calibration_clips(tiny_config, tiny_artifacts, tmp_path, calibration_seconds=1.5)
    calib, calib_hand = webcam.condition_calibration(tiny_config, base, tmp_path, "warm", n_hand)
    masks_art = webcam.linked_artifacts(tiny_artifacts, tmp_path / "art-masks")
    video_art = webcam.linked_artifacts(tiny_artifacts, tmp_path / "art-video")
    calibrate_colors.run(tiny_config, masks_art, [calib_hand], n_train=8, n_test=4, user=True, overwrite=True)
    calibrate_video.run(tiny_config, video_art, str(calib / "video.avi"), empty_seconds=webcam.EMPTY_SECONDS,
                        refine=False, review=tmp_path / "review.png", overwrite=True)
    images, masks = labelled_frames([calib_hand], 6, np.random.default_rng(5))
    acc = {name: evaluate(Tracker.from_artifacts(folder).table, images, masks)["glove_pixel_accuracy"]
           for name, folder in (("masks", masks_art), ("video", video_art))}
    assert acc["video"] >= acc["masks"] - 0.1, acc
    assert (tmp_path / "review.png").is_file()


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
def test_a_fitted_camera_model_undoes_another_colour_matrix_and_gamma():
    """The palette through the ``matrix`` webcam's colour matrix and gamma 1.8 (each colour lit
    and in shade, plus two clutter clusters): the translation swaps magenta and pink; the first
    labelling under a fitted camera (``camera_candidates``) has them right in both lights, every
    colour a cluster, the clutter background."""
    from colorglove.pipeline.rendering.camera_effects import OTHER_COLOR_MATRIX, srgb_to_linear
    from colorglove.pipeline.stages.calibrate_video import camera_candidates, match_features

    rng = np.random.default_rng(6)
    lin = srgb_to_linear(PALETTE_RGB[1:].astype(np.float32) / 255.0)
    encoded = np.clip(lin @ np.asarray(OTHER_COLOR_MATRIX, np.float32).T, 0, 1) ** (1 / 1.8)
    lit = match_features((encoded * 255).round().astype(np.uint8)[:, ::-1])
    shade = match_features((encoded * 0.7 * 255).round().astype(np.uint8)[:, ::-1])
    palette = match_features(np.asarray(PALETTE_RGB[1:], np.uint8)[:, ::-1])
    clutter = palette.mean(axis=0) + np.array([[0, 0, 3.0], [5, -8, 0]])
    centres = np.concatenate([lit + rng.normal(0, 0.7, (10, 3)), shade + rng.normal(0, 0.7, (10, 3)), clutter])
    truth = np.array([*range(1, 11), *range(1, 11), 0, 0])
    magenta_pink = [8, 9, 18, 19]
    labels, t = match_clusters(centres, palette)
    assert labels[magenta_pink].tolist() == [10, 9, 10, 9]  # swapped: the failure this fixes
    candidates = camera_candidates(centres, PALETTE_RGB[1:], labels, t, seed=0)
    assert candidates
    camera, info = candidates[0]
    assert camera[magenta_pink].tolist() == [9, 10, 9, 10]
    assert set(camera[:20].tolist()) == set(range(1, 11)) and camera[20:].tolist() == [0, 0]
    assert np.mean(camera == truth) >= 0.9 and info["camera_relabelled_clusters"] > 0


def test_a_matrix_webcam_clip_calibrates_from_video_about_as_well_as_from_masks(tiny_artifacts, tiny_config, tmp_path,
                                                                                  monkeypatch):
    """Under another colour matrix and gamma 1.8 the video route refused (docs/webcam.md: the
    translation's table tracked 2 of 150 frames well).  Now the clusters are labelled again under
    fitted camera models and the tracker picks the table that tracks the most frames well.  The
    tracker is stood in for here (the tiny database tracks too poorly to judge a table): it
    refuses the translation's table, as it did on the bench's clip, and a table tracks as many
    frames well as it labels per cent of the clip's glove pixels right; there is no refinement.
    The calibration then does not refuse, writes a table that labels the glove pixels better
    than the translation's and within 0.3 of the table calibrated from 8 painted masks of the
    same clip (unrefined, on a 1.5 s clip; refined by the tracker on the small preset's 5 s clip
    it comes within 0.01: docs/webcam.md)."""
    from colorglove.pipeline.bench import webcam
    from colorglove.pipeline.stages import calibrate_colors, calibrate_video
    from colorglove.pipeline.stages.calibrate_colors import evaluate, labelled_frames
    from colorglove.runtime.tracker import Tracker

    _scene, base, n_hand = webcam.calibration_clips(tiny_config, tiny_artifacts, tmp_path, calibration_seconds=1.5)
    calib, calib_hand = webcam.condition_calibration(tiny_config, base, tmp_path, "matrix", n_hand)
    masks_art = webcam.linked_artifacts(tiny_artifacts, tmp_path / "art-masks")
    video_art = webcam.linked_artifacts(tiny_artifacts, tmp_path / "art-video")
    calibrate_colors.run(tiny_config, masks_art, [calib_hand], n_train=8, n_test=4, user=True, overwrite=True)
    images, masks = labelled_frames([calib_hand], 6, np.random.default_rng(5))

    def accuracy(table) -> float:
        return float(evaluate(table, images, masks)["glove_pixel_accuracy"])

    refined = []

    def refine(artifacts, frames, table, seed, background_frames):
        refined.append(accuracy(table))
        if len(refined) == 1:  # the translation's table: refused, as the tracker refused it on the bench's clip
            raise calibrate_video.TrackRefusedError("track only 2 of 150 frames well")
        return table, {"frames": 0, "well_tracked": [len(frames)]}

    monkeypatch.setattr(calibrate_video, "_refine", refine)
    monkeypatch.setattr(calibrate_video, "_count_well_tracked",
                        lambda artifacts, frames, table: int(round(100 * accuracy(table))))
    calibrate_video.run(tiny_config, video_art, str(calib / "video.avi"), empty_seconds=webcam.EMPTY_SECONDS,
                        review=tmp_path / "review.png", overwrite=True)
    masks_acc = accuracy(Tracker.from_artifacts(masks_art).table)
    video_acc = accuracy(Tracker.from_artifacts(video_art).table)
    assert len(refined) == 2, refined
    assert video_acc > refined[0], (video_acc, refined)
    assert video_acc >= masks_acc - 0.3, (video_acc, masks_acc)


def test_the_default_camera_model_is_the_palette_itself():
    """``camera_palette`` with every parameter 0 (identity matrix, power 1, no translation) is the
    palette's own matching features; a translation moves them by itself; rows of the matrix sum
    to 1, so white stays where it is whatever the off-diagonal entries."""
    from colorglove.pipeline.stages.calibrate_video import (
        camera_palette,
        linear_match_features,
        match_features,
    )
    from colorglove.runtime.colorspace import srgb_to_linear

    lin = srgb_to_linear(np.asarray(PALETTE_RGB[1:], np.uint8)).astype(np.float64)
    palette = match_features(np.asarray(PALETTE_RGB[1:], np.uint8)[:, ::-1])
    assert np.allclose(camera_palette(np.zeros(10), lin), palette, atol=0.05)
    t = np.array([1.0, -2.0, 3.0])
    assert np.allclose(camera_palette(np.r_[np.zeros(7), t], lin), palette + t, atol=0.05)
    white = np.ones((1, 3))
    twisted = np.r_[0.3, -0.2, 0.1, 0.2, -0.3, 0.25, 0.0, 0.0, 0.0, 0.0]
    assert np.allclose(camera_palette(twisted, white), linear_match_features(white), atol=1e-6)


def test_from_a_camera_the_user_is_told_when_to_show_the_hand_and_when_to_leave(monkeypatch, caplog):
    import logging

    from colorglove.pipeline.stages import calibrate_video
    from colorglove.runtime import video

    said_at = []

    def camera(source):
        assert source == "0"
        for i in range(100):
            said_at.append(caplog.text.count("now take the hand out of view"))
            yield i, i / 30.0, np.zeros((4, 4, 3), np.uint8)

    monkeypatch.setattr(video, "open_source", camera)
    with caplog.at_level(logging.INFO, logger="colorglove"):
        frames, fps = calibrate_video._read("0", 60, empty_frames=15)
    assert len(frames) == 60 and fps == pytest.approx(30.0)
    assert ("recording 2 s from camera 0: show the gloved hand, turning it, for 1.5 s, then take it out of view "
            "for the last 0.5 s") in caplog.text
    assert said_at.index(1) == 45  # told after the 45 hand frames, before the 15 empty ones
