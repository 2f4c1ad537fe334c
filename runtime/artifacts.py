"""Versioned HDF5 artifacts: the one module that writes and reads them.

Every artifact carries root attributes

- ``schema``: what the file is, e.g. ``colorglove.glove``;
- ``schema_version``: an integer, bumped whenever the layout changes;
- ``config``: the resolved configuration (JSON) that made it;
- ``package_version``: the colorglove version that wrote it;
- ``inputs``: JSON ``{name: {"path": ..., "content_hash": ...}}`` of the
  artifacts it was made from;
- ``content_hash``: a SHA-256 over its own datasets and the attributes above,
  which is what later artifacts record as their input hash;
- ``complete``: True, written last, just before the atomic rename;
- ``glove``: which glove it was made for (``colorglove.runtime.glove_design``),
  taken from its inputs unless the stage names it; absent for glove-free files
  (camera.h5).  Not part of the content hash.

Writes go to a temporary file in the same folder, which is renamed over the
target only after everything is written and flushed: a stage killed midway
leaves a ``*.partial`` file, never a file under the artifact's own name.

Reading checks existence, schema, version and (optionally) that the inputs
it was made from still have the hashes it recorded, and raises a typed
``ArtifactError`` naming the file, what was found, what was expected and the
command that rebuilds it.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from colorglove import __version__
from colorglove.runtime.errors import ColorgloveError
from colorglove.runtime.stamps import Stamp


@dataclass(frozen=True)
class Schema:
    """An artifact kind: its name, current version, default file name and rebuild command."""

    name: str
    version: int
    filename: str
    command: str


# The registry of artifact kinds.  Bump a version whenever a layout changes.
SCHEMAS: dict[str, Schema] = {
    s.name: s
    for s in (
        Schema("colorglove.glove", 1, "glove.h5", "colorglove design-glove"),
        Schema("colorglove.fitted_poses", 1, "stb_poses.h5", "colorglove fit-keypoints"),
        Schema("colorglove.pose_collection", 1, "pose_collection.h5", "colorglove collect-poses"),
        Schema("colorglove.database_poses", 1, "database_poses.h5", "colorglove sample-poses"),
        Schema("colorglove.database", 1, "database.h5", "colorglove render"),
        Schema("colorglove.features", 1, "features.h5", "colorglove features"),
        Schema("colorglove.rerank", 1, "rerank.h5", "colorglove rerank-store"),
        Schema("colorglove.codes", 1, "codes.h5", "colorglove train-codes"),
        Schema("colorglove.search_index", 1, "search_index.h5", "colorglove index-codes"),
        Schema("colorglove.colors", 1, "colors.h5", "colorglove calibrate-colors"),
        Schema("colorglove.camera", 1, "camera.h5", "colorglove calibrate-camera"),
        Schema("colorglove.tracking_priors", 1, "priors.h5", "colorglove learn-priors"),
        Schema("colorglove.test_artifact", 1, "test.h5", "colorglove test"),
        Schema("colorglove.letters", 2, "letters.h5", "colorglove letter-library"),
        Schema("colorglove.tracker_settings", 1, "tracker.h5", "colorglove build-database"),
        Schema("colorglove.letter_model", 1, "letter_model.h5", "colorglove build-database"),
    )
}


class ArtifactError(ColorgloveError):
    """A missing, wrong, out-of-date or incomplete artifact."""

    def __init__(self, path: Path | str, problem: str, command: str | None):
        self.path = Path(path)
        self.command = command
        hint = f"; rebuild it with `{command}`" if command else ""
        super().__init__(f"{self.path}: {problem}{hint}")


class MissingArtifactError(ArtifactError):
    """The file does not exist."""


class SchemaMismatchError(ArtifactError):
    """The file is some other kind of artifact, or not an artifact at all."""


class VersionMismatchError(ArtifactError):
    """The file was written by an older or newer layout of the same schema."""


class StaleArtifactError(ArtifactError):
    """An input the file was built from has changed since."""


class IncompleteArtifactError(ArtifactError):
    """The file was not finished (no ``complete`` mark)."""


def _schema(name: str) -> Schema:
    if name not in SCHEMAS:
        raise ValueError(f"unknown artifact schema {name!r}")
    return SCHEMAS[name]


def _hash_group(h: Any, group: h5py.Group, prefix: str = "") -> None:
    """Feed every dataset of a group (sorted by name) into a hash."""
    for key in sorted(group.keys()):
        item = group[key]
        name = f"{prefix}/{key}"
        h.update(name.encode())
        if isinstance(item, h5py.Group):
            _hash_group(h, item, name)
            continue
        h.update(str(item.dtype).encode() + str(item.shape).encode())
        # Chunks of rows keep memory flat for large datasets.
        if item.shape and item.shape[0] > 0:
            step = max(1, (64 << 20) // max(1, item.dtype.itemsize * int(np.prod(item.shape[1:]) or 1)))
            for start in range(0, item.shape[0], step):
                h.update(np.ascontiguousarray(item[start : start + step]).tobytes())
        else:
            h.update(np.asarray(item[()]).tobytes())
        for attr in sorted(item.attrs):
            h.update(f"{attr}={item.attrs[attr]!r}".encode())


def content_hash_of(f: h5py.File) -> str:
    """SHA-256 over datasets and the descriptive root attributes of an open file."""
    h = hashlib.sha256()
    for attr in ("schema", "schema_version", "depends", "inputs"):
        h.update(f"{attr}={f.attrs.get(attr)!r}".encode())
    _hash_group(h, f)
    return h.hexdigest()


def read_content_hash(path: Path | str) -> str:
    """The ``content_hash`` recorded in an artifact (cheap: one attribute)."""
    path = Path(path)
    if not path.is_file():
        raise MissingArtifactError(path, "does not exist", None)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:  # truncated or not HDF5: the one-line error, not h5py's traceback
        raise SchemaMismatchError(path, f"is not a readable HDF5 file ({exc})", None) from None
    with f:
        value = f.attrs.get("content_hash")
        if value is None:
            raise IncompleteArtifactError(path, "has no content hash (not a finished artifact)", None)
        return str(value)


def _inputs_record(inputs: Mapping[str, Path | str] | None, out: Path) -> dict[str, dict[str, str]]:
    from colorglove.runtime.verify import input_record

    record = {}
    for name, p in (inputs or {}).items():
        p = Path(p)
        # relpath (relative to the artifact's folder) keeps a moved or copied folder checkable.
        record[name] = {"path": str(p.resolve()), "content_hash": read_content_hash(p), **input_record(p, out)}
    return record


def _write_tree(group: h5py.Group, data: Mapping[str, Any]) -> None:
    for key, value in data.items():
        if isinstance(value, Mapping):
            _write_tree(group.create_group(key), value)
        elif isinstance(value, str):
            group.create_dataset(key, data=value, dtype=h5py.string_dtype())
        else:
            arr = np.asarray(value)
            if arr.dtype.kind in "U":
                group.create_dataset(key, data=arr.astype(object), dtype=h5py.string_dtype())
            else:
                group.create_dataset(key, data=arr)


def _glove_of_inputs(inputs: Mapping[str, Path | str] | None) -> str | None:
    """The ``glove`` attribute (JSON) every input that names a glove agrees on; None if none does."""
    from colorglove.runtime.glove_design import GloveMismatchError, glove_of_path

    found: dict[str, Any] = {}
    for name, p in (inputs or {}).items():
        gid = glove_of_path(p)
        if gid is not None:
            found[name] = gid
    gids = list(found.values())
    for name, gid in found.items():
        if not gid.same_glove(gids[0]):
            first = next(iter(found))
            raise GloveMismatchError(f"inputs made for different gloves: {first} for {gids[0]}, {name} for {gid}")
    return gids[0].to_json() if gids else None


def temp_path_for(path: Path) -> Path:
    """Where an artifact is written before the rename: same folder, not its name."""
    return path.with_name(path.name + ".partial")


@contextmanager
def writing(
    path: Path | str,
    schema: str,
    *,
    config: Any,
    inputs: Mapping[str, Path | str] | None = None,
    depends: Mapping[str, Any] | None = None,
    attrs: Mapping[str, Any] | None = None,
    resume: bool = False,
) -> Iterator[h5py.File]:
    """Open an artifact for writing; it appears under its name only on success.

    ``config`` is a ``Config`` (or a plain dict); ``inputs`` maps names to the
    artifact files this one is made from; ``depends`` is the part of the
    configuration the stage actually uses (stored as ``depends``; a change
    elsewhere in the configuration does not make the file out of date).  With ``resume=True`` an existing
    ``.partial`` file is reopened instead of truncated, so that a chunked
    stage can continue where a killed run stopped (the stage itself decides
    what in it is reusable).
    """
    spec = _schema(schema)
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        raise ArtifactError(f"cannot write {path}: {path.parent} is not a folder") from exc
    tmp = temp_path_for(path)
    config_json = config.to_json() if hasattr(config, "to_json") else json.dumps(config, sort_keys=True)
    from colorglove.runtime import safe_io, verify

    inputs_json = json.dumps(_inputs_record(inputs, path), sort_keys=True)
    glove = (attrs or {}).get("glove") or _glove_of_inputs(inputs)
    lock = safe_io.FileLock(path).acquire()  # a second writer of this artifact gets a clear refusal
    mode = "a" if resume and tmp.exists() else "w"
    try:
        f = h5py.File(tmp, mode)
    except BaseException:
        lock.release()
        raise
    try:
        f.attrs["schema"] = spec.name
        f.attrs["schema_version"] = spec.version
        f.attrs["config"] = config_json
        f.attrs["inputs"] = inputs_json
        f.attrs["depends"] = json.dumps(depends if depends is not None else json.loads(config_json), sort_keys=True)
        f.attrs["package_version"] = __version__
        f.attrs["complete"] = False
        for key, value in (attrs or {}).items():
            f.attrs[key] = value
        if glove is not None:
            f.attrs["glove"] = glove
        yield f
        verify.wait_pending([Path(p) for p in (inputs or {}).values()])  # never commit from a damaged input
        f.attrs["dataset_hashes"] = json.dumps(verify.dataset_hashes(f), sort_keys=True)
        f.attrs["content_hash"] = content_hash_of(f)
        f.attrs["complete"] = True
        f.flush()
        f.close()
        os.replace(tmp, path)
    except BaseException:
        if f.id.valid:
            f.close()
        # A resumable stage keeps its partial file on interruption; others leave nothing.
        if not resume and tmp.exists():
            tmp.unlink()
        raise
    finally:
        lock.release()


def write_artifact(
    path: Path | str,
    schema: str,
    *,
    config: Any,
    datasets: Mapping[str, Any],
    inputs: Mapping[str, Path | str] | None = None,
    depends: Mapping[str, Any] | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> Path:
    """Write a whole artifact at once (nested dicts become groups); returns its path."""
    with writing(path, schema, config=config, inputs=inputs, depends=depends, attrs=attrs) as f:
        _write_tree(f, datasets)
    return Path(path)


class Artifact:
    """An opened, checked artifact: ``art["faces"]`` reads a dataset into memory."""

    def __init__(self, path: Path, file: h5py.File):
        self.path = path
        self.file = file
        self.attrs = dict(file.attrs)
        self.config: dict[str, Any] = json.loads(self.attrs.get("config", "{}"))
        self.inputs: dict[str, dict[str, str]] = json.loads(self.attrs.get("inputs", "{}"))

    def __getitem__(self, key: str) -> Any:
        item = self.file[key]
        if isinstance(item, h5py.Group):
            return {k: self[f"{key}/{k}"] for k in item}
        value = item[()]
        if isinstance(value, bytes):
            return value.decode()
        if isinstance(value, np.ndarray) and value.dtype == object:
            return np.array([v.decode() if isinstance(v, bytes) else v for v in value.ravel()]).reshape(
                value.shape
            )
        return value

    def __contains__(self, key: str) -> bool:
        return key in self.file

    def dataset(self, key: str) -> h5py.Dataset:
        """The lazy h5py dataset, for reading slices of large arrays."""
        return self.file[key]

    def close(self) -> None:
        if self.file.id.valid:
            self.file.close()

    def __enter__(self) -> Artifact:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_artifact(path: Path | str, schema: str, *, check_inputs: bool = True) -> Artifact:
    """Open an artifact after checking it is the right, complete, current file.

    Raises ``MissingArtifactError``, ``SchemaMismatchError``,
    ``VersionMismatchError``, ``IncompleteArtifactError`` or
    ``StaleArtifactError``, each naming the file and the command that rebuilds it.
    """
    spec = _schema(schema)
    path = Path(path)
    if not path.is_file():
        partial = temp_path_for(path)
        extra = f" (an unfinished {partial.name} is there)" if partial.exists() else ""
        raise MissingArtifactError(path, f"does not exist{extra}", spec.command)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise SchemaMismatchError(path, f"is not a readable HDF5 file ({exc})", spec.command) from exc
    try:
        found = f.attrs.get("schema")
        if found is None:
            raise SchemaMismatchError(path, f"has no schema attribute; expected {spec.name}", spec.command)
        if str(found) != spec.name:
            raise SchemaMismatchError(path, f"is a {found} artifact; expected {spec.name}", spec.command)
        version = int(f.attrs.get("schema_version", -1))
        if version != spec.version:
            age = "an older" if version < spec.version else "a newer"
            raise VersionMismatchError(
                path,
                f"has {age} {spec.name} schema version {version}; this colorglove ({__version__}) "
                f"reads version {spec.version}",
                spec.command,
            )
        if not bool(f.attrs.get("complete", False)):
            raise IncompleteArtifactError(path, "was not finished writing", spec.command)
        from colorglove.runtime import verify

        verify.check_opened(f, path, spec.name, spec.command)  # structure, values, hashes
        art = Artifact(path, f)
        if check_inputs:
            for name, rec in art.inputs.items():
                src = verify.resolve_input(path, rec)  # beside the artifact first: moved folders stay checked
                if src is None:
                    continue  # an input not shipped with the folder cannot be checked; the file itself is
                current = read_content_hash(src)
                if current != rec["content_hash"]:
                    _raise_if_invalid(src)  # a damaged input names itself, not the file built from it
                    raise StaleArtifactError(
                        path,
                        f"was built from {name} {src} with content hash {rec['content_hash'][:12]}, "
                        f"which now has {current[:12]}",
                        spec.command,
                    )
        return art
    except BaseException:
        f.close()
        raise


def _raise_if_invalid(path: Path) -> None:
    """Open the artifact at ``path`` with every check but its own inputs' and raise its typed error
    if it is damaged or invalid.  Called only when a file built from it finds its content hash
    changed: "rebuild the derived file" is the wrong advice when the input itself is broken."""
    try:
        with h5py.File(path, "r") as f:
            schema = str(f.attrs.get("schema", ""))
    except OSError:
        return  # read_content_hash has just read it; a race with a writer is reported as stale
    if schema in SCHEMAS:
        open_artifact(path, schema, check_inputs=False).close()


def recorded_stamp(art: Artifact) -> Stamp:
    """The stamp an artifact records in its root attributes: ``depends``, the content hashes of
    its ``inputs`` and, as its code version, ``package_version`` (``colorglove.runtime.stamps``)."""
    return Stamp(
        depends=json.loads(art.attrs.get("depends", "null")) or {},
        inputs={name: rec["content_hash"] for name, rec in art.inputs.items()},
        code=str(art.attrs.get("package_version", "")),
    )


def expected_stamp(depends: Mapping[str, Any], inputs: Mapping[str, Path | str] | None = None) -> Stamp:
    """The stamp an artifact made now from ``inputs`` (files) with ``depends`` would record."""
    return Stamp(depends=depends, inputs={name: read_content_hash(p) for name, p in (inputs or {}).items()},
                 code=__version__)


def is_current(
    path: Path | str, schema: str, *, depends: Mapping[str, Any], inputs: Mapping[str, Path | str] | None = None
) -> bool:
    """True when ``path`` is a complete artifact of ``schema`` made from the same inputs
    with the same values of the configuration it depends on (and the same package version):
    its recorded stamp equals the one it would get now."""
    path = Path(path)
    try:
        with open_artifact(path, schema) as art:
            return recorded_stamp(art) == expected_stamp(depends, inputs)
    except ArtifactError:
        return False


def default_path(folder: Path | str, schema: str) -> Path:
    """The conventional location of an artifact kind in an artifacts folder."""
    return Path(folder) / _schema(schema).filename
