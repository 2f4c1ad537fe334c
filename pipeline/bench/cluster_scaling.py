"""Render + features on local Dask clusters of different sizes: time per stage and peak memory per worker.

The bench's ``build_scaling`` section (``section``: 1 and 2 workers, one run each, on the bench's
artifacts) and a script with repeats and other worker counts:

    python -m colorglove.pipeline.bench.cluster_scaling SOURCE WORK [-c small] [--workers 1,2] [--repeats 2]
        [--features-only]

SOURCE is a built artifacts folder (only its glove.h5 and database_poses.h5 are read, plus its
database.h5 and features.h5 to check every run against); WORK a scratch folder this writes
fresh copies into (one per run, deleted after it).  Worker counts alternate within each repeat,
so a machine whose load drifts slows all of them alike.  Prints one JSON object: per worker
count the runs' seconds (cluster start, render, features), their medians, and the peak
resident memory of each worker process during each stage (sampled every 20 ms, MB).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import psutil

#: Seconds between two resident-memory samples of a worker.
RSS_INTERVAL_S = 0.02


_PEAK = {"bytes": 0, "thread": None}


def _sample_rss() -> None:
    proc = psutil.Process()
    while True:
        _PEAK["bytes"] = max(_PEAK["bytes"], proc.memory_info().rss)
        time.sleep(RSS_INTERVAL_S)


def _reset_peak_rss() -> None:
    """On a worker: start (once) sampling this process's resident memory; forget the peak so far."""
    _PEAK["bytes"] = psutil.Process().memory_info().rss
    if _PEAK["thread"] is None:
        _PEAK["thread"] = threading.Thread(target=_sample_rss, daemon=True, name="rss-sampler")
        _PEAK["thread"].start()


def _cpu_s() -> float:
    """On a worker: CPU seconds (user + system) this process has used so far."""
    t = psutil.Process().cpu_times()
    return t.user + t.system


def _peak_rss_mb() -> float:
    """On a worker: the highest resident memory sampled since ``_reset_peak_rss``, MB.

    Sampled, not ``ru_maxrss``: a spawned process's ``ru_maxrss`` starts at its parent's
    resident size (Linux keeps the high-water mark across exec), which is not the worker's."""
    return _PEAK["bytes"] / 2**20


def _same_arrays(a: Path, b: Path) -> bool:
    def arrays(path):
        out = {}
        with h5py.File(path, "r") as f:
            f.visititems(lambda k, v: out.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset) else None)
        return out

    x, y = arrays(a), arrays(b)
    return sorted(x) == sorted(y) and all(np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind == "f") for k in x)


def one_run(cfg, source: Path, folder: Path, n_workers: int, features_only: bool = False) -> dict:
    """Render and features of ``source``'s poses into ``folder`` on a fresh ``local:n_workers``
    (``features_only``: ``source``'s database.h5 is copied, so render is current and skipped)."""
    from colorglove.pipeline.cluster import Session
    from colorglove.pipeline.stages import features, render

    folder.mkdir(parents=True)
    for name in ("glove.h5", "database_poses.h5", *(("database.h5",) if features_only else ())):
        shutil.copy(source / name, folder / name)
    out: dict = {"workers": n_workers}
    with Session(f"local:{n_workers}", default_workers=n_workers, platform=cfg["render"]["platform"]) as s:
        t0 = time.perf_counter()
        client = s.client()
        client.wait_for_workers(n_workers)
        out["start_s"] = time.perf_counter() - t0
        client.run(_reset_peak_rss)
        out["idle_mb"] = sorted(client.run(_peak_rss_mb).values())
        cpu0 = client.run(_cpu_s)
        t0 = time.perf_counter()
        render.run(cfg, folder, cluster=s)
        out["render_s"] = time.perf_counter() - t0
        out["render_peak_mb"] = sorted(client.run(_peak_rss_mb).values())
        cpu1 = client.run(_cpu_s)
        # CPU seconds each worker spent: on a machine others load, wall time hides the split.
        out["render_worker_cpu_s"] = sorted(cpu1[w] - cpu0[w] for w in cpu1)
        client.run(_reset_peak_rss)
        t0 = time.perf_counter()
        features.run(cfg, folder, cluster=s)
        out["features_s"] = time.perf_counter() - t0
        out["features_peak_mb"] = sorted(client.run(_peak_rss_mb).values())
        cpu2 = client.run(_cpu_s)
        out["features_worker_cpu_s"] = sorted(cpu2[w] - cpu1[w] for w in cpu2)
        out["load_average_1min"] = psutil.getloadavg()[0]
    out["identical_to_source"] = all(_same_arrays(folder / n, source / n) for n in ("database.h5", "features.h5"))
    shutil.rmtree(folder)
    return out


def measure(cfg, source: Path, work: Path, workers=(1, 2), repeats: int = 2, features_only: bool = False) -> dict:
    runs = []
    for r in range(repeats):
        for n in workers:
            runs.append(one_run(cfg, source, work / f"run-{r}-{n}", n, features_only))
            print(json.dumps(runs[-1]), flush=True)
    summary = {}
    for n in workers:
        mine = [x for x in runs if x["workers"] == n]
        summary[str(n)] = {
            k: statistics.median(x[k] for x in mine) for k in ("start_s", "render_s", "features_s")
        } | {"render_plus_features_s": statistics.median(x["render_s"] + x["features_s"] for x in mine),
             "render_peak_mb_per_worker": max(max(x["render_peak_mb"]) for x in mine),
             "features_peak_mb_per_worker": max(max(x["features_peak_mb"]) for x in mine),
             "identical_to_source": all(x["identical_to_source"] for x in mine)}
    with h5py.File(source / "database_poses.h5", "r") as f:
        entries = int(f["poses"].shape[0])
    return {"runs": runs, "median": summary, "entries": entries}


#: worker counts and repeats of the bench section (each run renders the whole database once)
SECTION_WORKERS = (1, 2)
SECTION_REPEATS = 1


def section(ctx) -> None:
    """``build_scaling``: render and features of the bench's database on fresh local clusters of 1 and 2
    workers (seconds per stage, peak RSS per worker, CPU seconds per worker, the load average); every run
    checked array by array against the built database."""
    import os

    work = ctx.out / "build-scaling"
    shutil.rmtree(work, ignore_errors=True)  # a killed run's copies (this section's own folder)
    try:
        res = measure(ctx.cfg, ctx.artifacts, work, SECTION_WORKERS, SECTION_REPEATS)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    ctx.report["build_scaling"] = {"entries": res["entries"], "median": res["median"], "runs": res["runs"],
                                   "cpus": os.cpu_count()}
    loads = [r["load_average_1min"] for r in res["runs"]]
    ctx.report["notes"]["build_scaling"] = (
        f"{res['entries']:,} entries, {len(SECTION_WORKERS)} worker counts x {SECTION_REPEATS} run(s), alternating; "
        f"{os.cpu_count()} CPUs, 1-min load average {min(loads):.1f} to {max(loads):.1f} at the runs' ends "
        "(a loaded machine hides the second worker's gain: see render_worker_cpu_s)")


def markdown(r: dict) -> list[str]:
    """The report.md table of ``build_scaling`` (nothing when it was not measured)."""
    b = r.get("build_scaling") or {}
    if not b.get("median"):
        return []

    def f(v, fmt=".0f"):
        return "" if v is None else format(v, fmt)

    L = [f"## Build scaling: render and features at {b['entries']:,} entries on 1 and 2 workers", "",
         "| workers | cluster start s | render s | features s | render + features s | peak RSS per worker, "
         "render / features MB | worker CPU s, render | identical to the build |", "|---|---|---|---|---|---|---|---|"]
    for n, m in sorted(b["median"].items(), key=lambda kv: int(kv[0])):
        cpu = [x["render_worker_cpu_s"] for x in b.get("runs", []) if str(x["workers"]) == n]
        L.append(f"| {n} | {f(m['start_s'], '.1f')} | {f(m['render_s'])} | {f(m['features_s'])} | "
                 f"{f(m['render_plus_features_s'])} | {f(m['render_peak_mb_per_worker'])} / "
                 f"{f(m['features_peak_mb_per_worker'])} | {' + '.join(f(c) for c in cpu[-1]) if cpu else ''} | "
                 f"{m['identical_to_source']} |")
    note = (r.get("notes") or {}).get("build_scaling")
    return L + ([""] + [note] if note else []) + [""]


def main() -> None:
    from colorglove.runtime.config import resolve

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", type=Path)
    ap.add_argument("work", type=Path)
    ap.add_argument("-c", "--config", default="small")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--features-only", action="store_true", help="copy SOURCE's database.h5: time features alone")
    a = ap.parse_args()
    # By its module name, not __main__'s copy: the functions sent to the workers must be pickled
    # by reference, so that the RSS sampler's state lives in the workers' imported module.
    from colorglove.pipeline.bench import cluster_scaling

    res = cluster_scaling.measure(resolve(a.config, []), a.source, a.work, tuple(int(w) for w in a.workers.split(",")), a.repeats,
                  a.features_only)
    print(json.dumps(res["median"] | {"entries": res["entries"]}, indent=1))


if __name__ == "__main__":
    main()
