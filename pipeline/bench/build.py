"""Section 1 of the bench, build: every stage of ``colorglove.pipeline.build.build_database`` in a fresh
spawned process (a stage that did work ends its process; the next process
skips the finished stages), so each stage's peak memory is its own: the
peak RSS ("VmHWM", reset at the stage's start through
``/proc/self/clear_refs``), and for ``render`` also the largest worker's.
A stage counts as rebuilt when it changed any file in the artifacts
folder; on a current folder every stage is a quick skip (``build.rebuilt``
says so and the seconds are then the skip's).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import resource
import sys
import traceback
from contextlib import contextmanager
from pathlib import Path

from colorglove.pipeline.bench.context import (
    Context,
    proc_status_mb,
    reset_peak_rss,
    set_path,
)
from colorglove.runtime.config import Config


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(root, f)
            try:
                st = os.stat(p)
            except OSError:
                continue
            out[p] = (st.st_size, st.st_mtime_ns)
    return out


class _StopAfterStage(Exception):
    pass


def _build_child(cfg: Config, folder: str, done: list[str], build: str, conn) -> None:
    """Spawned: run the build (``"module:function"``) until the first stage not in ``done`` that
    changes the folder."""
    import importlib

    import colorglove.pipeline.stages as stages

    module, _, function = build.partition(":")
    build_database = getattr(importlib.import_module(module), function)

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    orig = stages.measured
    records: dict[str, dict] = {}
    can_reset = reset_peak_rss()

    @contextmanager
    def measured(name, stats=None):
        before = _snapshot(Path(folder))
        reset_peak_rss()
        with orig(name, stats) as s:
            yield s
        rebuilt = _snapshot(Path(folder)) != before
        records[name] = {"seconds": s.seconds, "peak_mb": proc_status_mb("self", "VmHWM"), "rebuilt": rebuilt,
                         "peak_mb_workers": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}
        if rebuilt and name not in done:
            raise _StopAfterStage(name)

    stages.measured = measured
    try:
        build_database(cfg, folder)
        conn.send({"records": records, "finished": True, "peak_reset": can_reset})
    except _StopAfterStage:
        conn.send({"records": records, "finished": False, "peak_reset": can_reset})
    except Exception as exc:
        conn.send({"records": records, "error": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc(limit=8)})
    finally:
        conn.close()


def section_build(ctx: Context) -> None:
    """Build (or verify) the database, one fresh process per stage that does work."""
    ctx.artifacts.mkdir(parents=True, exist_ok=True)
    mp = multiprocessing.get_context("spawn")
    done: list[str] = []
    stages: dict[str, dict] = {}
    peak_reset = None
    for _ in range(64):  # more processes than stages would mean a stage that never settles
        recv, send = mp.Pipe(duplex=False)
        proc = mp.Process(target=_build_child, args=(ctx.cfg, str(ctx.artifacts), list(done), ctx.build, send))
        proc.start()
        send.close()
        try:
            msg = recv.recv()
        except EOFError:
            msg = {"records": {}, "error": f"build process died (exit code {proc.join() or proc.exitcode})"}
        proc.join()
        peak_reset = msg.get("peak_reset", peak_reset)
        for name, rec in msg["records"].items():
            if name not in stages or (rec["rebuilt"] and name not in done):
                stages[name] = rec
            if rec["rebuilt"] and name not in done:
                done.append(name)
        if "error" in msg:
            ctx.report["sections"].setdefault("build", {})["traceback"] = msg.get("traceback")
            raise RuntimeError(f"build failed: {msg['error']}")
        if msg.get("finished"):
            break
    b = ctx.report["build"]
    for name, rec in stages.items():
        b["seconds"][name] = rec["seconds"]
        b["peak_mb"][name] = rec["peak_mb"]
        set_path(b, f"rebuilt.{name}", rec["rebuilt"])
        if name == "render" and rec["rebuilt"]:  # the workers of a skipped render never ran
            set_path(b, "peak_mb_workers.render", rec["peak_mb_workers"])
    b["total_seconds"] = float(sum(r["seconds"] for r in stages.values()))
    b["any_rebuilt"] = bool(any(r["rebuilt"] for r in stages.values()))
    b["peak_mb_method"] = (
        "VmHWM of a fresh process per rebuilt stage, reset at the stage's start" if peak_reset
        else "VmHWM of a fresh process per rebuilt stage (includes the skip checks of earlier stages)"
    )
    if not b["any_rebuilt"]:
        ctx.report["notes"]["build"] = "every stage was current: the seconds are skip checks, not build times"
