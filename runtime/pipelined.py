"""Live tracking pipelined over two processes: capture + image half | database half.

    with PipelinedTracker("artifacts") as pt:
        for index, timestamp_s, result in pt.track(0):          # camera 0
            ...
        print(pt.stats.summary())

    stats = run_pipelined("clip.avi", "artifacts", drop=False)  # every frame, offline

``Tracker.process(frame)`` is ``estimate(prepare(frame))``.  Here the two
halves run concurrently on two cores:

- stage A, a child process (``spawn`` context), owns the source (camera
  index, video file or image folder through ``colorglove.runtime.video.open_source``),
  reads a frame (any size, never resized: as
  ``colorglove.runtime.track_loop`` does) and runs ``Tracker.prepare`` (bilateral
  filter, colour table, mean-shift crop, tiny image and, see ``split``, the
  patch blobs).  It needs only the colour table and the camera, which the
  parent sends it, so the database is loaded once, in the parent.
- stage B, the calling process, runs ``Tracker.estimate`` (search, blend,
  IK) and holds the temporal state; it sees the items in capture order.

Why B in the main process: it holds the database (the large part: the codes,
the re-rank store of glove-pixel runs and the memory-mapped poses) and the
previous pose, and its results are what the caller consumes, so nothing big
crosses the process boundary: A sends the tiny image, the crop and the
blobs (~2.6 kB a frame) or the labels inside the crop (see ``split``; always, with the
label refinement on: ``track.label_refine_rounds``), never
the whole labels (307 kB at 640x480) and, unless ``with_frames=True``, not the
frame either.

Balance (measured 2026-12-15 at 100k, docs/speed-notes.md): the image half is the slower one,
not the database half: decode (~1.2 ms of MJPG) + prepare ~3.9 ms of CPU against estimate ~2.3 ms
per frame, so A sets the pace, by about 2x.  Since the filter runs only on the blocks that can
hold glove (2026-12-25), prepare is about half that on a plain background (A ~3.1 ms against
B ~1.7 ms on the loaded machine's ratios, still A-bound) and unchanged with clutter behind the hand.  The stage boundary that can
move without reaching into normalization is the patch blobs (~0.25 ms): ``split`` says who
finds them.  "auto" (the default) decides per frame from the measured times: B does
when A is the busier stage (A's decode + prepare without the blobs against B's
estimate without them, running means over the last frames), else A; the
blobs go to the less busy process, which is what shortens the slower stage's
period (at these figures B takes them on every frame).  Moving more would not balance the
halves: the tiny image (~0.3 ms) still leaves A the slower, and a balanced split needs the
crop in B and so the whole labels (307 kB at 640x480) crossing the processes every frame.
"prepare" keeps them in A (the layout before), "normalize" always hands them
to B.  A hands them over as the crop's window of labels (``blob_window``, a
few kB to ~100 kB), and B finds them with the same function A would use
(``blobs_in_window``), so the results do not depend on the split.

Dropping (``drop=True``, the live mode).  Between A and B is a queue of
``queue_size`` items (default 1).  When it is full, A removes the oldest
pending item and puts the new one, so B always gets the freshest frame and
latency stays bounded by about one B period plus one A period; the removed
item counts as dropped.  A camera paces itself (frames that arrive while A
is busy are dropped by the driver, and are not counted: OpenCV does not
report them).  A file source is paced to emulate a camera: frame i
"arrives" at its timestamp (or ``index / fps`` with ``fps`` given) after the
first; a frame whose successor has already arrived when A comes to it is
dropped unread by prepare, as a camera would have overwritten it.
``drop=False`` (file sources only) reads as fast as B consumes, blocking A
on the full queue: every frame is processed, in order, and the poses equal
``Tracker.process`` frame by frame.

Timestamps: ``time.monotonic()``, which is one system-wide clock on Linux,
macOS and Windows, so capture times taken in A and result times taken in B
compare directly.  Latency is from capture (a paced file frame's arrival
time, otherwise the moment its read returned) to the end of estimate.

Shutdown: end of source, ``max_frames`` captured, the consumer leaving the
iterator (break, KeyboardInterrupt, an error) or an error in A.  The child
ignores SIGINT (Ctrl-C reaches the whole process group; the parent decides),
stops at the stop event or when its parent has died, and is joined with a
timeout, then terminated, then killed: no process outlives ``track``.  A
``ColorgloveError`` in the child (unreadable, truncated or missing source) is
raised in the parent as ``InputError`` with the child's message, after the
frames read before it were processed; any other exception in the child is a
bug and is raised as ``RuntimeError`` carrying the child's traceback.

Runtime floor: stdlib multiprocessing, numpy, OpenCV (no pipeline imports).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import queue as queue_mod
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from colorglove.runtime.camera import Camera
from colorglove.runtime.errors import ColorgloveError, ConfigError, InputError
from colorglove.runtime.normalize import ColorTable, Crop
from colorglove.runtime.tracker import Prepared, Tracker, TrackResult, blob_window, blobs_in_window
from colorglove.runtime.video import open_source

# ---------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------

#: How often a blocked stage wakes to check the stop event / the other process, seconds.
POLL_S = 0.05
#: How long shutdown waits for stage A to exit on its own before terminating it, seconds.
JOIN_TIMEOUT_S = 5.0
#: How long to wait after terminate (SIGTERM) before kill (SIGKILL), seconds.
TERMINATE_TIMEOUT_S = 2.0
#: Frame period assumed for pacing until two timestamps give the real one, seconds (30 fps).
DEFAULT_PERIOD_S = 1.0 / 30.0
#: Latency percentile reported besides the median.
LATENCY_PERCENTILE = 95.0
#: Who finds the patch blobs (see the module notes): per frame by measured load, always A, always B.
SPLITS = ("auto", "prepare", "normalize")
#: Weight of the newest frame in the running means that ``split="auto"`` compares (about the last 10 frames).
BALANCE_ALPHA = 0.1
#: Slots of the shared balance array: A's and B's per-frame work without the blobs, ms.
_A_MS, _B_MS = 0, 1

# Message kinds from stage A to stage B.
_FRAME, _END, _ERROR = "frame", "end", "error"


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class PipelineStats:
    """What one pipelined run did.

    captured: frames read from the source (a paced file's frames dropped at
        capture included); processed: results produced; dropped: frames
        dropped at capture or replaced in the queue.  After a run that ended
        with its source (or ``max_frames``), captured == processed + dropped;
        after the consumer left early the difference was in flight.
    found: processed frames with a hand.
    wall_s: seconds from the first capture to the last result.
    throughput_fps: processed / wall_s.
    latency_ms_median / latency_ms_p95: capture -> result, milliseconds.
    stage_ms: medians, milliseconds: ``read`` (A: decode / wait for the
        camera), ``prepare`` (A: ``Tracker.prepare``, with the blobs when A
        found them), ``queue`` (A sent -> B received), ``estimate`` (B,
        including any test delay, with the blobs when B found them),
        ``blobs`` (finding the patch blobs, wherever it ran).
    blobs_in_b: processed frames whose blobs stage B found (``split``).
    """

    captured: int
    processed: int
    dropped: int
    found: int
    wall_s: float
    throughput_fps: float
    latency_ms_median: float
    latency_ms_p95: float
    stage_ms: dict[str, float] = field(default_factory=dict)
    blobs_in_b: int = 0

    def summary(self) -> str:
        """One line for a log."""
        stages = ", ".join(f"{k} {v:.1f}" for k, v in self.stage_ms.items())
        return (f"{self.processed} of {self.captured} frames processed ({self.dropped} dropped, hand in "
                f"{self.found}), {self.throughput_fps:.1f} fps, latency median {self.latency_ms_median:.1f} ms "
                f"p{LATENCY_PERCENTILE:.0f} {self.latency_ms_p95:.1f} ms; stage medians ms: {stages}; "
                f"blobs found by stage B in {self.blobs_in_b}")


class _Recorder:
    """Per-frame measurements of one run, turned into ``PipelineStats``."""

    def __init__(self) -> None:
        self.latency: list[float] = []
        self.read: list[float] = []
        self.prepare: list[float] = []
        self.queue: list[float] = []
        self.estimate: list[float] = []
        self.blobs: list[float] = []
        self.blobs_in_b = 0
        self.found = 0
        self.t_first: float | None = None
        self.t_last: float | None = None

    def add(self, *, t_capture: float, t_sent: float, t_received: float, t_done: float, read_ms: float,
            prepare_ms: float, estimate_ms: float, found: bool, blobs_ms: float | None, blobs_in_b: bool) -> None:
        if self.t_first is None:
            self.t_first = t_capture
        self.t_last = t_done
        self.latency.append((t_done - t_capture) * 1e3)
        self.read.append(read_ms)
        self.prepare.append(prepare_ms)
        self.queue.append((t_received - t_sent) * 1e3)
        self.estimate.append(estimate_ms)
        if blobs_ms is not None:
            self.blobs.append(blobs_ms)
        self.blobs_in_b += int(blobs_in_b)
        self.found += int(found)

    def stats(self, captured: int, dropped: int) -> PipelineStats:
        n = len(self.latency)
        wall = (self.t_last - self.t_first) if n else 0.0

        def med(v: list[float]) -> float:
            return float(np.median(v)) if v else float("nan")

        return PipelineStats(
            captured=captured, processed=n, dropped=dropped, found=self.found, wall_s=wall,
            throughput_fps=n / wall if wall > 0 else float("nan"),
            latency_ms_median=med(self.latency),
            latency_ms_p95=float(np.percentile(self.latency, LATENCY_PERCENTILE)) if n else float("nan"),
            stage_ms={"read": med(self.read), "prepare": med(self.prepare), "queue": med(self.queue),
                      "estimate": med(self.estimate), "blobs": med(self.blobs)},
            blobs_in_b=self.blobs_in_b,
        )


# ---------------------------------------------------------------------------
# Stage A (child process)
# ---------------------------------------------------------------------------


class _Preparer:
    """The image half of ``Tracker`` without its database: exactly the attributes
    ``Tracker.prepare`` reads (table, camera, bilateral), with the very same method,
    so the child cannot drift from the single-process tracker."""

    prepare = Tracker.prepare

    def __init__(self, table: ColorTable, camera: Camera, bilateral: bool) -> None:
        self.table = table
        self.camera = camera
        self.bilateral = bilateral


def _is_camera(source: str | int) -> bool:
    """Same rule as ``colorglove.runtime.video.open_source``."""
    return isinstance(source, int) or (isinstance(source, str) and source.isdigit())


def _running_mean(old: float, new: float) -> float:
    """Exponential running mean of per-frame milliseconds (the first frame starts it)."""
    return new if old <= 0.0 else old + BALANCE_ALPHA * (new - old)


def _stage_a(source: str | int, preparer: _Preparer, pace: bool, fps: float | None, max_frames: int | None,
             drop: bool, with_frames: bool, out: mp.Queue, stop, counts, split: str, balance,
             send_labels: bool = False) -> None:
    """Child process body: read, prepare, hand over; finish with one ``_END`` or ``_ERROR`` message.

    counts: shared int64 [captured, dropped], updated live so the parent knows them even when it
    stops the child before the final message.  split: who finds the blobs (``SPLITS``).
    balance: shared float64 [A's ms, B's ms] per frame without the blobs, running means (A writes
    its slot, B its own).  send_labels: hand over the crop's window of labels on every frame with a
    hand, wherever the blobs are found (B's label refinement reads them).
    """
    from colorglove.runtime import normalize_kernels

    camera_source = _is_camera(source)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    normalize_kernels.warm_up()  # this process never builds a Tracker: load the kernels before the first frame
    parent = mp.parent_process()

    def parent_gone() -> bool:
        return parent is not None and not parent.is_alive()

    def put_blocking(item) -> bool:
        while not (stop.is_set() or parent_gone()):
            try:
                out.put(item, timeout=POLL_S)
                return True
            except queue_mod.Full:
                continue
        return False

    def offer(item) -> int:
        """Put without waiting, replacing the oldest pending item if full; returns how many were dropped."""
        try:
            out.put_nowait(item)
            return 0
        except queue_mod.Full:
            pass
        removed = 0
        with contextlib.suppress(queue_mod.Empty):  # B may have taken it meanwhile
            out.get_nowait()
            removed = 1
        try:
            out.put_nowait(item)
            return removed
        except queue_mod.Full:  # the pending item was still in the pipe's feeder: drop the new one instead
            return removed + 1

    captured = dropped = 0
    try:
        frames = open_source(source)
        t_origin: float | None = None
        prev_ts: float | None = None
        t_read = time.monotonic()
        for index, ts, frame in frames:
            t_now = time.monotonic()
            read_ms = (t_now - t_read) * 1e3
            if stop.is_set() or parent_gone():
                break
            captured += 1
            counts[0] = captured
            t_capture = t_now
            if pace:
                rel = index / fps if fps else ts
                period = 1.0 / fps if fps else (ts - prev_ts if prev_ts is not None and ts > prev_ts
                                                else DEFAULT_PERIOD_S)
                prev_ts = ts
                if t_origin is None:
                    t_origin = t_now - rel
                due = t_origin + rel
                if t_now >= due + period:  # its successor has arrived: a camera would have overwritten it
                    dropped += 1
                    counts[1] = dropped
                    if max_frames is not None and captured >= max_frames:
                        break
                    t_read = time.monotonic()
                    continue
                if due > t_now:
                    time.sleep(due - t_now)
                t_capture = due
            t0 = time.monotonic()
            prep = preparer.prepare(frame, blobs=False)  # any frame size: never resized (Tracker.camera_for)
            t1 = time.monotonic()
            # a camera's read is mostly waiting for the next frame, a file's is decoding: work
            balance[_A_MS] = _running_mean(balance[_A_MS], (t1 - t0) * 1e3 + (0.0 if camera_source else read_ms))
            blobs, window, origin, blobs_ms = prep.blobs, None, None, None
            if blobs is None:  # a hand was cropped: its blobs are still to find
                x0, y0, x1, y1 = blob_window(prep.crop, prep.labels.shape)
                blobs_in_b = split == "normalize" or (split == "auto" and balance[_A_MS] > balance[_B_MS])
                if blobs_in_b or send_labels:
                    window, origin = np.ascontiguousarray(prep.labels[y0:y1, x0:x1]), (x0, y0)
                if not blobs_in_b:
                    blobs = blobs_in_window(prep.labels[y0:y1, x0:x1], (x0, y0), prep.crop)
                    blobs_ms = (time.monotonic() - t1) * 1e3
            t_sent = time.monotonic()
            item = (_FRAME, index, ts, t_capture, t_sent, read_ms, (t_sent - t0) * 1e3,
                    prep.tiny, prep.crop, blobs, window, origin, blobs_ms,
                    prep.normalize_ms + (blobs_ms or 0.0), prep.crop_fill, frame if with_frames else None,
                    prep.size)
            if drop:
                dropped += offer(item)
                counts[1] = dropped
            elif not put_blocking(item):
                break
            if max_frames is not None and captured >= max_frames:
                break
            t_read = time.monotonic()
        put_blocking((_END, captured, dropped))
    except ColorgloveError as exc:
        put_blocking((_ERROR, True, str(exc), ""))
    except Exception as exc:  # a bug: send it whole rather than die silently
        put_blocking((_ERROR, False, f"{type(exc).__name__}: {exc}", traceback.format_exc()))
    finally:
        if stop.is_set() or parent_gone():
            out.cancel_join_thread()  # nobody will read what is left: do not block exit on flushing it


# ---------------------------------------------------------------------------
# Stage B (this process) and the public API
# ---------------------------------------------------------------------------


class PipelinedTracker:
    """``Tracker`` split over two processes: capture + ``prepare`` in a child, ``estimate`` here.

    artifacts: the built artifacts folder (``Tracker.from_artifacts``).
    options: ``TrackerSettings`` overrides (``ik=False``, ``smooth=False``, ``bilateral=False``, ...)
    of the settings stored with the artifacts, as for ``Tracker.from_artifacts``.
    queue_size: items pending between the stages (>= 1; 1 keeps latency lowest).
    split: who finds the patch blobs: "auto" (per frame, the less busy process, by measured
        times), "prepare" (stage A, the layout before 2026-12-15) or "normalize" (stage B).
        See the module notes; the results are the same for all three.
    _test_delay_s: extra seconds stage B sleeps after each estimate (tests: a slow B).

    ``stats`` holds the ``PipelineStats`` of the last ``track`` once it has ended.
    Only one ``track`` runs at a time per instance.
    """

    def __init__(self, artifacts: Path | str, *, queue_size: int = 1, split: str = "auto", _test_delay_s: float = 0.0,
                 **options):
        if isinstance(queue_size, bool) or not isinstance(queue_size, int) or queue_size < 1:
            raise ConfigError(f"queue_size must be an integer >= 1, got {queue_size!r}")
        if split not in SPLITS:
            raise ConfigError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
        if not (np.isfinite(_test_delay_s) and _test_delay_s >= 0):
            raise ConfigError(f"_test_delay_s must be >= 0 seconds, got {_test_delay_s!r}")
        self.tracker = Tracker.from_artifacts(artifacts, **options)
        self.queue_size = queue_size
        self.split = split
        self._test_delay_s = float(_test_delay_s)
        self.stats: PipelineStats | None = None
        self._proc = None
        self._queue = None
        self._stop = None

    def __enter__(self) -> PipelinedTracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop a running stage A (idempotent)."""
        self._shutdown()

    def track(self, source: str | int, *, max_frames: int | None = None, drop: bool = True,
              fps: float | None = None, with_frames: bool = False) -> Iterator[tuple]:
        """Track ``source``, yielding ``(index, timestamp_s, TrackResult)`` per processed frame.

        source: camera index, video file or image folder (``open_source``).
        max_frames: stop after this many frames captured (None: the whole source).
        drop: True, live: bounded queue, freshest frame wins, file sources paced at their
            timestamps (or at ``fps``); False, offline (files only): every frame, in order.
        fps: pacing rate for a file source with ``drop=True`` (None: the source's own timestamps).
        with_frames: also send each (H, W, 3) uint8 BGR frame (resized to the camera) and yield
            ``(index, timestamp_s, TrackResult, frame)``, e.g. to draw an overlay (~0.9 MB a frame
            through the pipe at 640x480).

        Results carry ``labels=None`` (never sent across) and two extra ``timings_ms`` keys:
        ``latency`` (capture -> result) and ``queue`` (A sent -> B received), milliseconds.
        Leaving the loop early (break, an exception) stops stage A; so does ``close()``.
        Raises InputError for a bad source (after yielding the frames read before the error).
        """
        if max_frames is not None and (isinstance(max_frames, bool) or not isinstance(max_frames, int)
                                       or max_frames < 1):
            raise ConfigError(f"max_frames must be an integer >= 1 or None, got {max_frames!r}")
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"fps must be > 0 frames per second or None, got {fps!r}")
        camera = _is_camera(source)
        if camera and not drop:
            raise ConfigError(f"drop=False needs a file source (a camera cannot wait), got camera {source!r}")
        if camera and fps is not None:
            raise ConfigError(f"fps paces file sources only; camera {source!r} paces itself")
        if self._proc is not None:
            raise ConfigError("this PipelinedTracker is already tracking; finish or close() that run first")
        return self._run(source, max_frames=max_frames, drop=drop, pace=drop and not camera, fps=fps,
                         with_frames=with_frames)

    def _run(self, source, *, max_frames, drop, pace, fps, with_frames) -> Iterator[tuple]:
        if self._proc is not None:  # two iterators from track() both started
            raise ConfigError("this PipelinedTracker is already tracking; finish or close() that run first")
        tracker = self.tracker
        tracker.reset()
        ctx = mp.get_context("spawn")
        self._queue = ctx.Queue(maxsize=self.queue_size)
        self._stop = ctx.Event()
        counts = ctx.Array("q", 2, lock=False)  # [captured, dropped], written by A only
        balance = ctx.Array("d", 2, lock=False)  # [A ms, B ms]: each side writes its own slot
        preparer = _Preparer(tracker.table, tracker.camera, tracker.bilateral)
        self._proc = ctx.Process(
            target=_stage_a, name="colorglove-stage-a", daemon=True,
            args=(source, preparer, pace, fps, max_frames, drop, with_frames, self._queue, self._stop, counts,
                  self.split, balance, tracker.settings.label_refine_rounds > 0),
        )
        rec = _Recorder()
        final: tuple[int, int] | None = None
        try:
            _start_ignoring_sigint(self._proc)
            self._warm_up()  # while the child starts (imports take ~1 s): both costs overlap
            while True:
                msg = self._next_message()
                kind = msg[0]
                if kind == _END:
                    final = (msg[1], msg[2])
                    return
                if kind == _ERROR:
                    _, user_error, message, tb = msg
                    if user_error:
                        raise InputError(message)
                    raise RuntimeError(f"stage A (capture + prepare) failed in its child process: {message}\n{tb}")
                (_, index, ts, t_capture, t_sent, read_ms, prepare_ms, tiny, crop, blobs, window, origin, blobs_ms,
                 normalize_ms, crop_fill, frame, size) = msg
                t_received = time.monotonic()
                in_b = blobs is None and window is not None
                if in_b:  # A left this frame's blobs to us (split)
                    blobs = blobs_in_window(window, origin, crop)
                    blobs_ms = (time.monotonic() - t_received) * 1e3
                    normalize_ms += blobs_ms
                labels = None
                if window is not None and tracker.settings.label_refine_rounds > 0:
                    # the label refinement samples only inside the crop, all of which the window holds
                    labels = np.zeros((size[1], size[0]), np.uint8)
                    labels[origin[1]:origin[1] + window.shape[0], origin[0]:origin[0] + window.shape[1]] = window
                t_estimate = time.monotonic()
                result = tracker.estimate(Prepared(tiny=tiny, crop=crop, blobs=blobs if blobs is not None else [],
                                                   labels=labels, normalize_ms=normalize_ms, crop_fill=crop_fill,
                                                   size=size))
                result.labels = None  # results never carry labels (only the crop's window crossed)
                if self._test_delay_s:
                    time.sleep(self._test_delay_s)
                t_done = time.monotonic()
                balance[_B_MS] = _running_mean(balance[_B_MS], (t_done - t_estimate) * 1e3)
                result.timings_ms["latency"] = (t_done - t_capture) * 1e3
                result.timings_ms["queue"] = (t_received - t_sent) * 1e3
                rec.add(t_capture=t_capture, t_sent=t_sent, t_received=t_received, t_done=t_done,
                        read_ms=read_ms, prepare_ms=prepare_ms, estimate_ms=(t_done - t_received) * 1e3,
                        found=result.found, blobs_ms=blobs_ms, blobs_in_b=in_b)
                yield (index, ts, result, frame) if with_frames else (index, ts, result)
        finally:
            self._shutdown()
            captured, dropped = final if final is not None else (int(counts[0]), int(counts[1]))
            self.stats = rec.stats(captured, dropped)

    def _warm_up(self) -> None:
        """Run one estimate on a database entry and forget it: the first search in a process loads
        the compiled image distance and the index (~1 s), which would otherwise land on the first
        live frame's latency."""
        tracker = self.tracker
        cam = tracker.camera
        crop = Crop(cx=cam.width / 2.0, cy=cam.height / 2.0, half_size=cam.height / 4.0)
        tracker.estimate(Prepared(tiny=np.asarray(tracker.database.tiny[0]), crop=crop, blobs=[], labels=None,
                                  normalize_ms=0.0))
        tracker.reset()

    def _next_message(self) -> tuple:
        """The next message from stage A, noticing if it died without one."""
        q, proc = self._queue, self._proc
        while True:
            try:
                return q.get(timeout=POLL_S)
            except queue_mod.Empty:
                pass
            if not proc.is_alive():
                # A flushes its queue before exiting, so anything it sent is in the pipe by now
                try:
                    return q.get(timeout=POLL_S)
                except queue_mod.Empty:
                    raise InputError(
                        f"stage A (capture + prepare) process exited with code {proc.exitcode} "
                        "without finishing the source"
                    ) from None

    def _shutdown(self) -> None:
        """Stop stage A and reap it: stop event, drain (so its queue can flush), join, terminate, kill."""
        proc, q, stop = self._proc, self._queue, self._stop
        if proc is None:
            return
        try:
            stop.set()
            if proc.pid is not None:
                deadline = time.monotonic() + JOIN_TIMEOUT_S
                while proc.is_alive() and time.monotonic() < deadline:
                    with contextlib.suppress(queue_mod.Empty, OSError, EOFError):
                        q.get(timeout=POLL_S)
                if proc.is_alive():
                    proc.terminate()
                    proc.join(TERMINATE_TIMEOUT_S)
                if proc.is_alive():
                    proc.kill()
                proc.join()
            q.close()
            q.cancel_join_thread()  # the parent never puts: nothing of ours to flush
        finally:
            self._proc = self._queue = self._stop = None


def _start_ignoring_sigint(proc) -> None:
    """Start ``proc`` with SIGINT ignored, so a Ctrl-C during its start-up (imports) does not print a
    traceback from the child: a spawned interpreter keeps an inherited SIG_IGN for SIGINT."""
    if threading.current_thread() is not threading.main_thread():
        proc.start()
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        proc.start()
    finally:
        signal.signal(signal.SIGINT, previous)


def run_pipelined(
    source: str | int,
    artifacts: Path | str,
    *,
    max_frames: int | None = None,
    drop: bool = True,
    fps: float | None = None,
    ik: bool | None = None,
    smooth: bool | None = None,
    queue_size: int = 1,
    split: str = "auto",
    on_result: Callable[[int, float, TrackResult], None] | None = None,
) -> PipelineStats:
    """Track ``source`` pipelined to its end (or ``max_frames`` captured) and return the run's stats.

    on_result(index, timestamp_s, result) is called for every processed frame (e.g. to write JSONL).
    See ``PipelinedTracker.track`` for the other arguments.  Raises InputError for a bad source,
    after ``on_result`` has seen the frames read before the error.  ``ik`` / ``smooth`` given
    override the stored settings (None: keep them).
    """
    options = {name: value for name, value in (("ik", ik), ("smooth", smooth)) if value is not None}
    with PipelinedTracker(artifacts, queue_size=queue_size, split=split, **options) as pt:
        results = pt.track(source, max_frames=max_frames, drop=drop, fps=fps)
        with contextlib.closing(results):
            for index, ts, result in results:
                if on_result is not None:
                    on_result(index, ts, result)
        return pt.stats
