"""Timing of the offscreen renderers in pipeline.gl (prints medians, asserts nothing).

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_gl.py            # OSMesa, EGL, 2-worker pool
    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_gl.py --platform egl --no-pool

Mesh: a UV sphere of about 4,000 faces (the size of the glove mesh) with 20
patches in 10 colours, deformed and rotated anew for every render (vertices
change every frame, as for the skinned hand).  Each platform is timed in its
own subprocess, because a process can load OpenGL with one platform only.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "0")  # as in the render workers and the Makefile
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from pipeline import gl  # noqa: E402

N_RENDERS = 60
N_POOL_RENDERS = 600


def test_mesh():
    import trimesh

    m = trimesh.creation.uv_sphere(radius=60.0, count=[32, 32])
    vertices = np.asarray(m.vertices, np.float32)
    faces = np.asarray(m.faces, np.int32)
    rng = np.random.default_rng(0)
    # 20 patches: nearest of 20 random seed faces, 10 colours twice each.
    centroids = vertices[faces].mean(1)
    seeds = centroids[rng.choice(len(faces), 20, replace=False)]
    patch = np.argmin(((centroids[:, None] - seeds[None]) ** 2).sum(-1), axis=1)
    palette = rng.integers(0, 256, (10, 3), dtype=np.uint8)
    return vertices, faces, palette[patch % 10]


def poses(vertices, n, seed=1):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    out = []
    for r in Rotation.random(n, random_state=seed).as_matrix():
        v = vertices * rng.uniform(0.8, 1.2, 3) @ r.T
        out.append((v + [0.0, 0.0, 500.0]).astype(np.float32))
    return out


def median_ms(fn, args_list):
    fn(args_list[0])  # first render compiles shaders: not counted
    times = []
    for a in args_list:
        t = time.perf_counter()
        fn(a)
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def bench_platform(platform: str) -> dict:
    vertices, faces, colors = test_mesh()
    ps = poses(vertices, N_RENDERS)
    out = {"platform": platform, "faces": int(len(faces))}
    for size in (128, 160):
        f = 1.6 * size  # hand fills about half the image
        r = gl.FaceIdRenderer(size, size, f, f, (size - 1) / 2, (size - 1) / 2, faces, platform=platform)
        out[f"face_id_{size}x{size}_ms"] = median_ms(r.render, ps)
        r.close()
    r = gl.ShadedRenderer(640, 480, 800.0, 800.0, 319.5, 239.5, faces, platform=platform)
    rng = np.random.default_rng(2)
    lights = [gl.random_lighting(rng) for _ in ps]
    out["shaded_640x480_ms"] = median_ms(lambda i: r.render(ps[i], colors, lights[i]), list(range(len(ps))))
    r.close()
    return out


def bench_pool(platform: str, n_workers: int = 2) -> dict:
    vertices, faces, _ = test_mesh()
    ps = poses(vertices, N_POOL_RENDERS)
    args = (128, 128, 204.8, 204.8, 63.5, 63.5, faces)
    with gl.spawn_render_pool(n_workers, gl.init_face_id_worker, args, platform=platform) as pool:
        pool.map(gl.render_face_ids_in_worker, ps[: 2 * n_workers], chunksize=1)  # warm up every worker
        t = time.perf_counter()
        pool.map(gl.render_face_ids_in_worker, ps, chunksize=20)
        dt = time.perf_counter() - t
    return {
        "platform": platform,
        "workers": n_workers,
        "pool_face_id_128x128_ms_per_image": 1e3 * dt / len(ps),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--platform", choices=[p.value for p in gl.GLPlatform], help="time one platform in this process"
    )
    ap.add_argument("--no-pool", action="store_true", help="skip the 2-worker throughput run")
    ap.add_argument("--json", action="store_true", help="print one JSON line (used by the parent run)")
    a = ap.parse_args()
    if a.platform:
        result = bench_platform(a.platform)
        print(json.dumps(result) if a.json else result)
        return
    for platform in gl.GLPlatform:
        proc = subprocess.run(
            [sys.executable, __file__, "--platform", platform.value, "--json"], capture_output=True, text=True
        )
        if proc.returncode != 0:
            print(f"{platform.value}: failed: {proc.stderr.strip().splitlines()[-1:]}")
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        print(
            f"{platform.value:6s} ({r['faces']} faces)  FaceIdRenderer 128x128 {r['face_id_128x128_ms']:.2f} ms,"
            f" 160x160 {r['face_id_160x160_ms']:.2f} ms;  ShadedRenderer 640x480 {r['shaded_640x480_ms']:.1f} ms"
        )
    if not a.no_pool:
        r = bench_pool(gl.GLPlatform.OSMESA.value)
        print(
            f"osmesa 2 spawned workers, FaceIdRenderer 128x128: {r['pool_face_id_128x128_ms_per_image']:.2f} ms per image"
        )


if __name__ == "__main__":
    main()
