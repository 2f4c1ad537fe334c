"""What the live outputs add to each tracked frame: ``--show`` (drawing, and showing when OpenCV has a
GUI and there is a display), the VMC stream and the WebSocket stream.  For the bench report:

    from colorglove.apps.sdk.live_bench import measure_live_costs
    costs = measure_live_costs()          # {"show_draw": {...}, "vmc": {...}, "websocket": {...}, ...}

Each entry holds the median and 95th percentile wall time and the mean CPU time of the tracking
loop's thread (``thread_cpu_ms``), milliseconds per frame, of the work done in that thread (what
delays the next frame), over ``n_frames`` found frames of seeded random
hand poses drawn on a 640x480 frame; the WebSocket entry also gives ``cpu_ms``, the process CPU time
per frame of every thread (the server's event loop sending to one connected client, and that client
reading, included), which on a single core is the cost that counts.  One thread's timings: run it
with the thread-count variables at 1, as the bench does.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np

#: Frames measured per output (after ``WARM_UP`` unmeasured ones).
N_FRAMES = 300
WARM_UP = 20


def _results(n: int, seed: int = 0) -> list:
    from colorglove.runtime.camera import Camera
    from colorglove.runtime.hand import LOWER_LIMITS, UPPER_LIMITS, default_skeleton, forward_kinematics
    from colorglove.runtime.normalize import Crop
    from colorglove.runtime.tracker import TrackResult

    rng = np.random.default_rng(seed)
    cam, sk = Camera.default(), default_skeleton()
    out = []
    for _ in range(n):
        q = np.zeros(26)
        q[0:3] = rng.uniform([-60, -40, 400], [60, 40, 550])
        q[3:6] = rng.normal(size=3) * 0.5 + [np.pi, 0, 0]
        q[6:] = rng.uniform(LOWER_LIMITS[6:], UPPER_LIMITS[6:])
        kp = forward_kinematics(q, sk)
        px = cam.project(kp)
        out.append(TrackResult(found=True, pose=q, keypoints_mm=kp, keypoints_px=px,
                               crop=Crop(cx=float(px[:, 0].mean()), cy=float(px[:, 1].mean()), half_size=110.0),
                               timings_ms={"normalize": 10.0, "search": 5.0, "ik": 5.0, "total": 20.0}))
    return out


def _stats(timed: tuple[list[float], float], **extra) -> dict:
    ms, thread_cpu_ms = timed
    a = np.asarray(ms)
    return {"median_ms": round(float(np.median(a)), 4), "p95_ms": round(float(np.percentile(a, 95)), 4),
            "thread_cpu_ms": round(thread_cpu_ms, 4), "frames": len(a), **extra}


def _timed(fn, items) -> tuple[list[float], float]:
    """(wall milliseconds of each call after the warm-up, mean CPU milliseconds of this thread per
    call): the CPU figure leaves out time the thread waited or was preempted, which on a loaded
    machine inflates the wall figures."""
    ms = []
    cpu0 = 0.0
    for i, item in enumerate(items):
        if i == WARM_UP:
            cpu0 = time.thread_time()
        t0 = time.perf_counter()
        fn(item)
        if i >= WARM_UP:
            ms.append((time.perf_counter() - t0) * 1e3)
    return ms, (time.thread_time() - cpu0) * 1e3 / max(len(ms), 1)


def measure_live_costs(n_frames: int = N_FRAMES, *, frame: np.ndarray | None = None, display: bool = True) -> dict:
    """Per-frame cost of each live output (see the module notes); ``frame``: the (480, 640, 3) uint8
    BGR picture drawn on (default: mid grey).  ``display``: also time ``imshow`` + ``waitKey(1)``
    when a window can open here (else that entry says why not)."""
    from colorglove.apps.sdk import stream as st
    from colorglove.apps.sdk.show import gui_problem
    from colorglove.apps.sdk.vmc import VmcSender
    from colorglove.runtime.draw import draw_live
    from colorglove.runtime.hand import default_skeleton

    results = _results(n_frames + WARM_UP)
    frame = np.full((480, 640, 3), 110, np.uint8) if frame is None else frame
    report: dict = {}

    report["show_draw"] = _stats(_timed(lambda r: draw_live(frame, r, fps=30.0, latency_ms=40.0, confidence=0.7),
                                        results))
    problem = gui_problem() if display else "not asked"
    if problem is None:
        import cv2

        cv2.namedWindow("colorglove bench", cv2.WINDOW_AUTOSIZE | cv2.WINDOW_GUI_NORMAL)
        pictures = [draw_live(frame, r) for r in results]

        def show(p):
            cv2.imshow("colorglove bench", p)
            cv2.waitKey(1)

        report["show_display"] = _stats(_timed(show, pictures))
        cv2.destroyAllWindows()
    else:
        report["show_display"] = {"skipped": problem}

    # VMC: to a local UDP socket that never reads (the kernel drops what overflows, as for a receiver
    # that is not keeping up).
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sender = VmcSender("127.0.0.1", sink.getsockname()[1], default_skeleton())
    try:
        report["vmc"] = _stats(_timed(lambda r: sender.send(r, 0.0), results))
    finally:
        sender.close()
        sink.close()

    # WebSocket: one connected client reading every message in a thread.
    from websockets.sync.client import connect

    with st.WebSocketStream(0) as ws, connect(f"ws://127.0.0.1:{ws.port}{st.STREAM_PATH}") as client:
        got = [0]
        done = threading.Event()

        def read():
            while got[0] < len(results):
                client.recv(timeout=30)
                got[0] += 1
            done.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        ws.wait_for_clients(1)
        cpu0 = time.process_time()
        ms = _timed(lambda r: ws.send(st.frame_record(0, 0.0, r)), results)
        done.wait(60)
        cpu = (time.process_time() - cpu0) * 1e3 / len(results)
        report["websocket"] = _stats(ms, cpu_ms=round(cpu, 4), received=got[0])
    return report


if __name__ == "__main__":
    import json

    print(json.dumps(measure_live_costs(), indent=2))
