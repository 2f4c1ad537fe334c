"""What every bench section shares: the report's constants and the paper's numbers, the run's sizes
(``BenchSizes``), the ``Context`` a section reads and fills, and the JSON and machine helpers.
"""

from __future__ import annotations

import datetime
import math
import os
import platform as pyplatform
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.runtime.config import Config

SCHEMA = "colorglove.bench"
SCHEMA_VERSION = 1

REPO = Path(__file__).resolve().parents[2]
#: The STB keypoint sequence the tracking section fits and tracks when it is there (optional data,
#: beside the checkout as the tests find it; COLORGLOVE_SHARED names another folder).
STB_FILE = Path(os.environ.get("COLORGLOVE_SHARED", REPO.parent / "shared")) / "data" / "stb" / "B1Counting_BB.mat"

#: The paper's numbers (docs/method.md sections 6-8) that our figures correspond to.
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
    #: a built larger database (``bench --large-artifacts``): the ``scale`` section measures it as built
    #: (lookup, build cost, Figure 8 and the tracking clips at its size) instead of a synthetic one
    large_artifacts: Path | None = None
    cache: dict = field(default_factory=dict)
    plots: list[str] = field(default_factory=list)


def set_path(d: dict, dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        d = d.setdefault(k, {})
    d[keys[-1]] = value


def get_path(d: dict, dotted: str) -> Any:
    """``report["a"]["b"]`` for ``"a.b"``; KeyError when a level is missing."""
    for k in dotted.split("."):
        d = d[k]
    return d


def clean(x: Any) -> Any:
    """JSON-safe copy: numpy scalars and arrays to Python, NaN and inf to None."""
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean(x.tolist())
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x


def proc_status_mb(pid: int | str, key: str) -> float | None:
    """A memory line (VmRSS, VmHWM) of /proc/PID/status in MB, None when the process is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def reset_peak_rss() -> bool:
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
        "tracking": {}, "crop": {}, "accuracy": {},
        "timing": {k: None for k in ("frame_ms_median", "frame_ms_p95", "pipelined_fps",
                                     "pipelined_latency_ms")} | {"stage_ms": {}},
        "memory": {"runtime_rss_mb": None, "tracking_rss_mb": None}, "peer": {}, "rendering": {}, "fingerspelling": {"letter_accuracy": None},
        "notes": {}, "errors": {}, "sections": {}, "plots": [],
    }
    return r
