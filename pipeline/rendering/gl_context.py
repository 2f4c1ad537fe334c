"""The process's one OpenGL context and what both renderers draw with: the GL platform
(``osmesa`` or ``egl``), the OpenCV camera's projection matrix, the framebuffer target with its
readback, the raw GL helpers and the face-id colour code.  Conventions: see ``gl``.
"""

from __future__ import annotations

import ctypes
import os
import sys
from enum import StrEnum

import numpy as np

from colorglove.runtime.errors import ColorgloveError, InputError

BACKGROUND_ID = -1  # face id of a pixel that sees no face
DEFAULT_ZNEAR_MM = 10.0  # near clipping plane, mm along camera z
DEFAULT_ZFAR_MM = 5000.0  # far clipping plane, mm along camera z
MAX_FACES = (1 << 24) - 1  # face index + 1 must fit the 24-bit RGB code; 0 is background
CODE_MASK = 0x00FFFFFF  # RGB bytes of a little-endian RGBA uint32


class GLPlatform(StrEnum):
    """Offscreen GL back ends (values are ``PYOPENGL_PLATFORM`` values)."""

    OSMESA = "osmesa"
    EGL = "egl"


class GLRenderError(ColorgloveError, RuntimeError):
    """OpenGL could not create a context, compile a shader or a framebuffer."""


class PlatformMismatchError(GLRenderError):
    """OpenGL is already loaded in this process with another platform."""


class RendererInputError(InputError):
    """An argument to a renderer has the wrong shape, dtype or value."""



def parse_platform(platform: str | GLPlatform) -> GLPlatform:
    try:
        return GLPlatform(str(platform).lower())
    except ValueError:
        raise RendererInputError(
            f"unknown GL platform {platform!r}: expected one of {[p.value for p in GLPlatform]}"
        ) from None


def default_platform() -> GLPlatform:
    """``PYOPENGL_PLATFORM`` from the environment if set, else OSMesa."""
    return parse_platform(os.environ.get("PYOPENGL_PLATFORM", GLPlatform.OSMESA.value))


def select_platform(platform: str | GLPlatform) -> GLPlatform:
    """Set ``PYOPENGL_PLATFORM`` before OpenGL is imported in this process.

    Raises ``PlatformMismatchError`` if OpenGL was already imported with a
    different platform (PyOpenGL binds it once, at import).
    """
    wanted = parse_platform(platform)
    if "OpenGL.platform" in sys.modules:
        # What PyOpenGL actually bound (the env var may have changed since).
        loaded = type(sys.modules["OpenGL.platform"].PLATFORM).__name__.lower().removesuffix("platform")
        if loaded != wanted.value:
            raise PlatformMismatchError(
                f"OpenGL is already loaded in this process with PYOPENGL_PLATFORM={loaded!r}; "
                f"cannot switch to {wanted.value!r} (use a spawned process: spawn_render_pool)"
            )
        return wanted
    os.environ["PYOPENGL_PLATFORM"] = wanted.value
    return wanted


class _SharedContext:
    """The process's one GL context, created through pyrender's platforms.

    The context has no useful default framebuffer (OSMesa gets a 1x1 buffer,
    EGL none): every renderer draws into its own framebuffer object.
    """

    def __init__(self, platform: GLPlatform):
        self.platform = platform
        try:
            if platform is GLPlatform.OSMESA:
                from pyrender.platforms.osmesa import OSMesaPlatform

                self._impl = OSMesaPlatform(1, 1)
            else:
                from pyrender.platforms import egl

                device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
                self._impl = egl.EGLPlatform(1, 1, device=device)
            self._impl.init_context()
            self._impl.make_current()
        except Exception as exc:  # the GL stack raises assorted types
            raise GLRenderError(f"cannot create an offscreen {platform.value} GL context: {exc!r}") from exc
        if platform is GLPlatform.OSMESA:
            self._stabilize_osmesa_context_id()

    @staticmethod
    def _stabilize_osmesa_context_id() -> None:
        # PyOpenGL's OSMesa GetCurrentContext returns a fresh ctypes pointer
        # object per call, so anything keyed on "the current context"
        # (PyOpenGL's contextdata, pyrender's shader cache) sees a new context
        # every call and leaks.  Returning the integer address makes it stable.
        import OpenGL.platform

        OpenGL.platform.PLATFORM.GetCurrentContext.restype = ctypes.c_void_p

    def make_current(self) -> None:
        self._impl.make_current()


_CONTEXT: _SharedContext | None = None


def _shared_context(platform: str | GLPlatform | None) -> _SharedContext:
    global _CONTEXT
    wanted = select_platform(default_platform() if platform is None else platform)
    if _CONTEXT is None:
        _CONTEXT = _SharedContext(wanted)
    elif _CONTEXT.platform is not wanted:
        raise PlatformMismatchError(
            f"this process already has a {_CONTEXT.platform.value} context; cannot add {wanted.value}"
        )
    _CONTEXT.make_current()
    return _CONTEXT



def opencv_projection_matrix(
    width: int, height: int, fx: float, fy: float, cx: float, cy: float, znear_mm: float, zfar_mm: float
) -> np.ndarray:
    """OpenGL clip matrix for an OpenCV pinhole camera.

    Returns ``(4, 4) float32`` mapping a homogeneous point in the OpenCV
    camera frame (mm) to clip space, so that window x = ``u + 0.5`` and
    window y = ``v + 0.5`` with ``(u, v)`` as ``cv2.projectPoints`` gives them
    (window row 0 is image row 0: no vertical flip), and window depth 0..1
    spans ``znear_mm``..``zfar_mm`` along camera z.  Clip w is the camera z.
    """
    n, f = float(znear_mm), float(zfar_mm)
    p = np.zeros((4, 4), np.float64)
    # x_ndc = 2 (u + 0.5) / W - 1 with u = fx x / z + cx, times w = z.
    p[0, 0] = 2.0 * fx / width
    p[0, 2] = (2.0 * cx + 1.0) / width - 1.0
    p[1, 1] = 2.0 * fy / height
    p[1, 2] = (2.0 * cy + 1.0) / height - 1.0
    # z_ndc = A + B / z: -1 at z = n, +1 at z = f.
    p[2, 2] = (f + n) / (f - n)
    p[2, 3] = -2.0 * f * n / (f - n)
    p[3, 2] = 1.0
    return p.astype(np.float32)


def check_camera(width: int, height: int, fx: float, fy: float, znear_mm: float, zfar_mm: float) -> None:
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise RendererInputError(f"image size must be positive integers, got {width}x{height}")
    if not (np.isfinite(fx) and np.isfinite(fy) and fx > 0 and fy > 0):
        raise RendererInputError(f"focal lengths must be positive pixels, got fx={fx}, fy={fy}")
    if not (0 < znear_mm < zfar_mm):
        raise RendererInputError(f"need 0 < znear_mm < zfar_mm, got {znear_mm}, {zfar_mm}")


def check_faces(faces: np.ndarray) -> np.ndarray:
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] == 0:
        raise RendererInputError(f"faces must be (F, 3) with F >= 1, got shape {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        raise RendererInputError(f"faces must be integer, got dtype {faces.dtype}")
    if faces.min() < 0:
        raise RendererInputError(f"faces has a negative index {faces.min()}")
    if faces.shape[0] > MAX_FACES:
        raise RendererInputError(f"{faces.shape[0]} faces do not fit the 24-bit id code (max {MAX_FACES})")
    return np.ascontiguousarray(faces, dtype=np.int32)


def check_vertices(vertices: np.ndarray, n_vertices: int) -> np.ndarray:
    vertices = np.asarray(vertices)
    if vertices.shape != (n_vertices, 3):
        raise RendererInputError(f"vertices must be ({n_vertices}, 3) mm, got shape {vertices.shape}")
    if not np.isfinite(vertices).all():
        raise RendererInputError("vertices contain NaN or inf")
    return vertices



def compile_program(vertex_src: str, fragment_src: str) -> int:
    from OpenGL import GL

    shaders = []
    for src, kind in ((vertex_src, GL.GL_VERTEX_SHADER), (fragment_src, GL.GL_FRAGMENT_SHADER)):
        shader = GL.glCreateShader(kind)
        GL.glShaderSource(shader, src)
        GL.glCompileShader(shader)
        if not GL.glGetShaderiv(shader, GL.GL_COMPILE_STATUS):
            raise GLRenderError(f"shader compile failed: {GL.glGetShaderInfoLog(shader)!r}")
        shaders.append(shader)
    program = GL.glCreateProgram()
    for shader in shaders:
        GL.glAttachShader(program, shader)
    GL.glLinkProgram(program)
    if not GL.glGetProgramiv(program, GL.GL_LINK_STATUS):
        raise GLRenderError(f"shader link failed: {GL.glGetProgramInfoLog(program)!r}")
    for shader in shaders:
        GL.glDeleteShader(shader)
    return int(program)


def make_framebuffer(width: int, height: int) -> tuple[int, int, int]:
    """Single-sample RGBA8 + 32-bit float depth framebuffer: exact colours."""
    from OpenGL import GL

    fbo = GL.glGenFramebuffers(1)
    GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fbo)
    color_rb, depth_rb = GL.glGenRenderbuffers(2)
    GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, color_rb)
    GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA8, width, height)
    GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, color_rb)
    GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, depth_rb)
    GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT32F, width, height)
    GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, depth_rb)
    status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
    if status != GL.GL_FRAMEBUFFER_COMPLETE:
        raise GLRenderError(f"framebuffer {width}x{height} incomplete: status 0x{int(status):x}")
    return int(fbo), int(color_rb), int(depth_rb)


def upload(target: int, buffer: int, array: np.ndarray, usage: int) -> None:
    from OpenGL import GL

    GL.glBindBuffer(target, buffer)
    GL.glBufferData(target, array.nbytes, ctypes.c_void_p(array.ctypes.data), usage)


def attribute(location: int, buffer: int, size: int, gl_type: int, normalized: bool) -> None:
    from OpenGL import GL

    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, buffer)
    GL.glEnableVertexAttribArray(location)
    GL.glVertexAttribPointer(location, size, gl_type, normalized, 0, ctypes.c_void_p(0))


class GLTarget:
    """What both renderers share: camera, context, framebuffer, readback."""

    def __init__(self, width, height, fx, fy, cx, cy, *, platform, znear_mm, zfar_mm):
        check_camera(width, height, fx, fy, znear_mm, zfar_mm)
        self.width, self.height = int(width), int(height)
        self.fx, self.fy, self.cx, self.cy = float(fx), float(fy), float(cx), float(cy)
        self.znear_mm, self.zfar_mm = float(znear_mm), float(zfar_mm)
        self._ctx = _shared_context(platform)
        self.platform = self._ctx.platform
        self.projection = opencv_projection_matrix(
            self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.znear_mm, self.zfar_mm
        )
        self._fbo, self._color_rb, self._depth_rb = make_framebuffer(self.width, self.height)
        self._rgba = np.empty((self.height, self.width, 4), np.uint8)
        self._depth = np.empty((self.height, self.width), np.float32)

    def _begin(self, program: int) -> None:
        from OpenGL import GL

        self._ctx.make_current()
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo)
        GL.glViewport(0, 0, self.width, self.height)
        GL.glClearColor(0.0, 0.0, 0.0, 0.0)
        GL.glClearDepth(1.0)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_LESS)
        GL.glDisable(GL.GL_CULL_FACE)  # open meshes: back faces seen through holes are real
        GL.glDisable(GL.GL_BLEND)
        GL.glDisable(GL.GL_DITHER)
        GL.glDisable(GL.GL_MULTISAMPLE)
        GL.glUseProgram(program)
        GL.glUniformMatrix4fv(GL.glGetUniformLocation(program, "P"), 1, GL.GL_TRUE, self.projection)

    def _read_color(self) -> np.ndarray:
        from OpenGL import GL

        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        GL.glReadPixels(
            0, 0, self.width, self.height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE, self._rgba.ctypes.data
        )
        return self._rgba

    def _read_depth_mm(self) -> np.ndarray:
        from OpenGL import GL

        GL.glReadPixels(
            0, 0, self.width, self.height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT, self._depth.ctypes.data
        )
        # Invert z_ndc = A + B / z (see opencv_projection_matrix).
        a, b = float(self.projection[2, 2]), float(self.projection[2, 3])
        d = self._depth
        background = d >= 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (b / ((2.0 * d - 1.0) - a)).astype(np.float32)
        z[background] = 0.0
        return z

    def _delete_target(self) -> None:
        from OpenGL import GL

        GL.glDeleteFramebuffers(1, [self._fbo])
        GL.glDeleteRenderbuffers(2, [self._color_rb, self._depth_rb])


def decode_face_ids(rgba: np.ndarray) -> np.ndarray:
    """``(H, W, 4) uint8`` RGBA id image -> ``(H, W) int32`` face ids, -1 background.

    The code of face ``i`` is ``i + 1`` in 24 bits: R low byte, G, B high byte.
    """
    codes = np.ascontiguousarray(rgba).view(np.uint32)[..., 0] & np.uint32(CODE_MASK)
    return codes.astype(np.int32) - 1


def encode_face_ids(n_faces: int) -> np.ndarray:
    """``(n_faces, 4) uint8`` RGBA code of each face (alpha 255)."""
    code = np.arange(1, n_faces + 1, dtype=np.uint32)
    out = np.empty((n_faces, 4), np.uint8)
    out[:, 0] = code & 0xFF
    out[:, 1] = (code >> 8) & 0xFF
    out[:, 2] = (code >> 16) & 0xFF
    out[:, 3] = 255
    return out
