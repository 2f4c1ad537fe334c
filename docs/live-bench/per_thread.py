"""The SDL window entry's run (live_bench._window_run, 30 fps unless given) with every thread's CPU time
per frame from /proc/self/task/*/schedstat, so a thread the entry does not name (OpenCV's pool worker
on main before this change) shows.  Needs a display:

    xvfb-run -a -s "-screen 0 1024x768x24 -nolisten tcp" python docs/live-bench/per_thread.py [FPS]
"""

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from colorglove.apps.sdk import live_bench


def cpu_ns_by_thread() -> dict[str, int]:
    return {t.name: int((t / "schedstat").read_text().split()[0]) for t in Path("/proc/self/task").iterdir()}


feed, calls = live_bench._feed, [0]


def feed_counting_threads(results, fps, show):
    """The bench's feeding loop; on its second call (the window's run) every thread is counted too."""
    calls[0] += 1
    if calls[0] == 1:
        return feed(results, fps, show)
    start, seen = {}, [0]

    def show_counting(r):
        if seen[0] == live_bench.WARM_UP:
            start.update(cpu_ns_by_thread())
        seen[0] += 1
        show(r)

    out = feed(results, fps, show_counting)
    time.sleep(2 / fps)
    n = len(results) - live_bench.WARM_UP
    for tid, ns in sorted(cpu_ns_by_thread().items()):
        print(f"thread {tid}: {(ns - start.get(tid, 0)) / 1e6 / n:.4f} ms per frame", file=sys.stderr)
    return out


live_bench._feed = feed_counting_threads
print(f"OpenCV threads: {cv2.getNumThreads()}", file=sys.stderr)
fps = float(sys.argv[1]) if len(sys.argv) > 1 else 30.0
frame = np.full((480, 640, 3), 110, np.uint8)
print(json.dumps(live_bench._window_run(live_bench._results(300 + live_bench.WARM_UP), frame, fps, None)))
