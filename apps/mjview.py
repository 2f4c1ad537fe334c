"""Offscreen MuJoCo rendering for the applications: frames with cast shadows into a video, and
an optional live window.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when it is first imported; this
module sets it to ``osmesa`` (software, works headless; libosmesa6) unless the user
chose ``egl`` or ``glfw``, so import ``mujoco`` through ``load_mujoco()`` only.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from colorglove.runtime.errors import ColorgloveError, InputError

#: Rendered frame size, pixels (width, height).
FRAME_SIZE = (480, 360)


def quat_z_to(v: np.ndarray) -> np.ndarray:
    """(4,) MuJoCo quaternion (w, x, y, z) rotating +z onto direction ``v`` (3,) (identity for v = 0)."""
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    v = np.asarray(v, dtype=np.float64) / n
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ v)
    axis = np.cross(z, v)
    s = float(np.linalg.norm(axis))
    if s < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    ang = np.arctan2(s, c)
    return np.r_[np.cos(ang / 2), np.sin(ang / 2) * axis / s]


def load_mujoco():
    """The ``mujoco`` module, with an offscreen GL backend chosen (see the module notes)."""
    import logging

    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # "No OpenGL_accelerate module loaded" at INFO
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    if os.environ["MUJOCO_GL"] == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        import mujoco
    except ImportError:
        raise ColorgloveError("the applications need MuJoCo: pip install 'colorglove[apps]' (or pip install mujoco)") from None
    return mujoco


class Window:
    """A live window through ``cv2.imshow``; raises a one-line ``ColorgloveError`` when
    this OpenCV has no GUI (opencv-python-headless, or no display)."""

    NAME = "colorglove"

    def __init__(self) -> None:
        import cv2

        self._cv2 = cv2
        try:
            cv2.namedWindow(self.NAME, cv2.WINDOW_AUTOSIZE)
        except cv2.error:
            raise ColorgloveError(
                "--show needs an OpenCV with a GUI and a display (this one is headless: "
                "pip install opencv-python); the video is still written with --out") from None

    def show(self, bgr: np.ndarray) -> bool:
        """Show one frame; False when the user pressed q or Esc."""
        self._cv2.imshow(self.NAME, bgr)
        return (self._cv2.waitKey(1) & 0xFF) not in (ord("q"), 27)

    def close(self) -> None:
        self._cv2.destroyWindow(self.NAME)


class VideoOut:
    """Frames (H, W, 3) uint8 BGR into a video written under a temporary name and renamed
    on ``close`` (MJPG for .avi, mp4v otherwise)."""

    def __init__(self, path: Path | str, fps: float = 30.0):
        self.path = Path(path)
        if self.path.suffix.lower() not in (".avi", ".mp4"):
            raise InputError(f"video output must end in .avi or .mp4, got {self.path}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.stem + ".partial" + self.path.suffix)
        self.fps = fps
        self._w = None
        self.last: np.ndarray | None = None

    def write(self, bgr: np.ndarray) -> None:
        import cv2

        if self._w is None:
            fourcc = "MJPG" if self.path.suffix.lower() == ".avi" else "mp4v"
            self._w = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*fourcc), self.fps,
                                      (bgr.shape[1], bgr.shape[0]))
        self._w.write(bgr)
        self.last = bgr

    def close(self) -> None:
        if self._w is not None:
            self._w.release()
            os.replace(self._tmp, self.path)
            self._w = None


def caption(img: np.ndarray, text: str, camera_bgr: np.ndarray | None) -> np.ndarray:
    """An application frame's annotations, in place: ``text`` on a light band at the top left,
    and the camera frame the hand came from (when there is one) as a thumbnail at the bottom right."""
    import cv2

    (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)
    img[8:16 + h, 6:18 + w] = (0.35 * img[8:16 + h, 6:18 + w] + 0.65 * 255).astype(np.uint8)
    cv2.putText(img, text, (12, 12 + h), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (30, 30, 30), 1, cv2.LINE_AA)
    if camera_bgr is not None:
        th = cv2.resize(camera_bgr, (128, 96))
        img[img.shape[0] - 104:img.shape[0] - 8, img.shape[1] - 136:img.shape[1] - 8] = th
    return img


class SceneOutputs:
    """Where an application's rendered frames go: a video (``video``), a live window (``show``)
    and the last frame as a PNG (``last_frame``), any of them.  A context manager: on exit the
    video is renamed into place, the window closed and the last frame written.

    ``every``: each frame is wanted (video or window); with only ``last_frame`` the caller renders
    once, at the end, and hands that frame to ``keep``.
    """

    def __init__(self, *, video: Path | str | None = None, show: bool = False,
                 last_frame: Path | str | None = None, fps: float = 30.0) -> None:
        self.window = Window() if show else None
        self.video = VideoOut(video, fps) if video is not None else None
        self.last_frame = last_frame
        self.every = video is not None or show
        self.wanted = self.every or last_frame is not None
        self.last: np.ndarray | None = None

    def emit(self, bgr: np.ndarray) -> bool:
        """One frame to the video and the window; False when the user closed the window (q or Esc)."""
        self.last = bgr
        if self.video is not None:
            self.video.write(bgr)
        return self.window is None or self.window.show(bgr)

    def keep(self, bgr: np.ndarray) -> None:
        """The frame for ``last_frame`` without showing or recording it."""
        self.last = bgr

    def __enter__(self) -> SceneOutputs:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.video is not None:
            self.video.close()
        if self.window is not None:
            self.window.close()
        if exc[0] is None and self.last_frame is not None and self.last is not None:
            write_png(self.last_frame, self.last)


def write_png(path: Path | str, bgr: np.ndarray) -> Path:
    """A PNG written under a temporary name, then renamed."""
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.png")
    cv2.imwrite(str(tmp), bgr)
    os.replace(tmp, path)
    return path


@contextlib.contextmanager
def _mujoco_osmesa():
    """MuJoCo's OSMesa backend expects PyOpenGL's ``OSMesaGetCurrentContext`` to return
    pointer objects; ``colorglove.pipeline.rendering.gl`` makes it return plain integers
    (stable ids for pyrender's caches) once pyrender has rendered in this process (a bench
    run renders clips, then the applications).  Give MuJoCo the pointers while it runs."""
    if os.environ.get("MUJOCO_GL") != "osmesa":
        yield
        return
    import OpenGL.platform
    from OpenGL.raw.osmesa import _types

    fn = OpenGL.platform.PLATFORM.GetCurrentContext
    previous = fn.restype
    fn.restype = _types.OSMesaContext
    try:
        yield
    finally:
        fn.restype = previous


class Renderer:
    """Offscreen frames of a MuJoCo model, shadows on (the lights in the model cast them)."""

    def __init__(self, model, size: tuple[int, int] = FRAME_SIZE):
        self._mj = load_mujoco()
        self.model = model
        w, h = size
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, w)
        model.vis.global_.offheight = max(model.vis.global_.offheight, h)
        with _mujoco_osmesa():
            self._r = self._mj.Renderer(model, height=h, width=w)
        self.camera = self._mj.MjvCamera()
        self._mj.mjv_defaultFreeCamera(model, self.camera)

    def look(self, lookat, distance: float, azimuth: float, elevation: float) -> None:
        """Aim the free camera: at ``lookat`` (3,) m, from ``distance`` m, angles in degrees."""
        self.camera.lookat[:] = lookat
        self.camera.distance = distance
        self.camera.azimuth = azimuth
        self.camera.elevation = elevation

    def render(self, data) -> np.ndarray:
        """(H, W, 3) uint8 BGR of the current state of ``data``."""
        with _mujoco_osmesa():
            self._r.update_scene(data, camera=self.camera)
            return np.ascontiguousarray(self._r.render()[:, :, ::-1])

    def close(self) -> None:
        with _mujoco_osmesa():
            self._r.close()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
