"""Build the large preset (1,000,000 entries) and keep its per-stage cost beside the artifacts.

    nice -n 10 python docs/scale-bench/build_1m.py ARTIFACTS [PRESET [SECTION.KEY=VALUE ...]]

Runs ``colorglove.pipeline.build.build_database`` (the pipeline stages only: no letter library)
and writes ``ARTIFACTS/build_stats.json`` after every stage: per stage its seconds, the build
process's peak RSS (VmHWM, reset at the stage's start) and the largest worker process's peak
RSS (sampled every second from /proc, since a spawned worker's ``ru_maxrss`` starts at its
parent's), and whether it changed the folder.  Resumable like the build: a re-run skips current
stages and appends a run; ``stages`` keeps, per stage, the run that did its work (seconds summed
when a stage was resumed after a failure, or after a kill: the running stage's seconds are saved
every ``HEARTBEAT_S`` as ``in_progress``).  The bench's ``scale`` section reads this file.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

#: seconds between two saves of the running stage's time (what a killed run leaves)
HEARTBEAT_S = 30.0


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (through /proc/PID/task/*/children)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for t in tasks:
            try:
                kids = [int(k) for k in Path(f"/proc/{p}/task/{t}/children").read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


class WorkerPeaks:
    """Samples the VmRSS of this process's descendants once a second; ``take()`` returns the largest
    since the last ``take()``."""

    def __init__(self) -> None:
        from colorglove.pipeline.bench.context import proc_status_mb

        self._rss = proc_status_mb
        self._peak = 0.0
        self._lock = threading.Lock()
        threading.Thread(target=self._loop, daemon=True).start()

    def _loop(self) -> None:
        while True:
            for pid in _children(os.getpid()):
                mb = self._rss(pid, "VmRSS")
                if mb is not None:
                    with self._lock:
                        self._peak = max(self._peak, mb)
            time.sleep(1.0)

    @property
    def peak(self) -> float:
        """The largest since the last ``take()``."""
        with self._lock:
            return self._peak

    def take(self) -> float:
        with self._lock:
            peak, self._peak = self._peak, 0.0
        return peak


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            try:
                st = os.stat(os.path.join(root, f))
            except OSError:
                continue
            out[os.path.join(root, f)] = (st.st_size, st.st_mtime_ns)
    return out


def main() -> None:
    import colorglove
    from colorglove.pipeline import stages
    from colorglove.pipeline.bench.context import proc_status_mb, reset_peak_rss
    from colorglove.pipeline.build import build_database
    from colorglove.runtime.config import resolve

    folder = Path(sys.argv[1])
    preset = sys.argv[2] if len(sys.argv) > 2 else "large"
    overrides = sys.argv[3:]
    folder.mkdir(parents=True, exist_ok=True)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stderr)
    stats_path = folder / "build_stats.json"
    report = json.loads(stats_path.read_text()) if stats_path.is_file() else {"preset": preset, "overrides": overrides,
                                                                              "runs": [], "stages": {}}
    src = Path(colorglove.__file__).parent
    # A source snapshot (git archive) has no .git: its COMMIT file names the commit it was taken at.
    commit = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    if not commit and (src / "COMMIT").is_file():
        commit = (src / "COMMIT").read_text().strip()
    run = {"commit": commit,
           "source": str(src), "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "nice": os.nice(0), "cpus": os.cpu_count(), "stages": {}}
    report["runs"].append(run)
    killed = report.pop("in_progress", None)
    if killed:  # the last run was killed inside this stage: keep the seconds its heartbeat saw, to add up
        prev = report["stages"].get(killed["stage"])
        if not (prev and prev.get("ok")):
            report["stages"][killed["stage"]] = {
                "seconds": killed["seconds"] + (prev["seconds"] if prev else 0.0), "peak_mb": killed.get("peak_mb"),
                "peak_mb_worker": killed.get("peak_mb_worker"), "rebuilt": True, "ok": False, "killed": True}
    peaks = WorkerPeaks()
    orig = stages.measured
    lock = threading.RLock()  # the heartbeat's saves and the stage's own record

    def save() -> None:
        with lock:
            tmp = stats_path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(report, indent=2) + "\n")
            tmp.replace(stats_path)

    def heartbeat(name: str, t0: float, done: threading.Event) -> None:
        """Every half minute, the running stage's seconds so far: a killed run's work is not lost."""
        while not done.wait(HEARTBEAT_S):
            with lock:
                if done.is_set():
                    return
                report["in_progress"] = {"stage": name, "seconds": time.perf_counter() - t0,
                                         "peak_mb": proc_status_mb("self", "VmHWM"), "peak_mb_worker": peaks.peak or None}
                save()

    @contextmanager
    def measured(name, stats=None):
        before = _snapshot(folder)
        reset_peak_rss()
        peaks.take()
        ok = False
        done = threading.Event()
        threading.Thread(target=heartbeat, args=(name, time.perf_counter(), done), daemon=True).start()
        try:
            with orig(name, stats) as s:
                yield s
            ok = True
        finally:
            done.set()
            with lock:
                report.pop("in_progress", None)
                rec = {"seconds": s.seconds, "peak_mb": proc_status_mb("self", "VmHWM"),
                       "peak_mb_worker": peaks.take() or None, "rebuilt": _snapshot(folder) != before, "ok": ok}
                run["stages"][name] = rec
                if rec["rebuilt"]:
                    prev = report["stages"].get(name)
                    if prev and not prev.get("ok"):  # resumed after a failed or killed run: the work adds up
                        rec = dict(rec, seconds=prev["seconds"] + rec["seconds"],
                                   peak_mb=max(prev["peak_mb"] or 0, rec["peak_mb"] or 0),
                                   peak_mb_worker=max(prev["peak_mb_worker"] or 0, rec["peak_mb_worker"] or 0) or None,
                                   resumed=True)
                    report["stages"][name] = rec
                save()

    stages.measured = measured
    save()
    build_database(resolve(preset, overrides), folder)
    run["finished"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    save()
    for name, rec in report["stages"].items():
        print(name, rec["seconds"], rec["peak_mb"], rec["peak_mb_worker"], flush=True)


if __name__ == "__main__":  # spawned Dask workers re-import this module
    main()
