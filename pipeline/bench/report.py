"""The benchmark report: `colorglove bench --config PRESET --out DIR`.

``run_bench(cfg, out_dir)`` builds the database (or reuses ``artifacts``),
measures everything the paper reports plus what it could not (errors against
synthetic ground truth), and writes ``DIR/report.md`` (tables side by side
with the paper's numbers from docs/method.md, PNG plots beside it, the machine named)
and ``DIR/report.json`` (nested dicts; ``schema`` "colorglove.bench").  Every
section is a function that records its own wall time; a section that raises
is reported under ``errors`` and leaves its keys null, the others still run.

Each section is a module beside this one and says in its own docstring what it
measures and the choices it makes: ``build``, ``build_scaling`` (in ``cluster_scaling``:
render and features on 1 and 2 workers), ``coverage`` (Figure 8),
``retrieval`` (Figure 9), ``rendering``, ``tracking`` (Figure 11 with ground
truth), ``timing``, ``memory`` and ``peer`` (both in ``peer``: MediaPipe side by side),
``confidence`` and ``faults``; ``context`` holds the
``Context`` they fill and ``inputs`` what several of them read.  The
applications add theirs (finger spelling, real signers, walk, blocks, the
software kit's live outputs) through ``colorglove.apps.bench``.
"""

from __future__ import annotations

import json
import logging
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from colorglove.pipeline.bench import (
    build,
    cluster_scaling,
    coverage,
    peer,
    rendering,
    retrieval,
    timing,
    tracking,
    webcam,
)
from colorglove.pipeline.bench.context import (
    DEFAULT_BUILD,
    SCHEMA,
    SCHEMA_VERSION,
    BenchSizes,
    Context,
    clean,
    empty_report,
    git_commit,
)
from colorglove.runtime.config import Config
from colorglove.runtime.errors import InputError

log = logging.getLogger("colorglove")


def _run_section(name: str, fn: Callable[[Context], None], ctx: Context) -> None:
    t0 = time.perf_counter()
    log.info("bench: %s ...", name)
    ctx.report["sections"].pop(name, None)  # an earlier run's record (and traceback) is replaced whole
    try:
        fn(ctx)
        ok = True
    except Exception as exc:  # a failing section is reported, never the end of the bench
        ok = False
        ctx.report["errors"][name] = f"{type(exc).__name__}: {exc}"
        ctx.report["sections"].setdefault(name, {})["traceback"] = traceback.format_exc(limit=8)
        log.error("bench: %s failed: %s", name, exc)
    dt = time.perf_counter() - t0
    commit, dirty = git_commit()
    ctx.report["sections"].setdefault(name, {}).update(seconds=dt, ok=ok, git_commit=commit, git_dirty=dirty)
    log.info("bench: %s took %.1f s", name, dt)


# --------------------------------------------------------------------------- the bench

SECTIONS: tuple[tuple[str, Callable[[Context], None]], ...] = (
    ("build", build.section_build),
    # render + features again on 1 and 2 workers (issue 20's scaling; minutes at 100k)
    ("build_scaling", cluster_scaling.section),
    ("coverage", coverage.section_coverage),
    ("retrieval", retrieval.section_retrieval),
    ("tracking", tracking.section_tracking),
    ("rendering", rendering.section_rendering),  # after tracking: its contact sheet shows the clips tracking rendered
    ("timing", timing.section_timing),
    ("memory", peer.section_memory),  # resident memory after 1,000 tracked frames, in a process of its own
    ("peer", peer.section_peer),  # MediaPipe Hands beside colorglove, one core (issue 18)
    ("webcam", webcam.section),  # issue 15: simulated webcams x colour tables; only with COLORGLOVE_BENCH_WEBCAM=1
)


def _same_configuration(now: dict, recorded: dict) -> bool:
    """Whether a report measured with the ``recorded`` configuration compares with one measured
    with ``now``: every key equal, except that a key (or a whole section) added since the report
    may be present at its default (a new option's default keeps the behaviour the code had before it, the project's rule
    for new options, so the report measured that default)."""
    from colorglove.runtime.config import defaults

    base = json.loads(json.dumps(clean(defaults())))
    missing = object()
    for section in set(now) | set(recorded):
        a, b = now.get(section, missing), recorded.get(section, missing)
        if isinstance(a, dict) and b is missing:
            b = {}  # a section added since the report: each of its keys must be at its default
        if not (isinstance(a, dict) and isinstance(b, dict)):
            if a != b:
                return False
            continue
        for key in set(a) | set(b):
            if key in b:
                if a.get(key, missing) != b[key]:
                    return False
            elif a[key] != base.get(section, {}).get(key, missing):
                return False
    return True


def _previous_report(out: Path, cfg: Config, quick: bool) -> dict:
    """The report in ``out`` that ``--only`` updates; refused unless it is this bench's (schema, preset, quick)."""
    path = out / "report.json"
    if not path.is_file():
        raise InputError(f"{path} does not exist: --only re-runs sections of an earlier full bench; run it without --only first")
    r = json.loads(path.read_text())
    if r.get("schema") != SCHEMA or r.get("schema_version") != SCHEMA_VERSION:
        raise InputError(f"{path} is a {r.get('schema')} version {r.get('schema_version')} report, not "
                         f"{SCHEMA} version {SCHEMA_VERSION}: run the whole bench again without --only")
    if r.get("preset") != cfg.preset or bool(r.get("quick")) != quick:
        raise InputError(f"{path} was measured for preset {r.get('preset')!r}{' (quick)' if r.get('quick') else ''}, "
                         f"not {cfg.preset!r}{' (quick)' if quick else ''}: use another --out or drop --only")
    if not _same_configuration(json.loads(json.dumps(clean(cfg.to_dict()))), r.get("config") or {}):
        raise InputError(f"{path} was measured with another configuration: its figures and new ones would not "
                         "compare; run the whole bench again without --only")
    return empty_report(cfg) | r  # keys a newer bench adds start empty; the report's commit stays its own


def run_bench(cfg: Config, out_dir: Path | str, *, artifacts: Path | str | None = None, quick: bool = False,
              only: Sequence[str] | None = None,
              sections: Sequence[tuple[str, Callable[[Context], None]]] = SECTIONS,
              build: str = DEFAULT_BUILD, large_artifacts: Path | str | None = None) -> dict:
    """Build (or verify) the database, measure every section, write DIR/report.md and DIR/report.json.

    artifacts: the artifacts folder (default ``DIR/artifacts``); stages that
    are current there are skipped.  quick: fewer held-out poses, shorter
    clips, one cluttered run (minutes on the small preset).  only: re-run
    just these sections (names of ``sections``) and update the report
    already in DIR, keeping the others' figures; each section records the
    commit it was measured at.  large_artifacts: a built larger database
    (the large preset's) that the ``scale`` section measures as built.
    Returns the report as written to JSON (nested dicts, NaN as None).
    """
    out = Path(out_dir)
    names = [n for n, _ in sections]
    if only is not None:
        unknown = sorted(set(only) - set(names))
        if unknown or not only:
            raise InputError(f"unknown bench section(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(names)}")
    out.mkdir(parents=True, exist_ok=True)
    report = _previous_report(out, cfg, quick) if only is not None else empty_report(cfg)
    ctx = Context(cfg=cfg, out=out, artifacts=Path(artifacts) if artifacts is not None else out / "artifacts",
                  quick=quick, sizes=BenchSizes.for_run(cfg, quick), report=report, build=build,
                  large_artifacts=Path(large_artifacts) if large_artifacts is not None else None)
    ctx.report["quick"] = quick
    ctx.report["artifacts"] = str(ctx.artifacts)
    if large_artifacts is not None:
        if not (Path(large_artifacts) / "database.h5").is_file():
            raise InputError(f"--large-artifacts {large_artifacts} holds no database.h5: build it first "
                             "(docs/scale-bench/build_1m.py, or colorglove build-database -c large -a FOLDER)")
        ctx.report["large_artifacts"] = str(large_artifacts)
    t0 = time.perf_counter()
    for name, fn in sections:
        if only is not None and name not in only:
            continue
        ctx.report["errors"].pop(name, None)
        _run_section(name, fn, ctx)
        if name == "build" and not ctx.report["sections"]["build"]["ok"] and not ctx.report["build"]["seconds"]:
            if not (ctx.artifacts / "database.h5").exists():
                break  # nothing to measure without a database
    if "db" in ctx.cache:
        ctx.report["database_size"] = int(len(ctx.cache["db"]["tiny"]))
    if only is None:
        ctx.report["total_seconds"] = time.perf_counter() - t0
    plots = [Path(p).name for p in ctx.plots if p]
    ctx.report["plots"] = plots if only is None else sorted(set(ctx.report["plots"]) | set(plots))
    report = clean(ctx.report)
    (out / "report.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    from colorglove.pipeline.bench.plots import write_markdown

    write_markdown(report, out / "report.md")
    return report
