"""The benchmark report (issue 8): `colorglove bench --config PRESET --out DIR`.

``run_bench(cfg, out_dir)`` builds the database (or reuses ``artifacts``),
measures everything the paper reports plus what it could not (errors against
synthetic ground truth), and writes ``DIR/report.md`` (tables side by side
with the paper's numbers from SPEC, PNG plots beside it, the machine named)
and ``DIR/report.json`` (nested dicts; ``schema`` "colorglove.bench").  Every
section is a function that records its own wall time; a section that raises
is reported under ``errors`` and leaves its keys null, the others still run.

Sections and the choices they make:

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
   fitted STB motion when /work/shared/data/stb is there; metrics of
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

import dataclasses
import datetime
import importlib.util
import json
import logging
import math
import multiprocessing
import os
import platform as pyplatform
import resource
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.runtime.config import Config, seed_for
from colorglove.runtime.errors import InputError

log = logging.getLogger("colorglove")

SCHEMA = "colorglove.bench"
SCHEMA_VERSION = 1

REPO = Path(__file__).resolve().parents[2]
STB_FILE = Path("/work/shared/data/stb/B1Counting_BB.mat")

#: The paper's numbers (SPEC sections 6-8) that our figures correspond to.
PAPER = {
    "retrieval_bits": 192,
    "retrieval_mean_rank": 16.0,  # true neighbour's mean Hamming rank at 192 bits
    "retrieval_std_rank": 78.0,
    "shortlist": 300,
    "speedup": 50.0,  # codes + re-rank against brute force
    "stage_ms": {"normalize": 50.0, "search": 20.0, "ik": 30.0},  # single thread, ms
    "frame_ms": 150.0,
    "pipelined_fps": 10.0,  # four cores
    "pipelined_latency_ms": 160.0,
    "figure11_reprojection_range_px": (0.0, 6.0),
    "figure11_jitter_range_mm": (0.0, 40.0),
    "depth_error_mm": (50.0, 100.0),  # second camera: 5 to 10 cm
}
#: Targets the issues set.
TARGETS = {"recall_at_300": 0.99, "speedup": 50.0, "medley_mpjpe_mm": 12.0, "fps_single": 60.0}

CODE_LENGTHS = (32, 64, 128, 192, 256)
#: Recall is reported at the paper's shortlist (``recall_at_300``), whatever ``search.shortlist`` is.
SHORTLIST = PAPER["shortlist"]
POSE_VERTICES = 200  # vertices of the pose distance in coverage (colorglove.runtime.hand.select_vertex_subset)
COVERAGE_RATIO = 4  # successive coverage database sizes differ by this factor
VARIANTS = ("nn", "ik", "ik_smooth")
TRACK_METRICS = ("mpjpe_mm", "wrist_mm", "depth_mm", "jitter_mm", "reprojection", "found_rate")
TIMING_WARMUP_FRAMES = 2  # first frames compile kernels: left out of the timing statistics
RSS_SAMPLE_S = 0.1  # sampling period of the render workers' RSS, s
GL_PLATFORMS = ("osmesa", "egl")
QUICK_CLIP_S = 0.34  # clip length of a quick run, s (10 frames at 30 fps: two full jitter windows)
N_GL_RENDERS = 60  # renders per GL micro-benchmark (the first is not timed: shader compile)

#: The build the ``build`` section runs when the caller names none.
DEFAULT_BUILD = "colorglove.pipeline.build:build_database"


@dataclass(frozen=True)
class BenchSizes:
    """How much each section measures: ``quick`` runs in minutes, the full run is what the README quotes."""

    n_heldout: int
    n_coverage_sizes: int
    n_retrieval_heldout: int
    n_retrieval_frames: int
    clip_seconds: float
    cluttered: tuple[str, ...]
    rss_render_entries: int
    gl_renders: int
    gl_pool_renders: int
    stb_frames: int | None  # None: fit the whole STB sequence

    @classmethod
    def for_run(cls, cfg: Config, quick: bool) -> BenchSizes:
        seconds = float(cfg["synth"]["seconds"])
        if quick:
            short = min(seconds, QUICK_CLIP_S)
            return cls(n_heldout=100, n_coverage_sizes=4, n_retrieval_heldout=50, n_retrieval_frames=20,
                       clip_seconds=short, cluttered=("medley",), rss_render_entries=120, gl_renders=20,
                       gl_pool_renders=100, stb_frames=int(round(short * cfg["synth"]["fps"])))
        return cls(n_heldout=500, n_coverage_sizes=6, n_retrieval_heldout=300, n_retrieval_frames=200,
                   clip_seconds=seconds, cluttered=("medley", "free"), rss_render_entries=6000,
                   gl_renders=N_GL_RENDERS, gl_pool_renders=600, stb_frames=None)


@dataclass
class Context:
    cfg: Config
    out: Path
    artifacts: Path
    quick: bool
    sizes: BenchSizes
    report: dict
    build: str = DEFAULT_BUILD
    cache: dict = field(default_factory=dict)
    plots: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- helpers


def _set(d: dict, dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        d = d.setdefault(k, {})
    d[keys[-1]] = value


def get_path(d: dict, dotted: str) -> Any:
    """``report["a"]["b"]`` for ``"a.b"``; KeyError when a level is missing."""
    for k in dotted.split("."):
        d = d[k]
    return d


def _clean(x: Any) -> Any:
    """JSON-safe copy: numpy scalars and arrays to Python, NaN and inf to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x


def _proc_status_mb(pid: int | str, key: str) -> float | None:
    """A memory line (VmRSS, VmHWM) of /proc/PID/status in MB, None when the process is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _reset_peak_rss() -> bool:
    """Reset this process's VmHWM to its current RSS (Linux >= 4.0); False when not allowed."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def machine_info() -> dict:
    """CPU model, cores, RAM, date, git commit, versions."""
    cpu = pyplatform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram = int(line.split()[1]) / 1024.0**2
    except OSError:
        pass
    return {
        "cpu": cpu, "cores": os.cpu_count(), "ram_gb": ram,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "python": pyplatform.python_version(), "numpy": np.__version__, "os": pyplatform.platform(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
    }


def git_commit() -> tuple[str | None, bool | None]:
    """(HEAD commit, whether the working tree has changes), read-only git calls; None outside a repo."""
    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip() != ""
        return head, dirty
    except (OSError, subprocess.CalledProcessError):
        return None, None


def empty_report(cfg: Config) -> dict:
    """The report with every required key present (null until a section fills it)."""
    commit, dirty = git_commit()
    r: dict = {
        "schema": SCHEMA, "schema_version": SCHEMA_VERSION, "git_commit": commit, "git_dirty": dirty,
        "preset": cfg.preset, "database_size": cfg["poses"]["n_database"], "code_bits": cfg["codes"]["n_bits"],
        "machine": machine_info(), "config": cfg.to_dict(), "paper": PAPER, "targets": TARGETS,
        "build": {"seconds": {}, "peak_mb": {}}, "coverage": [],
        "retrieval": {k: None for k in ("bits", "mean_rank", "std_rank", "recall_at_300", "lookup_ms",
                                        "bruteforce_ms", "speedup")},
        "tracking": {}, "crop": {},
        "timing": {k: None for k in ("frame_ms_median", "frame_ms_p95", "pipelined_fps",
                                     "pipelined_latency_ms")} | {"stage_ms": {}},
        "memory": {"runtime_rss_mb": None}, "rendering": {}, "fingerspelling": {"letter_accuracy": None},
        "notes": {}, "errors": {}, "sections": {}, "plots": [],
    }
    return r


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


# --------------------------------------------------------------------------- 1. build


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
    can_reset = _reset_peak_rss()

    @contextmanager
    def measured(name, stats=None):
        before = _snapshot(Path(folder))
        _reset_peak_rss()
        with orig(name, stats) as s:
            yield s
        rebuilt = _snapshot(Path(folder)) != before
        records[name] = {"seconds": s.seconds, "peak_mb": _proc_status_mb("self", "VmHWM"), "rebuilt": rebuilt,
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
        _set(b, f"rebuilt.{name}", rec["rebuilt"])
        if name == "render" and rec["rebuilt"]:  # the workers of a skipped render never ran
            _set(b, "peak_mb_workers.render", rec["peak_mb_workers"])
    b["total_seconds"] = float(sum(r["seconds"] for r in stages.values()))
    b["any_rebuilt"] = bool(any(r["rebuilt"] for r in stages.values()))
    b["peak_mb_method"] = (
        "VmHWM of a fresh process per rebuilt stage, reset at the stage's start" if peak_reset
        else "VmHWM of a fresh process per rebuilt stage (includes the skip checks of earlier stages)"
    )
    if not b["any_rebuilt"]:
        ctx.report["notes"]["build"] = "every stage was current: the seconds are skip checks, not build times"


# --------------------------------------------------------------------------- shared inputs


def _artifact(ctx: Context, schema: str) -> Path:
    from colorglove.runtime import artifacts as art

    return art.default_path(ctx.artifacts, schema)


def _glove(ctx: Context):
    if "glove" not in ctx.cache:
        from colorglove.runtime.glove import Glove

        ctx.cache["glove"] = Glove.load(_artifact(ctx, "colorglove.glove"))
    return ctx.cache["glove"]


def _database(ctx: Context) -> dict:
    """tiny (N, 40, 40) uint8, poses (N, 26), dts (N, 10, 40, 40) uint8 memmap."""
    if "db" not in ctx.cache:
        from colorglove.runtime import artifacts as art
        from colorglove.runtime.database import load_dts

        with art.open_artifact(_artifact(ctx, "colorglove.database"), "colorglove.database") as a:
            db = {"tiny": a["tiny"], "poses": a["poses"].astype(np.float64)}
        db["dts"] = load_dts(_artifact(ctx, "colorglove.features"))
        ctx.cache["db"] = db
    return ctx.cache["db"]


def _render_camera(ctx: Context):
    from colorglove.pipeline.stages.render import RenderCamera

    return RenderCamera.for_config(ctx.cfg["render"]["size"], ctx.cfg["render"]["distance_mm"])


def heldout_poses(cfg: Config, glove, n: int) -> np.ndarray:
    """(n, 26) poses held out from the database: a fresh collection's configurations at random orientations.

    Seeded apart from ``collect-poses`` and ``sample-poses``; the palm centre
    sits at (0, 0, render.distance_mm) like every database entry.
    """
    from colorglove.pipeline.authoring.pose_library import collect
    from colorglove.pipeline.stages.sample_poses import orientation_candidates, palm_centre
    from colorglove.runtime.rotations import matrix_to_rotvec, quat_to_matrix

    rng = np.random.default_rng(seed_for(cfg, "bench:heldout"))
    pc = collect(rng, n_total=n, skeleton=glove.skeleton)
    pick = rng.permutation(len(pc.finger_configs))[:n]
    rot = quat_to_matrix(orientation_candidates(n, rng))
    poses = np.zeros((n, 26))
    poses[:, 0:3] = np.array([0.0, 0.0, cfg["render"]["distance_mm"]]) - rot @ palm_centre(glove.rest_keypoints)
    poses[:, 3:6] = matrix_to_rotvec(rot)
    poses[:, 6:26] = pc.finger_configs[pick]
    return poses


def _heldout(ctx: Context) -> dict:
    """Held-out poses and their renders: poses (n, 26), tiny (n, 40, 40), found (n,)."""
    if "heldout" not in ctx.cache:
        from colorglove.pipeline.rendering.gl import FaceIdRenderer
        from colorglove.pipeline.stages.render import render_entry

        glove = _glove(ctx)
        poses = heldout_poses(ctx.cfg, glove, ctx.sizes.n_heldout)
        cam = _render_camera(ctx)
        tiny, found = [], []
        with FaceIdRenderer(*cam.intrinsics, glove.faces, platform=ctx.cfg["render"]["platform"]) as r:
            for q in poses:
                t, _, ok, *_ = render_entry(r, glove, cam, q, ctx.cfg["tiny"]["size"])
                tiny.append(t)
                found.append(ok)
        ctx.cache["heldout"] = {"poses": poses, "tiny": np.stack(tiny), "found": np.array(found)}
    return ctx.cache["heldout"]


def _clip(ctx: Context, motion: str, background: str = "plain", poses_file: Path | None = None) -> Path:
    """A synth clip in DIR/clips/ (rendered once per run; skipped when current)."""
    from colorglove.pipeline.stages import synth

    name = motion if background == "plain" else f"{motion}-{background}"
    if name not in ctx.cache.setdefault("clips", {}):
        out = ctx.out / "clips" / name
        ctx.cache["clips"][name] = synth.run(ctx.cfg, ctx.artifacts, out, motion=motion, background=background,
                                            poses_file=poses_file, seconds=ctx.sizes.clip_seconds)
    return ctx.cache["clips"][name]


def shared_tracker(ctx: Context):
    """The tracker of the bench's artifacts, loaded once per run (settings as stored with them)."""
    if "tracker" not in ctx.cache:
        from colorglove.runtime.tracker import Tracker

        ctx.cache["tracker"] = Tracker.from_artifacts(ctx.artifacts)
    return ctx.cache["tracker"]


def _pose_points(poses: np.ndarray, glove, vsub: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """(N, 3 * V') float32 skinned vertex subset minus the palm centre, / sqrt(V'): Euclidean = RMS mm."""
    from colorglove.pipeline.stages.sample_poses import palm_centre
    from colorglove.runtime.hand import bone_transforms, rotvec_to_matrix, skin

    pc_hand = palm_centre(glove.rest_keypoints)
    rest, w = glove.rest_vertices[vsub], glove.weights[vsub]
    out = np.empty((len(poses), 3 * len(vsub)), np.float32)
    for s in range(0, len(poses), chunk):
        q = poses[s : s + chunk]
        v = skin(rest, w, bone_transforms(q, glove.skeleton))
        centre = np.einsum("nij,j->ni", rotvec_to_matrix(q[:, 3:6]), pc_hand) + q[:, 0:3]
        out[s : s + chunk] = (v - centre[:, None, :]).reshape(len(q), -1)
    return out / np.float32(np.sqrt(len(vsub)))


# --------------------------------------------------------------------------- 2. coverage


def coverage_sizes(n_database: int, n_sizes: int) -> list[int]:
    """Database sizes on a log scale (factor ``COVERAGE_RATIO`` apart) ending at the full database, each >= 10."""
    sizes = {max(10, int(round(n_database / COVERAGE_RATIO**k))) for k in range(n_sizes)}
    return sorted(s for s in sizes if s <= n_database)


def prefix_minima(d: np.ndarray, sizes: list[int]) -> np.ndarray:
    """(Q, len(sizes)): min over the first s columns of ``d (Q, N)`` for every size s."""
    run = np.minimum.accumulate(d, axis=1)
    return run[:, np.asarray(sizes) - 1]


def section_coverage(ctx: Context) -> None:
    """Figure 8: nearest-neighbour pose and image distance of held-out poses against database size."""
    from colorglove.runtime.distance import distances_to, squared_distance_transforms
    from colorglove.runtime.hand import select_vertex_subset

    glove, db, held = _glove(ctx), _database(ctx), _heldout(ctx)
    n = len(db["tiny"])
    sizes = coverage_sizes(n, ctx.sizes.n_coverage_sizes)
    perm = np.random.default_rng(seed_for(ctx.cfg, "bench:coverage")).permutation(n)
    vsub = select_vertex_subset(glove.rest_vertices, min(POSE_VERTICES, len(glove.rest_vertices)))
    qp = _pose_points(held["poses"], glove, vsub).astype(np.float64)
    best_sq = np.full((len(qp), len(sizes)), np.inf)
    chunk = 8192
    for s in range(0, n, chunk):  # permuted order: column j of the permutation is "entry j of every prefix"
        idx = perm[s : s + chunk]
        dp = _pose_points(db["poses"][idx], glove, vsub).astype(np.float64)
        d2 = (qp * qp).sum(1)[:, None] + (dp * dp).sum(1)[None] - 2.0 * qp @ dp.T
        for j, size in enumerate(sizes):
            if size > s:
                best_sq[:, j] = np.minimum(best_sq[:, j], d2[:, : size - s].min(axis=1))
    pose_nn = np.sqrt(np.maximum(best_sq, 0.0))
    found = np.flatnonzero(held["found"])
    img_nn = np.empty((len(found), len(sizes)))
    for row, i in enumerate(found):
        q = held["tiny"][i]
        d = distances_to(q, squared_distance_transforms(q), db["tiny"], db["dts"], perm)
        img_nn[row] = prefix_minima(d[None], sizes)[0]
    ctx.report["coverage"] = [
        {"database_size": int(size), "pose_nn_mm": float(pose_nn[:, j].mean()),
         "pose_nn_mm_p95": float(np.percentile(pose_nn[:, j], 95)),
         "image_nn": float(img_nn[:, j].mean()) if len(found) else None,
         "image_nn_p95": float(np.percentile(img_nn[:, j], 95)) if len(found) else None}
        for j, size in enumerate(sizes)
    ]
    ctx.report["notes"]["coverage"] = (
        f"{len(qp)} held-out poses ({len(found)} rendered with a crop); sizes are nested random subsets of the "
        f"built database; pose distance over {len(vsub)} vertices, orientation included")
    from colorglove.pipeline.bench import plots as bench_plots

    ctx.plots.append(bench_plots.coverage(ctx.report["coverage"], ctx.out / "coverage.png"))


# --------------------------------------------------------------------------- 3. retrieval


def _retrieval_queries(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """(tiny (Q, 40, 40), kind (Q,) str 'heldout' | 'frame')."""
    from colorglove.pipeline.stages.train_codes import perturb_tiny
    from colorglove.runtime.video import open_source

    held = _heldout(ctx)
    rng = np.random.default_rng(seed_for(ctx.cfg, "bench:retrieval"))
    idx = np.flatnonzero(held["found"])[: ctx.sizes.n_retrieval_heldout]
    queries = [perturb_tiny(held["tiny"][i], rng) for i in idx]
    kinds = ["heldout"] * len(queries)
    tracker = shared_tracker(ctx)
    frames = []
    for _, _, frame in open_source(str(_clip(ctx, "medley") / "video.avi")):
        prep = tracker.prepare(frame)
        if prep.tiny is not None:
            frames.append(prep.tiny)
    pick = np.linspace(0, len(frames) - 1, min(len(frames), ctx.sizes.n_retrieval_frames)).round().astype(int)
    queries += [frames[i] for i in np.unique(pick)] if frames else []
    kinds += ["frame"] * (len(queries) - len(kinds))
    return np.stack(queries), np.array(kinds)


def section_retrieval(ctx: Context) -> None:
    """Figure 9: rank of the true neighbour against code length; recall, speed-up, runtime memory."""
    from colorglove.pipeline.stages.train_codes import BoostSSC, rank_of_true_neighbour
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.distance import squared_distance_transforms
    from colorglove.runtime.search import BitEncoder

    ret = ctx.report["retrieval"]
    db = _database(ctx)
    tracker = shared_tracker(ctx)
    searcher = tracker.searcher
    queries, kinds = _retrieval_queries(ctx)
    k, shortlist = tracker.k, SHORTLIST
    true_idx = np.empty(len(queries), np.int64)
    fast_ms, brute_ms, in_shortlist, fast_exact = [], [], [], []
    searcher.search(queries[0], k=k, shortlist=shortlist)  # compile outside the timings
    for i, q in enumerate(queries):
        def fast(q=q):
            t = time.perf_counter()
            idx, _ = searcher.search(q, k=k, shortlist=shortlist)
            return idx, 1e3 * (time.perf_counter() - t)

        def brute(q=q):
            t = time.perf_counter()
            idx, _ = searcher.search_bruteforce(q, k=k)
            return idx, 1e3 * (time.perf_counter() - t)

        # interleaved, order alternating, so that drifts of the machine hit both alike
        (fi, ft), (bi, bt) = (fast(), brute()) if i % 2 == 0 else tuple(reversed((brute(), fast())))
        fast_ms.append(ft)
        brute_ms.append(bt)
        true_idx[i] = bi[0]
        fast_exact.append(fi[0] == bi[0])
        _, code = searcher.encode_query(q)
        cand, _ = searcher.hamming_shortlist(code, shortlist)
        in_shortlist.append(bool(np.isin(bi[0], cand)))
    ret["n_queries"] = {"total": int(len(queries)), "heldout": int((kinds == "heldout").sum()),
                        "frame": int((kinds == "frame").sum())}
    ret["recall_at_300"] = float(np.mean(in_shortlist))
    ret["recall_at_300_bits"] = int(searcher.encoder.n_bits)
    ret["recall_at_300_by_kind"] = {kd: float(np.mean(np.array(in_shortlist)[kinds == kd])) for kd in set(kinds)}
    ret["fast_path_exact_rate"] = float(np.mean(fast_exact))
    ret["lookup_ms"] = float(np.median(fast_ms))
    ret["bruteforce_ms"] = float(np.median(brute_ms))
    ret["speedup"] = ret["bruteforce_ms"] / ret["lookup_ms"]
    ret["timing_note"] = "median per query, one thread, interleaved; lookup = encode + Hamming top-300 + re-rank"

    # Figure 9: one long model; its first B bits are the B-bit model
    n_long = max(max(CODE_LENGTHS), int(ctx.cfg["codes"]["n_bits"]))
    t0 = time.perf_counter()
    from colorglove.pipeline.stages.train_codes import stage_training_pairs

    fa, fb, z = stage_training_pairs(ctx.cfg, db["tiny"], db["dts"])
    c = ctx.cfg["codes"]
    model = BoostSSC(n_bits=n_long, random_state=seed_for(ctx.cfg, "boost"),
                     feature_subsample=c["feature_subsample"] or None).fit(fa, fb, z)
    del fa, fb
    ret["train_seconds"] = time.perf_counter() - t0
    with art.open_artifact(_artifact(ctx, "colorglove.codes"), "colorglove.codes") as a:
        stored_k, stored_t = a["encoder/feature_index"], a["encoder/thresholds"]
    nb = len(stored_k)
    ret["prefix_matches_database"] = bool(np.array_equal(model.feature_index_[:nb], stored_k)
                                          and np.array_equal(model.thresholds_[:nb], stored_t))
    enc = model.encoder_
    codes = np.empty((len(db["tiny"]), enc.n_bytes), np.uint8)
    for s in range(0, len(codes), 2000):
        f = squared_distance_transforms(db["tiny"][s : s + 2000])
        codes[s : s + 2000] = enc.encode(f.reshape(len(f), -1))
    bits = [b for b in CODE_LENGTHS if b <= n_long]
    mean_rank, std_rank, median_rank, recall_b = [], [], [], []
    for b in bits:
        enc_b = BitEncoder.from_arrays(model.feature_index_[:b], model.thresholds_[:b])
        ranks = rank_of_true_neighbour(queries, (np.ascontiguousarray(codes[:, : b // 8]), enc_b), true_idx)
        mean_rank.append(float(ranks.mean()))
        std_rank.append(float(ranks.std()))
        median_rank.append(float(np.median(ranks)))
        recall_b.append(float(np.mean(ranks <= shortlist)))
    ret.update(bits=bits, mean_rank=mean_rank, std_rank=std_rank, median_rank=median_rank,
               recall_at_300_by_bits=recall_b)
    ret["rank_note"] = ("rank 1 = first; ties at the true neighbour's Hamming distance count half (TieRule.MEAN); "
                        "recall_at_300_by_bits counts ranks <= 300, recall_at_300 uses the runtime's faiss shortlist")
    from colorglove.pipeline.bench import plots as bench_plots

    ctx.plots.append(bench_plots.retrieval(ret, PAPER, len(db["tiny"]), ctx.out / "retrieval.png"))
    ctx.report["memory"].update(runtime_memory(ctx.artifacts))


_RSS_PROBE = """
import json, sys
import numpy
def rss(key="VmRSS"):
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
base = rss()
if sys.argv[1] != "-":
    from colorglove.runtime.tracker import Tracker
    t = Tracker.from_artifacts(sys.argv[1])
print(json.dumps({"rss_mb": rss(), "hwm_mb": rss("VmHWM")}))
"""


def runtime_memory(artifacts: Path) -> dict:
    """Resident memory of a fresh process holding ``Tracker.from_artifacts`` minus a bare python+numpy one."""
    def probe(arg: str) -> dict:
        proc = subprocess.run([sys.executable, "-c", _RSS_PROBE, arg], capture_output=True, text=True,
                              cwd=REPO, env=dict(os.environ), check=True)
        return json.loads(proc.stdout.strip().splitlines()[-1])

    base, full = probe("-"), probe(str(artifacts))
    return {"runtime_rss_mb": full["rss_mb"] - base["rss_mb"], "runtime_rss_total_mb": full["rss_mb"],
            "baseline_rss_mb": base["rss_mb"], "runtime_peak_mb": full["hwm_mb"],
            "note": "distance transforms are memory-mapped: pages count once touched by a search"}


# --------------------------------------------------------------------------- 4. rendering


class RssSampler:
    """Samples VmRSS (MB) of a set of processes every ``period`` s in a thread: ``samples[pid] = [(t, mb)]``."""

    def __init__(self, pids: list[int], period: float = RSS_SAMPLE_S):
        self.pids, self.period = list(pids), period
        self.samples: dict[int, list[tuple[float, float]]] = {p: [] for p in self.pids}
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        while not self._stop.is_set():
            t = time.perf_counter() - self._t0
            for p in self.pids:
                mb = _proc_status_mb(p, "VmRSS")
                if mb is not None:
                    self.samples[p].append((t, mb))
            self._stop.wait(self.period)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def long_render_rss(ctx: Context, n_entries: int) -> dict:
    """Render ``n_entries`` database poses with ``render.workers`` workers, sampling their RSS."""
    from colorglove.pipeline.rendering.gl import spawn_render_pool
    from colorglove.pipeline.stages import render
    from colorglove.runtime import artifacts as art

    rc = ctx.cfg["render"]
    with art.open_artifact(_artifact(ctx, "colorglove.database_poses"), "colorglove.database_poses") as a:
        poses = a["poses"]
    poses = np.resize(poses, (n_entries, poses.shape[1]))  # repeats a small database to make the run long
    cam = _render_camera(ctx)
    init = (str(_artifact(ctx, "colorglove.glove")), cam.size, cam.focal_px, ctx.cfg["tiny"]["size"], rc["platform"])
    chunk = max(1, min(rc["chunk"], n_entries // (4 * rc["workers"]) or 1))
    batches = [poses[s : s + chunk] for s in range(0, n_entries, chunk)]
    before = {p.pid for p in multiprocessing.active_children()}
    with spawn_render_pool(rc["workers"], render._init_worker, init, platform=rc["platform"]) as pool:
        pids = [p.pid for p in multiprocessing.active_children() if p.pid not in before]
        pool.map(render._render_chunk, [poses[:1]] * rc["workers"], chunksize=1)  # start every worker
        with RssSampler(pids) as sampler:
            t0 = time.perf_counter()
            for _ in pool.imap(render._render_chunk, batches):
                pass
            dt = time.perf_counter() - t0
    series = {str(p): s for p, s in sampler.samples.items() if s}
    out = {"entries": n_entries, "workers": rc["workers"], "seconds": dt, "entries_per_s": n_entries / dt,
           "rss_mb_by_worker": {}}
    for p, s in series.items():
        mb = np.array([m for _, m in s])
        q = max(1, len(mb) // 4)
        out["rss_mb_by_worker"][p] = {"first_quarter": float(mb[:q].mean()), "last_quarter": float(mb[-q:].mean()),
                                      "max": float(mb.max()), "samples": int(len(mb))}
    if out["rss_mb_by_worker"]:
        out["rss_growth_mb"] = max(v["last_quarter"] - v["first_quarter"] for v in out["rss_mb_by_worker"].values())
        out["rss_max_mb"] = max(v["max"] for v in out["rss_mb_by_worker"].values())
    out["_series"] = series
    return out


# The GL micro-benchmarks (formerly bench/bench_gl.py): a UV sphere of about 4,000 faces
# (the glove mesh's size) with 20 patches in 10 colours, deformed and rotated anew for
# every render, as the skinned hand is.


def gl_test_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (V, 3) float32 mm, faces (F, 3) int32, face colours (F, 3) uint8)."""
    import trimesh

    m = trimesh.creation.uv_sphere(radius=60.0, count=[32, 32])
    vertices = np.asarray(m.vertices, np.float32)
    faces = np.asarray(m.faces, np.int32)
    rng = np.random.default_rng(0)
    centroids = vertices[faces].mean(1)
    seeds = centroids[rng.choice(len(faces), 20, replace=False)]
    patch = np.argmin(((centroids[:, None] - seeds[None]) ** 2).sum(-1), axis=1)
    palette = rng.integers(0, 256, (10, 3), dtype=np.uint8)
    return vertices, faces, palette[patch % 10]


def gl_test_poses(vertices: np.ndarray, n: int, seed: int = 1) -> list[np.ndarray]:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    out = []
    for r in Rotation.random(n, random_state=seed).as_matrix():
        v = vertices * rng.uniform(0.8, 1.2, 3) @ r.T
        out.append((v + [0.0, 0.0, 500.0]).astype(np.float32))
    return out


def _median_ms(fn, args_list) -> float:
    fn(args_list[0])  # the first render compiles shaders: not counted
    times = []
    for a in args_list:
        t = time.perf_counter()
        fn(a)
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def gl_bench_platform(platform: str, n_renders: int = N_GL_RENDERS) -> dict:
    """Median ms of FaceIdRenderer at 128 and 160 px and ShadedRenderer at 640x480 (this process's platform)."""
    from colorglove.pipeline.rendering import gl

    vertices, faces, colors = gl_test_mesh()
    ps = gl_test_poses(vertices, n_renders)
    out = {"platform": platform, "faces": int(len(faces))}
    for size in (128, 160):
        f = 1.6 * size  # the hand fills about half the image
        r = gl.FaceIdRenderer(size, size, f, f, (size - 1) / 2, (size - 1) / 2, faces, platform=platform)
        out[f"face_id_{size}x{size}_ms"] = _median_ms(r.render, ps)
        r.close()
    r = gl.ShadedRenderer(640, 480, 800.0, 800.0, 319.5, 239.5, faces, platform=platform)
    rng = np.random.default_rng(2)
    lights = [gl.random_lighting(rng) for _ in ps]
    out["shaded_640x480_ms"] = _median_ms(lambda i: r.render(ps[i], colors, lights[i]), list(range(len(ps))))
    r.close()
    return out


def gl_bench_pool(platform: str, n_renders: int, n_workers: int = 2) -> dict:
    """Throughput of FaceIdRenderer 128x128 in ``n_workers`` spawned workers: ms per image."""
    from colorglove.pipeline.rendering import gl

    vertices, faces, _ = gl_test_mesh()
    ps = gl_test_poses(vertices, n_renders)
    args = (128, 128, 204.8, 204.8, 63.5, 63.5, faces)
    with gl.spawn_render_pool(n_workers, gl.init_face_id_worker, args, platform=platform) as pool:
        pool.map(gl.render_face_ids_in_worker, ps[: 2 * n_workers], chunksize=1)  # warm up every worker
        t = time.perf_counter()
        pool.map(gl.render_face_ids_in_worker, ps, chunksize=20)
        dt = time.perf_counter() - t
    return {"platform": platform, "workers": n_workers, "pool_face_id_128x128_ms_per_image": 1e3 * dt / len(ps)}


def gl_micro(n_renders: int, n_pool_renders: int) -> dict:
    """Every platform in its own process, then the 2-worker pool on OSMesa."""
    out: dict = {}
    for plat in GL_PLATFORMS:
        proc = subprocess.run(
            [sys.executable, "-m", "colorglove.pipeline.bench.report", "--gl-platform", plat, "--renders", str(n_renders)],
            capture_output=True, text=True,
            cwd=REPO, env=dict(os.environ, PYOPENGL_PLATFORM=plat),
        )
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            out[plat] = {"error": tail}
            continue
        out[plat] = json.loads(proc.stdout.strip().splitlines()[-1])
    out["pool"] = gl_bench_pool("osmesa", n_pool_renders)
    return out


def _contact_frames(ctx: Context) -> list[tuple[str, np.ndarray]]:
    """(clip name, middle frame BGR) of every clip rendered so far."""
    import cv2

    frames = []
    for name, folder in sorted(ctx.cache.get("clips", {}).items()):
        cap = cv2.VideoCapture(str(Path(folder) / "video.avi"))
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 1)
        cap.set(cv2.CAP_PROP_POS_FRAMES, n // 2)
        ok, frame = cap.read()
        cap.release()
        if ok:
            frames.append((name, frame))
    return frames


def section_rendering(ctx: Context) -> None:
    """Entries per second, workers' memory over a long render, GL micro-benchmarks, contact sheet."""
    from colorglove.pipeline.bench import plots as bench_plots

    rd = ctx.report["rendering"]
    b = ctx.report["build"]
    if b.get("rebuilt", {}).get("render"):
        rd["entries_per_s_build"] = ctx.cfg["poses"]["n_database"] / b["seconds"]["render"]
    else:
        rd["entries_per_s_build"] = None
        ctx.report["notes"]["rendering"] = "render was current: entries per second come from the long-render run"
    long = long_render_rss(ctx, ctx.sizes.rss_render_entries)
    series = long.pop("_series")
    rd["long_render"] = long
    ctx.plots.append(bench_plots.render_rss(series, ctx.out / "render_rss.png"))
    rd["gl"] = gl_micro(ctx.sizes.gl_renders, ctx.sizes.gl_pool_renders)
    # one frame of each motion and background kind (the tracking section renders the clips)
    _clip(ctx, "medley")
    for m in ctx.sizes.cluttered[:1]:
        _clip(ctx, m, "cluttered")
    frames = _contact_frames(ctx)
    ctx.plots.append(bench_plots.contact_sheet(frames, ctx.out / "contact_sheet.png"))
    rd["contact_sheet_clips"] = [n for n, _ in frames]
    ctx.report["notes"]["contact_sheet"] = "background kind 'image' needs a user photo (synth --background-image)"


# --------------------------------------------------------------------------- 5. tracking


def track_variant(tracker, clip: Path, variant: str):
    """An ``evaluate.ClipRun`` of one variant over a clip, with the blended pose's reprojection for ``nn``.

    The nn reprojection is the RMS pixel distance between the observed patch
    centroids and their corresponding vertices of the blended pose (the
    same correspondences IK would fit), so all three variants of Figure 11
    have a value.
    """
    from colorglove.pipeline.bench.evaluate import VARIANTS as EV
    from colorglove.pipeline.bench.evaluate import ClipRun
    from colorglove.runtime.video import open_source

    tracker = tracker.with_options(ik=EV[variant]["ik"], smooth=EV[variant]["smooth"])
    found, kps, rep, tim = [], [], [], []
    for _, _, frame in open_source(str(Path(clip) / "video.avi")):
        prep = tracker.prepare(frame)
        r = tracker.estimate(prep)
        reproj = r.reprojection_px
        if r.found and not tracker.ik:
            vids, targets = tracker.correspondences(prep.blobs, prep.crop, int(r.neighbours[0]))
            if len(vids):
                v = tracker.glove.skin(r.pose_nn)[vids]
                reproj = float(np.sqrt(np.mean(np.sum((tracker.camera.project(v) - targets) ** 2, axis=1))))
        found.append(r.found)
        kps.append(r.keypoints_mm if r.found else np.full((21, 3), np.nan))
        rep.append(reproj)
        tim.append(r.timings_ms)
    return ClipRun(np.array(found), np.array(kps).reshape(-1, 21, 3), np.array(rep, float), tim, [])


def evaluate_clip_all(ctx: Context, clip: Path) -> dict:
    """{variant: metrics} for one clip (``evaluate.clip_metrics`` + ``reprojection``)."""
    from colorglove.pipeline.bench.evaluate import clip_metrics, read_truth_keypoints

    truth = read_truth_keypoints(clip)
    out = {}
    for v in VARIANTS:
        m = clip_metrics(track_variant(shared_tracker(ctx), clip, v), truth)
        m["reprojection"] = m.get("reprojection_px")
        out[v] = m
    return out


def stb_clip(ctx: Context) -> Path | None:
    """Fit the STB sequence (``fit_keypoints.run``, into DIR/stb/) and render it; None without the data."""
    if not STB_FILE.is_file():
        return None
    from colorglove.pipeline.stages import fit_keypoints

    src = STB_FILE
    if ctx.sizes.stb_frames is not None:  # quick: only the frames the clip shows
        src = ctx.out / "stb" / "stb_keypoints.npy"
        src.parent.mkdir(parents=True, exist_ok=True)
        np.save(src, fit_keypoints.read_stb(STB_FILE)[: ctx.sizes.stb_frames])
    t0 = time.perf_counter()
    fitted = fit_keypoints.run(ctx.cfg, ctx.artifacts, src, out=ctx.out / "stb" / "stb.h5")
    ctx.report["tracking_stb_fit_seconds"] = time.perf_counter() - t0
    return _clip(ctx, "stb", "plain", poses_file=fitted)


def section_tracking(ctx: Context) -> None:
    """Figure 11 and errors against ground truth on every motion, cluttered runs and STB; how
    well each clip's camera-frame crop agrees with its true labels' (``report["crop"]``)."""
    from colorglove.pipeline.authoring.motions import MOTIONS
    from colorglove.pipeline.bench import plots as bench_plots
    from colorglove.pipeline.bench.evaluate import crop_agreement

    tr = ctx.report["tracking"]
    runs = [(m, "plain") for m in MOTIONS] + [(m, "cluttered") for m in ctx.sizes.cluttered]
    for motion, bg in runs:
        name = motion if bg == "plain" else f"{motion}-{bg}"
        clip = _clip(ctx, motion, bg)
        tr[name] = evaluate_clip_all(ctx, clip)
        ctx.report["crop"][name] = crop_agreement([clip], shared_tracker(ctx).table)
    clip = stb_clip(ctx)
    if clip is None:
        tr["stb"] = None
        ctx.report["notes"]["stb"] = f"{STB_FILE} is absent: no STB run"
    else:
        tr["stb"] = evaluate_clip_all(ctx, clip)
    ctx.plots.append(bench_plots.figure11(tr, ctx.out / "figure11.png"))
    ctx.plots.append(bench_plots.truth_errors(tr, ctx.out / "tracking_truth.png"))


# --------------------------------------------------------------------------- 6. timing


def section_timing(ctx: Context) -> None:
    """Per-stage ms per frame on one thread; pipelined throughput and latency when available."""
    from colorglove.pipeline.bench import plots as bench_plots
    from colorglove.runtime.video import open_source

    tm = ctx.report["timing"]
    clip = _clip(ctx, "medley")
    tracker = shared_tracker(ctx).with_options(ik=True, smooth=True)
    rows = []
    for i, _, frame in open_source(str(clip / "video.avi")):
        r = tracker.process(frame)
        if i >= TIMING_WARMUP_FRAMES and r.found:
            rows.append(r.timings_ms)
    if not rows:
        raise RuntimeError(f"no frame of {clip} found a hand: nothing to time")
    known = ["normalize", "search", "blend", "ik", "total"]
    stages = [s for s in known if any(s in r for r in rows)] + sorted({k for r in rows for k in r} - set(known))
    tm["stage_ms"] = {s: float(np.median([r.get(s, 0.0) for r in rows])) for s in stages}
    tm["stage_ms_p95"] = {s: float(np.percentile([r.get(s, 0.0) for r in rows], 95)) for s in stages}
    total = np.array([r["total"] for r in rows])
    tm["frame_ms_median"] = float(np.median(total))
    tm["frame_ms_p95"] = float(np.percentile(total, 95))
    tm["fps_single"] = 1e3 / tm["frame_ms_median"]
    tm["frames"] = len(rows)
    tm["note"] = (f"one process, one thread, {ctx.cfg['synth']['width']}x{ctx.cfg['synth']['height']}, "
                  f"{len(_database(ctx)['tiny'])} entries, ik + smoothing; frame decode not included")
    if importlib.util.find_spec("colorglove.runtime.pipelined") is None:
        ctx.report["notes"]["pipelined"] = "colorglove.runtime.pipelined does not exist yet: pipelined fps and latency are null"
    else:
        from colorglove.runtime.pipelined import run_pipelined

        video = str(clip / "video.avi")
        # throughput: every frame as fast as the two halves go; latency: the live mode (paced, dropping)
        every = run_pipelined(video, ctx.artifacts, drop=False)
        live = run_pipelined(video, ctx.artifacts, drop=True, fps=float(ctx.cfg["synth"]["fps"]))
        tm["pipelined_fps"] = every.throughput_fps
        tm["pipelined_latency_ms"] = live.latency_ms_median
        tm["pipelined"] = {"unpaced": dataclasses.asdict(every), "paced_live": dataclasses.asdict(live)}
    ctx.plots.append(bench_plots.timing(tm, PAPER, ctx.out / "timing.png"))


# --------------------------------------------------------------------------- the bench

SECTIONS: tuple[tuple[str, Callable[[Context], None]], ...] = (
    ("build", section_build),
    ("coverage", section_coverage),
    ("retrieval", section_retrieval),
    ("tracking", section_tracking),
    ("rendering", section_rendering),  # after tracking: its contact sheet shows the clips tracking rendered
    ("timing", section_timing),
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
    if json.loads(json.dumps(_clean(cfg.to_dict()))) != r.get("config"):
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
    report = _clean(ctx.report)
    (out / "report.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    from colorglove.pipeline.bench.plots import write_markdown

    write_markdown(report, out / "report.md")
    return report


def _main(argv: list[str]) -> int:
    """``python -m colorglove.pipeline.bench.report --gl-platform P``: one platform's GL micro-benchmark as a JSON line."""
    import argparse

    ap = argparse.ArgumentParser(description="GL micro-benchmark of one platform (run by the bench)")
    ap.add_argument("--gl-platform", choices=GL_PLATFORMS, required=True)
    ap.add_argument("--renders", type=int, default=N_GL_RENDERS)
    a = ap.parse_args(argv)
    print(json.dumps(gl_bench_platform(a.gl_platform, a.renders)))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("LP_NUM_THREADS", "0")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(_main(sys.argv[1:]))
