"""The rendered database as the runtime holds it (read from ``database.h5``).

The database camera is square and centred; every entry's palm centre sits
on its optical axis at ``distance_mm`` (see ``colorglove.pipeline.stages.sample_poses``), so
one entry's global pose can be carried over to any query crop by scale and
viewing direction alone (``Database.pose_for_query``).

``Database.poses_for_query`` carries the neighbours' poses with one compiled loop
(``colorglove.runtime.pose_fast.carry_poses``: 18-44x faster per frame than the numpy and
scipy reference, docs/speed-notes.md), which stays as ``Database.poses_for_query_reference``;
tests/runtime/test_pose_fast.py checks they agree to 1e-9 on random poses, crops and cameras.  The first call of a process compiles it (numba caches
it beside this file; later processes load it in well under a second).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.runtime import artifacts as art
from colorglove.runtime import pose_fast
from colorglove.runtime.camera import Camera
from colorglove.runtime.errors import InputError
from colorglove.runtime.normalize import PIXEL_CENTRE_OFFSET, Crop
from colorglove.runtime.rotations import matrix_to_rotvec, rotvec_to_matrix


@dataclass(frozen=True)
class Database:
    """tiny: (N, 40, 40) uint8 (an array, or the tracker's lazy ``rerank.TinyImages``).  poses: (N, 26) in the render camera's frame.
    crop: (N, 4) Crop arrays in render pixels.  patch_centroid: (N, P, 2) tiny coords (nan: hidden).
    patch_visible: (N, P) bool.  patch_vertex: (N, P) int32 (-1: hidden).
    render_focal_px, render_centre_px: the render camera (OpenCV convention).
    distance_mm: depth of the palm centre in every render.  palm_centre: (3,) mm hand frame."""

    tiny: np.ndarray
    poses: np.ndarray
    crop: np.ndarray
    patch_centroid: np.ndarray
    patch_visible: np.ndarray
    patch_vertex: np.ndarray
    render_focal_px: float
    render_centre_px: float
    distance_mm: float
    palm_centre: np.ndarray

    @classmethod
    def load(cls, path: Path | str, *, tiny: Any = None, mapped: bool = False) -> Database:
        """Read database.h5.

        tiny: the entries' tiny images if the caller holds them already (the tracker passes its
        re-rank store's ``TinyImages``, which paints them on demand, so that 1.6 KB per entry,
        160 MB at 100,000, is not read into memory); None reads them.
        mapped: memory-map the per-entry arrays (poses, crop, patch data: 50 MB at 100,000)
        instead of reading them, where the file stores them contiguous and uncompressed (as
        ``render`` writes them): a frame reads some ten entries, so only the pages of entries
        used become resident (with the kernel's fault-around, whole 64 KB blocks: 38 of these
        50 MB were resident after 1,000 frames of varied clips at 100k).  Copy-on-write (``np.memmap`` mode "c"): writable like
        the arrays it replaces (scipy refuses read-only buffers), and the file is never written.
        """
        path = Path(path)
        with art.open_artifact(path, "colorglove.database") as a:
            fx, fy, cx, cy = (float(v) for v in a["render_camera"])

            def read(key: str) -> np.ndarray:
                return _mapped(path, a.dataset(key), mode="c") if mapped else a[key]

            poses = read("poses")
            if tiny is None:
                tiny = read("tiny")
            elif len(tiny) != len(poses):
                raise art.ArtifactError(path, f"has {len(poses)} entries, the tiny images given {len(tiny)}",
                                        art.SCHEMAS["colorglove.database"].command)
            return cls(
                tiny=tiny,
                poses=poses,
                crop=read("crop"),
                patch_centroid=read("patch/centroid"),
                patch_visible=read("patch/visible"),
                patch_vertex=read("patch/vertex"),
                render_focal_px=fx,
                render_centre_px=cx,
                distance_mm=float(a.config["render"]["distance_mm"]),
                palm_centre=_palm_centre_of(np.asarray(poses[0]), a.config["render"]["distance_mm"]),
            )

    def __len__(self) -> int:
        return len(self.tiny)

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the carrying and blending kernels
        (``colorglove.runtime.pose_fast``): call once at start-up, so the first frame does not pay for it."""
        pose_fast.warm_up()

    def pose_for_query(self, index: int, query_crop: Crop, camera: Camera) -> np.ndarray:
        """Entry ``index``'s pose carried into the query camera's frame: (26,) (see ``poses_for_query``)."""
        return self.poses_for_query(np.array([index]), query_crop, camera)[0]

    def poses_for_query(self, indices: np.ndarray, query_crop: Crop, camera: Camera) -> np.ndarray:
        """Entries' poses carried into the query camera's frame: (k, 26) float64.

        indices: (k,) database entries.  query_crop: the query's crop (source pixels);
        camera: the query camera (mm, OpenCV convention; distortion plays no part, as in
        ``Camera.backproject``).  The arithmetic of ``poses_for_query_reference`` in one
        compiled loop over the entries: palm centre through the entry's crop to tiny
        coordinates and through the query crop to a query pixel, depth from the ratio of the two
        crops' scales, rotation turned by the one taking the render axis onto the line of sight.
        Rotations go through quaternions (scipy's formulas) instead of matrices, so results
        agree with the reference to ~1e-15, not bit for bit.
        """
        idx = np.asarray(indices, dtype=np.int64).ravel()
        out = np.empty((idx.size, self.poses.shape[1]), dtype=np.float64)
        # positional scalars: a Crop or Camera cannot enter a numba kernel, and a dict costs more
        bad = pose_fast.carry_poses(
            self.poses, self.crop, idx, out, self.render_centre_px + PIXEL_CENTRE_OFFSET,
            float(query_crop.cx - query_crop.half_size), float(query_crop.cy - query_crop.half_size),
            float(query_crop.scale), float(query_crop.half_size),
            float(camera.fx), float(camera.fy), float(camera.cx), float(camera.cy),
            self.distance_mm * ((0.5 * (camera.fx + camera.fy)) / self.render_focal_px),
            np.asarray(self.palm_centre, dtype=np.float64),
        )
        if bad >= 0:
            raise InputError(f"database entry {int(idx[bad])} does not exist (the database has {len(self)} entries)")
        return out

    def poses_for_query_reference(self, indices: np.ndarray, query_crop: Crop, camera: Camera) -> np.ndarray:
        """Entries' poses carried into the query camera's frame: (k, 26) (numpy and scipy; the
        reference ``poses_for_query`` is tested against, kept for that purpose).

        Each entry's palm centre (on the render axis) maps through its crop to
        tiny coordinates, and from there through the query crop to a query
        pixel; its depth follows from the ratio of the two crops' scales;
        the rotation is the entry's, turned by the rotation that takes the
        render axis onto the query's line of sight (so an off-centre hand is
        seen from the same side as in the render).
        """
        idx = np.asarray(indices, dtype=np.int64)
        q = np.array(self.poses[idx], dtype=np.float64)
        crops = np.asarray(self.crop[idx], dtype=np.float64)  # (k, 4): cx, cy, half_size, size
        c_r = self.render_centre_px + PIXEL_CENTRE_OFFSET
        # render pixel -> tiny (Crop.to_tiny) -> query pixel (Crop.to_image), vectorized over entries
        t = (c_r - (crops[:, :2] - crops[:, 2:3])) * (crops[:, 3:4] / (2.0 * crops[:, 2:3]))
        u = query_crop.to_image(t) - PIXEL_CENTRE_OFFSET
        fq = 0.5 * (camera.fx + camera.fy)
        z = self.distance_mm * (fq / self.render_focal_px) * (crops[:, 2] / query_crop.half_size)
        centre = camera.backproject(u, z)
        r = _rotations_between(np.array([0.0, 0.0, 1.0]), centre / np.linalg.norm(centre, axis=1, keepdims=True))
        r = r @ rotvec_to_matrix(q[:, 3:6])
        q[:, 3:6] = matrix_to_rotvec(r)
        q[:, 0:3] = centre - r @ self.palm_centre
        return q


def _palm_centre_of(pose: np.ndarray, distance_mm: float) -> np.ndarray:
    """Recover the hand-frame point that the sampler put at (0, 0, distance_mm)."""
    r = rotvec_to_matrix(np.asarray(pose[3:6], dtype=np.float64))
    return r.T @ (np.array([0.0, 0.0, distance_mm]) - np.asarray(pose[0:3], dtype=np.float64))


def _rotations_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotations (k, 3, 3) taking unit vector a (3,) onto unit vectors b (k, 3)
    (the query's line of sight is never opposite to the render axis, so no special case)."""
    v = np.cross(a, b)
    s = np.linalg.norm(v, axis=1, keepdims=True)
    c = b @ a
    axis = v / np.where(s > 1e-12, s, 1.0)
    return rotvec_to_matrix(axis * np.arctan2(s[:, 0], c)[:, None])


def load_dts(path: Path | str) -> np.ndarray:
    """The stored distance-transform codes of features.h5: (N, 10, 40, 40) uint8.

    Memory-mapped read-only when the dataset is contiguous and uncompressed
    (as the `features` stage writes it), so a 100,000-entry store costs page
    cache, not 1.6 GB of private memory; read into memory otherwise.
    """
    with art.open_artifact(path, "colorglove.features") as a:
        return _mapped(Path(path), a.dataset("dts"))


def _mapped(path: Path, ds: Any, mode: str = "r") -> np.ndarray:
    """An h5py dataset of ``path`` as an ``np.memmap`` (``mode`` "r": read-only, "c":
    copy-on-write) when it is contiguous and uncompressed (pages are read from the file as they
    are touched); read into memory otherwise."""
    offset = ds.id.get_offset()
    if offset is None or ds.chunks is not None or ds.compression or ds.size == 0:
        return ds[()]
    return np.memmap(path, mode=mode, dtype=ds.dtype, shape=ds.shape, offset=offset)
