"""Stage `render`: database poses -> 40x40 label images with everything IK needs.

Each entry: skin the glove mesh at the pose, render exact per-pixel face ids
(``colorglove.pipeline.rendering.gl.FaceIdRenderer``; no anti-aliasing, so every label is a
palette colour), map faces to colour labels, and pass the label image
through ``colorglove.runtime.normalize.normalize_labels``: the very function camera
queries go through.  Stored per entry (docs/method.md section 7): the tiny image, the
pose, the crop, and for each of the 20 patches its centroid in tiny-image
coordinates, its pixel count at render resolution, whether it is visible,
and the mesh vertex on the visible surface closest to the centroid.

Work is split into chunks of ``render.chunk`` entries, one Dask task each, on the
cluster ``--cluster`` names (``colorglove.pipeline.cluster``: by default a local cluster of
``render.workers`` spawned processes; or an existing scheduler; or ``serial``, this
process).  Each worker process keeps one glove and one renderer (its own offscreen GL
context, on one thread) for every chunk it renders, and saves each finished chunk
atomically beside the output itself (``database.h5.chunks/``, with a ``stamp.json``:
``chunk_stamp``); a chunk whose worker died is rendered again by another.  A killed run
starts again from the chunks it finds while that stamp is unchanged, and the final file
is assembled from all chunks in order, so a resumed or distributed build is
byte-identical to an uninterrupted serial one (rendering has no randomness).
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime import safe_io
from colorglove.runtime.config import Config
from colorglove.runtime.errors import InputError
from colorglove.runtime.glove import Glove
from colorglove.runtime.normalize import PIXEL_CENTRE_OFFSET, normalize_labels
from colorglove.runtime.stamps import Stamp, code_hash, write_stamp
from colorglove.runtime.stamps import is_current as stamp_is_current

log = logging.getLogger("colorglove")

#: A patch counts as visible when it covers at least this many render pixels.
MIN_VISIBLE_PIXELS = 3


@dataclass(frozen=True)
class RenderCamera:
    """The virtual camera of database renders: square, centred, hand at a fixed distance."""

    size: int
    focal_px: float

    @classmethod
    def for_config(cls, size: int, distance_mm: float, field_mm: float = 300.0) -> RenderCamera:
        """Focal length such that ``field_mm`` at ``distance_mm`` spans the image (a 240 mm glove fits at any orientation)."""
        return cls(size, size * distance_mm / field_mm)

    @property
    def intrinsics(self) -> tuple[int, int, float, float, float, float]:
        c = (self.size - 1) / 2.0
        return self.size, self.size, self.focal_px, self.focal_px, c, c

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) mm -> (..., 2) OpenCV pixels."""
        _, _, f, _, c, _ = self.intrinsics
        return points[..., :2] / points[..., 2:3] * f + c


@dataclass
class EntryArrays:
    """What one chunk of entries produces (arrays with a leading entry axis)."""

    tiny: np.ndarray  # (n, 40, 40) uint8
    crop: np.ndarray  # (n, 4) float64: Crop.as_array() (cx, cy, half_size, size), render pixels
    found: np.ndarray  # (n,) bool: enough glove pixels for a crop
    centroid: np.ndarray  # (n, P, 2) float32 tiny-image coords (continuous), nan when invisible
    pixels: np.ndarray  # (n, P) int32 render pixels
    visible: np.ndarray  # (n, P) bool
    vertex: np.ndarray  # (n, P) int32 closest visible vertex, -1 when invisible


def patch_statistics(
    face_ids: np.ndarray, vertices: np.ndarray, glove: Glove, project
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per patch: centroid (P, 2) in OpenCV pixels of the image, pixel count (P,), closest visible vertex (P,).

    face_ids: (H, W) int32, -1 background.  vertices: (V, 3) mm camera frame.
    ``project`` maps (N, 3) mm to (N, 2) pixels of the same image.
    """
    n_p = glove.n_patches
    ys, xs = np.nonzero(face_ids >= 0)
    fid = face_ids[ys, xs]
    patch = glove.face_patch[fid].astype(np.int64)
    count = np.bincount(patch, minlength=n_p)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = np.bincount(patch, weights=xs, minlength=n_p) / count
        cy = np.bincount(patch, weights=ys, minlength=n_p) / count
    centroid = np.stack([cx, cy], axis=1)
    vertex = np.full(n_p, -1, dtype=np.int32)
    for p in np.flatnonzero(count >= MIN_VISIBLE_PIXELS):
        faces = np.unique(fid[patch == p])
        verts = np.unique(glove.faces[faces].ravel())
        d = np.linalg.norm(project(vertices[verts]) - centroid[p], axis=1)
        vertex[p] = verts[np.argmin(d)]
    return centroid, count.astype(np.int32), vertex


def render_entry(renderer, glove: Glove, camera: RenderCamera, pose: np.ndarray, tiny_size: int):
    """Render and normalize one pose; returns the per-entry fields of ``EntryArrays``."""
    vertices = glove.skin(pose)
    face_ids, _ = renderer.render(vertices)
    labels = np.where(face_ids >= 0, glove.face_color[np.maximum(face_ids, 0)], 0).astype(np.uint8)
    norm = normalize_labels(labels, size=tiny_size)
    centroid, count, vertex = patch_statistics(face_ids, vertices, glove, camera.project)
    visible = count >= MIN_VISIBLE_PIXELS
    if norm is None:
        return np.zeros((tiny_size, tiny_size), np.uint8), np.zeros(4), False, \
            np.full((glove.n_patches, 2), np.nan, np.float32), count, np.zeros_like(visible), np.full_like(vertex, -1)
    tiny_xy = norm.crop.to_tiny(centroid + PIXEL_CENTRE_OFFSET)
    tiny_xy[~visible] = np.nan
    return norm.tiny, norm.crop.as_array(), True, tiny_xy.astype(np.float32), count, visible, np.where(visible, vertex, -1)


# -- worker side -------------------------------------------------------------

_W: dict = {}


def _init_worker(glove_path: str, size: int, focal_px: float, tiny_size: int, platform: str) -> None:
    from colorglove.pipeline.rendering.gl import FaceIdRenderer

    glove = Glove.load(glove_path)
    cam = RenderCamera(size, focal_px)
    _W.update(glove=glove, camera=cam, tiny=tiny_size,
              renderer=FaceIdRenderer(*cam.intrinsics, glove.faces, platform=platform))


def _render_chunk(poses: np.ndarray) -> EntryArrays:
    rows = [render_entry(_W["renderer"], _W["glove"], _W["camera"], q, _W["tiny"]) for q in poses]
    cols = list(zip(*rows, strict=True))
    return EntryArrays(*(np.stack(c) for c in cols))


def _render_with(init: tuple, poses: np.ndarray) -> EntryArrays:
    """``_render_chunk`` after (re)initializing this process's renderer for ``init`` if it changed
    (a worker serves every chunk of a stage, and may serve later builds with other inputs)."""
    if _W.get("init") != init:
        old = _W.pop("renderer", None)
        if old is not None:
            old.close()
        _init_worker(*init)
        _W["init"] = init
    return _render_chunk(poses)


def render_chunk_task(chunk_dir: str, i: int, poses: np.ndarray, init: tuple, gl_thread: bool = True) -> int:
    """One Dask task: render chunk ``i`` (``poses`` (n, D)) and save it into ``chunk_dir``; returns ``i``.

    ``init`` is ``_init_worker``'s arguments (the glove path must be the same on every worker: a
    shared folder).  ``gl_thread``: run the GL work on the process's one GL thread (workers);
    a serial build renders in the calling thread like any in-process renderer.
    """
    folder = Path(chunk_dir)
    if not folder.is_dir():
        raise InputError(f"worker {socket.gethostname()} cannot see {folder}: on a cluster the artifacts "
                         "folder must be on a filesystem every worker mounts at the same path")
    if gl_thread:
        from colorglove.pipeline.cluster import in_gl_thread

        arrays = in_gl_thread(_render_with, init, poses)
    else:
        arrays = _render_with(init, poses)
    _save_chunk(_chunk_path(folder, i), arrays)
    return i


# -- stage -------------------------------------------------------------------

FIELDS = ("tiny", "crop", "found", "centroid", "pixels", "visible", "vertex")


def _chunk_path(folder: Path, i: int) -> Path:
    return folder / f"chunk_{i:05d}.npz"


def _chunk_ok(path: Path, n: int) -> bool:
    """A chunk a resume can reuse: loads, holds every field, ``n`` entries each (a chunk cut short
    by a full disk or a crash fails here and is rendered again)."""
    try:
        with np.load(path) as c:
            return all(k in c and len(c[k]) == n for k in FIELDS)
    except Exception:  # noqa: BLE001 - any unreadable chunk (BadZipFile, EOFError, ValueError) is redone
        return False


def _save_chunk(path: Path, arrays: EntryArrays) -> None:
    # Unique per writer (host, process, call): two workers, or a worker of a killed run and this
    # one, never share a temporary name; remove_partial_chunks() finds leftovers by the ".tmp-" infix.
    tmp = path.with_suffix(f".tmp-{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:8]}-part.npz")
    np.savez(tmp, **{k: getattr(arrays, k) for k in FIELDS})
    os.replace(tmp, path)


def chunk_stamp(p: stages.Plan) -> Stamp:
    """The stamp of the chunk folder: the stage's depends and inputs, and the code of this module and
    what it imports (the renderer, the normalization); ``database.h5`` itself records the same
    depends and inputs with the package version as its code."""
    return Stamp(depends=p.depends, inputs={name: art.read_content_hash(path) for name, path in p.inputs.items()},
                 code=code_hash(__name__))


def run(
    cfg: Config, artifacts: Path | str, *, overwrite: bool = False, stop_after_chunks: int | None = None,
    cluster=None,
) -> Path:
    """Render every database pose; write database.h5.

    ``cluster``: a ``--cluster`` value (``colorglove.pipeline.cluster.parse_cluster``; None:
    ``local`` with ``render.workers`` workers) or an open ``cluster.Session`` shared by the
    build's stages.  ``stop_after_chunks`` (for tests of resumption) returns after that many
    new chunks without writing the final file (chunks other workers were in the middle of may
    still land, as when a build is killed).
    """
    from colorglove.pipeline.cluster import parse_cluster

    if not hasattr(cluster, "client"):
        parse_cluster(cluster)  # a bad --cluster fails before anything is read or written
    p = stages.plan(
        cfg, artifacts, "colorglove.database",
        inputs={"glove": "colorglove.glove", "poses": "colorglove.database_poses"},
        sections=("render", "tiny"), overwrite=overwrite,
    )
    if p.current:
        return p.out

    rc = cfg["render"]
    with art.open_artifact(p.inputs["poses"], "colorglove.database_poses") as a:
        poses = a["poses"]
    camera = RenderCamera.for_config(rc["size"], rc["distance_mm"])
    chunk_dir = p.out.with_name(p.out.name + ".chunks")
    # Chunks are only reusable when made from the same inputs, settings and code: the folder's stamp.
    stamp = chunk_stamp(p)
    if overwrite or (chunk_dir.exists() and not stamp_is_current(chunk_dir, stamp)):
        shutil.rmtree(chunk_dir, ignore_errors=True)
    chunk_dir.mkdir(parents=True, exist_ok=True)
    with safe_io.locked(chunk_dir):  # a second render into this folder is refused, not interleaved
        return _render_into(cfg, p, poses, camera, chunk_dir, stamp, stop_after_chunks, cluster)


def remove_partial_chunks(chunk_dir: Path) -> None:
    """Delete the temporary files of chunks whose writer died before renaming them (ours: the
    stage holds the folder's lock)."""
    for t in chunk_dir.glob("*.tmp-*"):
        t.unlink(missing_ok=True)


def _render_into(cfg, p, poses, camera, chunk_dir: Path, stamp, stop_after_chunks: int | None, cluster) -> Path:
    from colorglove.pipeline import cluster as clu
    from colorglove.runtime.progress import progress

    rc = cfg["render"]
    write_stamp(chunk_dir, stamp)
    remove_partial_chunks(chunk_dir)
    n_chunks = (len(poses) + rc["chunk"] - 1) // rc["chunk"]
    for i in range(n_chunks):
        c = _chunk_path(chunk_dir, i)
        if c.exists() and not _chunk_ok(c, len(poses[i * rc["chunk"] : (i + 1) * rc["chunk"]])):
            log.warning("%s is damaged (cut short?); rendering it again", c)
            c.unlink()
    todo = [i for i in range(n_chunks) if not _chunk_path(chunk_dir, i).exists()]
    if len(todo) < n_chunks:
        log.info("resuming: %d of %d chunks already rendered", n_chunks - len(todo), n_chunks)
    if todo:
        # Absolute paths: a worker's working folder is not this process's.
        init = (str(p.inputs["glove"].resolve()), camera.size, camera.focal_px, cfg["tiny"]["size"], rc["platform"])
        session, owned = clu.session_for(cluster, cfg, code_modules=(__name__,))
        args = [(str(chunk_dir.resolve()), i, poses[i * rc["chunk"] : (i + 1) * rc["chunk"]], init,
                 not session.serial) for i in todo]
        done = 0
        try:
            with progress(total=sum(len(a[2]) for a in args), desc="render", unit="entry") as bar:
                results = clu.map_chunks(session, render_chunk_task, args, name="render")
                for i in results:
                    bar.update(len(args[todo.index(i)][2]))
                    done += 1
                    if stop_after_chunks is not None and done >= stop_after_chunks:
                        results.close()  # cancels the chunks not started
                        return p.out
        finally:
            if owned:
                session.close()
    parts = [np.load(_chunk_path(chunk_dir, i)) for i in range(n_chunks)]
    data = {k: np.concatenate([c[k] for c in parts]) for k in FIELDS}
    n_lost = int((~data["found"]).sum())
    if n_lost:
        log.warning("%d entries had too few glove pixels for a crop (kept, marked found=False)", n_lost)
    art.write_artifact(
        p.out, "colorglove.database", config=cfg, inputs=p.inputs, depends=p.depends,
        datasets={
            "tiny": data["tiny"],
            "poses": poses,
            "crop": data["crop"],
            "found": data["found"],
            "patch": {
                "centroid": data["centroid"],
                "pixels": data["pixels"],
                "visible": data["visible"],
                "vertex": data["vertex"],
            },
            "render_camera": np.array(camera.intrinsics[2:], dtype=np.float64),
        },
        attrs={"render_size": camera.size},
    )
    shutil.rmtree(chunk_dir, ignore_errors=True)
    return p.out
