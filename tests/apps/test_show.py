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


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
def test_headless_opencv_is_a_one_line_config_error(monkeypatch):
    import cv2

    from colorglove.apps.sdk import show

    if "GUI:                           NONE" not in cv2.getBuildInformation():
        pytest.skip("this environment's OpenCV has a GUI")
    monkeypatch.setenv(show.BACKEND_ENV, "opencv")  # pygame may be installed: ask for OpenCV's window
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


# ---------------------------------------------------------------------------
# The window thread, with a stand-in for OpenCV's GUI (no display needed)
# ---------------------------------------------------------------------------


class FakeGui:
    """``OpenCvGui``'s four methods, recording what the window thread asks for.  ``block``: an Event
    ``show`` waits on (a display that hangs); ``quit_after``: pictures shown before ``wait_key``
    answers ``key``; ``visible``: what it says about the window."""

    def __init__(self, *, block=None, quit_after: int | None = None, key: int = ord("q"), visible: bool = True,
                 fail_open: bool = False):
        import threading

        self.block, self.quit_after, self.key, self.visible, self.fail_open = block, quit_after, key, visible, fail_open
        self.pictures: list[np.ndarray] = []
        self.threads: set[int] = set()
        self.in_show = threading.Event()
        self.opened = self.closed = False

    def _called(self) -> None:
        import threading

        self.threads.add(threading.get_ident())

    def open(self, title):
        self._called()
        if self.fail_open:
            raise RuntimeError("cannot connect to display")
        self.opened = True

    def show(self, title, picture):
        self._called()
        self.pictures.append(picture.copy())
        self.in_show.set()
        if self.block is not None:
            self.block.wait(60)

    def wait_key(self, title, ms):
        self._called()
        if self.quit_after is not None and len(self.pictures) >= self.quit_after:
            return self.key, self.visible
        return -1, True

    def close(self, title):
        self._called()
        self.closed = True


def _frame() -> np.ndarray:
    return np.full((480, 640, 3), 90, np.uint8)


def test_a_hanging_display_does_not_hold_up_the_tracking_loop():
    import threading

    from colorglove.apps.sdk.show import LiveWindow

    release = threading.Event()
    gui = FakeGui(block=release)
    window = LiveWindow("test", gui=gui)
    r, frame = open_hand(), _frame()
    try:
        assert window.show(frame, r)
        assert gui.in_show.wait(30)  # the window thread is now stuck showing the first picture
        # ... and the loop keeps going: 500 frames handed over while the display is stuck (were show()
        # waiting for the window, the first of them would never return).
        assert all(window.show(frame, r) for _ in range(500))
        assert window.submitted == 501 and len(gui.pictures) == 1
    finally:
        release.set()
        window.close()
    # Only the newest frame was drawn after the display came back: the ones in between were skipped,
    # never drawn (at most the one pending when it came back is shown).
    assert window.shown == len(gui.pictures) <= 2
    assert window.skipped >= 499
    assert gui.closed and not window._thread.is_alive()


def test_every_gui_call_is_made_from_one_window_thread_and_the_picture_is_draw_live():
    import threading

    from colorglove.apps.sdk.show import LiveWindow

    gui = FakeGui()
    window = LiveWindow("test", gui=gui)
    r, frame = open_hand(), _frame()
    window.show(frame, r, spelled={"letter": "B", "text": "AB"})
    deadline = 600  # wait for the picture without timing anything: the window thread shows it
    while not gui.pictures and deadline:
        threading.Event().wait(0.05)
        deadline -= 1
    window.close()
    assert gui.opened and gui.closed and len(gui.pictures) == 1
    assert gui.threads and threading.get_ident() not in gui.threads and len(gui.threads) == 1
    expected = draw.draw_live(frame, r, fps=None, latency_ms=35.0, confidence=r.confidence, letter="B", text="AB")
    np.testing.assert_array_equal(gui.pictures[0], expected)


@pytest.mark.parametrize("key, visible", [(ord("q"), True), (27, True), (-1, False)], ids=["q", "Esc", "closed"])
def test_q_esc_or_closing_the_window_stops_the_loop_and_closes_it(key, visible):
    from colorglove.apps.sdk.show import LiveWindow

    gui = FakeGui(quit_after=3, key=key, visible=visible)
    window = LiveWindow("test", gui=gui)
    r, frame = open_hand(), _frame()
    import time

    stopped_at = None
    for i in range(100_000):  # a tracking loop that stops when show() says so
        if not window.show(frame, r):
            stopped_at = i
            break
        time.sleep(0.001)  # a tracked frame's work
    window._thread.join(30)
    assert window.quit_requested and stopped_at is not None
    assert len(gui.pictures) == 3  # it quit right after the third picture
    assert gui.closed and not window._thread.is_alive()  # the window thread closed the window itself
    assert not window.show(frame, r)  # and it stays quit
    window.close()


def test_a_window_that_does_not_open_is_a_config_error():
    from colorglove.apps.sdk.show import LiveWindow

    with pytest.raises(ConfigError, match="did not open: cannot connect to display"):
        LiveWindow("test", gui=FakeGui(fail_open=True))


def test_a_second_opencv_window_in_one_process_is_refused(monkeypatch):
    from colorglove.apps.sdk import show

    monkeypatch.setattr(show, "gui_problem", lambda backend=None: None)
    monkeypatch.setattr(show, "_window_opened", True)  # as after a first LiveWindow
    with pytest.raises(ConfigError, match="one live window per process"):
        show.LiveWindow("second")


# ---------------------------------------------------------------------------
# What makes a picture cheap: the window's own pixels, one compiled call, cached text and inset
# ---------------------------------------------------------------------------


def test_a_picture_drawn_into_32_bit_pixels_is_the_bgr_picture():
    frame = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    r = open_hand()
    bgr = draw.draw_live(frame, r, fps=29.5, latency_ms=35.0, confidence=0.8, letter="B", text="AB")
    canvas = np.full((480, 640, 4), 7, np.uint8)
    out = draw.draw_live(frame, r, fps=29.5, latency_ms=35.0, confidence=0.8, letter="B", text="AB", out=canvas)
    assert out is canvas  # drawn where it was asked (a window's pixels), not into a copy
    np.testing.assert_array_equal(canvas[:, :, :3], bgr)


def test_the_compiled_skeleton_paints_every_keypoint_and_bone_in_its_colour():
    r = open_hand()
    image = np.full((480, 640, 3), 90, np.uint8)
    draw.draw_skeleton(image, r.keypoints_px, antialiased=False)
    px = np.rint(r.keypoints_px).astype(int)
    for k, (x, y) in enumerate(px):
        np.testing.assert_array_equal(image[y, x], draw.KEYPOINT_BGR[k], err_msg=f"keypoint {k}")
    # the dots are discs of radius 4 ringed in white (radius 5): 6 px to the left of the wrist is the frame
    x, y = px[0]
    np.testing.assert_array_equal(image[y, x - 5], draw.MP_WHITE)
    np.testing.assert_array_equal(image[y, x - 7], (90, 90, 90))
    # a fourth channel is left as it was
    bgra = np.full((480, 640, 4), 90, np.uint8)
    draw.draw_skeleton(bgra, r.keypoints_px, antialiased=False)
    np.testing.assert_array_equal(bgra[:, :, :3], image)
    assert np.all(bgra[:, :, 3] == 90)


def test_the_compiled_skeleton_covers_about_what_opencv_draws():
    """The whole-pixel drawing against OpenCV's own 8-connected lines and discs of the same widths:
    nearly the same pixels (it rounds differently at the edges)."""
    import cv2

    r = open_hand()
    ours = np.zeros((480, 640, 3), np.uint8)
    draw.draw_skeleton(ours, r.keypoints_px, antialiased=False)
    theirs = np.zeros((480, 640, 3), np.uint8)
    px = [tuple(p) for p in np.rint(r.keypoints_px).astype(int).tolist()]
    for a, b, color, width in draw.STYLED_CONNECTIONS:
        cv2.line(theirs, px[a], px[b], color, width)
    for k, p in enumerate(px):
        cv2.circle(theirs, p, 5, draw.MP_WHITE, -1)
        cv2.circle(theirs, p, 4, draw.KEYPOINT_BGR[k], -1)
    a, b = ours.any(axis=2), theirs.any(axis=2)
    assert (a & b).sum() / (a | b).sum() > 0.8
    same = np.all(ours == theirs, axis=2) & a & b
    assert same.sum() / (a & b).sum() > 0.8  # and in the same colours (0.87 and 0.87 when written)


def test_keypoints_far_outside_or_not_finite_are_drawn_safely():
    r = open_hand()
    image = np.full((480, 640, 3), 90, np.uint8)
    far = r.keypoints_px.copy()
    far[8] = (1e12, -1e12)  # a wild estimate: clipped, no overflow, nothing written out of bounds
    draw.draw_skeleton(image, far, antialiased=False)
    x, y = np.rint(r.keypoints_px[0]).astype(int)
    np.testing.assert_array_equal(image[y, x], draw.MP_RED)
    missing = r.keypoints_px.copy()
    missing[8] = np.nan  # the index tip: skipped with its bone, the rest drawn
    image = np.full((480, 640, 3), 90, np.uint8)
    draw.draw_skeleton(image, missing, antialiased=False)
    np.testing.assert_array_equal(image[y, x], draw.MP_RED)
    tx, ty = np.rint(r.keypoints_px[8]).astype(int)
    np.testing.assert_array_equal(image[ty, tx], (90, 90, 90))


def random_hands(n: int, seed: int) -> list[TrackResult]:
    """Seeded random hands in front of the default camera; some crops partly or wholly off the frame, some
    none."""
    from colorglove.apps.sdk.live_bench import _results

    rng = np.random.default_rng(seed)
    hands = _results(n, seed=seed)
    for i, r in enumerate(hands):
        if i % 5 == 1:
            r.crop = Crop(cx=float(rng.uniform(-150, 790)), cy=float(rng.uniform(-150, 630)),
                          half_size=float(rng.uniform(0, 300)))
        elif i % 5 == 3:
            r.crop = None
    return hands


@pytest.mark.parametrize("channels", [3, 4])
def test_the_one_compiled_call_draws_the_picture_of_the_general_drawing(monkeypatch, channels):
    """draw_live's picture by ``_paint_live`` (one compiled call) against the same picture drawn the
    general way (OpenCV's rectangle, draw_skeleton, draw_side_view, the strip pasted by NumPy), pixel for
    pixel and channel for channel, the side view drawn anew and reused."""
    frame = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    hands = random_hands(24, seed=2) + [TrackResult(found=False, timings_ms={"total": 4.0})]
    compiled, general = draw.LiveDrawCache(), draw.LiveDrawCache()
    paint, painted = draw._paint_live_compiled, []

    def counted(*args):
        painted.append(paint(*args))
        return painted[-1]

    for i, r in enumerate(hands):
        kw = dict(fps=29.0 + i, latency_ms=33.0, confidence=0.5, reuse_inset=i % 3 == 2)
        monkeypatch.setattr(draw, "_paint_live_compiled", counted)
        ours = draw.draw_live(frame, r, out=np.zeros((480, 640, channels), np.uint8), cache=compiled, **kw)
        monkeypatch.setattr(draw, "_paint_live_compiled", lambda *a: False)
        theirs = draw.draw_live(frame, r, out=np.full((480, 640, channels), 7, np.uint8), cache=general, **kw)
        np.testing.assert_array_equal(ours, theirs, err_msg=f"hand {i}")
    assert painted == [True] * len(hands)  # every picture was the compiled call's


def test_bgr_to_bgrx_is_opencvs_conversion_into_padded_rows_too():
    import cv2

    frame = np.random.default_rng(3).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    want = cv2.cvtColor(frame, cv2.COLOR_BGR2BGRA)
    padded = np.zeros((48, 64 * 4 + 12), np.uint8)  # a window surface's pitch: 12 bytes past each row
    out = draw.bgr_to_bgrx(frame, padded[:, :256].reshape(48, 64, 4))
    np.testing.assert_array_equal(out, want)
    assert np.all(padded[:, 256:] == 0)  # nothing written past the rows
    np.testing.assert_array_equal(draw.bgr_to_bgrx(frame[:, ::-1], np.zeros((48, 64, 4), np.uint8)),
                                  cv2.cvtColor(np.ascontiguousarray(frame[:, ::-1]), cv2.COLOR_BGR2BGRA))


def test_the_cache_gives_the_same_picture_and_reuse_inset_pastes_the_last_side_view():
    frame = np.full((480, 640, 3), 90, np.uint8)
    r1 = open_hand()
    r2 = open_hand()
    r2.keypoints_mm = r2.keypoints_mm + np.linspace(0, 60, 21)[:, None] * np.array([0, 0, 1.0])  # fingers deeper
    cache = draw.LiveDrawCache()
    first = draw.draw_live(frame, r1, fps=30.0, cache=cache)
    np.testing.assert_array_equal(first, draw.draw_live(frame, r1, fps=30.0))  # cached strips: the same picture
    np.testing.assert_array_equal(draw.draw_live(frame, r1, fps=30.0, cache=cache), first)
    inset = (slice(-draw.SIDE_VIEW_PX - 4, -4), slice(-draw.SIDE_VIEW_PX - 4, -4))
    fresh = draw.draw_live(frame, r2, fps=30.0, cache=cache)
    assert np.any(fresh[inset] != first[inset])  # r2's side view differs
    reused = draw.draw_live(frame, r1, fps=30.0, cache=cache, reuse_inset=True)
    np.testing.assert_array_equal(reused[inset], fresh[inset])  # the last one drawn (r2's), pasted again
    reused[inset] = first[inset]
    np.testing.assert_array_equal(reused, first)  # the rest is r1's picture


class CanvasGui(FakeGui):
    """A backend that hands out its own pixels to draw into (as SDL's window does)."""

    def __init__(self):
        super().__init__()
        self.canvas_array = np.zeros((480, 640, 4), np.uint8)
        self.shown_canvas = []

    def canvas(self, shape):
        self._called()
        return self.canvas_array

    def show(self, title, picture):
        self.shown_canvas.append(picture is self.canvas_array)
        super().show(title, picture)


def test_a_backend_with_a_canvas_gets_the_picture_drawn_into_it():
    import threading

    from colorglove.apps.sdk.show import LiveWindow

    gui = CanvasGui()
    window = LiveWindow("test", gui=gui)
    r, frame = open_hand(), _frame()
    window.show(frame, r)
    deadline = 600
    while not gui.pictures and deadline:
        threading.Event().wait(0.05)
        deadline -= 1
    window.close()
    assert gui.shown_canvas == [True] and len(gui.threads) == 1
    expected = draw.draw_live(frame, r, fps=None, latency_ms=35.0, confidence=r.confidence)
    np.testing.assert_array_equal(gui.pictures[0][:, :, :3], expected)


def test_the_window_backend_is_sdl_with_pygame_else_opencv_or_as_asked(monkeypatch):
    from colorglove.apps.sdk import show, window_sdl

    monkeypatch.delenv(show.BACKEND_ENV, raising=False)
    monkeypatch.setattr(window_sdl, "available", lambda: True)
    assert show.window_backend() == "sdl"
    monkeypatch.setattr(window_sdl, "available", lambda: False)
    assert show.window_backend() == "opencv"
    monkeypatch.setenv(show.BACKEND_ENV, "SDL")
    assert show.window_backend() == "sdl"
    monkeypatch.setenv("DISPLAY", ":0")
    assert "pygame is not installed" in show.gui_problem()
    monkeypatch.setenv(show.BACKEND_ENV, "tk")
    with pytest.raises(ConfigError, match="expected one of sdl, opencv"):
        show.window_backend()


def test_sdl_events_map_to_the_window_keys(monkeypatch):
    pygame = pytest.importorskip("pygame")
    from colorglove.apps.sdk.window_sdl import SdlGui

    class Event:
        def __init__(self, type_, key=0, mod=0):
            self.type, self.key, self.mod = type_, key, mod

    gui = SdlGui()
    gui._pg = pygame
    for events, expected in (([Event(pygame.KEYDOWN, pygame.K_q)], (ord("q"), True)),
                             ([Event(pygame.KEYDOWN, pygame.K_ESCAPE)], (27, True)),
                             ([Event(pygame.KEYDOWN, pygame.K_q, pygame.KMOD_LSHIFT)], (ord("Q"), True)),
                             ([Event(pygame.QUIT)], (-1, False)),
                             ([Event(pygame.KEYDOWN, pygame.K_F1)], (-1, True)),  # no character: no key
                             ([], (-1, True))):
        monkeypatch.setattr(pygame.event, "get", lambda events=events: events)
        assert gui.wait_key("t", 1) == expected


def test_the_antialiased_overlay_skeleton_has_each_bone_in_its_colour():
    """``track --overlay``'s drawing (antialiased, one OpenCV polylines call per colour)."""
    r = open_hand()
    out = draw.draw_result(np.full((480, 640, 3), 90, np.uint8), r)
    for f, conns in enumerate(FINGER_CONNECTIONS):
        for a, b in conns:
            x, y = np.round((r.keypoints_px[a] + r.keypoints_px[b]) / 2).astype(int)
            np.testing.assert_array_equal(out[y, x], draw.FINGER_BGR[f], err_msg=f"bone {a}-{b}")
    x, y = np.round(r.keypoints_px[0]).astype(int)
    np.testing.assert_array_equal(out[y, x], draw.MP_RED)
