"""Writing outputs without losing anything: temp-beside-then-rename, streaming temp files, locks.

Three tools every command that writes a user-visible file goes through:

- ``atomic_output(path)``: a context manager yielding a temporary path beside
  ``path`` (same folder, so the rename cannot cross file systems); the
  temporary file is renamed over ``path`` only when the block ends without an
  error, so an existing output is replaced only by a complete new one.
- ``StreamingOutput(path)``: a line-per-record file (JSONL) written and
  flushed record by record into a temporary file beside ``path``.  ``close()``
  renames it into place; so does a failure *after* the first record (every
  complete record is kept, a half-written last line is cut off); a failure
  before the first record removes the temporary file, so the previous
  ``path`` survives untouched.  A ``kill -9`` leaves the temporary file
  (``NAME.partial-PID.SUFFIX``) with every flushed record and the previous
  file unchanged.
- ``locked(path)``: an exclusive lock (``NAME.lock`` beside the file, holding
  the owner's pid).  The lock is an ``flock`` on that file, which the kernel
  drops when the owner dies, so a lock file left by a killed process is stale
  and simply taken over; a live owner gives a second writer a clear
  ``OutputError`` naming its pid instead of interleaved records.

Policy (documented in docs/faults.md): outputs are *replaced when complete*;
no ``--overwrite`` is needed to write over a previous result, and the
previous result is never truncated before the new one exists.  An output that
is the same file as one of the command's inputs is refused before anything
is opened (``check_distinct``).

OS errors (permission, full disk, read-only file system) become one-line
``OutputError`` messages naming the path (``output_error``).
"""

from __future__ import annotations

import errno
import fcntl
import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from colorglove.runtime.errors import OutputError

_REASONS = {
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ENOSPC: "no space left on the device (disk full)",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EISDIR: "is a directory",
    errno.ENOTDIR: "a parent is not a directory",
    errno.ENOENT: "no such file or directory",
    errno.EFBIG: "file too large",
}

#: errno values a user causes (a path, a permission, a full disk): reported in one line, not as a bug.
USER_ERRNOS = frozenset(_REASONS)


def output_error(exc: OSError, path: Path | str, action: str = "write") -> OutputError:
    """A one-line ``OutputError`` for an ``OSError`` met while writing ``path``."""
    reason = _REASONS.get(exc.errno or -1, exc.strerror or str(exc))
    return OutputError(f"cannot {action} {path}: {reason}")


def temp_path(path: Path | str) -> Path:
    """The temporary name beside ``path``: ``NAME.partial-PID.SUFFIX`` (the suffix kept, so that
    writers choosing a format by extension, such as OpenCV's VideoWriter, still work)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.partial-{os.getpid()}{path.suffix}")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_distinct(outputs: Mapping[str, Path | str | None], inputs: Mapping[str, Path | str | None]) -> None:
    """Refuse (``OutputError``) an output that is one of the inputs or another output.

    Compares resolved paths and, for files that exist, inode identity (hard
    links, symlinks).  Call it before opening anything, so a mistyped
    ``--out video.avi`` never truncates the video it was about to read.
    """
    outs = [(n, Path(p)) for n, p in outputs.items() if p is not None]
    ins = [(n, Path(p)) for n, p in inputs.items() if p is not None]
    for i, (name, out) in enumerate(outs):
        for other_name, other in ins + outs[i + 1:]:
            if out.resolve() == other.resolve() or _same_file(out, other):
                raise OutputError(f"{name} {out} is the same file as {other_name} {other}; "
                                  f"refusing to overwrite it (choose another {name})")


class LockedError(OutputError):
    """Another live process holds the lock."""


class FileLock:
    """An exclusive, non-blocking lock on ``path`` via ``PATH.lock`` (see the module docstring)."""

    def __init__(self, path: Path | str):
        self.target = Path(path)
        self.lock_path = self.target.with_name(self.target.name + ".lock")
        self._fd: int | None = None

    def acquire(self) -> FileLock:
        self.lock_path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(10):  # retries only when the lock file is replaced under us
            try:
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise output_error(exc, self.lock_path, "create the lock") from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                owner = _read_owner(fd)
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise LockedError(
                        f"{self.target} is being written by process {owner or '(unknown)'} "
                        f"(lock {self.lock_path}); wait for it to finish or stop it"
                    ) from None
                raise output_error(exc, self.lock_path, "lock") from exc
            # The previous owner may have released and unlinked the file between our open and
            # flock; a lock on an unlinked inode excludes nobody, so start again.
            try:
                same = os.fstat(fd).st_ino == os.stat(self.lock_path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            # Any pid still in the file is a killed owner's (the kernel dropped its flock): stale.
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self._fd = fd
            return self
        raise LockedError(f"could not lock {self.target}: its lock file {self.lock_path} keeps changing")

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.lock_path)  # unlink while still holding it: see the inode check in acquire
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FileLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_owner(fd: int) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        return os.read(fd, 64).decode(errors="replace").strip()
    except OSError:
        return ""


@contextmanager
def locked(path: Path | str) -> Iterator[FileLock]:
    """Hold ``path``'s lock for a block (``LockedError`` if a live process holds it)."""
    with FileLock(path) as lock:
        yield lock


@contextmanager
def locked_all(paths: Iterable[Path | str | None]) -> Iterator[None]:
    """Hold the locks of several paths (in sorted order, so two writers cannot deadlock)."""
    locks: list[FileLock] = []
    try:
        for p in sorted({Path(p).resolve() for p in paths if p is not None}):
            locks.append(FileLock(p).acquire())
        yield
    finally:
        for lock in reversed(locks):
            lock.release()


def _discard(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass


def commit(tmp: Path, path: Path) -> None:
    """fsync ``tmp`` and rename it over ``path`` (``OutputError`` on an OS failure)."""
    try:
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise output_error(exc, path) from exc


@contextmanager
def atomic_output(path: Path | str, *, lock: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` when the block succeeds.

    On any error the temporary file is removed and ``path`` (if it existed) is
    untouched.  ``OSError`` inside the block becomes a one-line ``OutputError``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(exc, path.parent, "create the folder") from exc
    tmp = temp_path(path)
    holder = FileLock(path).acquire() if lock else None
    try:
        try:
            yield tmp
        except OSError as exc:
            if isinstance(exc, OutputError):
                raise
            raise output_error(exc, path) from exc
        if not tmp.exists():
            raise OutputError(f"nothing was written to {path}")
        commit(tmp, path)
    finally:
        _discard(tmp)
        if holder is not None:
            holder.release()


class StreamingOutput:
    """Text records, one per line, flushed as they are written (see the module docstring).

    ``write_line(text)`` appends ``text + "\\n"``; ``close()`` commits;
    ``abort()`` (also called by ``__exit__`` on an exception) keeps the
    complete records written so far, or the previous file if there are none.
    """

    def __init__(self, path: Path | str, *, lock: bool = True):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise output_error(exc, self.path.parent, "create the folder") from exc
        self._lock = FileLock(self.path).acquire() if lock else None
        self.tmp = temp_path(self.path)
        try:
            self._f: IO[str] | None = open(self.tmp, "w")
        except OSError as exc:
            self._release()
            raise output_error(exc, self.path) from exc
        self.records = 0
        self._good = 0  # bytes of complete, flushed records

    def write_line(self, text: str) -> None:
        if self._f is None:
            raise OutputError(f"{self.path} is already closed")
        try:
            self._f.write(text + "\n")
            self._f.flush()
        except OSError as exc:
            raise output_error(exc, self.path) from exc
        self.records += 1
        self._good = self._f.tell()

    def close(self) -> Path:
        """Commit: rename the temporary file over ``path``."""
        self._finish(keep=True)
        return self.path

    def abort(self) -> None:
        """After a failure: keep the complete records (if any), else leave the previous file."""
        self._finish(keep=self.records > 0)

    def _finish(self, keep: bool) -> None:
        if self._f is None:
            return
        f, self._f = self._f, None
        try:
            try:
                f.close()
            except OSError:
                pass  # a failed final flush: the truncate below cuts what did not make it
            if keep:
                try:
                    os.truncate(self.tmp, self._good)  # drop a half-written last line (full disk)
                except OSError:
                    pass
                commit(self.tmp, self.path)
        finally:
            _discard(self.tmp)
            self._release()

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> StreamingOutput:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _finite(obj):
    if isinstance(obj, float):
        return obj if obj == obj and obj not in (float("inf"), float("-inf")) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def json_line(obj) -> str:
    """``obj`` as one line of valid JSON: NaN and infinity become null (JSON has neither)."""
    import json

    return json.dumps(_finite(obj), allow_nan=False)


def source_paths(source: str | int | Path | None) -> dict[str, Path]:
    """The input files a frame source reads (for ``check_distinct``): a video file, or every
    image of a folder; nothing for a camera index."""
    if source is None or isinstance(source, int) or str(source).isdigit():
        return {}
    p = Path(source)
    if p.is_dir():
        return {f"source image {q.name}": q for q in sorted(p.iterdir())} | {"source folder": p}
    return {"source": p}
