"""What every pipeline stage shares: where its inputs and output live, and whether it is current.

A stage module exposes ``run(cfg, artifacts, *, overwrite=False, ...) -> Path``.
It calls ``plan`` first: when the output is already current for the same
inputs and the configuration sections the stage depends on, the stage is
skipped; otherwise it builds and writes through ``colorglove.runtime.artifacts``.
"""

from __future__ import annotations

import logging
import resource
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config
from colorglove.runtime.errors import InputError

log = logging.getLogger("colorglove")


@dataclass(frozen=True)
class Plan:
    """A stage's output path, its inputs and the config it depends on."""

    out: Path
    schema: str
    inputs: dict[str, Path]
    depends: dict[str, Any]
    current: bool


def plan(
    cfg: Config,
    artifacts: Path | str,
    schema: str,
    *,
    inputs: Mapping[str, str] | None = None,
    sections: Sequence[str] = (),
    extra: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    out: Path | str | None = None,
) -> Plan:
    """Resolve paths and decide whether the stage's output is current.

    ``inputs`` maps an input name to the schema of an artifact in the same
    folder; each must exist and be whole (its typed error says how to build
    it otherwise).  ``sections`` are the configuration sections the stage
    reads; ``extra`` adds anything else that changes the output (e.g. a
    command-line file argument).
    """
    folder = Path(artifacts)
    if folder.exists() and not folder.is_dir():
        # Checked here, before the stage works for minutes and then fails to write.
        raise InputError(f"artifacts folder {folder} is a file, not a folder")
    in_paths = {}
    for name, schema_name in (inputs or {}).items():
        p = art.default_path(folder, schema_name)
        art.open_artifact(p, schema_name).close()  # raises a typed error when missing/stale
        in_paths[name] = p
    depends: dict[str, Any] = cfg.section(*sections, "project") if sections else cfg.section("project")
    if extra:
        depends["extra"] = dict(extra)
    out_path = Path(out) if out is not None else art.default_path(folder, schema)
    current = not overwrite and art.is_current(out_path, schema, depends=depends, inputs=in_paths)
    if current:
        log.info("%s is current; skipping (use --overwrite to rebuild)", out_path)
    return Plan(out_path, schema, in_paths, depends, current)


@dataclass
class StageStats:
    seconds: float = 0.0
    peak_mb: float = 0.0


@contextmanager
def measured(name: str, stats: dict[str, StageStats] | None = None) -> Iterator[StageStats]:
    """Time a block and record the process's peak resident memory after it (MB)."""
    s = StageStats()
    t0 = time.perf_counter()
    failed = True
    try:
        yield s
        failed = False
    finally:
        s.seconds = time.perf_counter() - t0
        s.peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        if stats is not None:
            stats[name] = s
        # A failed stage's cost only at debug level: the CLI's one-line error stays the only line.
        log.log(logging.DEBUG if failed else logging.INFO, "%s %s %.1f s (peak RSS %.0f MB)",
                name, "failed after" if failed else "took", s.seconds, s.peak_mb)
