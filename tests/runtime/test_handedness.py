"""A left hand tracked by mirroring (colorglove.runtime.handedness; issue 15, item 2)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from colorglove.runtime.camera import Camera
from colorglove.runtime.errors import InputError
from colorglove.runtime.handedness import (
    MIRROR,
    check_hand,
    mirror_keypoints_mm,
    mirror_keypoints_px,
    mirror_pose,
)


def test_the_mirrored_pose_poses_the_mirrored_hand():
    """FK of the mirrored pose on the mirrored (left) model is the mirror image of the right hand."""
    from colorglove.runtime.hand import default_skeleton, forward_kinematics, global_rotation_matrix

    sk = default_skeleton()
    cam = Camera.default()  # principal point at the centre: the mirror is exactly X -> -X
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = np.zeros(26)
        q[:3] = rng.uniform([-80, -60, 350], [80, 60, 600])
        q[3:6] = rng.uniform(-1.5, 1.5, 3)
        q[6:] = rng.uniform(-0.2, 0.8, 20)
        right = forward_kinematics(q, sk)
        local = forward_kinematics(np.concatenate([np.zeros(6), q[6:]]), sk)  # hand frame
        ql = mirror_pose(q, cam)
        left = (local @ MIRROR) @ global_rotation_matrix(ql[3:6]).T + ql[:3]
        np.testing.assert_allclose(left, mirror_keypoints_mm(right, cam), atol=1e-9)
        np.testing.assert_allclose(ql[6:], q[6:])  # finger angles are the same


def test_mirrored_keypoints_stay_on_the_rays_of_the_mirrored_pixels():
    """With the principal point off the centre, the mm keypoints project onto the mirrored pixels."""
    cam = Camera(640, 480, 540.0, 540.0, 331.0, 236.0, np.zeros(5))
    rng = np.random.default_rng(2)
    kp = np.column_stack([rng.uniform(-100, 100, 21), rng.uniform(-80, 80, 21), rng.uniform(300, 700, 21)])
    flipped_px = cam.project(kp)
    np.testing.assert_allclose(cam.project(mirror_keypoints_mm(kp, cam)), mirror_keypoints_px(flipped_px, 640),
                               atol=1e-9)
    assert mirror_keypoints_px(np.array([[0.0, 5.0]]), 640).tolist() == [[639.0, 5.0]]


def test_hand_names():
    assert check_hand("Left") == "left" and check_hand("right") == "right"
    with pytest.raises(InputError, match="--hand must be right or left"):
        check_hand("both")


def _png_folder(frames, folder):
    folder.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:06d}.png"), f)
    return folder


def _mpjpe(pred, truth):
    ok = np.array([p is not None for p in pred])
    p = np.array([x for x in pred if x is not None])
    t = truth[ok]
    return float(np.linalg.norm((p - p[:, :1]) - (t - t[:, :1]), axis=2).mean()), ok


def test_a_mirrored_clip_tracks_as_a_left_hand_as_well_as_the_right(tiny_artifacts, tmp_path):
    """A right-hand clip flipped left to right is a left-hand clip (its truth mirrored): tracked with
    --hand left it is as accurate as the right one, and its keypoints are in the left clip's image."""
    from colorglove.pipeline.stages.synth import read_truth
    from colorglove.runtime.output import read_jsonl
    from colorglove.runtime.track_loop import track_source
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import read_video

    clip = tiny_artifacts / "training" / "medley-plain"
    frames = read_video(clip / "video.avi")[:12]
    truth = read_truth(clip)[: len(frames)]
    right_dir = _png_folder(frames, tmp_path / "right")  # PNG: the flip back is exact
    left_dir = _png_folder([f[:, ::-1] for f in frames], tmp_path / "left")
    h, w = frames[0].shape[:2]
    cam = Tracker.from_artifacts(tiny_artifacts).camera_for(w, h)
    true_right = np.array([r["keypoints_mm"] for r in truth])
    true_left = mirror_keypoints_mm(true_right, cam)
    true_left_px = mirror_keypoints_px(np.array([r["keypoints_px"] for r in truth]), w)

    track_source(str(right_dir), tiny_artifacts, tmp_path / "right.jsonl", pipelined=False)
    track_source(str(left_dir), tiny_artifacts, tmp_path / "left.jsonl", pipelined=False, hand="left")
    head_r, rec_r = read_jsonl(tmp_path / "right.jsonl")
    head_l, rec_l = read_jsonl(tmp_path / "left.jsonl")
    assert head_r["handedness"] == "Right" and head_l["handedness"] == "Left" and head_l["mirrored"] is True
    json.dumps(head_l, allow_nan=False)
    m_right, ok_r = _mpjpe([r["keypoints_mm"] for r in rec_r], true_right)
    m_left, ok_l = _mpjpe([r["keypoints_mm"] for r in rec_l], true_left)
    assert ok_r.sum() >= len(frames) // 2 and (ok_l == ok_r).all()
    assert m_left == pytest.approx(m_right, abs=0.05), (m_left, m_right)  # the same computation, mirrored
    # the keypoints are in the left clip's own image: near its (mirrored) truth, and mirrored from the right's
    px_l = np.array([r["keypoints_px"] for r in rec_l if r["found"]])
    px_r = np.array([r["keypoints_px"] for r in rec_r if r["found"]])
    np.testing.assert_allclose(px_l, mirror_keypoints_px(px_r, w), atol=0.01)
    err_l = np.linalg.norm(px_l - true_left_px[ok_l], axis=2).mean()
    err_wrong_side = np.linalg.norm(px_l - np.array([r["keypoints_px"] for r in truth])[ok_l], axis=2).mean()
    assert err_l < 0.25 * err_wrong_side, (err_l, err_wrong_side)


def test_track_refuses_an_unknown_hand_in_one_line(tmp_path):
    from typer.testing import CliRunner

    from colorglove.cli import app

    r = CliRunner().invoke(app, ["track", str(tmp_path), "--hand", "both", "-a", str(tmp_path)])
    assert r.exit_code == 2 and r.output.strip() == "colorglove: error: --hand must be right or left, got 'both'"
    r = CliRunner().invoke(app, ["track", "--help"])
    assert "--hand" in r.output
