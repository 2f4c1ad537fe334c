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

The window (``display=True``) is measured in child processes, one per entry, on an ``Xvfb`` this
module starts for each (Debian's ``xvfb``; skipped, saying why, without it).  The OpenCV entries run
with the GUI build of OpenCV that ``make setup`` puts beside the environment ($VENV/gui-cv2, or
$COLORGLOVE_GUI_CV2) first on their ``PYTHONPATH`` (the environment's own is headless); the SDL
entries need pygame (the ``gui`` extra).  ``show_display`` is OpenCV's ``imshow`` + ``waitKey(1)``
of a drawn picture, back to back in one thread; ``show_inline_30fps`` what ``--show`` cost before
the window had its thread: drawing and showing each frame in the tracking thread (OpenCV), a frame
every 1/30 s (caches go cold between frames, as they do when tracking).  ``show_window_<N>fps`` is
``LiveWindow`` (its own thread) with the default backend (``backend``: SDL when pygame is there) fed
by a loop handing it a frame N times a second, ``show_window_opencv_<N>fps`` the same on OpenCV's
window: ``median_ms`` / ``thread_cpu_ms`` what the tracking thread spends in ``show()``,
``window_cpu_ms`` the window thread, split into ``draw_cpu_ms`` (``draw_live``, with the BGR to
BGRX conversion on SDL), ``present_cpu_ms`` (``imshow``; SDL's flip), ``events_cpu_ms`` (``waitKey``
with Qt's painting; SDL's event queue) and the rest (the thread's loop); ``cpu_ms`` the window and
tracking threads together: all that ``--show`` adds per tracked frame; ``process_cpu_ms`` every
thread of the process, the feeding loop's own ``loop_cpu_ms`` (measured alone first) included, and
``added_cpu_ms`` the difference (what ``--show`` adds, every thread: the figure to read);
``other_cpu_ms`` the part of it in neither the window nor the tracking thread (libraries' own threads:
OpenCV's pool worker, busy-waiting after each parallel call, was 0.5-0.9 ms of it before the window
stopped using ``cvtColor``; about 0 now on SDL, noise can make it a little negative); ``xvfb_cpu_ms`` the X server's share (another process, on the
same cores); ``shown`` the pictures drawn and shown, ``display_fps`` their rate.

    python -m colorglove.apps.sdk.live_bench            # every entry, the window under its own Xvfb
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

#: Frames measured per output (after ``WARM_UP`` unmeasured ones).
N_FRAMES = 300
WARM_UP = 20
#: Rates (frames per second) at which the window is fed: a camera's, and a tracker on a video.
WINDOW_PACES = (30.0, 100.0)
#: Longest the window's child process may take, s.
DISPLAY_TIMEOUT_S = 300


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
    BGR picture drawn on (default: mid grey).  ``display``: also measure the window
    (``display_costs``: under Xvfb with the GUI OpenCV; entries that say why not when it cannot)."""
    from colorglove.apps.sdk import stream as st
    from colorglove.apps.sdk.vmc import VmcSender
    from colorglove.runtime.draw import draw_live
    from colorglove.runtime.hand import default_skeleton

    results = _results(n_frames + WARM_UP)
    frame = np.full((480, 640, 3), 110, np.uint8) if frame is None else frame
    report: dict = {}

    report["show_draw"] = _stats(_timed(lambda r: draw_live(frame, r, fps=30.0, latency_ms=40.0, confidence=0.7),
                                        results))
    report.update(display_costs(n_frames, frame=frame) if display else {"show_display": {"skipped": "not asked"}})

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


def gui_cv2_folder() -> Path | None:
    """The folder holding a GUI build of cv2 beside the environment (``make setup``:
    ``pip install --target $VENV/gui-cv2``; or $COLORGLOVE_GUI_CV2), or None."""
    folder = Path(os.environ.get("COLORGLOVE_GUI_CV2") or Path(sys.prefix) / "gui-cv2")
    return folder if (folder / "cv2").is_dir() else None


def _process_cpu_s(pid: int | None) -> float | None:
    """CPU seconds (user + system) another process has used so far (Linux /proc), or None."""
    if pid is None:
        return None
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _per_frame_ms(before: float | None, after: float | None, n: int) -> float | None:
    return None if before is None or after is None else round((after - before) * 1e3 / n, 4)


def _feed(results: list, fps: float, show) -> tuple[list[float], float, float, float]:
    """Call ``show(r)`` for each of ``results`` at ``fps``, sleeping between calls (where a tracker would
    work): (wall ms of each call after the warm-up, this thread's CPU s in them, the process's CPU s and
    the wall s from the warm-up on)."""
    period, ms, in_show = 1.0 / fps, [], 0.0
    start = time.perf_counter()
    process0 = wall0 = 0.0
    for i, r in enumerate(results):
        delay = start + i * period - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        if i == WARM_UP:
            process0, wall0 = time.process_time(), time.perf_counter()
        c0, t0 = time.thread_time(), time.perf_counter()
        show(r)
        if i >= WARM_UP:
            ms.append((time.perf_counter() - t0) * 1e3)
            in_show += time.thread_time() - c0
    return ms, in_show, time.process_time() - process0, time.perf_counter() - wall0


def _timed_method(obj, name: str, totals: dict, key: str) -> None:
    """Wrap ``obj.name`` (if it has one) so that the calling thread's CPU s in it add up in ``totals[key]``."""
    method = getattr(obj, name, None)
    if method is None:
        return

    def timed(*args, **kwargs):
        c0 = time.thread_time()
        try:
            return method(*args, **kwargs)
        finally:
            totals[key] += time.thread_time() - c0

    setattr(obj, name, timed)


def _window_run(results: list, frame: np.ndarray, fps: float, xvfb_pid: int | None) -> dict:
    """``LiveWindow`` fed ``results`` at ``fps`` by this thread: see the module notes for the entry's fields."""
    from colorglove.apps.sdk.show import LiveWindow

    # The feeding loop alone first (a show that does nothing), so its own CPU can be told apart.
    _, _, loop_cpu, _ = _feed(results, fps, lambda r: None)
    window = LiveWindow("colorglove bench")
    parts = {"draw": 0.0, "present": 0.0, "events": 0.0}
    _timed_method(window, "_draw", parts, "draw")
    _timed_method(window._gui, "show", parts, "present")
    _timed_method(window._gui, "wait_key", parts, "events")
    clock = time.pthread_getcpuclockid(window._thread.ident)
    try:
        # The first picture (the compiled drawing loads, the window maps) before anything is counted.
        window.show(frame, results[0])
        deadline = time.monotonic() + 60
        while window.shown < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)
        state = {"calls": 0}

        def show(r):
            if state["calls"] == WARM_UP:  # the first measured frame: where every counter starts
                state.update(shown=window.shown, window=time.clock_gettime(clock), xvfb=_process_cpu_s(xvfb_pid),
                             parts=dict(parts))
            state["calls"] += 1
            window.show(frame, r)

        ms, in_show, process_cpu, wall = _feed(results, fps, show)
        # the last frame's picture is drawn and shown before the counters are read
        time.sleep(2.0 / fps)
        window_cpu, xvfb1 = time.clock_gettime(clock) - state["window"], _process_cpu_s(xvfb_pid)
        shown = window.shown - state["shown"]
        spent = {k: parts[k] - state["parts"][k] for k in parts}
    finally:
        window.close()
    n = len(ms)

    def per_frame(seconds: float) -> float:
        return round(seconds * 1e3 / max(n, 1), 4)

    entry = _stats((ms, in_show * 1e3 / max(n, 1)), fps=fps, backend=window.backend)
    entry.update(window_cpu_ms=per_frame(window_cpu), draw_cpu_ms=per_frame(spent["draw"]),
                 present_cpu_ms=per_frame(spent["present"]), events_cpu_ms=per_frame(spent["events"]),
                 cpu_ms=per_frame(window_cpu + in_show), process_cpu_ms=per_frame(process_cpu),
                 loop_cpu_ms=per_frame(loop_cpu), added_cpu_ms=per_frame(process_cpu - loop_cpu),
                 other_cpu_ms=per_frame(process_cpu - loop_cpu - window_cpu - in_show),
                 xvfb_cpu_ms=_per_frame_ms(state["xvfb"], xvfb1, n), shown=shown,
                 display_fps=round(shown / wall, 2) if wall > 0 else None)
    return entry


def measure_display_costs(n_frames: int = N_FRAMES, *, frame: np.ndarray | None = None,
                          xvfb_pid: int | None = None, part: str = "window") -> dict:
    """The window's entries (module notes), in this process: it needs OpenCV with a GUI and a display.
    ``part``: "sync" (``show_display``, OpenCV's window in the calling thread) or a rate in frames per
    second as text ("30": ``show_window_30fps``, the backend ``show.window_backend`` picks; the caller
    sets $COLORGLOVE_WINDOW for the ``show_window_opencv_*`` entries).  One part per process: OpenCV's Qt backend
    belongs to the thread that first opened a window (``LiveWindow``: one per process).
    ``xvfb_pid``: the X server, whose CPU time is then reported too."""
    results = _results(n_frames + WARM_UP)
    frame = np.full((480, 640, 3), 110, np.uint8) if frame is None else frame
    if part != "sync":
        return {_entry_name(part): _window_run(results, frame, float(part.rsplit(":", 1)[-1]), xvfb_pid)}
    import cv2

    from colorglove.apps.sdk.show import OpenCvGui
    from colorglove.runtime.draw import draw_live

    gui = OpenCvGui()
    gui.open("colorglove bench")
    pictures = [draw_live(frame, r) for r in results]  # (compiles the drawing, too)

    def show(p):
        cv2.imshow("colorglove bench", p)
        cv2.waitKey(1)

    xvfb0 = _process_cpu_s(xvfb_pid)
    timed = _timed(show, pictures)
    report = {"show_display": _stats(timed, xvfb_cpu_ms=_per_frame_ms(xvfb0, _process_cpu_s(xvfb_pid), len(pictures)))}

    # What --show cost before it had its own thread, at a camera's pace: the tracking thread drew each
    # frame and showed it (imshow + waitKey(1)) before tracking the next.
    def inline(r):
        show(draw_live(frame, r, fps=30.0, latency_ms=40.0, confidence=0.7))

    fps = WINDOW_PACES[0]
    start, ms, cpu = time.perf_counter(), [], 0.0
    for i, r in enumerate(results):
        delay = start + i / fps - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        if i == WARM_UP:
            xvfb0 = _process_cpu_s(xvfb_pid)
        c0, t0 = time.thread_time(), time.perf_counter()
        inline(r)
        if i >= WARM_UP:
            ms.append((time.perf_counter() - t0) * 1e3)
            cpu += time.thread_time() - c0
    n = len(ms)
    report[f"show_inline_{fps:g}fps"] = _stats((ms, cpu * 1e3 / n), fps=fps, cpu_ms=round(cpu * 1e3 / n, 4),
                                               xvfb_cpu_ms=_per_frame_ms(xvfb0, _process_cpu_s(xvfb_pid), n))
    gui.close("colorglove bench")
    return report


def _start_xvfb() -> tuple[subprocess.Popen, str]:
    """Xvfb on a free display number (``-displayfd``), TCP off: (process, ":N")."""
    r, w = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                            pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if not number:
        proc.kill()
        proc.wait(10)
        raise RuntimeError("Xvfb did not report a display")
    return proc, f":{number}"


def display_costs(n_frames: int = N_FRAMES, *, frame: np.ndarray | None = None) -> dict:
    """The window's entries, each measured in a child process on an Xvfb of its own (module notes):
    OpenCV's with the GUI OpenCV, the default backend's (SDL) with the environment's own; an entry
    says ``{"skipped": why}`` when it cannot run here (``{"show_display": ...}`` alone without Xvfb)."""
    from colorglove.apps.sdk import window_sdl

    if shutil.which("Xvfb") is None:
        return {"show_display": {"skipped": "no Xvfb (Debian's xvfb: make system-deps)"}}
    folder = gui_cv2_folder()
    no_cv2 = "no GUI OpenCV beside the environment ($VENV/gui-cv2: make setup)"
    report: dict = {}
    for part in ("sync", *(f"{fps:g}" for fps in WINDOW_PACES), *(f"opencv:{fps:g}" for fps in WINDOW_PACES)):
        opencv = part == "sync" or part.startswith("opencv:") or \
            os.environ.get("COLORGLOVE_WINDOW", "").strip().lower() == "opencv" or not window_sdl.available()
        if opencv and folder is None:
            report[_entry_name(part)] = {"skipped": no_cv2}
            continue
        report.update(_display_child(part, n_frames, folder if opencv else None, frame))
    return report


def _entry_name(part: str) -> str:
    if part == "sync":
        return "show_display"
    backend, _, fps = part.rpartition(":")
    return f"show_window_{backend + '_' if backend else ''}{float(fps):g}fps"


def _display_child(part: str, n_frames: int, folder: Path | None, frame: np.ndarray | None) -> dict:
    """``measure_display_costs(part=part)`` in a child process with ``folder``'s cv2 (if given) first on
    its path, on an Xvfb started for it; "opencv:N" parts ask for OpenCV's window."""
    args = [sys.executable, "-m", "colorglove.apps.sdk.live_bench", "--display-only", part, "--frames", str(n_frames)]
    tmp = None
    xvfb, display = _start_xvfb()
    try:
        if frame is not None:
            import tempfile

            with tempfile.NamedTemporaryFile(suffix=".npy", delete=False) as f:
                np.save(f, frame)
            tmp = f.name
            args += ["--frame", tmp]
        path = ([str(folder)] if folder is not None else []) + [os.environ.get("PYTHONPATH", "")]
        env = {**os.environ, "DISPLAY": display, "COLORGLOVE_XVFB_PID": str(xvfb.pid),
               "PYTHONPATH": os.pathsep.join(path).rstrip(os.pathsep)}
        env.pop("WAYLAND_DISPLAY", None)
        if part.startswith("opencv:"):
            env["COLORGLOVE_WINDOW"] = "opencv"
        run = subprocess.run(args, env=env, capture_output=True, text=True, timeout=DISPLAY_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return {_entry_name(part): {"skipped": f"the window's measurement took over {DISPLAY_TIMEOUT_S} s"}}
    finally:
        xvfb.terminate()
        xvfb.wait(10)
        if tmp is not None:
            os.unlink(tmp)
    if run.returncode != 0:
        last = (run.stderr.strip().splitlines() or ["no message"])[-1]
        return {_entry_name(part): {"skipped": f"the window's measurement failed (exit {run.returncode}): {last}"}}
    return json.loads(run.stdout)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="Per-frame cost of each live output (JSON on stdout).")
    parser.add_argument("--frames", type=int, default=N_FRAMES)
    parser.add_argument("--display-only", metavar="sync|FPS|opencv:FPS",
                        help="only this window entry, in this process (needs a GUI OpenCV and a display)")
    parser.add_argument("--frame", help="a .npy (480, 640, 3) uint8 BGR picture to draw on")
    a = parser.parse_args()
    picture = np.load(a.frame) if a.frame else None
    if a.display_only:
        pid = os.environ.get("COLORGLOVE_XVFB_PID")
        out = measure_display_costs(a.frames, frame=picture, xvfb_pid=int(pid) if pid else None, part=a.display_only)
    else:
        out = measure_live_costs(a.frames, frame=picture)
    print(json.dumps(out, indent=2))
