"""The live window drawn with SDL2 (``pygame``, the ``gui`` extra): the picture is drawn straight into
the window's own 32-bit pixels and sent to the X server through shared memory (MIT-SHM), so a shown
frame costs one conversion of the camera frame (BGR to BGRX, in ``draw_live``), the drawing, and a
``XShmPutImage`` (docs/live.md: about half what OpenCV's Qt window costs per picture, drawing included).

``SdlGui`` has the methods ``colorglove.apps.sdk.show.LiveWindow`` calls (``open``, ``canvas``,
``show``, ``wait_key``, ``close``), all from the window thread, which owns SDL's video subsystem from
``open`` to ``close``.  It needs no GUI build of OpenCV: the headless one the runtime depends on draws.
Linux (X11; Wayland through SDL's own driver) and Windows; not macOS, where SDL's windows must live
in the main thread (``available`` says so, and ``--show`` uses OpenCV's window there).
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import sys

import numpy as np

#: SDL settings made before its video starts (a user's own environment wins: setdefault).
SDL_HINTS = {
    # Python handles Ctrl-C (KeyboardInterrupt); SDL would otherwise take SIGINT/SIGTERM for itself.
    "SDL_NO_SIGNAL_HANDLERS": "1",
    # The desktop's screensaver is not the tracker's business.
    "SDL_VIDEO_ALLOW_SCREENSAVER": "1",
    "PYGAME_HIDE_SUPPORT_PROMPT": "1",
    # The X11 window class (desktops group windows by it; SDL's default is the script's name, __main__.py).
    "SDL_VIDEO_X11_WMCLASS": "colorglove",
}
#: On X11: the window's pixels in shared memory, not an OpenGL texture.  Without it SDL 2 draws the
#: window through OpenGL when it can, which on a display without a GPU (Xvfb, a remote X) is Mesa's
#: software rasteriser: 3.3 ms of CPU per picture against 0.14 ms (docs/live.md).
X11_HINTS = {"SDL_FRAMEBUFFER_ACCELERATION": "0"}


def available() -> bool:
    """Whether this window can be used here: pygame installed, and not macOS (main-thread windows)."""
    return sys.platform != "darwin" and importlib.util.find_spec("pygame") is not None


class SdlGui:
    """A window of SDL2 through pygame, sized to the frame (no scaling, no toolbar: the frame 1:1).

    The picture is drawn into ``canvas``, a (H, W, 4) uint8 BGRX view of the window surface's own
    pixels (when the surface is 32-bit XRGB, as X11 and Windows give it; otherwise a BGR buffer that
    ``show`` converts).  The window opens at the first picture, the frame's size.
    """

    name = "sdl"

    def __init__(self):
        self._pg = None
        self._title = ""
        self._surface = None
        self._canvas: np.ndarray | None = None
        self._canvas_key: tuple | None = None
        self._bgr: np.ndarray | None = None  # the picture's buffer when the surface is not 32-bit XRGB

    def open(self, title: str) -> None:
        for key, value in SDL_HINTS.items():
            os.environ.setdefault(key, value)
        import pygame

        pygame.display.init()
        if pygame.display.get_driver() == "x11":
            for key, value in X11_HINTS.items():
                os.environ.setdefault(key, value)
        pygame.display.set_caption(title)
        self._pg, self._title = pygame, title

    def canvas(self, shape: tuple[int, ...]) -> np.ndarray:
        """The array to draw the next picture into, for a frame of ``shape`` (H, W, 3): the window's
        pixels, (H, W, 4) BGRX (the window opens or takes this size first)."""
        pg = self._pg
        h, w = int(shape[0]), int(shape[1])
        surface = pg.display.get_surface()
        if surface is None or surface.get_size() != (w, h):
            surface = pg.display.set_mode((w, h))
            pg.display.set_caption(self._title)
        # The surface's pixels stay where they are until the window is made again (set_mode) or
        # resized; the view is made again when its address or size changes.
        key = (surface.get_size(), surface.get_pitch(), getattr(surface, "_pixels_address", None))
        if key != self._canvas_key or self._surface is not surface:
            self._surface, self._canvas_key = surface, key
            self._canvas = self._wrap(surface, h, w)
        if self._canvas is not None:
            return self._canvas
        if self._bgr is None or self._bgr.shape != (h, w, 3):
            self._bgr = np.empty((h, w, 3), np.uint8)
        return self._bgr

    @staticmethod
    def _wrap(surface, h: int, w: int) -> np.ndarray | None:
        """A (H, W, 4) uint8 view of a 32-bit XRGB surface's pixels (BGRX in memory on little-endian
        machines), or None for another pixel format."""
        if surface.get_bytesize() != 4 or tuple(surface.get_masks()[:3]) != (0xFF0000, 0xFF00, 0xFF) \
                or sys.byteorder != "little" or getattr(surface, "_pixels_address", None) is None:
            return None
        pitch = surface.get_pitch()
        # No lock: SDL's window surfaces are not RLE, so their pixels need none (SDL_MUSTLOCK is false),
        # and pygame's locking view would stay locked while the window thread keeps the picture.
        raw = (ctypes.c_uint8 * (pitch * h)).from_address(surface._pixels_address)
        rows = np.frombuffer(raw, np.uint8).reshape(h, pitch)
        # Rows without padding (the usual case) give a C-contiguous array, the layout the compiled
        # drawing (draw._paint_skeleton) was compiled for at the window's start.
        return rows.reshape(h, w, 4) if pitch == 4 * w else rows[:, : 4 * w].reshape(h, w, 4)

    def show(self, title: str, picture: np.ndarray) -> None:
        """Show ``picture``: the canvas as drawn, or any (H, W, 3) BGR array (copied in)."""
        pg = self._pg
        if picture is not self._canvas:
            h, w = picture.shape[:2]
            surface = pg.display.get_surface()
            if surface is None or surface.get_size() != (w, h):
                surface = pg.display.set_mode((w, h))
            surface.blit(pg.image.frombuffer(np.ascontiguousarray(picture[:, :, :3]).tobytes(), (w, h), "BGR"),
                         (0, 0))
        pg.display.flip()

    def wait_key(self, title: str, ms: int) -> tuple[int, bool]:
        """The window's pending events, without waiting (the window thread sleeps elsewhere): (the
        first key pressed, as a waitKey code & 0xFF, or -1; whether the window is still open)."""
        pg = self._pg
        key, visible = -1, True
        for event in pg.event.get():
            if event.type == pg.QUIT or event.type == getattr(pg, "WINDOWCLOSE", -1):
                visible = False
            elif event.type == pg.KEYDOWN and key < 0:
                key = 27 if event.key == pg.K_ESCAPE else (event.key & 0xFF if event.key < 0x110000 else -1)
                if event.key == pg.K_q and event.mod & pg.KMOD_SHIFT:
                    key = ord("Q")
        return key, visible

    def close(self, title: str) -> None:
        if self._pg is not None:
            self._canvas = self._surface = None
            self._pg.display.quit()
