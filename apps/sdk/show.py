"""The live window of ``colorglove track --show``, ``fingerspell --show`` and ``stream --show``.

    window = LiveWindow()                      # ConfigError if OpenCV has no GUI or there is no display
    for index, t, frame, result in ...:
        if not window.show(frame, result):     # False: the user pressed q or Esc (or closed it)
            break
    window.close()

The picture is ``colorglove.runtime.draw.draw_live``: the frame with the skeleton in MediaPipe's
colours, the crop, fps, latency, found / confidence, the finger-spelling letter and text, and a
side view of the 3-D hand.  Showing it needs an OpenCV build with a GUI (``highgui``):
``opencv-python`` (the ``gui`` extra), not the headless build the runtime depends on.  Both
provide the same ``cv2`` module, so only one can be installed in an environment; ``gui_problem``
says which one is there and what to do.
"""

from __future__ import annotations

import os
import sys
import time
from collections import deque

import numpy as np

from colorglove.runtime.errors import ConfigError

#: Keys that close the window (waitKey codes): q, Q, Esc.
QUIT_KEYS = {ord("q"), ord("Q"), 27}
#: Frames the fps figure averages over.
FPS_WINDOW = 30

GUI_HINT = ("--show needs OpenCV with a GUI; the headless build is installed: "
            "pip uninstall -y opencv-python-headless && pip install 'colorglove[gui]'")


def _gui_backend() -> str:
    """OpenCV's GUI backend as its build information names it (QT5, GTK3, WIN32UI, COCOA; NONE)."""
    import cv2

    return next((line.split(":", 1)[1].strip() for line in cv2.getBuildInformation().splitlines()
                 if line.strip().startswith("GUI:")), "NONE")


def gui_problem() -> str | None:
    """Why a window cannot open here (one line), or None when it can: OpenCV built without a GUI, or
    (Linux) no X11 / Wayland display to open it on."""
    if _gui_backend().upper() == "NONE":
        return GUI_HINT
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "--show needs a display: DISPLAY is not set (run it in a desktop session, or under xvfb-run)"
    return None


class LiveWindow:
    """One OpenCV window showing ``draw_live`` pictures; measures fps over the last frames shown.

    title: the window's name.  Raises ConfigError (one line, what to install) when ``gui_problem``.
    """

    def __init__(self, title: str = "colorglove"):
        problem = gui_problem()
        if problem is not None:
            raise ConfigError(problem)
        import cv2

        self.title = title
        # GUI_NORMAL: no Qt toolbar or status bar, so the frame is the whole window, 1:1.
        cv2.namedWindow(title, cv2.WINDOW_AUTOSIZE | cv2.WINDOW_GUI_NORMAL)
        self._times: deque[float] = deque(maxlen=FPS_WINDOW)
        self.shown = 0

    def fps(self) -> float | None:
        """Frames per second over the last ``FPS_WINDOW`` frames shown (None before two)."""
        if len(self._times) < 2 or self._times[-1] <= self._times[0]:
            return None
        return (len(self._times) - 1) / (self._times[-1] - self._times[0])

    def show(self, frame: np.ndarray, result, *, spelled: dict | None = None) -> bool:
        """Draw and show one frame (H, W, 3) uint8 BGR with its ``TrackResult``; ``spelled``:
        ``{"letter", "text"}`` of finger spelling.  Returns False when the user asked to quit."""
        import cv2

        from colorglove.runtime.draw import draw_live

        self._times.append(time.monotonic())
        t = result.timings_ms
        latency = t.get("latency", t.get("total"))
        picture = draw_live(frame, result, fps=self.fps(), latency_ms=latency,
                            confidence=getattr(result, "confidence", None),
                            letter=(spelled or {}).get("letter"), text=(spelled or {}).get("text"))
        cv2.imshow(self.title, picture)
        self.shown += 1
        key = cv2.waitKey(1) & 0xFF
        if key in QUIT_KEYS:
            return False
        # The window's close button: it is no longer visible after the first frame was shown.
        return cv2.getWindowProperty(self.title, cv2.WND_PROP_VISIBLE) >= 1

    def close(self) -> None:
        """Close the window (idempotent)."""
        import cv2

        try:
            cv2.destroyWindow(self.title)
            cv2.waitKey(1)
        except cv2.error:
            pass


def frame_hooks(*, show: bool = False, rerun=None, title: str = "colorglove"):
    """The per-frame callback of ``track_source`` (``on_frame(index, t, frame, result, tracker)``) for
    ``--show`` (a ``LiveWindow``) and ``--rerun FILE`` (a ``RerunLog``), and a function closing them.

    Returns ``(on_frame or None, close)``; the callback returns False when the window was closed.
    The window opens first, so a missing GUI is reported before anything is written.
    """
    window = LiveWindow(title=title) if show else None
    log = None
    if rerun is not None:
        from colorglove.apps.sdk.rerun_log import RerunLog

        log = RerunLog(rerun)

    def on_frame(index, t, frame, result, tracker) -> bool:
        if log is not None:
            log.log(index, t, frame, result)
        return window.show(frame, result) if window is not None else True

    def close() -> None:
        if log is not None:
            log.close()
        if window is not None:
            window.close()

    return (on_frame if window is not None or log is not None else None), close
