"""colorglove.pipeline.stages.calibrate_video: colour calibration from a video without masks."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.pipeline.stages.calibrate_video import (
    MATCH_MAX,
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
    far = palette.mean(axis=0) + t + np.array([[0, 0, 4 * MATCH_MAX], [0, 4 * MATCH_MAX, 0]])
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
    skin = palette.mean(axis=0) + t + np.array([0.0, 4 * MATCH_MAX, 0.0])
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
    fake = SimpleNamespace(process=lambda frame: lost, table=None, glove=None)
    monkeypatch.setattr(tracker_mod.Tracker, "from_artifacts", classmethod(lambda cls, folder: fake))
    frames = [np.zeros((8, 8, 3), np.uint8)] * 5
    with pytest.raises(VideoCalibrationError, match=r"track only 0 of 5 frames well .*white balance to auto"):
        calibrate_video._refine(tmp_path, frames, table=None, seed=0, background_frames=[])
