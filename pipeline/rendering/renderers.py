"""The two renderers: ``FaceIdRenderer`` (exact per-pixel face ids and depth) and
``ShadedRenderer`` (a matte, cloth-like shaded image with its face ids), with their shaders and
lighting.  Conventions: see ``gl``.
"""

from __future__ import annotations

import ctypes
import dataclasses
from enum import IntEnum

import numpy as np

from colorglove.pipeline.rendering.gl_context import (
    DEFAULT_ZFAR_MM,
    DEFAULT_ZNEAR_MM,
    GLPlatform,
    GLTarget,
    RendererInputError,
    attribute,
    check_faces,
    check_vertices,
    compile_program,
    decode_face_ids,
    encode_face_ids,
    upload,
)

SPECULAR_EXPONENT = 12.0  # Blinn-Phong exponent of the cloth's weak, broad highlight
LUMA_REC709 = (0.2126, 0.7152, 0.0722)  # luminance weights of linear sRGB primaries


class ColorMode(IntEnum):
    """How ``ShadedRenderer.render`` reads its colour array."""

    AUTO = 0  # by row count: F rows -> per face, V rows -> per vertex
    PER_FACE = 1  # (F, 3): sharp patch boundaries (vertices split by colour)
    PER_VERTEX = 2  # (V, 3): colours interpolated across faces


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



class FaceIdRenderer:
    """Exact per-pixel face ids and depth of a mesh with fixed topology.

    Parameters: ``width, height`` pixels; ``fx, fy, cx, cy`` OpenCV intrinsics
    in pixels (pixel centres at integers, see the docstring of ``colorglove.pipeline.rendering.gl``);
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
        self.faces = check_faces(faces)
        self.n_faces = int(self.faces.shape[0])
        self.n_vertices = int(self.faces.max()) + 1
        # The target selects the platform and creates the context: only then import GL.
        self._target = GLTarget(
            width, height, fx, fy, cx, cy, platform=platform, znear_mm=znear_mm, zfar_mm=zfar_mm
        )
        from OpenGL import GL

        self._program = compile_program(_ID_VERT, _ID_FRAG)
        self._corner_index = self.faces.reshape(-1)  # (3F,) vertex of each corner
        self._corners = np.zeros((3 * self.n_faces, 3), np.float32)  # reused gather buffer
        codes = np.repeat(encode_face_ids(self.n_faces), 3, axis=0)  # (3F, 4), one code per corner
        self._vao = int(GL.glGenVertexArrays(1))
        GL.glBindVertexArray(self._vao)
        self._pos_vbo, self._code_vbo = (int(b) for b in GL.glGenBuffers(2))
        upload(GL.GL_ARRAY_BUFFER, self._pos_vbo, self._corners, GL.GL_DYNAMIC_DRAW)
        attribute(0, self._pos_vbo, 3, GL.GL_FLOAT, False)
        upload(GL.GL_ARRAY_BUFFER, self._code_vbo, codes, GL.GL_STATIC_DRAW)
        attribute(1, self._code_vbo, 4, GL.GL_UNSIGNED_BYTE, True)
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

        vertices = check_vertices(vertices, self.n_vertices)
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
    faces = check_faces(faces)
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
    of a ``FaceIdRenderer`` with the same camera, context and framebuffer; both
    passes use ``invariant gl_Position``, so they cover the same pixels.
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
        # One camera, context and framebuffer for both passes: the shaded pass's colours are copied
        # out before the id pass draws into the same framebuffer (a second target would only double
        # the framebuffer memory and the camera checks).
        self._target = self._ids._target
        from OpenGL import GL

        self._program = compile_program(_SHADED_VERT, _SHADED_FRAG)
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
        upload(GL.GL_ARRAY_BUFFER, self._pos_vbo, self._pos, GL.GL_DYNAMIC_DRAW)
        attribute(0, self._pos_vbo, 3, GL.GL_FLOAT, False)
        upload(GL.GL_ARRAY_BUFFER, self._normal_vbo, self._normals, GL.GL_DYNAMIC_DRAW)
        attribute(1, self._normal_vbo, 3, GL.GL_FLOAT, False)
        upload(GL.GL_ARRAY_BUFFER, self._color_vbo, np.ascontiguousarray(vertex_colors), GL.GL_STATIC_DRAW)
        attribute(2, self._color_vbo, 3, GL.GL_UNSIGNED_BYTE, True)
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
        vertices = check_vertices(vertices, self.n_vertices).astype(np.float32, copy=False)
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
        self._program = None
        self._ids.close()  # frees the shared target too

    def __enter__(self) -> ShadedRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
