"""Section 4 of the bench, rendering: entries per second of the build's render; the RSS of two
render workers sampled over a long render (/proc/PID/status VmRSS); the
OpenGL micro-benchmarks (each platform in its own process: a process can
load OpenGL with one platform only); a contact sheet of one frame per clip.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.context import (
    GL_PLATFORMS,
    N_GL_RENDERS,
    REPO,
    RSS_SAMPLE_S,
    Context,
    proc_status_mb,
)
from colorglove.pipeline.bench.inputs import (
    artifact_path,
    clip_of,
    render_camera_of,
)


class RssSampler:
    """Samples VmRSS (MB) of a set of processes every ``period`` s in a thread: ``samples[pid] = [(t, mb)]``."""

    def __init__(self, pids: list[int], period: float = RSS_SAMPLE_S):
        self.pids, self.period = list(pids), period
        self.samples: dict[int, list[tuple[float, float]]] = {p: [] for p in self.pids}
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        while not self._stop.is_set():
            t = time.perf_counter() - self._t0
            for p in self.pids:
                mb = proc_status_mb(p, "VmRSS")
                if mb is not None:
                    self.samples[p].append((t, mb))
            self._stop.wait(self.period)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def long_render_rss(ctx: Context, n_entries: int) -> dict:
    """Render ``n_entries`` database poses with ``render.workers`` workers, sampling their RSS."""
    from colorglove.pipeline.rendering.gl import spawn_render_pool
    from colorglove.pipeline.stages import render
    from colorglove.runtime import artifacts as art

    rc = ctx.cfg["render"]
    with art.open_artifact(artifact_path(ctx, "colorglove.database_poses"), "colorglove.database_poses") as a:
        poses = a["poses"]
    poses = np.resize(poses, (n_entries, poses.shape[1]))  # repeats a small database to make the run long
    cam = render_camera_of(ctx)
    init = (str(artifact_path(ctx, "colorglove.glove")), cam.size, cam.focal_px, ctx.cfg["tiny"]["size"], rc["platform"])
    chunk = max(1, min(rc["chunk"], n_entries // (4 * rc["workers"]) or 1))
    batches = [poses[s : s + chunk] for s in range(0, n_entries, chunk)]
    before = {p.pid for p in multiprocessing.active_children()}
    with spawn_render_pool(rc["workers"], render._init_worker, init, platform=rc["platform"]) as pool:
        pids = [p.pid for p in multiprocessing.active_children() if p.pid not in before]
        pool.map(render._render_chunk, [poses[:1]] * rc["workers"], chunksize=1)  # start every worker
        with RssSampler(pids) as sampler:
            t0 = time.perf_counter()
            for _ in pool.imap(render._render_chunk, batches):
                pass
            dt = time.perf_counter() - t0
    series = {str(p): s for p, s in sampler.samples.items() if s}
    out = {"entries": n_entries, "workers": rc["workers"], "seconds": dt, "entries_per_s": n_entries / dt,
           "rss_mb_by_worker": {}}
    for p, s in series.items():
        mb = np.array([m for _, m in s])
        q = max(1, len(mb) // 4)
        out["rss_mb_by_worker"][p] = {"first_quarter": float(mb[:q].mean()), "last_quarter": float(mb[-q:].mean()),
                                      "max": float(mb.max()), "samples": int(len(mb))}
    if out["rss_mb_by_worker"]:
        out["rss_growth_mb"] = max(v["last_quarter"] - v["first_quarter"] for v in out["rss_mb_by_worker"].values())
        out["rss_max_mb"] = max(v["max"] for v in out["rss_mb_by_worker"].values())
    out["_series"] = series
    return out


# The GL micro-benchmarks (formerly bench/bench_gl.py): a UV sphere of about 4,000 faces
# (the glove mesh's size) with 20 patches in 10 colours, deformed and rotated anew for
# every render, as the skinned hand is.


def gl_test_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (V, 3) float32 mm, faces (F, 3) int32, face colours (F, 3) uint8)."""
    import trimesh

    m = trimesh.creation.uv_sphere(radius=60.0, count=[32, 32])
    vertices = np.asarray(m.vertices, np.float32)
    faces = np.asarray(m.faces, np.int32)
    rng = np.random.default_rng(0)
    centroids = vertices[faces].mean(1)
    seeds = centroids[rng.choice(len(faces), 20, replace=False)]
    patch = np.argmin(((centroids[:, None] - seeds[None]) ** 2).sum(-1), axis=1)
    palette = rng.integers(0, 256, (10, 3), dtype=np.uint8)
    return vertices, faces, palette[patch % 10]


def gl_test_poses(vertices: np.ndarray, n: int, seed: int = 1) -> list[np.ndarray]:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    out = []
    for r in Rotation.random(n, random_state=seed).as_matrix():
        v = vertices * rng.uniform(0.8, 1.2, 3) @ r.T
        out.append((v + [0.0, 0.0, 500.0]).astype(np.float32))
    return out


def _median_ms(fn, args_list) -> float:
    fn(args_list[0])  # the first render compiles shaders: not counted
    times = []
    for a in args_list:
        t = time.perf_counter()
        fn(a)
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def gl_bench_platform(platform: str, n_renders: int = N_GL_RENDERS) -> dict:
    """Median ms of FaceIdRenderer at 128 and 160 px and ShadedRenderer at 640x480 (this process's platform)."""
    from colorglove.pipeline.rendering import gl

    vertices, faces, colors = gl_test_mesh()
    ps = gl_test_poses(vertices, n_renders)
    out = {"platform": platform, "faces": int(len(faces))}
    for size in (128, 160):
        f = 1.6 * size  # the hand fills about half the image
        r = gl.FaceIdRenderer(size, size, f, f, (size - 1) / 2, (size - 1) / 2, faces, platform=platform)
        out[f"face_id_{size}x{size}_ms"] = _median_ms(r.render, ps)
        r.close()
    r = gl.ShadedRenderer(640, 480, 800.0, 800.0, 319.5, 239.5, faces, platform=platform)
    rng = np.random.default_rng(2)
    lights = [gl.random_lighting(rng) for _ in ps]
    out["shaded_640x480_ms"] = _median_ms(lambda i: r.render(ps[i], colors, lights[i]), list(range(len(ps))))
    r.close()
    return out


def gl_bench_pool(platform: str, n_renders: int, n_workers: int = 2) -> dict:
    """Throughput of FaceIdRenderer 128x128 in ``n_workers`` spawned workers: ms per image."""
    from colorglove.pipeline.rendering import gl

    vertices, faces, _ = gl_test_mesh()
    ps = gl_test_poses(vertices, n_renders)
    args = (128, 128, 204.8, 204.8, 63.5, 63.5, faces)
    with gl.spawn_render_pool(n_workers, gl.init_face_id_worker, args, platform=platform) as pool:
        pool.map(gl.render_face_ids_in_worker, ps[: 2 * n_workers], chunksize=1)  # warm up every worker
        t = time.perf_counter()
        pool.map(gl.render_face_ids_in_worker, ps, chunksize=20)
        dt = time.perf_counter() - t
    return {"platform": platform, "workers": n_workers, "pool_face_id_128x128_ms_per_image": 1e3 * dt / len(ps)}


def gl_micro(n_renders: int, n_pool_renders: int) -> dict:
    """Every platform in its own process, then the 2-worker pool on OSMesa."""
    out: dict = {}
    for plat in GL_PLATFORMS:
        proc = subprocess.run(
            [sys.executable, "-m", "colorglove.pipeline.bench.rendering", "--gl-platform", plat, "--renders", str(n_renders)],
            capture_output=True, text=True,
            cwd=REPO, env=dict(os.environ, PYOPENGL_PLATFORM=plat),
        )
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            out[plat] = {"error": tail}
            continue
        out[plat] = json.loads(proc.stdout.strip().splitlines()[-1])
    out["pool"] = gl_bench_pool("osmesa", n_pool_renders)
    return out


def _contact_frames(ctx: Context) -> list[tuple[str, np.ndarray]]:
    """(clip name, middle frame BGR) of every clip rendered so far."""
    from itertools import islice

    from colorglove.pipeline.stages.synth import read_truth
    from colorglove.runtime.video import open_source

    frames = []
    for name, folder in sorted(ctx.cache.get("clips", {}).items()):
        middle = len(read_truth(folder)) // 2  # one truth line per frame
        for _, _, frame in islice(open_source(str(Path(folder) / "video.avi")), middle, middle + 1):
            frames.append((name, frame))
    return frames


def section_rendering(ctx: Context) -> None:
    """Entries per second, workers' memory over a long render, GL micro-benchmarks, contact sheet."""
    from colorglove.pipeline.bench import plots as bench_plots

    rd = ctx.report["rendering"]
    b = ctx.report["build"]
    if b.get("rebuilt", {}).get("render"):
        rd["entries_per_s_build"] = ctx.cfg["poses"]["n_database"] / b["seconds"]["render"]
    else:
        rd["entries_per_s_build"] = None
        ctx.report["notes"]["rendering"] = "render was current: entries per second come from the long-render run"
    long = long_render_rss(ctx, ctx.sizes.rss_render_entries)
    series = long.pop("_series")
    rd["long_render"] = long
    ctx.plots.append(bench_plots.render_rss(series, ctx.out / "render_rss.png"))
    rd["gl"] = gl_micro(ctx.sizes.gl_renders, ctx.sizes.gl_pool_renders)
    # one frame of each motion and background kind (the tracking section renders the clips)
    clip_of(ctx, "medley")
    for m in ctx.sizes.cluttered[:1]:
        clip_of(ctx, m, "cluttered")
    frames = _contact_frames(ctx)
    ctx.plots.append(bench_plots.contact_sheet(frames, ctx.out / "contact_sheet.png"))
    rd["contact_sheet_clips"] = [n for n, _ in frames]
    ctx.report["notes"]["contact_sheet"] = "background kind 'image' needs a user photo (synth --background-image)"


def _main(argv: list[str]) -> int:
    """``python -m colorglove.pipeline.bench.rendering --gl-platform P``: one platform's GL micro-benchmark as a JSON line."""
    import argparse

    ap = argparse.ArgumentParser(description="GL micro-benchmark of one platform (run by the bench)")
    ap.add_argument("--gl-platform", choices=GL_PLATFORMS, required=True)
    ap.add_argument("--renders", type=int, default=N_GL_RENDERS)
    a = ap.parse_args(argv)
    print(json.dumps(gl_bench_platform(a.gl_platform, a.renders)))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("LP_NUM_THREADS", "0")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(_main(sys.argv[1:]))
