"""The live window of ``colorglove track --show``, ``fingerspell --show`` and ``stream --show``.

    window = LiveWindow()                      # ConfigError if OpenCV has no GUI or there is no display
    for index, t, frame, result in ...:
        if not window.show(frame, result):     # False: the user pressed q or Esc (or closed it)
            break
    window.close()

The window lives in its own thread (``colorglove-window``), off the tracking loop's critical path:
``show`` only hands the newest frame over (microseconds) and never waits; the window thread draws
the newest frame it has not shown yet, shows it, and reads the keys, at most ``max_fps`` times a
second.  A tracker faster than that (a video at 100+ fps) has its in-between frames skipped, not
drawn; a 30 fps camera shows every frame.  The window's GUI calls all happen in that one thread,
which owns the window from opening to closing.

The picture is ``colorglove.runtime.draw.draw_live``: the frame with the skeleton in MediaPipe's
colours, the crop, fps, latency, found / confidence, the finger-spelling letter and text, and a
side view of the 3-D hand.  Two window backends (``window_backend``): SDL2 through ``pygame`` (the
``gui`` extra; ``colorglove.apps.sdk.window_sdl``), which draws into the window's own pixels and
costs about half the CPU of the other per picture, and OpenCV's highgui (``opencv-python``, Qt on Linux,
whose ``cv2`` replaces the headless build the runtime depends on: only one can be installed).
``COLORGLOVE_WINDOW=sdl|opencv`` picks one; otherwise SDL when pygame is there.  ``gui_problem``
says what is missing and what to do.
"""

from __future__ import annotations

import atexit
import logging
import os
import sys
import threading
import time
from collections import deque

import numpy as np

from colorglove.runtime.draw import INSET_FPS, LiveDrawCache, draw_live, warm_up
from colorglove.runtime.errors import ConfigError

log = logging.getLogger("colorglove")

#: Keys that close the window (waitKey codes): q, Q, Esc.
QUIT_KEYS = {ord("q"), ord("Q"), 27}
#: Frames the fps figure averages over.
FPS_WINDOW = 30
#: Most pictures the window thread draws and shows per second: a 30 fps camera shows every frame; a faster
#: tracker's in-between frames are skipped, not drawn (each picture costs ~0.6-1 ms of CPU on SDL, ~2 ms
#: on OpenCV's window, docs/live.md).
MAX_DISPLAY_FPS = 30.0
#: How much sooner than 1 / max_fps after a picture the next may be shown, s: a camera at max_fps delivers
#: its frames a little early or late, and without it every late picture would push the next frame out.
PACE_SLACK_S = 0.004
#: Longest the window thread goes without reading the keys, ms (q stays prompt when no frame comes).
KEY_POLL_MS = 50
#: How often the status line's figures (fps, latency, confidence) change, s: read at a glance, and its
#: text is drawn again only when it changes (``LiveDrawCache``); found / no hand shows at once.
STATUS_PERIOD_S = 0.25
#: The environment variable that picks the window backend: "sdl" or "opencv" (default: sdl if pygame is there).
BACKEND_ENV = "COLORGLOVE_WINDOW"
BACKENDS = ("sdl", "opencv")
#: Longest the window may take to open, s (a display that does not answer).
OPEN_TIMEOUT_S = 60.0
#: Longest ``close`` waits for the window thread to finish, s.
CLOSE_TIMEOUT_S = 10.0

GUI_HINT = ("--show needs a window library: pip install 'colorglove[gui]' (pygame); or OpenCV with a GUI: "
            "pip uninstall -y opencv-python-headless && pip install opencv-python")


def _gui_backend() -> str:
    """OpenCV's GUI backend as its build information names it (QT5, GTK3, WIN32UI, COCOA; NONE)."""
    import cv2

    return next((line.split(":", 1)[1].strip() for line in cv2.getBuildInformation().splitlines()
                 if line.strip().startswith("GUI:")), "NONE")


def window_backend() -> str:
    """The window backend ``LiveWindow`` uses: $COLORGLOVE_WINDOW if set ("sdl" or "opencv"; ConfigError
    otherwise), else "sdl" when pygame can be used here (``window_sdl.available``), else "opencv"."""
    from colorglove.apps.sdk import window_sdl

    asked = os.environ.get(BACKEND_ENV, "").strip().lower()
    if asked:
        if asked not in BACKENDS:
            raise ConfigError(f"{BACKEND_ENV}={asked!r}: expected one of {', '.join(BACKENDS)}")
        return asked
    return "sdl" if window_sdl.available() else "opencv"


def gui_problem(backend: str | None = None) -> str | None:
    """Why a window cannot open here (one line), or None when it can: no window library (neither
    pygame nor an OpenCV built with a GUI; or the one asked for is missing), or (Linux) no X11 /
    Wayland display to open it on.  ``backend``: default ``window_backend()``."""
    from colorglove.apps.sdk import window_sdl

    backend = backend or window_backend()
    if backend == "sdl" and not window_sdl.available():
        return f"{BACKEND_ENV}=sdl: pygame is not installed (pip install 'colorglove[gui]')"
    if backend == "opencv" and _gui_backend().upper() == "NONE":
        return GUI_HINT
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "--show needs a display: DISPLAY is not set (run it in a desktop session, or under xvfb-run)"
    return None


class OpenCvGui:
    """The window operations ``LiveWindow`` uses, done with OpenCV's highgui (every call from the
    window thread).  A stand-in with the same four methods lets tests run the window without a
    display; a backend may also have ``canvas(shape)``, the array to draw the next picture into
    (``window_sdl.SdlGui``: the window's own pixels), else the window draws into a BGR buffer of its own.

    Per picture (docs/live.md) ``imshow`` converts the picture to RGB, and the ``waitKey`` after it
    has Qt convert that to its 32-bit backing store and paint it through a QGraphicsView: ~1 ms of
    CPU that neither the window flags nor the picture's format change."""

    name = "opencv"

    def open(self, title: str) -> None:
        import cv2

        # GUI_NORMAL: no Qt toolbar or status bar, so the frame is the whole window, 1:1.
        cv2.namedWindow(title, cv2.WINDOW_AUTOSIZE | cv2.WINDOW_GUI_NORMAL)

    def show(self, title: str, picture: np.ndarray) -> None:
        """Show ``picture`` (H, W, 3) uint8 BGR; it is drawn into again for the next frame, so a
        stand-in that keeps it must copy it (``imshow`` copies at once)."""
        import cv2

        cv2.imshow(title, picture)

    def wait_key(self, title: str, ms: int) -> tuple[int, bool]:
        """Process window events for ``ms`` (>= 1) ms, or until a key: (key code & 0xFF or -1, whether
        the window is still open)."""
        import cv2

        key = cv2.waitKey(ms)
        return (key & 0xFF if key >= 0 else -1), cv2.getWindowProperty(title, cv2.WND_PROP_VISIBLE) >= 1

    def close(self, title: str) -> None:
        import cv2

        try:
            cv2.destroyWindow(title)
            cv2.waitKey(1)
        except cv2.error:
            pass


#: Whether this process has opened a ``LiveWindow`` on a real window backend (see the class notes).
_window_opened = False


class LiveWindow:
    """One window showing ``draw_live`` pictures of the newest frame, from its own thread.

    title: the window's name.  max_fps: most pictures drawn and shown per second.  gui: the window
    operations (default: ``window_sdl.SdlGui`` or ``OpenCvGui``, as ``window_backend`` says; tests pass
    a stand-in).  Raises ConfigError (one line, what to install) when ``gui_problem``, or when the
    window does not open.  ``backend``: the backend's name ("sdl", "opencv", or the stand-in's).

    One per process: OpenCV's Qt backend stays with the thread that opened the first window, and a
    second window thread would wait on that (finished) one for ever; SDL (pygame) has one display
    per process.  So a second ``LiveWindow`` on either is refused (ConfigError); nothing else in the
    process may open OpenCV or pygame windows.

    Counters (read them after ``close``): ``submitted`` frames handed over by ``show``, ``shown``
    pictures drawn and shown, ``skipped`` frames replaced by a newer one before they were drawn,
    ``thread_cpu_s`` the window thread's CPU time.
    """

    def __init__(self, title: str = "colorglove", *, max_fps: float = MAX_DISPLAY_FPS, gui=None):
        if not max_fps > 0:
            raise ConfigError(f"max_fps must be > 0, got {max_fps}")
        if gui is None:
            backend = window_backend()
            problem = gui_problem(backend)
            if problem is not None:
                raise ConfigError(problem)
            global _window_opened
            if _window_opened:
                raise ConfigError("one live window per process: the window library stays with the thread of the first")
            _window_opened = True
            if backend == "sdl":
                from colorglove.apps.sdk.window_sdl import SdlGui

                gui = SdlGui()
            else:
                gui = OpenCvGui()
        self.backend = getattr(gui, "name", type(gui).__name__)
        self.title = title
        self.max_fps = float(max_fps)
        self._gui = gui
        self._times: deque[float] = deque(maxlen=FPS_WINDOW)  # when show() was called: the tracked rate
        # The hand-over, in C-level calls only (the tracking thread pays for it on every frame): the newest
        # frame not drawn yet, (frame, result, spelled), replaces an older one in the slot, and the window
        # thread sleeps on _wake, a lock used as an event (released: "look at the slot"), held otherwise.
        self._slot: deque[tuple] = deque(maxlen=1)
        self._wake = threading.Lock()
        self._wake.acquire()
        self._stopping = False
        self._quit = False  # q, Esc or the window closed (set by the window thread)
        self._opened = threading.Event()
        self._error: BaseException | None = None
        self.submitted = self.shown = 0
        self.thread_cpu_s = 0.0
        self._picture: np.ndarray | None = None  # drawn into again for each frame (see draw_live's out)
        self._status: tuple = (None, None, None)  # the fps, latency and confidence the status line shows
        self._status_due = 0.0  # monotonic time after which they are updated
        self._inset_due = 0.0  # monotonic time after which the side view is drawn anew
        self._cache = None  # draw_live's LiveDrawCache (made in the window thread)
        self._canvas = None  # the backend's canvas(shape) method, when it has one (made in the window thread)
        self._thread = threading.Thread(target=self._run, name="colorglove-window", daemon=True)
        self._thread.start()
        if not self._opened.wait(OPEN_TIMEOUT_S):
            raise ConfigError(f"the live window did not open within {OPEN_TIMEOUT_S:g} s")
        if self._error is not None:
            self._thread.join(CLOSE_TIMEOUT_S)
            raise ConfigError(f"the live window did not open: {self._error}")
        # A caller that never closes it (an exception, sys.exit) still has the window thread end before
        # the interpreter does: a daemon thread killed inside Qt can crash the exit.
        atexit.register(self.close)

    def fps(self) -> float | None:
        """Frames per second handed to the window (the tracked rate) over the last ``FPS_WINDOW``
        (None before two)."""
        times = tuple(self._times)  # one snapshot: the tracking thread appends meanwhile
        if len(times) < 2 or times[-1] <= times[0]:
            return None
        return (len(times) - 1) / (times[-1] - times[0])

    def show(self, frame: np.ndarray, result, *, spelled: dict | None = None) -> bool:
        """Hand one frame (H, W, 3) uint8 BGR with its ``TrackResult`` to the window thread (it is
        drawn later, or skipped if a newer one comes first: do not modify ``frame`` afterwards);
        ``spelled``: ``{"letter", "text"}`` of finger spelling.  Never waits for the window.
        Returns False once the user asked to quit (q, Esc, or closing the window)."""
        self._times.append(time.monotonic())
        self.submitted += 1
        self._slot.append((frame, result, spelled))
        self._signal()
        return not self._quit

    def _signal(self) -> None:
        """Wake the window thread (if it has not been woken since it last looked)."""
        if self._wake.locked():
            try:
                self._wake.release()
            except RuntimeError:  # released meanwhile by close() from another thread: woken all the same
                pass

    @property
    def skipped(self) -> int:
        """Frames replaced by a newer one before they were drawn (exact once the window is closed)."""
        return self.submitted - self.shown - len(self._slot)

    @property
    def quit_requested(self) -> bool:
        """Whether the user pressed q or Esc or closed the window."""
        return self._quit

    def close(self) -> None:
        """Stop the window thread and close the window (idempotent; the frame not yet shown is dropped)."""
        self._stopping = True
        self._signal()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(CLOSE_TIMEOUT_S)
        atexit.unregister(self.close)

    # -- the window thread -------------------------------------------------------------------------

    def _draw(self, item: tuple) -> np.ndarray:
        """The picture of ``item`` (``draw_live``), into the window's own pixels when the backend has
        them (SDL), else into the window's BGR buffer."""
        frame, result, spelled = item
        now = time.monotonic()
        if now >= self._status_due:  # the figures change a few times a second (read at a glance)
            t = result.timings_ms
            self._status = (self.fps(), t.get("latency", t.get("total")), getattr(result, "confidence", None))
            self._status_due = now + STATUS_PERIOD_S
        canvas = self._canvas
        out = canvas(frame.shape) if canvas is not None else self._picture
        fps, latency, confidence = self._status
        reuse_inset = now < self._inset_due
        if not reuse_inset and result.found:
            self._inset_due = now + 1.0 / INSET_FPS
        letter, text = (spelled.get("letter"), spelled.get("text")) if spelled else (None, None)
        picture = draw_live(frame, result, fps=fps, latency_ms=latency, confidence=confidence, letter=letter,
                            text=text, out=out, cache=self._cache, reuse_inset=reuse_inset)
        if canvas is None:
            self._picture = picture
        return picture

    def _run(self) -> None:
        cpu0 = time.thread_time()
        gui, title = self._gui, self.title
        try:
            gui.open(title)
        except Exception as exc:  # noqa: BLE001 - reported by __init__ in the caller's thread
            self._error = exc
            self._opened.set()
            return
        self._opened.set()
        # The compiled drawing (numba: seconds the first time on a machine, then its cache), after the
        # window opened: the tracking goes on meanwhile, and the first frames are skipped, not late.
        warm_up()
        self._cache = LiveDrawCache()
        self._canvas = getattr(gui, "canvas", None)  # the backend's own pixels to draw into, if it has them
        period = 1.0 / self.max_fps
        next_show = 0.0  # monotonic time before which no new picture is shown (the pace)
        next_poll = 0.0  # when the keys are read next if no picture is shown before
        slot, wake = self._slot, self._wake
        try:
            while not self._stopping:
                now = time.monotonic()
                if slot and now >= next_show:
                    gui.show(title, self._draw(slot.popleft()))  # (only this thread takes from the slot)
                    self.shown += 1
                    next_show = now + period - PACE_SLACK_S
                elif now < next_poll:
                    # Sleep on the lock, not in waitKey: OpenCV's Qt waitKey(ms) polls the event queue
                    # every millisecond it waits, which costs CPU for nothing.  Woken by a new frame (or
                    # close), or at the pace's next picture, or to read the keys.
                    wake.acquire(timeout=(min(next_show, next_poll) if slot else next_poll) - now)
                    continue
                # OpenCV: Qt paints the picture and delivers the keys while waitKey processes window
                # events; SDL: the pending events are read (the picture was sent by show).
                key, visible = gui.wait_key(title, 1)
                next_poll = time.monotonic() + KEY_POLL_MS / 1e3
                # The window's close button: it is no longer visible once a first frame was shown.
                if key in QUIT_KEYS or (self.shown and not visible):
                    self._quit = True
                    break
        except Exception as exc:  # noqa: BLE001 - the tracking must not die with the window
            log.warning("the live window failed and closed: %s", exc)
            self._quit = True
        finally:
            gui.close(title)
            self.thread_cpu_s = time.thread_time() - cpu0


def frame_hooks(*, show: bool = False, rerun=None, title: str = "colorglove"):
    """The per-frame callback of ``track_source`` (``on_frame(index, t, frame, result, tracker)``) for
    ``--show`` (a ``LiveWindow``) and ``--rerun FILE`` (a ``RerunLog``), and a function closing them.

    Returns ``(on_frame or None, close)``; the callback returns False when the window was closed.
    The window opens first, so a missing GUI is reported before anything is written.
    """
    window = LiveWindow(title=title) if show else None
    log_ = None
    if rerun is not None:
        from colorglove.apps.sdk.rerun_log import RerunLog

        log_ = RerunLog(rerun)

    def on_frame(index, t, frame, result, tracker) -> bool:
        if log_ is not None:
            log_.log(index, t, frame, result)
        return window.show(frame, result) if window is not None else True

    def close() -> None:
        if log_ is not None:
            log_.close()
        if window is not None:
            window.close()

    return (on_frame if window is not None or log_ is not None else None), close
