"""Spawned render workers: a ``multiprocessing`` pool whose workers each hold one renderer.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.pool
import os
from collections.abc import Callable
from typing import Any

import numpy as np

from colorglove.pipeline.rendering.gl_context import (
    GLPlatform,
    GLRenderError,
    RendererInputError,
    default_platform,
    parse_platform,
)
from colorglove.pipeline.rendering.renderers import (
    FaceIdRenderer,
    ShadedRenderer,
)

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
    plat = default_platform() if platform is None else parse_platform(platform)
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
