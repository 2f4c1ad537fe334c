"""colorglove's side of the bench's ``peer`` section and of ``memory.tracking_rss_mb``: a worker process.

``python -m colorglove.pipeline.bench.peer_track --artifacts DIR --core N`` loads the tracker of DIR
(IK and smoothing on, as the timing section runs it), pins itself to core N and speaks the same
one-JSON-object-per-line protocol as ``mediapipe_runner.py`` beside it, so that both trackers are
timed, measured and compared by the same code:

- ``{"cmd": "clip", "video": PATH}``: track the clip from a reset tracker; answers
  ``{"frames": [{"ms", "found", "keypoints_mm"}, ...], "rss_mb", "hwm_mb"}`` (``ms`` includes
  decode; ``keypoints_mm``: (21, 3) camera frame, mm, null when no hand was reported).
- ``{"cmd": "loop", "videos": [PATH, ...], "frames": N}``: track N frames, the clips one after the
  other, replayed as often as needed (the tracker reset at each clip); answers ``{"frames", "rss_mb", "hwm_mb"}``.
- ``{"cmd": "quit"}``.

A process of its own, so that its resident memory (VmRSS, VmHWM of /proc/self/status) is the
tracker's alone and not the bench's, which holds databases and renderers of other sections.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

PROTOCOL_VERSION = 1


def status_mb(key: str) -> float | None:
    """A memory line of /proc/self/status (VmRSS, VmHWM) in MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    return None


def _frames(video: str):
    import cv2

    from colorglove.runtime.errors import InputError

    cap = cv2.VideoCapture(video)
    if not cap.isOpened():
        raise InputError(f"cannot open {video}")
    try:
        while True:
            t0 = time.perf_counter()
            ok, frame = cap.read()
            if not ok:
                return
            yield t0, frame
    finally:
        cap.release()


def run_clip(tracker, video: str) -> dict:
    tracker.reset()
    rows = []
    for t0, frame in _frames(video):
        r = tracker.process(frame)
        ms = (time.perf_counter() - t0) * 1e3
        ok = r.found and r.keypoints_mm is not None and bool(np.isfinite(r.keypoints_mm).all())
        kp = r.keypoints_mm.tolist() if ok else None  # JSON has no NaN: a non-finite answer is no answer
        rows.append({"ms": ms, "found": kp is not None, "keypoints_mm": kp})
    return {"frames": rows, "rss_mb": status_mb("VmRSS"), "hwm_mb": status_mb("VmHWM"),
            "rss_anon_mb": status_mb("RssAnon"), "rss_file_mb": status_mb("RssFile")}


def run_loop(tracker, videos: list[str], n: int) -> dict:
    from colorglove.runtime.errors import InputError

    done = 0
    while done < n:
        before = done
        for video in videos:
            tracker.reset()
            for _, frame in _frames(video):
                tracker.process(frame)
                done += 1
                if done >= n:
                    break
            if done >= n:
                break
        if done == before:
            raise InputError(f"{videos} have no frames")
    return {"frames": done, "rss_mb": status_mb("VmRSS"), "hwm_mb": status_mb("VmHWM"),
            "rss_anon_mb": status_mb("RssAnon"), "rss_file_mb": status_mb("RssFile")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--artifacts", required=True, help="the built artifacts folder to track with")
    ap.add_argument("--core", type=int, default=None, help="pin this process (and its threads) to this core")
    ap.add_argument("--keep-compiler-pages", action="store_true",
                    help="keep LLVM's code pages resident after loading (the tracker gives them back by default)")
    args = ap.parse_args(argv)
    if args.core is not None:
        os.sched_setaffinity(0, {args.core})
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # progress or warnings printed by libraries must not break the protocol

    def say(obj: dict) -> None:
        proto.write(json.dumps(obj, allow_nan=False) + "\n")
        proto.flush()

    try:
        from colorglove.runtime.tracker import Tracker

        tracker = Tracker.from_artifacts(args.artifacts, keep_compiler_pages=args.keep_compiler_pages).with_options(
            ik=True, smooth=True)
    except Exception as exc:  # the bench records why colorglove could not start
        say({"ready": False, "reason": f"{type(exc).__name__}: {exc}"})
        return 3
    say({"ready": True, "protocol": PROTOCOL_VERSION, "rss_mb": status_mb("VmRSS")})
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        try:
            if req["cmd"] == "quit":
                return 0
            if req["cmd"] == "clip":
                say(run_clip(tracker, req["video"]))
            elif req["cmd"] == "loop":
                say(run_loop(tracker, list(req["videos"]), int(req["frames"])))
            else:
                say({"error": f"unknown command {req['cmd']!r}"})
        except Exception as exc:  # reported to the bench, which records it
            say({"error": f"{type(exc).__name__}: {exc}"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
