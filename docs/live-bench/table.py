"""The lines of ab.sh as a table: each run, the medians per side, and B's added_cpu_ms over A's per round.

    python docs/live-bench/table.py ab.txt
"""

import json
import sys

import numpy as np

KEYS = ("added_cpu_ms", "process_cpu_ms", "window_cpu_ms", "draw_cpu_ms", "present_cpu_ms", "events_cpu_ms",
        "thread_cpu_ms", "loop_cpu_ms", "xvfb_cpu_ms", "shown")

runs: dict[str, list[dict]] = {"A": [], "B": []}
for line in open(sys.argv[1]):
    side, entry = line.split(" ", 1)
    runs[side].append(json.loads(entry))
print("side " + " ".join(f"{k.removesuffix('_cpu_ms'):>8s}" for k in KEYS))
for side, entries in runs.items():
    for e in entries:
        cells = (f"{e[k]:8.3f}" if isinstance(e[k], float) else f"{e[k]!s:>8s}" for k in KEYS)
        print(f"{side:4s} " + " ".join(cells))
for side, entries in runs.items():
    print(f"median {side}: " + ", ".join(f"{k} {np.median([e[k] for e in entries]):.3f}" for k in KEYS[:-1]))
ratios = [b["added_cpu_ms"] / a["added_cpu_ms"] for a, b in zip(runs["A"], runs["B"], strict=False)]
print("B / A, added_cpu_ms, per round:", [round(r, 2) for r in ratios],
      "median", round(float(np.median(ratios)), 2))
