"""Verifying artifacts on load: structure, recorded hashes, shapes, dtypes, finiteness, configuration.

``colorglove.runtime.artifacts.open_artifact`` calls ``check_opened`` (imported
inside the function: this module imports ``artifacts``) on every file it opens, after its schema/version/complete checks.  In order:

1. **Structure** (metadata only): external links, soft links, external raw
   storage and virtual datasets are refused, so a crafted artifact cannot
   make the reader open another file (``/etc/shadow`` as a "dataset").
2. **Values** (small reads): the ``config`` attribute parses as JSON and
   every value in it passes the configuration schema's type and range check
   (NaN and infinity included); every dataset the runtime reads has the
   expected dtype kind, rank, consistent sizes and, for floating-point data
   that must be finite, no NaN or infinity (``SPECS``).
3. **Content hash**: artifacts written by this version record a SHA-256 per
   dataset (``dataset_hashes``), each recomputed and compared, so the error
   names the damaged dataset.  Artifacts written before it carry only the
   whole-file ``content_hash`` (the one later artifacts record as their
   input hash); that is recomputed with ``artifacts.content_hash_of``.  One
   exception: that older hash fed the *pointers* of variable-length string
   datasets into SHA-256, so a pre-existing file holding strings
   (``pose_collection.h5``, ``letters.h5``) cannot be re-verified; its
   numeric datasets are still checked by step 2, and a rebuild records
   per-dataset hashes.

Hashing runs at about 0.6 GB/s on one core (SHA-256 over 64 MB slices).
Files smaller than ``BACKGROUND_BYTES`` are hashed before ``open_artifact``
returns; larger ones (``features.h5`` of the full preset: 1.6 GB) in a
background thread, and every consumer that must not act on unverified data
waits for it: ``Tracker.process`` on its first frame (the hash overlaps the
rest of loading: codes, numba warm-up) and ``artifacts.writing`` before it
renames a new artifact into place.  A damaged file raises
``CorruptArtifactError`` there, naming the file, the dataset and the rebuild
command.  A file verified once in a process is not hashed again while its
size, modification time and inode stay the same.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from colorglove.runtime.artifacts import ArtifactError

log = logging.getLogger("colorglove")

#: Files at least this large are hashed in a background thread (see the module docstring).
BACKGROUND_BYTES = 256 << 20
#: Bytes hashed or checked per read: keeps memory flat for the largest datasets.  8 MB, not 64:
#: checking database.h5 (218 MB at 100k) when the tracker loads held two 64 MB slices at once
#: (hash and finiteness), which set the tracking process's peak resident memory (328 MB against
#: 203 MB after loading); hashing throughput is the same in 8 MB reads.
_SLICE_BYTES = 8 << 20


class CorruptArtifactError(ArtifactError):
    """An artifact whose content does not match its recorded hashes, or whose values are invalid."""


corrupt = CorruptArtifactError


# --- 1. structure ---------------------------------------------------------------------------


def check_structure(f: h5py.File, path: Path, command: str | None) -> None:
    """Refuse links and storage that point outside the file (metadata reads only)."""

    def walk(group: h5py.Group, prefix: str) -> None:
        for key in group:
            name = f"{prefix}/{key}"
            link = group.get(key, getlink=True)
            if isinstance(link, h5py.ExternalLink):
                raise corrupt(path, f"{name} is an external link to {link.filename}:{link.path}; refused", command)
            if isinstance(link, h5py.SoftLink):
                raise corrupt(path, f"{name} is a soft link to {link.path}; refused", command)
            item = group[key]
            if isinstance(item, h5py.Group):
                walk(item, name)
                continue
            if item.external:
                raise corrupt(path, f"dataset {name} is stored in external file(s) "
                                    f"{', '.join(str(e[0]) for e in item.external)}; refused", command)
            if item.is_virtual:
                raise corrupt(path, f"dataset {name} is a virtual dataset mapping other files; refused", command)

    walk(f, "")


# --- 2. values -------------------------------------------------------------------------------

#: What the runtime reads from each artifact: dataset -> (dtype kinds, shape, check).
#: Shape entries are ints (exact) or letters (a size that must agree across the file's
#: datasets; the letters are per file).  check: "finite" (floats must be finite),
#: "nan-ok" (NaN allowed, e.g. hidden patches; infinity is not), None.
SPECS: dict[str, dict[str, tuple[str, tuple[int | str, ...], str | None]]] = {
    "colorglove.glove": {
        "mesh/rest_vertices": ("f", ("V", 3), "finite"),
        "mesh/faces": ("iu", ("F", 3), None),
        "mesh/weights": ("f", ("V", "J"), "finite"),
        "face_patch": ("iu", ("F",), None),
        "patch_color": ("iu", ("P",), None),
        "skeleton/rest_keypoints": ("f", (21, 3), "finite"),
        "skeleton/axes": ("f", (5, 4, 3), "finite"),
        "palette_rgb": ("iu", ("C", 3), None),
    },
    "colorglove.database": {
        "tiny": ("u", ("N", "S", "S"), None),
        "poses": ("f", ("N", 26), "finite"),
        "crop": ("f", ("N", 4), "finite"),
        "patch/centroid": ("f", ("N", "P", 2), "nan-ok"),
        "patch/visible": ("b", ("N", "P"), None),
        "patch/vertex": ("iu", ("N", "P"), None),
        "render_camera": ("f", (4,), "finite"),
    },
    "colorglove.features": {"dts": ("u", ("N", 10, "S", "S"), None)},
    "colorglove.rerank": {"offsets": ("i", ("M",), None), "runs": ("u", ("R", 3), None)},
    "colorglove.codes": {
        "codes": ("u", ("N", "B"), None),
        "encoder/feature_index": ("iu", ("K",), None),
        "encoder/thresholds": ("f", ("K",), "finite"),
    },
    "colorglove.search_index": {
        "centroids": ("u", ("L", "W"), None),
        "list_offsets": ("i", ("M",), None),
        "list_ids": ("i", ("N",), None),
    },
    "colorglove.colors": {"table": ("u", ("T", "T", "T"), None)},
    "colorglove.camera": {
        "K": ("f", (3, 3), "finite"),
        "distortion": ("f", ("D",), "finite"),
        "image_size": ("iu", (2,), None),
    },
    "colorglove.tracking_priors": {
        "r_px2": ("f", (), "finite"),
        "q_var": ("f", (26,), "finite"),
        "p_var": ("f", (26,), "finite"),
    },
    "colorglove.database_poses": {"poses": ("f", ("N", 26), "finite")},
    "colorglove.fitted_poses": {"poses": ("f", ("T", 26), "finite")},
    "colorglove.pose_collection": {"finger_configs": ("f", ("N", 20), "finite")},
    "colorglove.letters": {
        "keypoints": ("f", ("L", 21, 3), "finite"),
        "skeleton/rest_keypoints": ("f", (21, 3), "finite"),
        "skeleton/axes": ("f", (5, 4, 3), "finite"),
    },
}

#: Values that must also be positive (the rest of the range is the schema's own check).
_POSITIVE = {
    "colorglove.database": ("crop", "render_camera"),
    "colorglove.camera": ("image_size",),
    "colorglove.tracking_priors": ("r_px2", "q_var", "p_var"),
}


def _finite_check(ds: h5py.Dataset, name: str, mode: str, path: Path, command: str | None) -> None:
    rows = max(1, _SLICE_BYTES // max(1, ds.dtype.itemsize * int(np.prod(ds.shape[1:]) or 1)))
    n = ds.shape[0] if ds.shape else 1
    for start in range(0, n, rows):
        block = np.asarray(ds[start:start + rows] if ds.shape else ds[()], dtype=np.float64)
        bad = np.isinf(block) if mode == "nan-ok" else ~np.isfinite(block)
        if bad.any():
            what = "infinite" if mode == "nan-ok" else "non-finite (NaN or infinite)"
            raise corrupt(path, f"dataset {name} holds {int(bad.sum())} {what} values", command)


def check_values(f: h5py.File, path: Path, schema: str, command: str | None) -> None:
    """Configuration attribute and dataset shapes, dtypes and finiteness (see ``SPECS``)."""
    _check_config(f, path, command)
    sizes: dict[str, int] = {}
    for name, (kinds, shape, mode) in SPECS.get(schema, {}).items():
        if name not in f:
            raise corrupt(path, f"dataset {name} is missing", command)
        ds = f[name]
        if not isinstance(ds, h5py.Dataset):
            raise corrupt(path, f"{name} is a group, expected a dataset", command)
        kind = "b" if ds.dtype == np.bool_ else ds.dtype.kind
        if kind not in kinds:
            raise corrupt(path, f"dataset {name} has dtype {ds.dtype}, expected kind {'/'.join(kinds)}", command)
        if len(ds.shape) != len(shape):
            raise corrupt(path, f"dataset {name} has shape {ds.shape}, expected rank {len(shape)}", command)
        for axis, (got, want) in enumerate(zip(ds.shape, shape, strict=True)):
            if isinstance(want, int):
                ok = got == want
            else:
                ok = sizes.setdefault(want, got) == got
            if not ok:
                expected = want if isinstance(want, int) else sizes[want]
                raise corrupt(path, f"dataset {name} has shape {ds.shape}: axis {axis} is {got}, expected "
                                    f"{expected}", command)
        if mode is not None and kind == "f":
            _finite_check(ds, name, mode, path, command)
    for name in _POSITIVE.get(schema, ()):
        values = np.asarray(f[name][()], dtype=np.float64)
        if schema == "colorglove.database" and name == "crop":
            values = values[:, 2:]  # half size and size (the centre may be anywhere)
        if values.size and not (values > 0).all():
            raise corrupt(path, f"dataset {name} holds zero or negative values", command)


def _check_config(f: h5py.File, path: Path, command: str | None) -> None:
    from colorglove.runtime.config import SCHEMA, _check
    from colorglove.runtime.errors import ConfigError

    raw = f.attrs.get("config", "{}")
    try:
        cfg = json.loads(raw)
    except (TypeError, ValueError) as exc:
        raise corrupt(path, f"its config attribute is not valid JSON ({exc})", command) from None
    if not isinstance(cfg, dict):
        raise corrupt(path, "its config attribute is not a mapping of sections", command)
    for section, keys in cfg.items():
        if not isinstance(keys, dict):
            raise corrupt(path, f"config section {section!r} is not a table", command)
        for key, value in keys.items():
            if section not in SCHEMA or key not in SCHEMA[section]:
                continue  # a key an older version had: nothing reads it
            try:
                _check(section, key, value)
            except ConfigError as exc:
                raise corrupt(path, f"its recorded configuration is invalid: {exc}", command) from None


# --- 3. hashes -------------------------------------------------------------------------------


def _raw_span(ds: h5py.Dataset) -> tuple[int, int] | None:
    """(offset, bytes) of a contiguous, uncompressed, allocated dataset in its file, else None.
    Its bytes on disk are exactly what ``ds[()]`` returns (same dtype and byte order)."""
    if ds.chunks is not None or ds.compression or ds.external or ds.is_virtual or not ds.shape:
        return None
    offset = ds.id.get_offset()
    size = ds.id.get_storage_size()
    if offset is None or size != ds.dtype.itemsize * int(np.prod(ds.shape)):
        return None
    return int(offset), int(size)


def _hash_bytes_of(h: Any, ds: h5py.Dataset) -> None:
    """Feed a numeric dataset's bytes into ``h``, in 64 MB slices.

    Contiguous data is read with plain file I/O rather than through h5py: h5py keeps its global
    lock (and the GIL) during a read, so a background verification through it starves the main
    thread's own HDF5 calls; measured on the full preset's 1.6 GB ``features.h5`` on a loaded
    2-core machine, 36 s through h5py against 11 s this way (about 2.5 s when idle)."""
    span = _raw_span(ds)
    if span is not None:
        offset, size = span
        with open(ds.file.filename, "rb") as fh:
            fh.seek(offset)
            while size > 0:
                block = fh.read(min(_SLICE_BYTES, size))
                if not block:
                    raise OSError(f"dataset {ds.name} ends {size} bytes early (truncated file)")
                h.update(block)
                size -= len(block)
        return
    rows = max(1, _SLICE_BYTES // max(1, ds.dtype.itemsize * int(np.prod(ds.shape[1:]) or 1)))
    for start in range(0, ds.shape[0], rows):
        h.update(np.ascontiguousarray(ds[start:start + rows]).tobytes())


def _content_hash(f: h5py.File) -> str:
    """``artifacts.content_hash_of`` recomputed with the fast reads above (same value)."""
    h = hashlib.sha256()
    for attr in ("schema", "schema_version", "depends", "inputs"):
        h.update(f"{attr}={f.attrs.get(attr)!r}".encode())

    def group(g: h5py.Group, prefix: str) -> None:
        for key in sorted(g.keys()):
            item = g[key]
            name = f"{prefix}/{key}"
            h.update(name.encode())
            if isinstance(item, h5py.Group):
                group(item, name)
                continue
            h.update(str(item.dtype).encode() + str(item.shape).encode())
            if item.shape and item.shape[0] > 0:
                _hash_bytes_of(h, item)
            else:
                h.update(np.asarray(item[()]).tobytes())
            for attr in sorted(item.attrs):
                h.update(f"{attr}={item.attrs[attr]!r}".encode())

    group(f, "")
    return h.hexdigest()


def _hash_dataset(h: Any, ds: h5py.Dataset) -> None:
    h.update(str(ds.dtype).encode() + str(ds.shape).encode())
    if ds.dtype.kind == "O" or h5py.check_string_dtype(ds.dtype) is not None:
        # Variable-length strings: hash their UTF-8 bytes, each length-prefixed (not object pointers).
        for v in np.asarray(ds[()], dtype=object).ravel():
            b = v if isinstance(v, bytes) else str(v).encode()
            h.update(len(b).to_bytes(8, "little") + b)
    elif ds.shape and ds.shape[0] > 0:
        _hash_bytes_of(h, ds)
    else:
        h.update(np.asarray(ds[()]).tobytes())
    for attr in sorted(ds.attrs):
        h.update(f"{attr}={ds.attrs[attr]!r}".encode())


def dataset_hashes(f: h5py.File) -> dict[str, str]:
    """SHA-256 of every dataset of an open file: ``{"/group/name": hex}`` (what ``writing`` records)."""
    names: list[str] = []
    # Collect first, hash after: h5py holds its global lock for the whole of visititems, which
    # would block every other thread's HDF5 call for as long as the hashing takes.
    f.visititems(lambda name, item: names.append(name) if isinstance(item, h5py.Dataset) else None)
    out: dict[str, str] = {}
    for name in names:
        h = hashlib.sha256()
        _hash_dataset(h, f[name])
        out[name] = h.hexdigest()
    return out


def _has_strings(f: h5py.File) -> bool:
    found = []
    f.visititems(lambda n, o: found.append(n) if isinstance(o, h5py.Dataset) and (
        o.dtype.kind == "O" or h5py.check_string_dtype(o.dtype) is not None) else None)
    return bool(found)


def verify_hashes(path: Path, command: str | None) -> None:
    """Recompute and compare the recorded hashes of a file (raises ``CorruptArtifactError``)."""
    try:
        with h5py.File(path, "r") as f:
            recorded = f.attrs.get("dataset_hashes")
            if recorded is not None:
                try:
                    want = json.loads(recorded)
                except ValueError:
                    raise corrupt(path, "its dataset_hashes attribute is not valid JSON", command) from None
                got = dataset_hashes(f)
                for name in sorted(set(want) | set(got)):
                    if name not in got:
                        raise corrupt(path, f"dataset {name} is missing", command)
                    if name not in want:
                        raise corrupt(path, f"dataset {name} was not in the file when it was written", command)
                    if got[name] != want[name]:
                        raise corrupt(path, f"dataset {name} does not match its recorded content hash "
                                            f"(damaged on disk?)", command)
                return
            expected = f.attrs.get("content_hash")
            if expected is None:
                raise corrupt(path, "has no recorded content hash", command)
            if _content_hash(f) != str(expected):
                if _has_strings(f):
                    log.debug("%s: written before per-dataset hashes and holds strings; its hash cannot be "
                              "re-verified (rebuild it to record verifiable hashes)", path)
                    return
                raise corrupt(path, "its content does not match its recorded content hash (damaged on disk?)",
                              command)
    except (OSError, KeyError, ValueError, RuntimeError) as exc:
        # h5py raises these for truncated files, broken B-trees and unreadable chunks.
        raise corrupt(path, f"cannot be read back ({type(exc).__name__}: {exc})", command) from None


# --- the hook and the background registry ------------------------------------------------------

_lock = threading.Lock()
_done: dict[tuple, BaseException | None] = {}
_pending: dict[tuple, threading.Thread] = {}

#: Set COLORGLOVE_VERIFY=0 to skip hash verification (structure and values are always checked).
ENV_SWITCH = "COLORGLOVE_VERIFY"


def _identity(path: Path) -> tuple:
    st = os.stat(path)
    return (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)


def check_opened(f: h5py.File, path: Path, schema: str, command: str | None) -> None:
    """Everything above for a file ``open_artifact`` has just opened (see the module docstring)."""
    try:
        check_structure(f, path, command)
        check_values(f, path, schema, command)
    except ArtifactError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise corrupt(path, f"cannot be read back ({type(exc).__name__}: {exc})", command) from None
    if os.environ.get(ENV_SWITCH, "1") == "0":
        return
    key = _identity(path)
    with _lock:
        if key in _done:
            if _done[key] is not None:
                raise _done[key]
            return
        if key in _pending:
            return
        if key[1] >= BACKGROUND_BYTES:
            thread = threading.Thread(target=_run, args=(key, path, command), daemon=True,
                                      name=f"verify {path.name}")
            _pending[key] = thread
            thread.start()
            return
    _run(key, path, command)
    if _done[key] is not None:
        raise _done[key]


def _run(key: tuple, path: Path, command: str | None) -> None:
    try:
        verify_hashes(path, command)
        result: BaseException | None = None
    except BaseException as exc:  # noqa: BLE001 - stored and re-raised in the consumer's thread
        result = exc
    with _lock:
        _done[key] = result
        _pending.pop(key, None)


def wait_pending(paths: list[Path] | None = None) -> None:
    """Wait for background verifications (of ``paths``, or all); raise the first failure."""
    with _lock:
        threads = [(k, t) for k, t in _pending.items()
                   if paths is None or k[0] in {str(Path(p).resolve()) for p in paths}]
    for _, t in threads:
        t.join()
    with _lock:
        wanted = None if paths is None else {str(Path(p).resolve()) for p in paths}
        for k, err in _done.items():
            if err is not None and (wanted is None or k[0] in wanted):
                raise err


def forget() -> None:
    """Drop the cache of verified files (tests that damage a file in place with the same mtime)."""
    with _lock:
        for t in list(_pending.values()):
            t.join(timeout=0)
        _done.clear()


# --- inputs of a moved or copied folder ---------------------------------------------------------


def input_record(p: Path, artifact_path: Path) -> dict[str, str]:
    """The extra fields ``artifacts`` records for one input: its path relative to the artifact's folder."""
    try:
        rel = os.path.relpath(Path(p).resolve(), Path(artifact_path).resolve().parent)
    except ValueError:  # another drive (Windows)
        return {}
    return {"relpath": rel}


def resolve_input(artifact_path: Path, rec: Mapping[str, str]) -> Path | None:
    """Where an artifact's recorded input is now: beside it (relative path, then the same file
    name, which covers files written before relative paths were recorded), else the absolute
    path recorded; ``None`` when none exists (a folder shipped without its build inputs)."""
    folder = Path(artifact_path).resolve().parent
    candidates = []
    if rec.get("relpath"):
        candidates.append(folder / rec["relpath"])
    if rec.get("path"):
        candidates += [folder / Path(rec["path"]).name, Path(rec["path"])]
    for c in candidates:
        if c.is_file():
            return c
    return None


def finite_or_none(x: float) -> float | None:
    """JSON has no NaN: a non-finite float becomes ``None`` (null)."""
    return float(x) if x is not None and math.isfinite(x) else None


def warn_missing_optional(path: Path | str, fallback: str) -> None:
    """Name a missing optional artifact in a warning (once per path and process)."""
    path = Path(path)
    if path.exists() or str(path) in _warned:
        return
    _warned.add(str(path))
    log.warning("warning: %s not found; using %s", path, fallback)


_warned: set[str] = set()
