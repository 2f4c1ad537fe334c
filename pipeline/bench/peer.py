"""The bench's ``peer`` and ``memory`` sections: colorglove against MediaPipe Hands, side by side.

``peer``: MediaPipe Hands 0.10.21 (the legacy ``mp.solutions.hands`` API, lite and full models,
tracking mode) runs on bare-hand (skin-toned) renders of the bench's clips
(``colorglove.pipeline.stages.synth.run(..., bare_hand=True)``: same motion, light, noise,
background and seed), colorglove on the gloved renders of the same motions.  Each tracker is a
process of its own, pinned to the same single core, started once and fed the clips in turns
(lite, colorglove, full, the order rotating each round) so that whatever else loads the machine
hits all three alike.  MediaPipe runs in its own virtual environment (``make peer-setup`` makes
``.venv-peer``; ``COLORGLOVE_PEER_PYTHON`` names another interpreter) through
``mediapipe_runner.py``, a script that imports nothing of colorglove; colorglove through
``colorglove.pipeline.bench.peer_track``.  Both speak one JSON object per line.

Per tracker: wall ms per frame including decode (median, p95; the first
``TIMING_WARMUP_FRAMES`` of each clip left out), resident memory (VmRSS, and the peak VmHWM)
after ``MEMORY_FRAMES`` tracked frames (the clips replayed), and accuracy against the clips' ground truth (the same
21 keypoints in the same order): MediaPipe's world landmarks are metres about the hand's centre,
so only root-relative MPJPE (both skeletons moved to their wrist; mean over the 20 other
keypoints) and Procrustes-aligned MPJPE (the prediction rotated, scaled and moved onto the truth;
mean over all 21) compare.  colorglove is scored both ways too.  The ratios are MediaPipe's figure
over colorglove's, so above 1 means colorglove is faster or leaner.

When the peer's environment is missing or mediapipe does not import, the section reports
``{"available": false, "reason": ...}`` and returns; the rest of the bench runs.

``memory``: ``memory.tracking_rss_mb``, colorglove's resident memory after ``MEMORY_FRAMES``
tracked frames of the bench's clips (``MOTIONS``, replayed when shorter; the more distinct frames,
the more of the search's memory-mapped store is paged in) in a fresh worker process: what a user's
tracking process holds, as opposed to ``memory.runtime_rss_mb`` after loading.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.context import REPO, TIMING_WARMUP_FRAMES, Context
from colorglove.pipeline.bench.inputs import clip_of
from colorglove.runtime.errors import ColorgloveError

log = logging.getLogger("colorglove")

#: The interpreter of the peer's environment (``make peer-setup``); this variable names another.
PEER_PYTHON_ENV = "COLORGLOVE_PEER_PYTHON"
PEER_VENV = REPO / ".venv-peer"
RUNNER = Path(__file__).with_name("mediapipe_runner.py")
#: Report name -> MediaPipe's ``model_complexity``.
MODELS = {"mediapipe_lite": 0, "mediapipe_full": 1}
#: Tracked frames before resident memory is read (issue 18: "after a thousand frames").
MEMORY_FRAMES = 1000
#: Clips each tracker sees per round, and rounds (turns through the three trackers).
MOTIONS = ("medley", "free")
MOTIONS_QUICK = ("medley",)
ROUNDS, ROUNDS_QUICK = 3, 2
#: A worker that says nothing for this long is taken to have hung (a clip takes seconds on an idle
#: core; 1,000 frames took 6 minutes on this machine under a load average of 12).
REPLY_TIMEOUT_S = 1800.0
#: The keypoints root-relative errors are taken about (colorglove.runtime.hand_layout.Keypoint.WRIST).
ROOT = 0


class PeerError(ColorgloveError):
    """A tracker worker of the peer section did not start or did not answer."""


def peer_python() -> Path:
    """The peer environment's interpreter: ``$COLORGLOVE_PEER_PYTHON`` or ``.venv-peer/bin/python``."""
    env = os.environ.get(PEER_PYTHON_ENV)
    return Path(env) if env else PEER_VENV / "bin" / "python"


def bench_core() -> int:
    """The one core every timed worker is pinned to: the last this process may run on."""
    return max(os.sched_getaffinity(0))


def _thread_env(base: dict[str, str]) -> dict[str, str]:
    env = dict(base)
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        env[k] = "1"
    return env


class Worker:
    """One tracker process speaking the line protocol of ``mediapipe_runner.py`` / ``peer_track``."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str], log_path: Path) -> None:
        self.name = name
        log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = log_path.open("w")  # stderr to a file: a full pipe would stall the worker
        try:
            self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
                                         text=True, env=env, bufsize=1)
        except OSError as exc:
            self._log.close()
            raise PeerError(f"{name}: cannot start {argv[0]}: {exc}") from exc
        self.hello = self._read()

    def _read(self) -> dict:
        import select

        ready, _, _ = select.select([self.proc.stdout], [], [], REPLY_TIMEOUT_S)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.close()
            tail = Path(self._log.name).read_text()[-400:].strip().replace("\n", " | ")
            raise PeerError(f"{self.name} stopped without answering (exit {self.proc.returncode}): {tail}")
        return json.loads(line)

    def request(self, **req) -> dict:
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        reply = self._read()
        if "error" in reply:
            raise PeerError(f"{self.name}: {reply['error']}")
        return reply

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.proc.stdin.close()
                self.proc.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self._log.close()


def start_mediapipe(model: int, core: int, log_path: Path, python: Path | None = None) -> Worker:
    """The MediaPipe runner for ``model_complexity`` ``model`` in the peer environment (no PYTHONPATH:
    the peer's numpy and protobuf must not meet ours)."""
    env = _thread_env({k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")})
    return Worker(f"mediapipe model {model}", [str(python or peer_python()), str(RUNNER), "--model", str(model),
                                               "--core", str(core)], env, log_path)


def start_colorglove(artifacts: Path, core: int, log_path: Path, *, keep_compiler_pages: bool = False) -> Worker:
    """colorglove's tracker worker, importing this very tree (its parent folder first on PYTHONPATH)."""
    env = _thread_env(dict(os.environ))
    env["PYTHONPATH"] = os.pathsep.join([str(REPO.parent), *filter(None, [os.environ.get("PYTHONPATH")])])
    return Worker("colorglove", [sys.executable, "-m", "colorglove.pipeline.bench.peer_track", "--artifacts",
                                 str(artifacts), "--core", str(core),
                                 *(["--keep-compiler-pages"] if keep_compiler_pages else [])], env, log_path)


def peer_unavailable(python: Path | None = None) -> str | None:
    """Why the peer cannot run (None when its interpreter exists; whether mediapipe imports is
    the runner's first answer)."""
    py = python or peer_python()
    if not py.exists():
        how = f"${PEER_PYTHON_ENV} names {py}" if os.environ.get(PEER_PYTHON_ENV) else "run `make peer-setup`"
        return f"no peer environment: {py} does not exist ({how}: mediapipe==0.10.21 in a virtual environment of its own)"
    return None


def bare_clip_of(ctx: Context, motion: str) -> Path:
    """The bare-hand twin of ``clip_of(ctx, motion)`` in DIR/clips/MOTION-bare (rendered once per run)."""
    from colorglove.pipeline.stages import synth

    name = f"{motion}-bare"
    if name not in ctx.cache.setdefault("clips", {}):
        ctx.cache["clips"][name] = synth.run(ctx.cfg, ctx.artifacts, ctx.out / "clips" / name, motion=motion,
                                            background="plain", seconds=ctx.sizes.clip_seconds, bare_hand=True,
                                            seed_name=f"synth:{motion}:plain")
    return ctx.cache["clips"][name]


# --------------------------------------------------------------------------- accuracy

def procrustes_align(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, float]:
    """``pred`` (J, 3) moved onto ``truth`` (J, 3) by the best rotation, uniform scale and translation
    (Umeyama; no reflection).  Returns (the aligned (J, 3), the scale)."""
    mp, mt = pred.mean(axis=0), truth.mean(axis=0)
    p, t = pred - mp, truth - mt
    u, s, vt = np.linalg.svd(t.T @ p)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    fix = np.diag([1.0, 1.0, d])
    rot = u @ fix @ vt
    var = float((p**2).sum())
    scale = float((s * np.diag(fix)).sum() / var) if var > 0 else 1.0
    return scale * p @ rot.T + mt, scale


def pose_errors(pred: np.ndarray, truth: np.ndarray) -> dict:
    """Root-relative and Procrustes-aligned errors of one frame's (21, 3) keypoints, mm."""
    pr, tr = pred - pred[ROOT], truth - truth[ROOT]
    others = [j for j in range(len(pred)) if j != ROOT]
    aligned, scale = procrustes_align(pred, truth)
    return {"root": float(np.linalg.norm(pr[others] - tr[others], axis=1).mean()),
            "pa": float(np.linalg.norm(aligned - truth, axis=1).mean()), "scale": scale}


def accuracy(frames: list[dict], truth: list[dict]) -> dict:
    """found rate, mean root-relative / Procrustes-aligned MPJPE (mm) and median Procrustes scale over
    the frames a tracker reported a hand in (rows of a worker's ``clip`` answer against truth.jsonl)."""
    errs = []
    for row, tru in zip(frames, truth, strict=False):
        if row.get("found") and row.get("keypoints_mm") is not None and tru.get("keypoints_mm") is not None:
            errs.append(pose_errors(np.asarray(row["keypoints_mm"], float), np.asarray(tru["keypoints_mm"], float)))
    n = min(len(frames), len(truth))
    if not errs:
        return {"frames": n, "found_rate": 0.0, "mpjpe_root_mm": None, "mpjpe_pa_mm": None, "pa_scale": None}
    return {"frames": n, "found_rate": len(errs) / max(1, n),
            "mpjpe_root_mm": float(np.mean([e["root"] for e in errs])),
            "mpjpe_pa_mm": float(np.mean([e["pa"] for e in errs])),
            "pa_scale": float(np.median([e["scale"] for e in errs]))}


# --------------------------------------------------------------------------- the sections

def _timed(frames: list[dict]) -> list[float]:
    return [f["ms"] for f in frames[TIMING_WARMUP_FRAMES:]]


def section_peer(ctx: Context) -> None:
    """MediaPipe lite and full against colorglove on one core: ms per frame, memory, accuracy."""
    from colorglove.pipeline.stages.synth import read_truth

    report = ctx.report.setdefault("peer", {})
    report.clear()
    reason = peer_unavailable()
    if reason is not None:
        report.update(available=False, reason=reason)
        ctx.report["notes"]["peer"] = reason
        log.warning("bench: peer: %s", reason)
        return
    core = bench_core()
    logs = ctx.out / "peer"
    workers: dict[str, Worker] = {}
    try:
        for name, model in MODELS.items():
            w = start_mediapipe(model, core, logs / f"{name}.log")
            workers[name] = w
            if not w.hello.get("ready"):
                reason = w.hello.get("reason") or "the MediaPipe runner did not start"
                report.update(available=False, reason=reason)
                ctx.report["notes"]["peer"] = reason
                return
        motions = MOTIONS_QUICK if ctx.quick else MOTIONS
        glove = {m: clip_of(ctx, m) for m in motions}
        bare = {m: bare_clip_of(ctx, m) for m in motions}
        truth = {m: read_truth(glove[m]) for m in motions}
        workers["colorglove"] = start_colorglove(ctx.artifacts, core, logs / "colorglove.log")
        if not workers["colorglove"].hello.get("ready"):
            raise PeerError(f"colorglove's worker did not start: {workers['colorglove'].hello.get('reason')}")
        order = ["mediapipe_lite", "colorglove", "mediapipe_full"]
        rounds = ROUNDS_QUICK if ctx.quick else ROUNDS
        ms: dict[str, list[float]] = {k: [] for k in order}
        first: dict[str, dict[str, list]] = {k: {} for k in order}
        after: dict[str, dict] = {}
        for r in range(rounds):
            turn = order[r % 3:] + order[:r % 3]  # each tracker goes first in some round
            for m in motions:
                for name in turn:
                    video = glove[m] if name == "colorglove" else bare[m]
                    ans = workers[name].request(cmd="clip", video=str(video / "video.avi"))
                    ms[name] += _timed(ans["frames"])
                    first[name].setdefault(m, ans["frames"])  # accuracy from the first round
                    after[name] = ans
        for name in order:
            videos = [str((glove[m] if name == "colorglove" else bare[m]) / "video.avi") for m in motions]
            mem = workers[name].request(cmd="loop", videos=videos, frames=MEMORY_FRAMES)
            n = {m: min(len(first[name][m]), len(truth[m])) for m in motions}  # frame i against truth i, per clip
            rows = [f for m in motions for f in first[name][m][:n[m]]]
            acc = accuracy(rows, [t for m in motions for t in truth[m][:n[m]]])
            entry = {"frame_ms_median": float(np.median(ms[name])) if ms[name] else None,
                     "frame_ms_p95": float(np.percentile(ms[name], 95)) if ms[name] else None,
                     "frames_timed": len(ms[name]),
                     "rss_mb": mem["rss_mb"], "hwm_mb": mem["hwm_mb"], "memory_frames": mem["frames"],
                     "rss_anon_mb": mem.get("rss_anon_mb"), "rss_file_mb": mem.get("rss_file_mb"),
                     "rss_mb_after_clip": after[name]["rss_mb"], "rss_mb_loaded": workers[name].hello.get("rss_mb"),
                     **acc}
            if name != "colorglove":
                hands = [f.get("handedness") for f in rows if f.get("found")]
                entry["right_hand_rate"] = (sum(h == "Right" for h in hands) / len(hands)) if hands else None
            report[name] = entry
        cg = report["colorglove"]
        for name, short in (("mediapipe_lite", "lite"), ("mediapipe_full", "full")):
            mp_ = report[name]
            report[f"speed_ratio_{short}"] = (mp_["frame_ms_median"] / cg["frame_ms_median"]
                                              if mp_["frame_ms_median"] and cg["frame_ms_median"] else None)
            report[f"memory_ratio_{short}"] = (mp_["rss_mb"] / cg["rss_mb"] if mp_["rss_mb"] and cg["rss_mb"] else None)
        report.update(available=True, mediapipe=workers["mediapipe_lite"].hello.get("mediapipe"), core=core,
                      rounds=rounds, motions=list(motions), memory_frames=MEMORY_FRAMES,
                      note=(f"each tracker a process pinned to core {core}, clips in turns over {rounds} rounds; "
                            "ms per frame including decode; MediaPipe on bare-hand renders, colorglove on the gloved "
                            "renders of the same motions; memory after "
                            f"{MEMORY_FRAMES} frames; ratios = MediaPipe / colorglove"))
    finally:
        for w in workers.values():
            w.close()


def _tracked_memory(ctx: Context, videos: list[str], *, keep_compiler_pages: bool) -> tuple[dict, dict]:
    """(the worker's hello, its answer to ``loop``) for one tracking process of ``MEMORY_FRAMES`` frames."""
    name = "memory-compiler-kept" if keep_compiler_pages else "memory"
    w = start_colorglove(ctx.artifacts, bench_core(), ctx.out / "peer" / f"{name}.log",
                         keep_compiler_pages=keep_compiler_pages)
    try:
        if not w.hello.get("ready"):
            raise PeerError(f"colorglove's worker did not start: {w.hello.get('reason')}")
        return w.hello, w.request(cmd="loop", videos=videos, frames=MEMORY_FRAMES)
    finally:
        w.close()


def section_memory(ctx: Context) -> None:
    """``memory.tracking_rss_mb``: colorglove's VmRSS after ``MEMORY_FRAMES`` tracked frames (own process),
    as a user's tracker runs (the compiler's code pages given back after loading), and the same with
    them kept (``tracking_rss_mb_compiler_kept``), so that what the release buys stays visible."""
    motions = MOTIONS_QUICK if ctx.quick else MOTIONS
    videos = [str(clip_of(ctx, m) / "video.avi") for m in motions]
    hello, ans = _tracked_memory(ctx, videos, keep_compiler_pages=False)
    _, kept = _tracked_memory(ctx, videos, keep_compiler_pages=True)
    mem = ctx.report["memory"]
    mem.update(tracking_rss_mb=ans["rss_mb"], tracking_hwm_mb=ans["hwm_mb"], tracking_frames=ans["frames"],
               tracking_rss_mb_loaded=hello.get("rss_mb"),
               # VmRSS's two parts: the process's own memory, and the pages of mapped files (shared
               # libraries, the memory-mapped artifacts), which kernels fault in by different amounts
               tracking_rss_anon_mb=ans.get("rss_anon_mb"), tracking_rss_file_mb=ans.get("rss_file_mb"),
               tracking_rss_mb_compiler_kept=kept["rss_mb"], tracking_rss_file_mb_compiler_kept=kept.get("rss_file_mb"),
               tracking_clips=list(motions),
               tracking_note=(f"VmRSS / VmHWM of a process that loaded {ctx.artifacts.name} and tracked "
                              f"{ans['frames']} frames of the {' and '.join(motions)} clips (replayed), IK and "
                              "smoothing on; LLVM's code pages given back after loading as Tracker.from_artifacts "
                              "does (colorglove.runtime.compiler_pages); tracking_rss_mb_compiler_kept: a second "
                              "process with them kept"))


def markdown(r: dict) -> list[str]:
    """report.md's lines for the peer section and the tracking memory (empty when neither ran)."""
    from colorglove.pipeline.bench.plots import _f

    L: list[str] = []
    peer = r.get("peer") or {}
    mem = r.get("memory") or {}
    if peer.get("available") is False:
        L += ["## Peer: MediaPipe Hands", "", f"Not measured: {peer.get('reason')}", ""]
    elif peer.get("available"):
        L += ["## Peer: MediaPipe Hands, same run, one core", "",
              "| tracker | ms / frame median | p95 | RSS after "
              f"{peer.get('memory_frames')} frames (MB) | peak (MB) | found | root-relative MPJPE (mm) | "
              "Procrustes MPJPE (mm) | Procrustes scale |", "|---|---|---|---|---|---|---|---|---|"]
        for name, label in (("colorglove", "colorglove (glove)"),
                            ("mediapipe_lite", f"MediaPipe {peer.get('mediapipe')} lite (bare hand)"),
                            ("mediapipe_full", f"MediaPipe {peer.get('mediapipe')} full (bare hand)")):
            e = peer.get(name) or {}
            L.append(f"| {label} | {_f(e.get('frame_ms_median'), '.2f')} | {_f(e.get('frame_ms_p95'), '.2f')} | "
                     f"{_f(e.get('rss_mb'), '.0f')} | {_f(e.get('hwm_mb'), '.0f')} | {_f(e.get('found_rate'), '.2f')} | "
                     f"{_f(e.get('mpjpe_root_mm'))} | {_f(e.get('mpjpe_pa_mm'))} | {_f(e.get('pa_scale'), '.2f')} |")
        L += ["", f"MediaPipe / colorglove: time lite {_f(peer.get('speed_ratio_lite'), '.2f')}x, full "
              f"{_f(peer.get('speed_ratio_full'), '.2f')}x; memory lite {_f(peer.get('memory_ratio_lite'), '.2f')}x, "
              f"full {_f(peer.get('memory_ratio_full'), '.2f')}x (above 1: colorglove faster / leaner).  "
              f"Clips: {', '.join(peer.get('motions', []))}; {peer.get('note', '')}.", ""]
    if mem.get("tracking_rss_mb") is not None:
        L += [f"Tracking memory: {_f(mem.get('tracking_rss_mb'), '.0f')} MB resident (peak "
              f"{_f(mem.get('tracking_hwm_mb'), '.0f')} MB) after {mem.get('tracking_frames')} frames; "
              f"{_f(mem.get('tracking_rss_mb_loaded'), '.0f')} MB after loading; of the resident memory after the "
              f"frames, {_f(mem.get('tracking_rss_anon_mb'), '.0f')} MB is the process's own (RssAnon) and "
              f"{_f(mem.get('tracking_rss_file_mb'), '.0f')} MB mapped files (RssFile: libraries, artifacts).  "
              f"With the compiler's code pages kept resident (not given back after loading): "
              f"{_f(mem.get('tracking_rss_mb_compiler_kept'), '.0f')} MB.", ""]
    return L
