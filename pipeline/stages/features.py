"""Stage `features`: the distance-transform features of every database entry.

For each tiny image, the squared distance transform of each of the 10 colour
channels (docs/method.md section 6: D(r) in R^(40 x 40 x 10)), stored quantized as
``colorglove.runtime.distance.quantize_dt`` codes (uint8, 16 KB per entry; at most 1/12
pixel of distance error, see ``colorglove.runtime.distance``).  The runtime re-ranks the
Hamming shortlist against these, and the boosting trains on them.  The
dataset is written contiguous and uncompressed so the runtime can
memory-map it instead of reading 1.6 GB at 100,000 entries.

The transforms of each chunk of ``CHUNK`` entries are one Dask task on the build's cluster
(``colorglove.pipeline.cluster``), which saves its chunk beside the output
(``features.h5.chunks/``, stamped like render's chunks); this process then copies the
chunks in order into ``features.h5``.  A killed run resumes from the chunks it finds, a
chunk whose worker died is computed again, and the result is the same bytes whichever
cluster computed it.  While the stage runs, the chunks take as much disk again as
``features.h5``.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import uuid
from pathlib import Path

import numpy as np

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime import safe_io
from colorglove.runtime.config import Config
from colorglove.runtime.distance import quantize_dt, squared_distance_transforms
from colorglove.runtime.errors import InputError
from colorglove.runtime.stamps import Stamp, code_hash, write_stamp
from colorglove.runtime.stamps import is_current as stamp_is_current

log = logging.getLogger("colorglove")

#: Entries per task.  A task's memory grows with it (measured: 110 MB above the worker's baseline
#: at 500 entries, 430 MB at 2,000); its chunk file is 8 MB; 200 tasks at 100,000 entries.
CHUNK = 500

#: The per-entry shape of the stored transforms: (colour channel, row, column).
DT_SHAPE = (10, 40, 40)


def _chunk_path(folder: Path, i: int) -> Path:
    return folder / f"chunk_{i:05d}.npy"


def _chunk_ok(path: Path, n: int) -> bool:
    """A chunk a resume can reuse: a whole (n, 10, 40, 40) uint8 array (a cut-short file fails here)."""
    try:
        a = np.load(path, mmap_mode="r")
        return a.shape == (n, *DT_SHAPE) and a.dtype == np.uint8
    except Exception:  # noqa: BLE001 - any unreadable chunk (ValueError, OSError) is computed again
        return False


def features_chunk_task(chunk_dir: str, i: int, tiny: np.ndarray) -> int:
    """One Dask task: quantized transforms of ``tiny`` (n, 40, 40) uint8 labels, saved as chunk ``i``
    ((n, 10, 40, 40) uint8) into ``chunk_dir``; returns ``i``."""
    folder = Path(chunk_dir)
    if not folder.is_dir():
        raise InputError(f"worker {socket.gethostname()} cannot see {folder}: on a cluster the artifacts "
                         "folder must be on a filesystem every worker mounts at the same path")
    dts = quantize_dt(squared_distance_transforms(tiny))
    path = _chunk_path(folder, i)
    # Unique per writer, renamed when whole: a killed worker leaves no file that looks like a chunk.
    tmp = path.with_name(f"{path.stem}.tmp-{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:8]}-part.npy")
    with tmp.open("wb") as f:
        np.save(f, dts)
    os.replace(tmp, path)
    return i


def chunk_stamp(p: stages.Plan) -> Stamp:
    """The chunk folder's stamp: the stage's depends, inputs and the code of this module and its imports."""
    return Stamp(depends=p.depends, inputs={name: art.read_content_hash(path) for name, path in p.inputs.items()},
                 code=code_hash(__name__))


def run(cfg: Config, artifacts: Path | str, *, overwrite: bool = False, cluster=None) -> Path:
    """Compute and write features.h5 from database.h5.

    ``cluster``: a ``--cluster`` value or an open ``colorglove.pipeline.cluster.Session``
    (None: ``local`` with ``render.workers`` workers).
    """
    from colorglove.pipeline.cluster import parse_cluster

    if not hasattr(cluster, "client"):
        parse_cluster(cluster)  # a bad --cluster fails before anything is read or written
    p = stages.plan(cfg, artifacts, "colorglove.features", inputs={"database": "colorglove.database"},
                    sections=("tiny",), overwrite=overwrite)
    if p.current:
        return p.out
    with art.open_artifact(p.inputs["database"], "colorglove.database") as a:
        tiny = a["tiny"]
    chunk_dir = p.out.with_name(p.out.name + ".chunks")
    stamp = chunk_stamp(p)
    if overwrite or (chunk_dir.exists() and not stamp_is_current(chunk_dir, stamp)):
        shutil.rmtree(chunk_dir, ignore_errors=True)
    chunk_dir.mkdir(parents=True, exist_ok=True)
    with safe_io.locked(chunk_dir):  # a second features run into this folder is refused, not interleaved
        write_stamp(chunk_dir, stamp)
        _compute_chunks(cfg, tiny, chunk_dir, cluster)
        _merge(cfg, p, len(tiny), chunk_dir)
    shutil.rmtree(chunk_dir, ignore_errors=True)
    return p.out


def _compute_chunks(cfg: Config, tiny: np.ndarray, chunk_dir: Path, cluster) -> None:
    from colorglove.pipeline import cluster as clu
    from colorglove.runtime.progress import progress

    for t in chunk_dir.glob("*.tmp-*"):  # leftovers of writers that died (we hold the lock)
        t.unlink(missing_ok=True)
    starts = range(0, len(tiny), CHUNK)
    todo = []
    for i, s in enumerate(starts):
        c = _chunk_path(chunk_dir, i)
        n = len(tiny[s : s + CHUNK])
        if c.exists() and not _chunk_ok(c, n):
            log.warning("%s is damaged (cut short?); computing it again", c)
            c.unlink()
        if not c.exists():
            todo.append(i)
    if len(todo) < len(starts):
        log.info("resuming: %d of %d feature chunks already computed", len(starts) - len(todo), len(starts))
    if not todo:
        return
    session, owned = clu.session_for(cluster, cfg, code_modules=(__name__,))
    folder = str(chunk_dir.resolve())
    args = [(folder, i, tiny[i * CHUNK : (i + 1) * CHUNK]) for i in todo]
    try:
        with progress(total=len(args), desc="features", unit="chunk") as bar:
            for _ in clu.map_chunks(session, features_chunk_task, args, name="features"):
                bar.update(1)
    finally:
        if owned:
            session.close()


def _merge(cfg: Config, p: stages.Plan, n: int, chunk_dir: Path) -> None:
    with art.writing(p.out, "colorglove.features", config=cfg, inputs=p.inputs, depends=p.depends,
                     attrs={"encoding": "colorglove.runtime.distance.quantize_dt"}) as f:
        ds = f.create_dataset("dts", shape=(n, *DT_SHAPE), dtype=np.uint8)  # contiguous: memory-mappable
        for i, start in enumerate(range(0, n, CHUNK)):
            ds[start : start + CHUNK] = np.load(_chunk_path(chunk_dir, i))
