"""Resident memory of a tracking process at 100k: after imports, after loading, after N frames.

Usage: PYTHONPATH=<tree> python memory.py ARTIFACTS [N]   (frames streamed from the training
clips in turn, medley-plain, medley-cluttered, letters..., decoded one at a time).
Prints one JSON line: VmRSS / VmHWM (MB) at each point.
"""
import glob
import json
import sys
import time
from pathlib import Path


def status():
    d = {}
    for line in open("/proc/self/status"):
        if line.startswith(("VmRSS", "VmHWM", "RssAnon", "RssFile")):
            k, v = line.split(":")
            d[k] = round(int(v.split()[0]) / 1024, 1)
    return d


art = Path(sys.argv[1])
n_frames = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
out = {"start": status()}
from colorglove.runtime.tracker import Tracker  # noqa: E402
from colorglove.runtime.video import open_source  # noqa: E402

out["imported"] = status()
t = Tracker.from_artifacts(art)
out["loaded"] = status()
clips = [art / "training" / "medley-plain" / "video.avi", art / "training" / "medley-cluttered" / "video.avi"]
clips += sorted(glob.glob(str(art / "training" / "letters" / "clips" / "*" / "video.avi")))
n, found = 0, 0
t0 = time.perf_counter()
while n < n_frames:
    for clip in clips:
        t.reset()
        for _, _, frame in open_source(str(clip)):
            found += bool(t.process(frame).found)
            n += 1
            if n == n_frames:
                break
        if n == n_frames:
            break
out["after_frames"] = status()


def smaps_top(n=8):
    """Resident MB per mapped file (and [anon]), largest first."""
    per, name = {}, "[anon]"
    for line in open("/proc/self/smaps"):
        parts = line.split()
        if parts and "-" in parts[0] and len(parts) >= 5 and not parts[0].endswith(":"):
            name = parts[5] if len(parts) > 5 else "[anon]"
        elif line.startswith("Rss:"):
            per[name] = per.get(name, 0) + int(parts[1]) / 1024
    return {k: round(v, 1) for k, v in sorted(per.items(), key=lambda kv: -kv[1])[:n]}


out["resident_by_mapping_mb"] = smaps_top()
out["frames"] = n
out["found"] = found
out["seconds"] = round(time.perf_counter() - t0, 1)
out["searcher"] = type(t.searcher).__name__
out["faiss_imported"] = "faiss" in sys.modules
print(json.dumps(out))
