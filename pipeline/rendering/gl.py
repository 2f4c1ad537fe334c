"""Offscreen OpenGL rendering of a triangle mesh through a pinhole camera.

This is the one module of the project that imports OpenGL (PyOpenGL) and
pyrender.  Both are imported lazily, inside functions, so ``import
colorglove.pipeline.rendering.gl`` is cheap and does not fix the GL platform.

Conventions
-----------
* Meshes: ``vertices (V, 3) float32``, millimetres, OpenCV camera frame
  (x right, y down, z forward); ``faces (F, 3) int32``.  The topology is fixed
  per renderer; the vertices change every render.
* Camera: OpenCV pinhole, ``u = fx * x / z + cx``, ``v = fy * y / z + cy``,
  in pixels, with the *centre* of pixel ``(col, row)`` at ``u = col, v = row``
  (integers), exactly as ``cv2.projectPoints``.  Image row 0 is the top row.
  OpenGL samples at window coordinates ``col + 0.5``, so the projection
  matrix below shifts by half a pixel; it also maps image row ``v`` to window
  row ``v`` (no vertical flip), so ``glReadPixels`` returns the image
  top-row-first and no copy is needed to flip it.
* Outputs: ``face_ids (H, W) int32`` with ``BACKGROUND_ID`` (-1) where no face
  is seen; ``depth_mm (H, W) float32``, camera-frame z in millimetres, 0 for
  background; ``rgb (H, W, 3) uint8``, sRGB-encoded, black background.

Why not pyrender's ``Scene``/``OffscreenRenderer``?  pyrender is used for what
it does well here, creating the OSMesa or EGL context (its ``platforms``); the
drawing itself is ~40 lines of raw OpenGL 3.3 core so that: the OpenCV
projection is exact (pyrender's ``IntrinsicsCamera`` puts pixel centres half a
pixel off the OpenCV convention); no gamma or lighting touches the id colours
(pyrender's mesh shader gamma-encodes its output); we render into our own
single-sample framebuffer object on every platform (pyrender enables 4x
multisampling under EGL, which blends patch colours at edges, defect 3 in
NOTES-rendering.md); there is no per-render scene-graph walk or shader-cache
lookup (pyrender keys its shader cache on the unstable OSMesa context object,
defect 2); and ``np.infty`` (defect 1) is never reached.

Fast path of ``FaceIdRenderer``: unshared vertices (three per face, so each
face can carry its own flat colour); a static vertex buffer holding the
24-bit RGB code ``face_index + 1`` of each corner (uploaded once); one dynamic
position buffer of ``3F`` vertices overwritten in place with
``glBufferSubData`` each render (the gather ``vertices[faces]`` goes into a
preallocated array); one ``glDrawArrays``; two ``glReadPixels`` straight into
preallocated numpy arrays.  No blending, no dithering, no multisampling, so
every pixel is exactly one face's code or the clear colour 0.

Processes: GL state is per process.  One GL context is created per process
(``_shared_context``) and shared by every renderer in it; it is never
destroyed before the process exits, because destroying an EGL display breaks
every other renderer in the process (defect 4).  The platform (``osmesa`` or
``egl``) is fixed by the first import of OpenGL in a process; asking for the
other one later raises ``PlatformMismatchError``.  For parallel rendering use
``spawn_render_pool`` (spawned, never forked, workers; one renderer each).
"""

from __future__ import annotations

import ctypes
import dataclasses
import multiprocessing
import multiprocessing.pool
import os
import sys
from collections.abc import Callable
from enum import IntEnum, StrEnum
from typing import Any

import numpy as np

from colorglove.runtime.errors import ColorgloveError, InputError

# ---------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------

BACKGROUND_ID = -1  # face id of a pixel that sees no face
DEFAULT_ZNEAR_MM = 10.0  # near clipping plane, mm along camera z
DEFAULT_ZFAR_MM = 5000.0  # far clipping plane, mm along camera z
MAX_FACES = (1 << 24) - 1  # face index + 1 must fit the 24-bit RGB code; 0 is background
CODE_MASK = 0x00FFFFFF  # RGB bytes of a little-endian RGBA uint32
SPECULAR_EXPONENT = 12.0  # Blinn-Phong exponent of the cloth's weak, broad highlight
LUMA_REC709 = (0.2126, 0.7152, 0.0722)  # luminance weights of linear sRGB primaries
# Environment every render worker gets before anything imports OpenGL.
# LP_NUM_THREADS=0: llvmpipe rasterizes in the calling thread instead of
# starting ncores threads per worker (and it is what keeps a child alive if a
# parent ever forked after creating a context).
WORKER_ENV = {
    "LP_NUM_THREADS": "0",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


class GLPlatform(StrEnum):
    """Offscreen GL back ends (values are ``PYOPENGL_PLATFORM`` values)."""

    OSMESA = "osmesa"
    EGL = "egl"


class ColorMode(IntEnum):
    """How ``ShadedRenderer.render`` reads its colour array."""

    AUTO = 0  # by row count: F rows -> per face, V rows -> per vertex
    PER_FACE = 1  # (F, 3): sharp patch boundaries (vertices split by colour)
    PER_VERTEX = 2  # (V, 3): colours interpolated across faces


class GLRenderError(ColorgloveError, RuntimeError):
    """OpenGL could not create a context, compile a shader or a framebuffer."""


class PlatformMismatchError(GLRenderError):
    """OpenGL is already loaded in this process with another platform."""


class RendererInputError(InputError):
    """An argument to a renderer has the wrong shape, dtype or value."""


# ---------------------------------------------------------------------------
# Platform and context (one per process)
# ---------------------------------------------------------------------------


def _parse_platform(platform: str | GLPlatform) -> GLPlatform:
    try:
        return GLPlatform(str(platform).lower())
    except ValueError:
        raise RendererInputError(
            f"unknown GL platform {platform!r}: expected one of {[p.value for p in GLPlatform]}"
        ) from None


def default_platform() -> GLPlatform:
    """``PYOPENGL_PLATFORM`` from the environment if set, else OSMesa."""
    return _parse_platform(os.environ.get("PYOPENGL_PLATFORM", GLPlatform.OSMESA.value))


def select_platform(platform: str | GLPlatform) -> GLPlatform:
    """Set ``PYOPENGL_PLATFORM`` before OpenGL is imported in this process.

    Raises ``PlatformMismatchError`` if OpenGL was already imported with a
    different platform (PyOpenGL binds it once, at import).
    """
    wanted = _parse_platform(platform)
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


# ---------------------------------------------------------------------------
# Camera
# ---------------------------------------------------------------------------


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


def _check_camera(width: int, height: int, fx: float, fy: float, znear_mm: float, zfar_mm: float) -> None:
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise RendererInputError(f"image size must be positive integers, got {width}x{height}")
    if not (np.isfinite(fx) and np.isfinite(fy) and fx > 0 and fy > 0):
        raise RendererInputError(f"focal lengths must be positive pixels, got fx={fx}, fy={fy}")
    if not (0 < znear_mm < zfar_mm):
        raise RendererInputError(f"need 0 < znear_mm < zfar_mm, got {znear_mm}, {zfar_mm}")


def _check_faces(faces: np.ndarray) -> np.ndarray:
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


def _check_vertices(vertices: np.ndarray, n_vertices: int) -> np.ndarray:
    vertices = np.asarray(vertices)
    if vertices.shape != (n_vertices, 3):
        raise RendererInputError(f"vertices must be ({n_vertices}, 3) mm, got shape {vertices.shape}")
    if not np.isfinite(vertices).all():
        raise RendererInputError("vertices contain NaN or inf")
    return vertices


# ---------------------------------------------------------------------------
# Raw GL helpers
# ---------------------------------------------------------------------------

_ID_VERT = """
#version 330 core
layout(location = 0) in vec3 pos_mm;
layout(location = 1) in vec4 code;
uniform mat4 P;
flat out vec4 v_code;
invariant gl_Position;  // the id pass and the shaded pass cover the same pixels
void main() {
    gl_Position = P * vec4(pos_mm, 1.0);
    v_code = code;
}
"""

_ID_FRAG = """
#version 330 core
flat in vec4 v_code;
out vec4 frag;
void main() { frag = v_code; }
"""

_SHADED_VERT = """
#version 330 core
layout(location = 0) in vec3 pos_mm;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec3 albedo_srgb;
uniform mat4 P;
out vec3 v_pos;
out vec3 v_normal;
out vec3 v_albedo;
invariant gl_Position;
void main() {
    gl_Position = P * vec4(pos_mm, 1.0);
    v_pos = pos_mm;
    v_normal = normal;
    v_albedo = albedo_srgb;
}
"""

_SHADED_FRAG = """
#version 330 core
in vec3 v_pos;
in vec3 v_normal;
in vec3 v_albedo;
uniform vec3 key_dir;      // unit, camera frame, from the surface towards the light
uniform vec3 key_rgb;      // linear radiance scale of the key light
uniform vec3 ambient_rgb;  // linear ambient
uniform float specular;    // peak of the weak highlight
uniform float shininess;
out vec4 frag;
vec3 srgb_to_linear(vec3 c) {
    return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(vec3(0.04045), c));
}
vec3 linear_to_srgb(vec3 c) {
    return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), c));
}
void main() {
    vec3 n = normalize(v_normal);
    vec3 view = normalize(-v_pos);      // camera at the origin
    if (dot(n, view) < 0.0) n = -n;     // two-sided: light the side we see
    float ndl = max(dot(n, key_dir), 0.0);
    vec3 h = normalize(key_dir + view);
    float spec = ndl > 0.0 ? specular * pow(max(dot(n, h), 0.0), shininess) : 0.0;
    vec3 lin = srgb_to_linear(v_albedo) * (ambient_rgb + key_rgb * ndl) + key_rgb * spec;
    frag = vec4(linear_to_srgb(clamp(lin, 0.0, 1.0)), 1.0);
}
"""


def _compile_program(vertex_src: str, fragment_src: str) -> int:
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


def _make_framebuffer(width: int, height: int) -> tuple[int, int, int]:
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


def _upload(target: int, buffer: int, array: np.ndarray, usage: int) -> None:
    from OpenGL import GL

    GL.glBindBuffer(target, buffer)
    GL.glBufferData(target, array.nbytes, ctypes.c_void_p(array.ctypes.data), usage)


def _attribute(location: int, buffer: int, size: int, gl_type: int, normalized: bool) -> None:
    from OpenGL import GL

    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, buffer)
    GL.glEnableVertexAttribArray(location)
    GL.glVertexAttribPointer(location, size, gl_type, normalized, 0, ctypes.c_void_p(0))


class _GLTarget:
    """What both renderers share: camera, context, framebuffer, readback."""

    def __init__(self, width, height, fx, fy, cx, cy, *, platform, znear_mm, zfar_mm):
        _check_camera(width, height, fx, fy, znear_mm, zfar_mm)
        self.width, self.height = int(width), int(height)
        self.fx, self.fy, self.cx, self.cy = float(fx), float(fy), float(cx), float(cy)
        self.znear_mm, self.zfar_mm = float(znear_mm), float(zfar_mm)
        self._ctx = _shared_context(platform)
        self.platform = self._ctx.platform
        self.projection = opencv_projection_matrix(
            self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.znear_mm, self.zfar_mm
        )
        self._fbo, self._color_rb, self._depth_rb = _make_framebuffer(self.width, self.height)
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


# ---------------------------------------------------------------------------
# Face-id renderer
# ---------------------------------------------------------------------------


class FaceIdRenderer:
    """Exact per-pixel face ids and depth of a mesh with fixed topology.

    Parameters: ``width, height`` pixels; ``fx, fy, cx, cy`` OpenCV intrinsics
    in pixels (pixel centres at integers, see the module docstring);
    ``faces (F, 3) int``; ``platform`` ``"osmesa"`` or ``"egl"``, default
    ``None``: ``PYOPENGL_PLATFORM`` if set, else ``"osmesa"``;
    ``znear_mm, zfar_mm`` clipping distances along camera z.

    ``render(vertices)`` with ``vertices (V, 3)`` mm, camera frame (V is
    ``faces.max() + 1``) returns ``(face_ids (H, W) int32, -1 background;
    depth_mm (H, W) float32, camera z in mm, 0 background)``.
    """

    def __init__(
        self,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        faces: np.ndarray,
        *,
        platform: str | GLPlatform | None = None,
        znear_mm: float = DEFAULT_ZNEAR_MM,
        zfar_mm: float = DEFAULT_ZFAR_MM,
    ):
        self.faces = _check_faces(faces)
        self.n_faces = int(self.faces.shape[0])
        self.n_vertices = int(self.faces.max()) + 1
        # The target selects the platform and creates the context: only then import GL.
        self._target = _GLTarget(
            width, height, fx, fy, cx, cy, platform=platform, znear_mm=znear_mm, zfar_mm=zfar_mm
        )
        from OpenGL import GL

        self._program = _compile_program(_ID_VERT, _ID_FRAG)
        self._corner_index = self.faces.reshape(-1)  # (3F,) vertex of each corner
        self._corners = np.zeros((3 * self.n_faces, 3), np.float32)  # reused gather buffer
        codes = np.repeat(encode_face_ids(self.n_faces), 3, axis=0)  # (3F, 4), one code per corner
        self._vao = int(GL.glGenVertexArrays(1))
        GL.glBindVertexArray(self._vao)
        self._pos_vbo, self._code_vbo = (int(b) for b in GL.glGenBuffers(2))
        _upload(GL.GL_ARRAY_BUFFER, self._pos_vbo, self._corners, GL.GL_DYNAMIC_DRAW)
        _attribute(0, self._pos_vbo, 3, GL.GL_FLOAT, False)
        _upload(GL.GL_ARRAY_BUFFER, self._code_vbo, codes, GL.GL_STATIC_DRAW)
        _attribute(1, self._code_vbo, 4, GL.GL_UNSIGNED_BYTE, True)
        GL.glBindVertexArray(0)

    @property
    def width(self) -> int:
        return self._target.width

    @property
    def height(self) -> int:
        return self._target.height

    @property
    def platform(self) -> GLPlatform:
        return self._target.platform

    @property
    def projection(self) -> np.ndarray:
        """(4, 4) float32 OpenCV-camera-to-clip matrix in use."""
        return self._target.projection

    def render(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Face ids and depth of ``vertices (V, 3)`` mm, camera frame; see class doc."""
        from OpenGL import GL

        vertices = _check_vertices(vertices, self.n_vertices)
        np.take(vertices.astype(np.float32, copy=False), self._corner_index, axis=0, out=self._corners)
        t = self._target
        t._begin(self._program)
        GL.glBindVertexArray(self._vao)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self._pos_vbo)
        GL.glBufferSubData(
            GL.GL_ARRAY_BUFFER, 0, self._corners.nbytes, ctypes.c_void_p(self._corners.ctypes.data)
        )
        GL.glDrawArrays(GL.GL_TRIANGLES, 0, 3 * self.n_faces)
        GL.glBindVertexArray(0)
        face_ids = decode_face_ids(t._read_color())
        depth_mm = t._read_depth_mm()
        return face_ids, depth_mm

    def close(self) -> None:
        """Free this renderer's GL objects (the process's context stays)."""
        from OpenGL import GL

        if self._program is None:
            return
        self._target._ctx.make_current()
        GL.glDeleteVertexArrays(1, [self._vao])
        GL.glDeleteBuffers(2, [self._pos_vbo, self._code_vbo])
        GL.glDeleteProgram(self._program)
        self._target._delete_target()
        self._program = None

    def __enter__(self) -> FaceIdRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------
# Shaded renderer
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Lighting:
    """One key light plus ambient, all in the camera frame.

    ``key_direction``: (3,) unit vector, camera frame (x right, y down, z
    forward), pointing FROM the surface TOWARDS the light (so a light above
    and behind the camera is about ``(0, -0.5, -0.85)``).
    ``key_intensity``: key-light scale, 1 = albedo fully lit at normal incidence.
    ``color_temperature_k``: kelvin, colour of both key and ambient light.
    ``ambient``: ambient level, fraction of albedo seen with no direct light.
    ``specular``: peak of a weak broad highlight (cloth: a few percent).
    """

    key_direction: tuple[float, float, float] = (0.0, -0.5, -0.866)
    key_intensity: float = 0.8
    color_temperature_k: float = 5000.0
    ambient: float = 0.3
    specular: float = 0.03

    def __post_init__(self):
        d = np.asarray(self.key_direction, np.float64)
        if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
            raise RendererInputError(
                f"key_direction must be a finite non-zero (3,) vector, got {self.key_direction}"
            )
        for name in ("key_intensity", "ambient", "specular"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise RendererInputError(f"{name} must be >= 0, got {value}")
        from colorglove.pipeline.rendering.camera_effects import KELVIN_RANGE

        if not KELVIN_RANGE[0] <= self.color_temperature_k <= KELVIN_RANGE[1]:
            raise RendererInputError(
                f"color_temperature_k must be in [{KELVIN_RANGE[0]}, {KELVIN_RANGE[1]}] K, got {self.color_temperature_k}"
            )

    def unit_direction(self) -> np.ndarray:
        """(3,) float32 unit vector towards the light, camera frame."""
        d = np.asarray(self.key_direction, np.float64)
        return (d / np.linalg.norm(d)).astype(np.float32)

    def light_rgb(self) -> np.ndarray:
        """(3,) float32 linear RGB of the light colour (Rec. 709 luminance 1)."""
        from colorglove.pipeline.rendering.camera_effects import color_temperature_rgb

        return color_temperature_rgb(self.color_temperature_k)


def random_lighting(rng: np.random.Generator) -> Lighting:
    """Varied but plausible desk lighting: a key light from above the desk,
    on the camera's side of the hand, warm bulb to daylight, some ambient."""
    # Towards-light vector: above (y < 0 in the camera frame), camera side
    # (z < 0), anywhere from left to right.
    x = rng.uniform(-0.8, 0.8)
    y = -rng.uniform(0.2, 1.0)
    z = -rng.uniform(0.3, 1.0)
    d = np.array([x, y, z]) / np.linalg.norm([x, y, z])
    return Lighting(
        key_direction=(float(d[0]), float(d[1]), float(d[2])),
        key_intensity=float(rng.uniform(0.55, 1.0)),
        color_temperature_k=float(rng.uniform(2700.0, 6500.0)),
        ambient=float(rng.uniform(0.15, 0.45)),
        specular=float(rng.uniform(0.0, 0.06)),
    )


def split_vertices_by_face_color(
    faces: np.ndarray, face_colors: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Duplicate vertices where faces of different colours meet.

    ``faces (F, 3) int``, ``face_colors (F, 3) uint8``.  Returns
    ``(new_faces (F, 3) int32, source (V', ) int32, vertex_colors (V', 3) uint8)``:
    new vertex ``k`` is a copy of original vertex ``source[k]`` carrying colour
    ``vertex_colors[k]``; each face's three new vertices all carry its colour,
    so colours change sharply at patch boundaries.  Positions and normals of
    a copy are those of its source (the caller gathers them through
    ``source``), so shading stays smooth across and within patches.
    """
    faces = _check_faces(faces)
    face_colors = np.asarray(face_colors)
    if face_colors.shape != (faces.shape[0], 3) or face_colors.dtype != np.uint8:
        raise RendererInputError(
            f"face_colors must be ({faces.shape[0]}, 3) uint8, got {face_colors.shape} {face_colors.dtype}"
        )
    code = (
        face_colors[:, 0].astype(np.int64) << 16 | face_colors[:, 1].astype(np.int64) << 8 | face_colors[:, 2]
    )
    keys = faces.astype(np.int64) * (1 << 24) + code[:, None]  # (F, 3): (vertex, colour) per corner
    unique_keys, inverse = np.unique(keys.reshape(-1), return_inverse=True)
    source = (unique_keys >> 24).astype(np.int32)
    ucode = unique_keys & 0xFFFFFF
    vertex_colors = np.stack([(ucode >> 16) & 0xFF, (ucode >> 8) & 0xFF, ucode & 0xFF], axis=1).astype(
        np.uint8
    )
    return inverse.reshape(-1, 3).astype(np.int32), source, vertex_colors


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, incidence=None) -> np.ndarray:
    """Area-weighted vertex normals, ``(V, 3) float32`` unit (zero for unused vertices).

    ``vertices (V, 3)`` mm, ``faces (F, 3)``; ``incidence`` an optional
    precomputed ``(V, F)`` scipy sparse vertex-face matrix (see
    ``vertex_face_incidence``).  The sign follows the winding; the shader
    lights whichever side faces the camera.
    """
    v = np.asarray(vertices, np.float32)
    e1 = v[faces[:, 1]] - v[faces[:, 0]]
    e2 = v[faces[:, 2]] - v[faces[:, 0]]
    face_n = np.cross(e1, e2)  # length = twice the area: area weighting for free
    if incidence is None:
        incidence = vertex_face_incidence(faces, v.shape[0])
    n = np.asarray(incidence @ face_n, np.float32)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def vertex_face_incidence(faces: np.ndarray, n_vertices: int):
    """``(V, F)`` scipy CSR matrix, 1 where vertex v is a corner of face f."""
    import scipy.sparse

    f = faces.shape[0]
    rows = faces.reshape(-1)
    cols = np.repeat(np.arange(f), 3)
    return scipy.sparse.csr_matrix((np.ones(3 * f, np.float32), (rows, cols)), shape=(n_vertices, f))


class ShadedRenderer:
    """Matte, cloth-like shaded render of a coloured mesh, with exact face ids.

    Parameters as ``FaceIdRenderer``.  ``render(vertices, colors, lighting)``:
    ``vertices (V, 3)`` mm, camera frame; ``colors`` sRGB ``uint8`` albedo,
    either per face ``(F, 3)`` (sharp patch boundaries) or per vertex
    ``(V, 3)`` (see ``ColorMode``); ``lighting`` a ``Lighting``.  Returns
    ``(rgb (H, W, 3) uint8 sRGB, black background; face_ids (H, W) int32,
    -1 background; mask (H, W) bool == face_ids >= 0)``.

    Shading: Lambert diffuse + ambient + a weak Blinn-Phong highlight, in
    linear light, sRGB-encoded on output; smooth area-weighted vertex normals
    of the original topology; two-sided.  The face ids come from a second pass
    of a ``FaceIdRenderer`` with the same camera and context; both passes use
    ``invariant gl_Position``, so they cover the same pixels.
    """

    def __init__(
        self,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        faces: np.ndarray,
        *,
        platform: str | GLPlatform | None = None,
        znear_mm: float = DEFAULT_ZNEAR_MM,
        zfar_mm: float = DEFAULT_ZFAR_MM,
    ):
        self._ids = FaceIdRenderer(
            width, height, fx, fy, cx, cy, faces, platform=platform, znear_mm=znear_mm, zfar_mm=zfar_mm
        )
        self.faces = self._ids.faces
        self.n_faces, self.n_vertices = self._ids.n_faces, self._ids.n_vertices
        self._target = _GLTarget(
            width, height, fx, fy, cx, cy, platform=platform, znear_mm=znear_mm, zfar_mm=zfar_mm
        )
        from OpenGL import GL

        self._program = _compile_program(_SHADED_VERT, _SHADED_FRAG)
        self._uniforms = {
            name: GL.glGetUniformLocation(self._program, name)
            for name in ("key_dir", "key_rgb", "ambient_rgb", "specular", "shininess")
        }
        self._incidence = vertex_face_incidence(self.faces, self.n_vertices)
        self._vao = int(GL.glGenVertexArrays(1))
        self._pos_vbo, self._normal_vbo, self._color_vbo, self._ebo = (int(b) for b in GL.glGenBuffers(4))
        self._colors_key: tuple | None = None  # (mode, bytes) of the colours the buffers hold
        self._source = np.arange(self.n_vertices, dtype=np.int32)
        self._n_indices = 0

    @property
    def width(self) -> int:
        return self._target.width

    @property
    def height(self) -> int:
        return self._target.height

    @property
    def platform(self) -> GLPlatform:
        return self._target.platform

    def _set_colors(self, colors: np.ndarray, mode: ColorMode) -> None:
        """(Re)build split topology and colour buffers when the colours change."""
        from OpenGL import GL

        colors = np.asarray(colors)
        if colors.dtype != np.uint8 or colors.ndim != 2 or colors.shape[1] != 3:
            raise RendererInputError(
                f"colors must be (F, 3) or (V, 3) uint8 sRGB, got {colors.shape} {colors.dtype}"
            )
        mode = ColorMode(mode)
        if mode is ColorMode.AUTO:
            if colors.shape[0] == self.n_faces and self.n_faces != self.n_vertices:
                mode = ColorMode.PER_FACE
            elif colors.shape[0] == self.n_vertices and self.n_faces != self.n_vertices:
                mode = ColorMode.PER_VERTEX
            elif colors.shape[0] == self.n_faces:
                raise RendererInputError(
                    f"{colors.shape[0]} colours match both F and V: pass colors_per=ColorMode.PER_FACE or PER_VERTEX"
                )
        expected = self.n_faces if mode is ColorMode.PER_FACE else self.n_vertices
        if mode is ColorMode.AUTO or colors.shape[0] != expected:
            raise RendererInputError(
                f"colors has {colors.shape[0]} rows: expected F={self.n_faces} (per face) or V={self.n_vertices} (per vertex)"
            )
        key = (mode, colors.tobytes())
        if key == self._colors_key:
            return
        if mode is ColorMode.PER_FACE:
            new_faces, source, vertex_colors = split_vertices_by_face_color(self.faces, colors)
        else:
            new_faces, source, vertex_colors = self.faces, np.arange(self.n_vertices, dtype=np.int32), colors
        new_faces = np.ascontiguousarray(new_faces, dtype=np.uint32)  # GL_UNSIGNED_INT indices
        self._source = source
        self._pos = np.zeros((source.shape[0], 3), np.float32)
        self._normals = np.zeros((source.shape[0], 3), np.float32)
        self._n_indices = int(new_faces.size)
        GL.glBindVertexArray(self._vao)
        _upload(GL.GL_ARRAY_BUFFER, self._pos_vbo, self._pos, GL.GL_DYNAMIC_DRAW)
        _attribute(0, self._pos_vbo, 3, GL.GL_FLOAT, False)
        _upload(GL.GL_ARRAY_BUFFER, self._normal_vbo, self._normals, GL.GL_DYNAMIC_DRAW)
        _attribute(1, self._normal_vbo, 3, GL.GL_FLOAT, False)
        _upload(GL.GL_ARRAY_BUFFER, self._color_vbo, np.ascontiguousarray(vertex_colors), GL.GL_STATIC_DRAW)
        _attribute(2, self._color_vbo, 3, GL.GL_UNSIGNED_BYTE, True)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self._ebo)  # recorded in the VAO
        GL.glBufferData(
            GL.GL_ELEMENT_ARRAY_BUFFER,
            new_faces.nbytes,
            ctypes.c_void_p(new_faces.ctypes.data),
            GL.GL_STATIC_DRAW,
        )
        GL.glBindVertexArray(0)
        self._colors_key = key

    def render(
        self,
        vertices: np.ndarray,
        colors: np.ndarray,
        lighting: Lighting,
        *,
        colors_per: ColorMode = ColorMode.AUTO,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shaded sRGB image, face ids and mask; see the class docstring."""
        from OpenGL import GL

        if not isinstance(lighting, Lighting):
            raise RendererInputError(f"lighting must be a Lighting, got {type(lighting).__name__}")
        vertices = _check_vertices(vertices, self.n_vertices).astype(np.float32, copy=False)
        self._target._ctx.make_current()
        self._set_colors(colors, colors_per)
        normals = vertex_normals(vertices, self.faces, self._incidence)
        np.take(vertices, self._source, axis=0, out=self._pos)
        np.take(normals, self._source, axis=0, out=self._normals)
        light = lighting.light_rgb()
        t = self._target
        t._begin(self._program)
        u = self._uniforms
        GL.glUniform3fv(u["key_dir"], 1, lighting.unit_direction())
        GL.glUniform3fv(u["key_rgb"], 1, (light * lighting.key_intensity).astype(np.float32))
        GL.glUniform3fv(u["ambient_rgb"], 1, (light * lighting.ambient).astype(np.float32))
        GL.glUniform1f(u["specular"], float(lighting.specular))
        GL.glUniform1f(u["shininess"], SPECULAR_EXPONENT)
        GL.glBindVertexArray(self._vao)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self._pos_vbo)
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, self._pos.nbytes, ctypes.c_void_p(self._pos.ctypes.data))
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self._normal_vbo)
        GL.glBufferSubData(
            GL.GL_ARRAY_BUFFER, 0, self._normals.nbytes, ctypes.c_void_p(self._normals.ctypes.data)
        )
        GL.glDrawElements(GL.GL_TRIANGLES, self._n_indices, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0))
        GL.glBindVertexArray(0)
        rgb = t._read_color()[..., :3].copy()
        face_ids, _ = self._ids.render(vertices)
        mask = face_ids >= 0
        rgb[~mask] = 0  # black outside the mask, whatever the shaded pass did at the edges
        return rgb, face_ids, mask

    def close(self) -> None:
        """Free this renderer's GL objects (the process's context stays)."""
        from OpenGL import GL

        if self._program is None:
            return
        self._target._ctx.make_current()
        GL.glDeleteVertexArrays(1, [self._vao])
        GL.glDeleteBuffers(4, [self._pos_vbo, self._normal_vbo, self._color_vbo, self._ebo])
        GL.glDeleteProgram(self._program)
        self._target._delete_target()
        self._program = None
        self._ids.close()

    def __enter__(self) -> ShadedRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------
# Spawned render workers
# ---------------------------------------------------------------------------


def _worker_bootstrap(env: dict[str, str], initializer: Callable | None, initargs: tuple) -> None:
    # Runs first in every worker; the spawned child already inherited `env`
    # (set around Pool creation), this covers workers the pool restarts later.
    global _WORKER_INIT_ERROR
    os.environ.update(env)
    if initializer is not None:
        try:
            initializer(*initargs)
        except Exception as exc:
            # A Pool whose initializer raises respawns workers forever and
            # map() never returns; keep the worker alive and fail its tasks.
            _WORKER_INIT_ERROR = f"{type(exc).__name__}: {exc}"


def spawn_render_pool(
    n_workers: int,
    initializer: Callable | None,
    initargs: tuple = (),
    *,
    platform: str | GLPlatform | None = None,
    maxtasksperchild: int | None = None,
) -> multiprocessing.pool.Pool:
    """A ``spawn``-context ``multiprocessing.Pool`` for GL rendering.

    Each worker starts with ``WORKER_ENV`` (``LP_NUM_THREADS=0``,
    ``OMP_NUM_THREADS=1``, ...) and ``PYOPENGL_PLATFORM`` (``platform``, default
    ``default_platform()``) in its environment before anything imports
    OpenGL, then calls ``initializer(*initargs)``, which should build ONE
    renderer and keep it in a module global (``init_face_id_worker`` /
    ``init_shaded_worker`` do that; ``render_face_ids_in_worker`` /
    ``render_shaded_in_worker`` use it).  Spawn, never fork: a forked child
    of a process that has a GL context hangs.  Use as a context manager.
    """
    if int(n_workers) != n_workers or n_workers < 1:
        raise RendererInputError(f"n_workers must be a positive integer, got {n_workers}")
    plat = default_platform() if platform is None else _parse_platform(platform)
    env = dict(WORKER_ENV, PYOPENGL_PLATFORM=plat.value)
    ctx = multiprocessing.get_context("spawn")
    # Spawned children inherit os.environ at start: set it around Pool()
    # (which starts the workers) and restore the parent's afterwards.
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        return ctx.Pool(
            int(n_workers),
            initializer=_worker_bootstrap,
            initargs=(env, initializer, tuple(initargs)),
            maxtasksperchild=maxtasksperchild,
        )
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


_WORKER_RENDERER: Any = None  # the one renderer of a render worker process
_WORKER_INIT_ERROR: str | None = None  # why this worker's initializer failed


def worker_renderer() -> Any:
    """The renderer built by this worker's initializer.

    Raises ``GLRenderError`` if the initializer failed (with its error) or
    built none; the error reaches the parent through ``pool.map``.
    """
    if _WORKER_INIT_ERROR is not None:
        raise GLRenderError(f"render worker initializer failed: {_WORKER_INIT_ERROR}")
    if _WORKER_RENDERER is None:
        raise GLRenderError(
            "no renderer in this process: use init_face_id_worker/init_shaded_worker as initializer"
        )
    return _WORKER_RENDERER


def init_face_id_worker(width, height, fx, fy, cx, cy, faces, renderer_kwargs: dict | None = None) -> None:
    """Pool initializer: build this worker's ``FaceIdRenderer``."""
    global _WORKER_RENDERER
    _WORKER_RENDERER = FaceIdRenderer(width, height, fx, fy, cx, cy, faces, **(renderer_kwargs or {}))


def init_shaded_worker(width, height, fx, fy, cx, cy, faces, renderer_kwargs: dict | None = None) -> None:
    """Pool initializer: build this worker's ``ShadedRenderer``."""
    global _WORKER_RENDERER
    _WORKER_RENDERER = ShadedRenderer(width, height, fx, fy, cx, cy, faces, **(renderer_kwargs or {}))


def render_face_ids_in_worker(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pool task: ``FaceIdRenderer.render`` with the worker's renderer."""
    return worker_renderer().render(vertices)


def render_shaded_in_worker(args: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pool task: ``ShadedRenderer.render(*args)`` with the worker's renderer;
    ``args = (vertices, colors, lighting)``."""
    return worker_renderer().render(*args)
