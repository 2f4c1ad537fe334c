"""The live outputs for real: the browser viewer in a headless Chromium and the ``--show`` window
under Xvfb, each while ``colorglove`` tracks a synthetic clip, checked pixel by pixel against the
tracked keypoints; the screenshots are what docs/images/ shows.

The viewer test needs Debian's ``chromium``; the window test ``Xvfb`` and ``xdotool``, and runs once
per window backend: SDL (pygame, the ``gui`` extra, beside the environment's headless OpenCV) and
OpenCV's own, with a GUI build of OpenCV kept out of the environment (the headless one is the
runtime's): the folder that ``make setup`` installs ``opencv-python`` into with ``pip --target``
($VENV/gui-cv2, or $COLORGLOVE_GUI_CV2), put first on the window process's PYTHONPATH.  Each is
skipped without what it needs.
Chromium is driven over the DevTools protocol (a WebSocket); nothing but 127.0.0.1 is contacted.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

#: MediaPipe's finger colours, RGB (thumb .. little), as the window and the viewer draw them.
FINGER_RGB = ((255, 229, 180), (128, 64, 128), (255, 204, 0), (48, 255, 48), (21, 101, 192))
#: Each finger's three connections (keypoint pairs), thumb .. little.
FINGER_CONNECTIONS = [[(b + i, b + i + 1) for i in range(3)] for b in (1, 5, 9, 13, 17)]
#: Largest per-channel difference (0-255) that still counts as a finger's colour (antialiasing).
COLOUR_TOLERANCE = 40


def colored_bones(image_rgb: np.ndarray, points: np.ndarray, *, search_px: int = 2) -> list[bool]:
    """For each of the 15 finger connections, whether a pixel within ``search_px`` of the midpoint
    of its two projected keypoints ``points`` (21, 2) has that finger's colour."""
    h, w = image_rgb.shape[:2]
    out = []
    for f, conns in enumerate(FINGER_CONNECTIONS):
        want = np.array(FINGER_RGB[f], dtype=np.int16)
        for a, b in conns:
            x, y = np.round((points[a] + points[b]) / 2).astype(int)
            x0, x1, y0, y1 = max(x - search_px, 0), min(x + search_px + 1, w), max(y - search_px, 0), min(y + search_px + 1, h)
            patch = image_rgb[y0:y1, x0:x1].astype(np.int16).reshape(-1, 3)
            out.append(bool(len(patch)) and bool(np.any(np.abs(patch - want).max(axis=1) <= COLOUR_TOLERANCE)))
    return out


def clip_of(artifacts: Path) -> Path:
    """The synthetic clip (a plain-background medley) the build renders for the colour table."""
    clip = artifacts / "training" / "medley-plain" / "video.avi"
    if not clip.exists():
        raise FileNotFoundError(f"no synthetic clip at {clip}: the artifacts build renders one")
    return clip


class Cli:
    """``python -m colorglove ARGS`` in the background; stderr collected line by line."""

    def __init__(self, args: list[str], env: dict | None = None):
        self.lines: list[str] = []
        self.proc = subprocess.Popen([sys.executable, "-m", "colorglove", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, needle: str, timeout_s: float = 120.0) -> str:
        """The first stderr line containing ``needle`` (AssertionError if the process ends first)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if needle in line:
                    return line
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.1)
        raise AssertionError(f"no {needle!r} from colorglove (exit {self.proc.poll()}): {self.lines[-20:]}")

    def stop(self) -> int | None:
        """Terminate if still running (SIGTERM, then SIGKILL); returns the exit code."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._reader.join(5)
        return self.proc.returncode


class DevTools:
    """A minimal Chrome DevTools protocol client over the page target's WebSocket."""

    def __init__(self, ws_url: str):
        from websockets.sync.client import connect

        self._connection = connect(ws_url, max_size=None, open_timeout=30)
        self.ws = self._connection.__enter__()  # the context-manager protocol, without a with block
        self._id = 0

    def call(self, method: str, timeout_s: float = 30.0, **params) -> dict:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while True:
            msg = json.loads(self.ws.recv(timeout=max(deadline - time.monotonic(), 0.01)))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def evaluate(self, expression: str, **kw):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True, **kw)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def close(self) -> None:
        self._connection.__exit__(None, None, None)


#: Chromium flags: headless, no GPU, nothing that reaches for the network on its own.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-extensions", "--disable-default-apps", "--remote-debugging-address=127.0.0.1",
                  "--remote-debugging-port=0"]


def start_chromium(binary: str, profile: Path, size: tuple[int, int]) -> tuple[subprocess.Popen, str]:
    """Launch headless Chromium on about:blank with a fresh profile; returns (process, page WS URL)."""
    import urllib.request

    proc = subprocess.Popen([binary, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                             f"--window-size={size[0]},{size[1]}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port_file = profile / "DevToolsActivePort"
    deadline = time.monotonic() + 60
    while not (port_file.exists() and port_file.read_text().strip()):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"chromium did not start (exit {proc.poll()})")
        time.sleep(0.1)
    port = int(port_file.read_text().split()[0])
    while True:
        pages = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10).read())
        pages = [p for p in pages if p.get("type") == "page"]
        if pages:
            return proc, pages[0]["webSocketDebuggerUrl"]
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError("chromium has no page target")
        time.sleep(0.1)




CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

#: The viewer's DEFAULT_VIEW (apps/sdk/viewer/viewer.js), repeated here to project independently.
VIEW = {"yaw": 0.6, "pitch": -0.35, "distance": 600.0, "focal": 1.8}
SIZE = (800, 600)


def project(kp: np.ndarray, view: dict, width: int, height: int) -> np.ndarray:
    """The viewer's projection (its header comment) of (21, 3) camera-frame mm: (21, 2) page pixels."""
    p = kp - kp.mean(axis=0)
    cy, sy = np.cos(view["yaw"]), np.sin(view["yaw"])
    cp, sp = np.cos(view["pitch"]), np.sin(view["pitch"])
    x1 = cy * p[:, 0] + sy * p[:, 2]
    z1 = -sy * p[:, 0] + cy * p[:, 2]
    y2 = cp * p[:, 1] - sp * z1
    z2 = sp * p[:, 1] + cp * z1
    f = view["focal"] * min(width, height)
    d = z2 + view["distance"]
    return np.stack([width / 2 + f * x1 / d, height / 2 + f * y2 / d], axis=1)


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (make system-deps)")
def test_viewer_draws_the_streamed_hand_where_the_projection_puts_it(tiny_artifacts, tmp_path):
    from websockets.sync.client import connect

    stream = Cli(["stream", str(clip_of(tiny_artifacts)), "-a", str(tiny_artifacts), "--websocket", "0", "--serve",
                  "--loop", "--single", "--max-frames", "5000", "--fingerspell"])
    chromium = devtools = None
    received: dict[int, dict] = {}
    stop = threading.Event()
    try:
        line = stream.wait_line("viewer at ")
        url = line.split("viewer at ", 1)[1].strip()
        port = int(url.rstrip("/").rsplit(":", 1)[1])

        def listen():  # a second client: the keypoints of every frame, by index
            with connect(f"ws://127.0.0.1:{port}/stream") as ws:
                while not stop.is_set():
                    try:
                        msg = json.loads(ws.recv(timeout=0.5))
                    except TimeoutError:
                        continue
                    if msg.get("type") == "frame":
                        received[msg["index"]] = msg

        listener = threading.Thread(target=listen, daemon=True)
        listener.start()
        chromium, page = start_chromium(CHROMIUM, tmp_path / "profile", SIZE)
        devtools = DevTools(page)
        devtools.call("Page.enable")
        devtools.call("Page.navigate", url=url)
        deadline = time.monotonic() + 90
        state = None
        while time.monotonic() < deadline:
            frames = devtools.evaluate("window.colorgloveViewer ? colorgloveViewer.frames : 0")
            if frames >= 10:
                # freeze on a frame with a hand, then let one animation frame draw it
                state = devtools.evaluate(
                    "colorgloveViewer.paused = true;"
                    "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r({"
                    "index: colorgloveViewer.lastIndex, found: colorgloveViewer.lastFound,"
                    "view: colorgloveViewer.view, connected: colorgloveViewer.connected,"
                    "w: document.getElementById('view').width, h: document.getElementById('view').height}))))")
                if state["found"] and state["index"] in received:
                    break
                devtools.evaluate("colorgloveViewer.paused = false")
            time.sleep(0.2)
        assert state is not None and state["found"], f"the viewer drew no hand: {state}"
        assert state["connected"] and state["view"] == VIEW
        png = devtools.call("Page.captureScreenshot", format="png")["data"]
        # The finger-spelling text as the page draws it (the tiny library rarely registers a letter,
        # so set one on the paused page and redraw).
        devtools.evaluate("colorgloveViewer.spelling = {letter: 'W', text: 'HELLO W'}; draw(); true")
        png_spelled = devtools.call("Page.captureScreenshot", format="png")["data"]
    finally:
        stop.set()
        if devtools is not None:
            devtools.close()
        if chromium is not None:
            chromium.kill()
            chromium.wait(10)
        stream.stop()
    import base64

    shot = cv2.imdecode(np.frombuffer(base64.b64decode(png), np.uint8), cv2.IMREAD_COLOR)
    spelled = cv2.imdecode(np.frombuffer(base64.b64decode(png_spelled), np.uint8), cv2.IMREAD_COLOR)
    cv2.imwrite(str(tmp_path / "viewer-spelled.png"), spelled)
    # the stream carried the finger-spelling fields; the page drew the letter (top left) and the text
    # (above the help line, bottom left) and nothing else changed
    msg = received[state["index"]]
    assert "letter" in msg and isinstance(msg["text"], str)
    changed = np.any(shot != spelled, axis=2)
    ys, xs = np.nonzero(changed)
    assert len(ys) > 200
    top, bottom = ys < 100, ys > state["h"] - 80
    assert np.all(top | bottom) and top.any() and bottom.any() and xs.max() < 400
    cv2.imwrite(str(tmp_path / "viewer.png"), shot)
    rgb = shot[:, :, ::-1]
    assert shot.shape[:2] == (state["h"], state["w"])
    kp = np.array(received[state["index"]]["keypoints_mm"])
    pts = project(kp, VIEW, state["w"], state["h"])
    hits = colored_bones(rgb, pts)
    # painter's order may hide a bone or two behind others; most must show their finger's colour
    assert sum(hits) >= 12, f"finger-coloured bones at the projected midpoints: {hits}"
    # and nowhere far from the hand: a point 150 px beyond the hand's box is background, not hand
    far = np.array([min(pts[:, 0].max() + 150, state["w"] - 5), pts[:, 1].mean()]).round().astype(int)
    assert colored_bones(rgb, np.tile(far, (21, 1)), search_px=3) == [False] * 15


# ---------------------------------------------------------------------------
# The --show window under Xvfb
# ---------------------------------------------------------------------------


def gui_cv2_folder() -> Path | None:
    """The folder holding a GUI build of cv2 (``pip install --target``), or None."""
    folder = Path(os.environ.get("COLORGLOVE_GUI_CV2") or Path(sys.prefix) / "gui-cv2")
    return folder if (folder / "cv2").is_dir() else None


def start_xvfb(size: tuple[int, int]) -> tuple[subprocess.Popen, str]:
    """Xvfb on a free display number (``-displayfd``), TCP off; returns (process, ":N")."""
    r, w = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", f"{size[0]}x{size[1]}x24",
                             "-nolisten", "tcp"], pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if not number:
        proc.kill()
        raise AssertionError("Xvfb did not report a display")
    return proc, f":{number}"


def _has_pygame() -> bool:
    from colorglove.apps.sdk import window_sdl

    return window_sdl.available()


def press_q_until_it_quits(run: Cli, search: list[str], xenv: dict, attempts: int = 5) -> int:
    """Focus the viewable window and press q, again if the run goes on (a press can be lost under load),
    until it ends: its exit code (AssertionError if it never does).

    The key goes by XTEST to the focused window (``xdotool key q``), not to the window by id (``xdotool
    search ... key q``): the press closes the window, and xdotool sends a key's release to a window by id
    with XSendEvent when that window no longer has the focus, which then fails with BadWindow on a
    window already destroyed (under load xdotool is late with the release: the test's old flake)."""
    for _ in range(attempts):
        if run.proc.poll() is not None:
            return run.proc.returncode
        try:
            focus = subprocess.run(["xdotool", "search", "--sync", "--onlyvisible", *search, "windowfocus",
                                    "--sync"], env=xenv, timeout=30, capture_output=True, text=True)
        except subprocess.TimeoutExpired:  # no viewable window (it closed, or the display is very slow)
            continue
        if focus.returncode == 0:
            subprocess.run(["xdotool", "key", "q"], env=xenv, timeout=30, capture_output=True, check=True)
        try:
            return run.proc.wait(15)
        except subprocess.TimeoutExpired:
            continue
    raise AssertionError(f"q did not stop colorglove after {attempts} presses: {run.lines[-10:]}")


@pytest.mark.skipif(shutil.which("Xvfb") is None or shutil.which("xdotool") is None,
                    reason="needs Debian's xvfb and xdotool (make system-deps)")
@pytest.mark.parametrize("backend", [
    pytest.param("sdl", marks=pytest.mark.skipif(not _has_pygame(), reason="needs pygame (the gui extra)")),
    pytest.param("opencv", marks=pytest.mark.skipif(gui_cv2_folder() is None,
                                                    reason="needs a GUI OpenCV in $VENV/gui-cv2 (make setup)")),
])
def test_show_window_draws_the_tracked_skeleton_and_quits_on_q(tiny_artifacts, tmp_path, backend):
    """Both window backends: SDL with the environment's headless OpenCV (no GUI OpenCV needed), and
    OpenCV's own window with the GUI build first on the path."""
    from PIL import ImageGrab

    from colorglove.runtime.output import read_jsonl
    from colorglove.runtime.tracker import Tracker

    # A still hand: one found frame of the synthetic clip, repeated, so every result is the same pose.
    from colorglove.runtime.video import read_video

    frames = read_video(clip_of(tiny_artifacts))
    tracker = Tracker.from_artifacts(tiny_artifacts)
    still = next(f for f in frames if tracker.process(f).found)
    folder = tmp_path / "still"
    folder.mkdir()
    cv2.imwrite(str(folder / "000000.png"), still)
    n_frames = 900
    for i in range(1, n_frames):
        (folder / f"{i:06d}.png").symlink_to(folder / "000000.png")
    xvfb, display = start_xvfb((1024, 768))
    out = tmp_path / "track.jsonl"
    path = ([str(gui_cv2_folder())] if backend == "opencv" else []) + [os.environ.get("PYTHONPATH", "")]
    env = {"DISPLAY": display, "COLORGLOVE_WINDOW": backend, "PYTHONPATH": os.pathsep.join(path).rstrip(os.pathsep)}
    run = Cli(["track", str(folder), "-a", str(tiny_artifacts), "-o", str(out), "--show", "--pipelined"], env=env)
    xenv = {**os.environ, "DISPLAY": display}
    # xdotool cannot read the UTF-8 title SDL sets, but the window class colorglove's SDL window has.
    search = ["--class", "colorglove"] if backend == "sdl" else ["--name", "colorglove track"]
    try:
        deadline = time.monotonic() + 120
        shot = None
        while time.monotonic() < deadline and run.proc.poll() is None:
            time.sleep(0.5)
            # track streams into a temporary file beside --out and renames it at the end
            streaming = sorted(tmp_path.glob("track.partial-*.jsonl"))
            if streaming and streaming[0].read_text().count("\n") >= 21:  # header + 20 frames
                # The window shows its first picture once its drawing is compiled (or loaded): wait for it,
                # mapped and viewable (--onlyvisible).
                geometry = subprocess.run(["xdotool", "search", "--onlyvisible", *search, "getwindowgeometry",
                                           "--shell"], env=xenv, timeout=30, capture_output=True, text=True)
                if geometry.returncode == 0:
                    time.sleep(1.0)  # a few pictures shown
                    shot = np.asarray(ImageGrab.grab(xdisplay=display))  # RGB
                    geometry = geometry.stdout
                    break
        assert shot is not None, f"no window frames (exit {run.proc.poll()}): {run.lines[-10:]}"
        code = press_q_until_it_quits(run, search, xenv)
    finally:
        run.stop()
        xvfb.terminate()
        xvfb.wait(10)
    assert code == 0, run.lines[-10:]
    _, records = read_jsonl(out)
    assert len(records) < n_frames, "q did not stop the run before the end of the source"
    found = [r for r in records if r["found"]]
    assert found
    cv2.imwrite(str(tmp_path / "screen.png"), shot[:, :, ::-1])
    geo = dict(line.split("=", 1) for line in geometry.split())
    x0, y0 = int(geo["X"]), int(geo["Y"])
    # The window is the frame, 1:1 (no toolbar): its size is the frame's.
    assert (int(geo["WIDTH"]), int(geo["HEIGHT"])) == (still.shape[1], still.shape[0])
    window = shot[y0:y0 + still.shape[0], x0:x0 + still.shape[1]]
    cv2.imwrite(str(tmp_path / "window.png"), window[:, :, ::-1])
    pts = np.array(found[-1]["keypoints_px"])
    hits = colored_bones(window, pts, search_px=3)
    assert sum(hits) >= 12, f"finger-coloured bones at the tracked midpoints: {hits}"
    # the side-view inset (bottom right) holds the skeleton too
    inset = window[-164:-4, -164:-4].astype(np.int16).reshape(-1, 3)
    for rgb in FINGER_RGB:
        assert np.any(np.abs(inset - np.array(rgb)).max(axis=1) <= COLOUR_TOLERANCE), rgb


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Debian's xvfb (make system-deps)")
@pytest.mark.skipif(gui_cv2_folder() is None, reason="needs a GUI OpenCV in $VENV/gui-cv2 (make setup)")
def test_live_bench_measures_the_window_under_its_own_xvfb():
    from colorglove.apps.sdk.live_bench import display_costs

    r = display_costs(n_frames=5)
    windows = ("show_window_30fps", "show_window_100fps", "show_window_opencv_30fps", "show_window_opencv_100fps")
    assert set(r) == {"show_display", "show_inline_30fps", *windows}, r
    for key, entry in r.items():
        assert entry["frames"] == 5 and entry["median_ms"] > 0 and entry["thread_cpu_ms"] > 0, (key, entry)
        assert entry["xvfb_cpu_ms"] is not None, key  # the X server it started, measured too
    for key in windows:
        # the window thread drew and showed pictures; the process figure includes it
        e = r[key]
        assert e["shown"] >= 1 and e["cpu_ms"] >= e["window_cpu_ms"] > 0, e
        assert e["window_cpu_ms"] >= e["draw_cpu_ms"] > 0 and e["present_cpu_ms"] > 0, e
        assert e["display_fps"] > 0 and e["added_cpu_ms"] == pytest.approx(e["process_cpu_ms"] - e["loop_cpu_ms"],
                                                                         abs=1e-3), e
        assert e["other_cpu_ms"] == pytest.approx(e["added_cpu_ms"] - e["cpu_ms"], abs=1e-3), e
    assert r["show_window_opencv_30fps"]["backend"] == "opencv"
    assert r["show_window_30fps"]["backend"] == ("sdl" if _has_pygame() else "opencv")


def test_live_bench_says_why_the_window_is_not_measured(monkeypatch, tmp_path):
    from colorglove.apps.sdk import live_bench, window_sdl

    if shutil.which("Xvfb") is None:
        assert live_bench.display_costs(5) == {"show_display": {"skipped": "no Xvfb (Debian's xvfb: make system-deps)"}}
        return
    monkeypatch.setenv("COLORGLOVE_GUI_CV2", str(tmp_path))  # no cv2 there
    monkeypatch.setattr(window_sdl, "available", lambda: False)  # and no pygame
    why = {"skipped": "no GUI OpenCV beside the environment ($VENV/gui-cv2: make setup)"}
    assert live_bench.display_costs(5) == {key: why for key in (
        "show_display", "show_window_30fps", "show_window_100fps", "show_window_opencv_30fps",
        "show_window_opencv_100fps")}
