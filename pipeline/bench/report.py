"""The benchmark report (issue 8): `colorglove bench --config PRESET --out DIR`.

``run_bench(cfg, out_dir)`` builds the database (or reuses ``artifacts``),
measures everything the paper reports plus what it could not (errors against
synthetic ground truth), and writes ``DIR/report.md`` (tables side by side
with the paper's numbers from docs/method.md, PNG plots beside it, the machine named)
and ``DIR/report.json`` (nested dicts; ``schema`` "colorglove.bench").  Every
section is a function that records its own wall time; a section that raises
is reported under ``errors`` and leaves its keys null, the others still run.

Sections and the choices they make (each section is a module beside this one, named
as below; ``context`` holds the ``Context`` they fill, ``inputs`` what several of them read):

1. build: every stage of ``colorglove.pipeline.build.build_database`` in a fresh
   spawned process (a stage that did work ends its process; the next process
   skips the finished stages), so each stage's peak memory is its own: the
   peak RSS ("VmHWM", reset at the stage's start through
   ``/proc/self/clear_refs``), and for ``render`` also the largest worker's.
   A stage counts as rebuilt when it changed any file in the artifacts
   folder; on a current folder every stage is a quick skip (``build.rebuilt``
   says so and the seconds are then the skip's).
2. coverage (Figure 8): held-out poses = finger configurations of a freshly
   collected, differently seeded ``pose_library.collect`` (every source) at
   uniformly random orientations of the database's range
   (``sample_poses.orientation_candidates``), the palm centre where the
   database puts it.  Database sizes: nested random subsets (prefixes of one
   seeded permutation) of the built database, 4x apart; rebuilding
   ``sample-poses`` at smaller K would sample each size more evenly, so these
   curves are an upper bound on what a smaller build would reach.  Pose
   distance: RMS over ``POSE_VERTICES`` well-spread vertices of the full
   skinned pose (orientation included) after subtracting the palm centre,
   mm.  Image distance: the exact tiny-image distance against the stored DTs.
3. retrieval (Figure 9): queries are held-out renders perturbed by
   ``train_codes.perturb_tiny`` and normalized frames of the medley clip; the
   true neighbour comes from brute force against the stored DTs (what the
   re-rank uses).  One model of ``max(256, codes.n_bits)`` bits is trained on
   the very pairs ``train-codes`` draws (same seeds): GentleBoost bits are
   sequential, so its first B bits ARE the B-bit model
   (``retrieval.prefix_matches_database`` checks that against codes.h5).
   Lookup (codes + re-rank of 300) and brute force are timed interleaved on
   the same queries, one thread.  Runtime memory: RSS of a fresh process
   that only loads ``Tracker.from_artifacts``, minus that of a bare
   python + numpy process.
4. rendering: entries per second of the build's render; the RSS of two
   render workers sampled over a long render (/proc/PID/status VmRSS); the
   OpenGL micro-benchmarks (each platform in its own process: a process can
   load OpenGL with one platform only); a contact sheet of one frame per clip.
5. tracking (Figure 11 + ground truth): every motion on the plain
   background, medley (and free, full runs) on the cluttered one, and the
   fitted STB motion when ``STB_FILE`` is there; metrics of
   ``colorglove.pipeline.bench.evaluate.clip_metrics`` for nn, ik, ik_smooth.  ``reprojection``
   (camera pixels, RMS over patch-centroid correspondences) is also computed
   for nn, from the blended pose, so that Figure 11's three bars exist.
6. timing: per-stage ``TrackResult.timings_ms`` over the medley clip (one
   process, one thread; the first frames, which compile, are left out);
   pipelined (``colorglove.runtime.pipelined.run_pipelined``, two processes):
   throughput with every frame processed unpaced, latency in the live mode
   (paced at the clip's fps, dropping).
7. fingerspelling: ``colorglove.apps.fingerspell.build.run_bench`` (quick: one
   word, plain background).
"""

from __future__ import annotations

import json
import logging
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from colorglove.pipeline.bench import build, coverage, rendering, retrieval, timing, tracking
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
    ("coverage", coverage.section_coverage),
    ("retrieval", retrieval.section_retrieval),
    ("tracking", tracking.section_tracking),
    ("rendering", rendering.section_rendering),  # after tracking: its contact sheet shows the clips tracking rendered
    ("timing", timing.section_timing),
)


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
    if json.loads(json.dumps(clean(cfg.to_dict()))) != r.get("config"):
        raise InputError(f"{path} was measured with another configuration: its figures and new ones would not "
                         "compare; run the whole bench again without --only")
    return empty_report(cfg) | r  # keys a newer bench adds start empty; the report's commit stays its own


def run_bench(cfg: Config, out_dir: Path | str, *, artifacts: Path | str | None = None, quick: bool = False,
              only: Sequence[str] | None = None,
              sections: Sequence[tuple[str, Callable[[Context], None]]] = SECTIONS,
              build: str = DEFAULT_BUILD) -> dict:
    """Build (or verify) the database, measure every section, write DIR/report.md and DIR/report.json.

    artifacts: the artifacts folder (default ``DIR/artifacts``); stages that
    are current there are skipped.  quick: fewer held-out poses, shorter
    clips, one cluttered run (minutes on the small preset).  only: re-run
    just these sections (names of ``sections``) and update the report
    already in DIR, keeping the others' figures; each section records the
    commit it was measured at.  Returns the report as written to JSON
    (nested dicts, NaN as None).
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
                  quick=quick, sizes=BenchSizes.for_run(cfg, quick), report=report, build=build)
    ctx.report["quick"] = quick
    ctx.report["artifacts"] = str(ctx.artifacts)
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
