"""``colorglove stream``: each tracked frame out as it happens, to VMC receivers, WebSocket clients
and the browser viewer.

    with WebSocketStream(8765, serve_viewer=True) as ws:       # http://127.0.0.1:8765/ is the viewer
        ws.send(frame_record(index, t, result))

Messages on the WebSocket are JSON text in the schema of ``colorglove track``'s JSONL
(``colorglove.runtime.output``, docs/output.md): a client that connects first receives the header
record (``stream_header``), then one frame record per frame (``frame_record``), with ``letter`` (the
letter held now, or null) and ``text`` (spelled so far) when finger spelling is on.
The server runs its asyncio loop in a thread of its own, so the tracking loop only serialises the
record and hands it over (``send`` does not wait for slow clients: each connection has its own
bounded buffer in ``websockets``, and a client that falls behind is dropped by its library, not
waited for).
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections.abc import Callable, Iterator
from importlib import resources
from pathlib import Path
from typing import Any

from colorglove.runtime.errors import ConfigError, InputError

log = logging.getLogger("colorglove")
#: websockets' own log ("server listening on ...", handshake failures of port scanners): warnings only.
_ws_log = logging.getLogger("colorglove.websocket")
_ws_log.setLevel(logging.WARNING)

#: Files of the browser viewer (apps/sdk/viewer/) served with --serve, by URL path.
VIEWER_FILES = {"/": ("index.html", "text/html; charset=utf-8"),
                "/index.html": ("index.html", "text/html; charset=utf-8"),
                "/viewer.js": ("viewer.js", "text/javascript; charset=utf-8")}
#: URL path of the WebSocket (any other path with an Upgrade header is accepted too).
STREAM_PATH = "/stream"


def frame_record(index: int, timestamp_s: float, result, **extra) -> dict:
    """One frame as the JSON object streamed: the schema's frame record, as ``colorglove track`` writes
    it (``colorglove.runtime.output.frame_record``: pose (26,), keypoints_mm (21, 3) camera frame mm,
    keypoints_px (21, 2) OpenCV pixels, null without a hand); extra: ``letter``, ``text``."""
    from colorglove.runtime.output import frame_record as record

    return record(index, timestamp_s, result, **extra)


def stream_header(camera, source: str | int | None = None) -> dict:
    """The first message a WebSocket client receives: the schema's header record (camera, names, units)."""
    from colorglove.runtime.output import header_record

    return header_record(camera, source=None if source is None else str(source))


def parse_host_port(value: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (or ``":PORT"``: 127.0.0.1) -> (host, port); ConfigError when malformed."""
    host, sep, port = value.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"expected HOST:PORT with a port in 1..65535, e.g. 127.0.0.1:39539, got {value!r}")
    return host or "127.0.0.1", int(port)


def _viewer_file(name: str) -> bytes:
    return resources.files("colorglove.apps.sdk").joinpath("viewer", name).read_bytes()


class WebSocketStream:
    """A WebSocket server (``websockets``) broadcasting one JSON text message per frame.

    port: TCP port (0: any free one; ``port`` holds the bound one after ``start``).
    host: interface to bind (127.0.0.1: this machine only; 0.0.0.0 to let the network in).
    serve_viewer: also answer plain HTTP GETs of ``/`` with the browser viewer (same port).
    header: sent to each client when it connects (``stream_header``).
    header_later: the header is not known yet (the first frame's size gives its camera): a client
    that connects before ``set_header`` waits for it, and never gets a frame before it.
    """

    def __init__(self, port: int, *, host: str = "127.0.0.1", serve_viewer: bool = False,
                 header: dict | None = None, header_later: bool = False):
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port < 65536:
            raise ConfigError(f"port must be an integer in 0..65535, got {port!r}")
        self.host, self.port = host, port
        self.serve_viewer = serve_viewer
        self.header = header
        self._header_later = header_later
        self._header_known: asyncio.Event | None = None  # set once the header is (made in the loop's thread)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server = None
        self._stopped: asyncio.Event | None = None
        self._clients: set = set()  # connections that have had the header (touched in the loop's thread only)
        self.sent = 0

    # -- lifecycle --------------------------------------------------------
    def start(self) -> WebSocketStream:
        """Bind and serve in a background thread; raises ConfigError when the port cannot be bound."""
        ready = threading.Event()
        failure: list[BaseException] = []

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._serve(ready))
            except BaseException as exc:  # noqa: BLE001 - reported to start() below
                failure.append(exc)
                ready.set()
            finally:
                loop.close()

        self._thread = threading.Thread(target=run, name="colorglove-websocket", daemon=True)
        self._thread.start()
        ready.wait()
        if failure:
            self._thread.join()
            raise ConfigError(f"cannot serve the WebSocket on {self.host}:{self.port}: {failure[0]}")
        return self

    async def _serve(self, ready: threading.Event) -> None:
        from websockets.asyncio.server import serve

        self._stopped = asyncio.Event()
        self._header_known = asyncio.Event()
        if not self._header_later:
            self._header_known.set()
        async with serve(self._handler, self.host, self.port, process_request=self._process_request,
                         compression=None, logger=_ws_log) as server:
            self._server = server
            self.port = server.sockets[0].getsockname()[1]
            ready.set()
            await self._stopped.wait()

    def close(self) -> None:
        """Stop the server and its thread (idempotent)."""
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stopped.set)
            self._thread.join(10.0)
        self._thread = None

    def __enter__(self) -> WebSocketStream:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def url(self) -> str:
        """The viewer's address (with ``serve_viewer``) and, with ``ws://``, the stream's."""
        return f"http://{'127.0.0.1' if self.host in ('', '0.0.0.0') else self.host}:{self.port}/"

    # -- connections ------------------------------------------------------
    async def _handler(self, connection) -> None:
        # A client joins the broadcast only once its header is out, so no frame can come before it.
        await self._header_known.wait()
        if self.header is not None:
            await connection.send(json.dumps(self.header))
        self._clients.add(connection)
        try:
            await connection.wait_closed()
        finally:
            self._clients.discard(connection)

    def _process_request(self, connection, request):
        """Plain HTTP: the viewer's files (with serve_viewer), 404 otherwise; upgrades pass through."""
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        path = request.path.split("?", 1)[0]
        if self.serve_viewer and path in VIEWER_FILES:
            name, ctype = VIEWER_FILES[path]
            body = _viewer_file(name)
            headers = Headers([("Content-Type", ctype), ("Content-Length", str(len(body))),
                               ("Cache-Control", "no-store")])
            return Response(200, "OK", headers, body)
        return connection.respond(404, "not found: the stream is at ws://HOST:PORT/stream"
                                  + (", the viewer at /" if self.serve_viewer else "") + "\n")

    # -- frames -----------------------------------------------------------
    def set_header(self, header: dict) -> None:
        """Give the header (with ``header_later``): sent to every client waiting for it and to later ones.
        Frames sent after this call reach a waiting client only once it has the header."""
        loop = self._loop
        if loop is None or self._server is None:
            raise ConfigError("WebSocketStream.set_header before start()")
        json.dumps(header, allow_nan=False)  # refused here, not in the loop's thread

        def known() -> None:
            self.header = header
            self._header_known.set()

        loop.call_soon_threadsafe(known)

    def send(self, record: dict) -> None:
        """Broadcast one record (JSON-serialisable, no NaN) to every client; returns at once."""
        message = json.dumps(record, allow_nan=False)
        loop, server = self._loop, self._server
        if loop is None or server is None:
            raise ConfigError("WebSocketStream.send before start()")
        loop.call_soon_threadsafe(self._broadcast, message)
        self.sent += 1

    def _broadcast(self, message: str) -> None:
        from websockets.asyncio.server import broadcast

        broadcast(self._clients, message)

    def wait_for_clients(self, n: int = 1, timeout_s: float = 10.0) -> bool:
        """Wait until ``n`` clients have had the header and receive frames; False on time-out."""
        deadline = time.monotonic() + timeout_s
        while self.n_clients < n:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    @property
    def n_clients(self) -> int:
        """Clients connected now."""
        return len(self._clients)


# ---------------------------------------------------------------------------
# The loop: frames -> tracker -> outputs
# ---------------------------------------------------------------------------


def iter_tracked(source: str | int, artifacts: Path | str, *, pipelined: bool | None = None,
                 max_frames: int | None = None, loop: bool = False, with_frames: bool = False,
                 ik: bool = True, smooth: bool = True) -> Iterator[tuple]:
    """Yield ``(index, timestamp_s, result, frame_or_None, tracker)`` per tracked frame, paced to the
    source's clock (a file streams at its own frame rate, as a camera would).

    pipelined: capture + image half in a second process (default: on for cameras), frames that
        arrive while busy dropped.  loop: replay a file source from the start when it ends (indices
        and timestamps keep growing), until ``max_frames`` or Ctrl-C.
    """
    live = isinstance(source, int) or str(source).isdigit()
    if loop and live:
        raise ConfigError(f"--loop replays a file source; camera {source!r} never ends")
    if pipelined is None:
        pipelined = live
    n = 0
    offset_index, offset_t = 0, 0.0
    if pipelined:
        from contextlib import closing

        from colorglove.runtime.pipelined import PipelinedTracker

        with PipelinedTracker(artifacts, ik=ik, smooth=smooth) as pt:
            while True:
                last_index, last_t = -1, 0.0
                results = pt.track(source, max_frames=None if max_frames is None else max_frames - n,
                                   drop=True, with_frames=with_frames)
                with closing(results):
                    for index, t, result, *rest in results:
                        last_index, last_t = index, t
                        yield index + offset_index, t + offset_t, result, (rest[0] if rest else None), pt.tracker
                        n += 1
                if not loop or (max_frames is not None and n >= max_frames) or last_index < 0:
                    return
                offset_index, offset_t = offset_index + last_index + 1, offset_t + last_t + 1.0 / 30.0
    else:
        from colorglove.runtime.tracker import Tracker
        from colorglove.runtime.video import open_source

        tracker = Tracker.from_artifacts(artifacts, ik=ik, smooth=smooth)
        start = time.monotonic()
        while True:
            last_index, last_t = -1, 0.0
            for index, t, frame in open_source(source):
                if not live:  # pace a file at its timestamps
                    wait = start + offset_t + t - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                t_capture = time.monotonic()
                result = tracker.process(frame)
                result.timings_ms["latency"] = (time.monotonic() - t_capture) * 1e3
                last_index, last_t = index, t
                yield index + offset_index, t + offset_t, result, frame, tracker
                n += 1
                if max_frames is not None and n >= max_frames:
                    return
            if not loop or last_index < 0:
                return
            tracker.reset()
            offset_index, offset_t = offset_index + last_index + 1, offset_t + last_t + 1.0 / 30.0


class Spelling:
    """Finger spelling alongside the stream: the letter held now and the text so far."""

    def __init__(self, artifacts: Path | str):
        from colorglove.apps.fingerspell.letter_model import LetterModel
        from colorglove.apps.fingerspell.recognizer import FingerSpeller, LetterLibrary

        # the learnt letter model votes too when the artifacts have one, as in `colorglove fingerspell`
        self.speller = FingerSpeller(LetterLibrary.from_artifacts(artifacts), fps=30.0,
                                     model=LetterModel.from_artifacts(artifacts))

    def update(self, index: int, t: float, result) -> dict:
        """Feed one frame; returns ``{"letter": held letter or None, "text": letters so far}`` (the frame
        record's stream fields)."""
        self.speller.update(index, t, result)
        ev = self.speller.events[-1] if self.speller.events else None
        held = ev.letter if ev is not None and ev.end_frame >= index - 1 else None
        return {"letter": held, "text": self.speller.text}


def stream_source(
    source: str | int,
    artifacts: Path | str,
    *,
    vmc: str | None = None,
    websocket: int | None = None,
    host: str = "127.0.0.1",
    serve: bool = False,
    fingerspell: bool = False,
    show: bool = False,
    loop: bool = False,
    max_frames: int | None = None,
    pipelined: bool | None = None,
    on_ready: Callable[[str], Any] | None = None,
) -> str:
    """Track ``source`` and send every frame to the outputs asked for; returns a one-line summary.

    vmc: ``HOST:PORT`` of a VMC receiver (OSC/UDP).  websocket: port of the WebSocket server
    (0: any free one), bound on ``host``; serve: the browser viewer on the same port.
    fingerspell: run the letter recognizer too (``letters.h5``) and add its letter and text to
    the messages and the window.  show: the live window (``colorglove.apps.sdk.show``).
    on_ready(message): called once the outputs are up (default: log it), e.g. with the viewer's URL.
    """
    if vmc is None and websocket is None and not show:
        raise ConfigError("nothing to stream to: give --vmc HOST:PORT, --websocket PORT and/or --show")
    if serve and websocket is None:
        raise ConfigError("--serve serves the viewer on the WebSocket's port: give --websocket PORT too")
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.glove import Glove

    folder = Path(artifacts)
    skeleton = Glove.load(art.default_path(folder, "colorglove.glove")).skeleton
    spelling = Spelling(folder) if fingerspell else None
    window = None
    if show:
        from colorglove.apps.sdk.show import LiveWindow

        window = LiveWindow(title="colorglove stream")
    sender = None
    ws = None
    n = found = 0
    try:
        if vmc is not None:
            from colorglove.apps.sdk.vmc import VmcSender

            sender = VmcSender(*parse_host_port(vmc), skeleton)
        if websocket is not None:
            # the header's camera is the first frame's size's (Tracker.camera_for): known at the first frame
            ws = WebSocketStream(websocket, host=host, serve_viewer=serve, header_later=True).start()
        parts = []
        if sender is not None:
            parts.append(f"VMC to {sender.host}:{sender.port}")
        if ws is not None:
            parts.append(f"WebSocket on ws://{host}:{ws.port}{STREAM_PATH}")
            if serve:
                parts.append(f"viewer at {ws.url}")
        (on_ready or log.info)("streaming: " + ", ".join(parts) if parts else "showing")
        for index, t, result, frame, tracker in iter_tracked(source, folder, pipelined=pipelined,
                                                             max_frames=max_frames, loop=loop,
                                                             with_frames=show):
            if ws is not None and n == 0:
                ws.set_header(stream_header(tracker.camera_of(result.image_size), source))
            n += 1
            found += int(result.found)
            spelled = spelling.update(index, t, result) if spelling is not None else None
            if sender is not None:
                sender.send(result, t)
            if ws is not None:
                ws.send(frame_record(index, t, result, **(spelled or {})))
            if window is not None and frame is not None:
                if not window.show(frame, result, spelled=spelled):
                    break
    except InputError as exc:
        raise InputError(f"{exc} (after {n} frames streamed)") from exc
    finally:
        if window is not None:
            window.close()
        if ws is not None:
            ws.close()
        if sender is not None:
            sender.close()
    text = f"; spelled {spelling.speller.text!r}" if spelling is not None else ""
    return f"{n} frames streamed, hand found in {found}{text}"
