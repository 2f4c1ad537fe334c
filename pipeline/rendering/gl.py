"""Offscreen OpenGL rendering of a triangle mesh through a pinhole camera.

Three modules do the work, this one names them all: ``gl_context`` (the process's
context, platform, camera, framebuffer target, GL helpers), ``renderers``
(``FaceIdRenderer``, ``ShadedRenderer``, lighting) and ``render_pool`` (spawned
workers with one renderer each).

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
docs/rendering-notes.md); there is no per-render scene-graph walk or shader-cache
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

from colorglove.pipeline.rendering.gl_context import (
    BACKGROUND_ID,
    CODE_MASK,
    DEFAULT_ZFAR_MM,
    DEFAULT_ZNEAR_MM,
    MAX_FACES,
    GLPlatform,
    GLRenderError,
    PlatformMismatchError,
    RendererInputError,
    decode_face_ids,
    default_platform,
    encode_face_ids,
    opencv_projection_matrix,
    select_platform,
)
from colorglove.pipeline.rendering.render_pool import (
    WORKER_ENV,
    init_face_id_worker,
    init_shaded_worker,
    render_face_ids_in_worker,
    render_shaded_in_worker,
    spawn_render_pool,
    worker_renderer,
)
from colorglove.pipeline.rendering.renderers import (
    LUMA_REC709,
    SPECULAR_EXPONENT,
    ColorMode,
    FaceIdRenderer,
    Lighting,
    ShadedRenderer,
    random_lighting,
    split_vertices_by_face_color,
    vertex_face_incidence,
    vertex_normals,
)

__all__ = [
    "BACKGROUND_ID", "CODE_MASK", "ColorMode", "DEFAULT_ZFAR_MM", "DEFAULT_ZNEAR_MM", "FaceIdRenderer",
    "GLPlatform", "GLRenderError", "LUMA_REC709", "Lighting", "MAX_FACES", "PlatformMismatchError",
    "RendererInputError", "SPECULAR_EXPONENT", "ShadedRenderer", "WORKER_ENV", "decode_face_ids",
    "default_platform", "encode_face_ids", "init_face_id_worker", "init_shaded_worker",
    "opencv_projection_matrix", "random_lighting", "render_face_ids_in_worker",
    "render_shaded_in_worker", "select_platform", "spawn_render_pool", "split_vertices_by_face_color",
    "vertex_face_incidence", "vertex_normals", "worker_renderer",
]
