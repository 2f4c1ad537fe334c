"""The live window's picture (``runtime.draw.draw_live``) pixel by pixel, and what ``--show`` says
when OpenCV has no GUI (this environment's headless build) or there is no display.  The window
itself, under Xvfb, is tests/apps/test_live.py."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from colorglove.runtime import draw
from colorglove.runtime.camera import Camera
from colorglove.runtime.errors import ConfigError
from colorglove.runtime.hand import default_skeleton, forward_kinematics
from colorglove.runtime.normalize import Crop
from colorglove.runtime.tracker import TrackResult

FINGER_CONNECTIONS = [[(b + i, b + i + 1) for i in range(3)] for b in (1, 5, 9, 13, 17)]


def open_hand() -> TrackResult:
    """A flat open hand 450 mm in front of the default camera, palm towards it, fingers up."""
    q = np.zeros(26)
    q[0:3] = [0.0, 80.0, 450.0]
    q[3:6] = [np.pi, 0.0, 0.0]  # hand +y (fingers) to camera -y (up)
    q[[7, 11, 15, 19, 23]] = [0.3, 0.15, 0.0, -0.12, -0.25]  # spread the fingers apart a little
    kp = forward_kinematics(q, default_skeleton())
    px = Camera.default().project(kp)
    return TrackResult(found=True, pose=q, keypoints_mm=kp, keypoints_px=px,
                       crop=Crop(cx=float(px[:, 0].mean()), cy=float(px[:, 1].mean()), half_size=120.0),
                       timings_ms={"total": 21.0, "latency": 35.0})


def test_live_picture_has_each_finger_in_its_mediapipe_colour_where_it_was_tracked():
    frame = np.full((480, 640, 3), 90, np.uint8)
    r = open_hand()
    out = draw.draw_live(frame, r, fps=29.5, latency_ms=35.0, confidence=0.8)
    assert out.shape == frame.shape and not np.shares_memory(out, frame)
    for f, conns in enumerate(FINGER_CONNECTIONS):
        for a, b in conns:
            x, y = np.round((r.keypoints_px[a] + r.keypoints_px[b]) / 2).astype(int)
            np.testing.assert_array_equal(out[y, x], draw.FINGER_BGR[f], err_msg=f"bone {a}-{b}")
    # the wrist dot is MediaPipe's palm red (ringed in white)
    x, y = np.round(r.keypoints_px[0]).astype(int)
    np.testing.assert_array_equal(out[y, x], draw.MP_RED)


def test_side_view_shows_depth_left_to_right():
    kp = np.zeros((21, 3))
    kp[:, 2] = 500.0
    kp[8, 2] = 552.0  # the index tip 52 mm farther from the camera
    pts = draw.side_view_points(kp)
    s = draw.SIDE_VIEW_PX / draw.SIDE_VIEW_SPAN_MM
    assert pts[8, 0] - pts[0, 0] == pytest.approx(52.0 * s)
    assert pts[8, 1] == pytest.approx(pts[0, 1])
    r = open_hand()
    out = draw.draw_live(np.full((480, 640, 3), 90, np.uint8), r)
    inset = out[-draw.SIDE_VIEW_PX - 4:-4, -draw.SIDE_VIEW_PX - 4:-4].reshape(-1, 3).astype(int)
    # Seen from the side the fingers of a flat hand overlap, so not every finger shows; most do.
    shown = [bool(np.any(np.abs(inset - bgr).max(axis=1) <= 30)) for bgr in draw.FINGER_BGR]
    assert sum(shown) >= 3, shown


def test_no_hand_picture_has_no_skeleton_and_says_so():
    frame = np.full((480, 640, 3), 90, np.uint8)
    out = draw.draw_live(frame, TrackResult(found=False, timings_ms={"total": 4.0}), fps=30.0)
    colours = out.reshape(-1, 3)
    for bgr in draw.FINGER_BGR:
        assert not np.any(np.all(colours == bgr, axis=1))
    # the status line is drawn (and only there: the rest of the frame is untouched)
    assert np.any(out[:26] != 90) and np.all(out[40:] == 90)


def test_letter_and_text_are_drawn():
    frame = np.full((480, 640, 3), 90, np.uint8)
    plain = draw.draw_live(frame, open_hand())
    spelled = draw.draw_live(frame, open_hand(), letter="B", text="AB")
    assert np.any(plain[40:90, :100] != spelled[40:90, :100])  # the letter, top left
    assert np.any(plain[-30:, :60] != spelled[-30:, :60])  # the text, bottom left


def test_headless_opencv_is_a_one_line_config_error(monkeypatch):
    import cv2

    from colorglove.apps.sdk import show

    if "GUI:                           NONE" not in cv2.getBuildInformation():
        pytest.skip("this environment's OpenCV has a GUI")
    assert show.gui_problem() == show.GUI_HINT
    with pytest.raises(ConfigError, match="opencv-python-headless"):
        show.LiveWindow()
    r = subprocess.run([sys.executable, "-m", "colorglove", "track", "0", "--show"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"colorglove: error: {show.GUI_HINT}"]


def test_no_display_is_a_config_error(monkeypatch):
    from colorglove.apps.sdk import show

    monkeypatch.setattr(show, "_gui_backend", lambda: "QT5")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert "DISPLAY" in show.gui_problem()
