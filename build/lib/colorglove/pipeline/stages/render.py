"""Stage `render`: database poses -> 40x40 label images with everything IK needs.

Each entry: skin the glove mesh at the pose, render exact per-pixel face ids
(``colorglove.pipeline.rendering.gl.FaceIdRenderer``; no anti-aliasing, so every label is a
palette colour), map faces to colour labels, and pass the label image
through ``colorglove.runtime.normalize.normalize_labels``: the very function camera
queries go through.  Stored per entry (SPEC section 7): the tiny image, the
pose, the crop, and for each of the 20 patches its centroid in tiny-image
coordinates, its pixel count at render resolution, whether it is visible,
and the mesh vertex on the visible surface closest to the centroid.

Work is split into chunks of ``render.chunk`` entries rendered by
``render.workers`` spawned processes, each with one renderer.  Every finished
chunk is saved atomically beside the output (``database.h5.chunks/``); a
killed run starts again from the chunks it finds, and the final file is
assembled from all chunks in order, so a resumed build is byte-identical to
an uninterrupted one.
"""

from __future__ import annotations

import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config
from colorglove.runtime.glove import Glove
from colorglove.runtime.normalize import PIXEL_CENTRE_OFFSET, normalize_labels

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


# -- stage -------------------------------------------------------------------

FIELDS = ("tiny", "crop", "found", "centroid", "pixels", "visible", "vertex")


def _chunk_path(folder: Path, i: int) -> Path:
    return folder / f"chunk_{i:05d}.npz"


def _save_chunk(path: Path, arrays: EntryArrays) -> None:
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **{k: getattr(arrays, k) for k in FIELDS})
    os.replace(tmp, path)


def run(
    cfg: Config, artifacts: Path | str, *, overwrite: bool = False, stop_after_chunks: int | None = None
) -> Path:
    """Render every database pose; write database.h5.

    ``stop_after_chunks`` (for tests of resumption) returns after that many
    new chunks without writing the final file.
    """
    p = stages.plan(
        cfg, artifacts, "colorglove.database",
        inputs={"glove": "colorglove.glove", "poses": "colorglove.database_poses"},
        sections=("render", "tiny"), overwrite=overwrite,
    )
    if p.current:
        return p.out
    from tqdm import tqdm

    from colorglove.pipeline.rendering.gl import spawn_render_pool

    rc = cfg["render"]
    with art.open_artifact(p.inputs["poses"], "colorglove.database_poses") as a:
        poses = a["poses"]
    camera = RenderCamera.for_config(rc["size"], rc["distance_mm"])
    chunk_dir = p.out.with_name(p.out.name + ".chunks")
    # Chunks are only reusable for the same inputs and settings: key the folder by them.
    key = art.read_content_hash(p.inputs["poses"])[:16] + art.read_content_hash(p.inputs["glove"])[:16]
    stamp = chunk_dir / f"key_{key}_{rc['size']}_{rc['chunk']}_{cfg['tiny']['size']}_{rc['distance_mm']:g}"
    if overwrite or (chunk_dir.exists() and not stamp.exists()):
        shutil.rmtree(chunk_dir, ignore_errors=True)
    chunk_dir.mkdir(parents=True, exist_ok=True)
    stamp.touch()
    n_chunks = (len(poses) + rc["chunk"] - 1) // rc["chunk"]
    todo = [i for i in range(n_chunks) if not _chunk_path(chunk_dir, i).exists()]
    if len(todo) < n_chunks:
        log.info("resuming: %d of %d chunks already rendered", n_chunks - len(todo), n_chunks)
    if todo:
        init = (str(p.inputs["glove"]), camera.size, camera.focal_px, cfg["tiny"]["size"], rc["platform"])
        batches = [poses[i * rc["chunk"] : (i + 1) * rc["chunk"]] for i in todo]
        done = 0
        with spawn_render_pool(rc["workers"], _init_worker, init, platform=rc["platform"]) as pool, \
                tqdm(total=sum(len(b) for b in batches), desc="render", unit="entry") as bar:
            for i, arrays in zip(todo, pool.imap(_render_chunk, batches), strict=True):
                _save_chunk(_chunk_path(chunk_dir, i), arrays)
                bar.update(len(arrays.tiny))
                done += 1
                if stop_after_chunks is not None and done >= stop_after_chunks:
                    pool.terminate()
                    return p.out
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
