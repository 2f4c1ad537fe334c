"""Experiment: colour calibration from video vs masks vs the default table, under a plain and a warm camera.

python video_calib.py ART OUT
"""
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from colorglove.pipeline.bench.evaluate import evaluate_clip
from colorglove.pipeline.rendering.camera_effects import encode_video, read_video
from colorglove.pipeline.stages import calibrate_colors, calibrate_video, synth
from colorglove.pipeline.stages.calibrate_colors import evaluate, read_label_png
from colorglove.pipeline.stages.synth import make_motion
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import resolve, seed_for
from colorglove.runtime.glove import Glove
from colorglove.runtime.normalize import ColorTable

ART, OUT = Path(sys.argv[1]), Path(sys.argv[2])
OUT.mkdir(parents=True, exist_ok=True)
cfg = resolve("small")

glove = Glove.load(ART / "glove.h5")
poses = make_motion("medley", 240, 30.0, np.random.default_rng(seed_for(cfg, "exp:video-calib:user")),
                    glove.rest_keypoints)
away = np.repeat(poses[-1:], 90, axis=0).copy()
away[:, 0] += 4000.0  # 4 m to the side: the empty scene
np.save(OUT / "user.npy", np.concatenate([poses, away]))
user_video = synth.run(cfg, ART, OUT / "user-video", poses_file=OUT / "user.npy", background="cluttered",
                       seed_name="exp:video-calib:user")
test_clip = synth.run(cfg, ART, OUT / "test-medley", motion="medley", background="cluttered", seconds=4.0,
                      seed_name="exp:video-calib:test")

METHODS = sys.argv[3].split(",") if len(sys.argv) > 3 else ["a_default", "b_masks8", "c_video"]
CONDITIONS = {
    "as rendered": lambda f: f,
    # warm light / wrong white balance: red up, blue down (~2,800 K seen by a daylight-balanced camera)
    "warm": lambda f: np.clip(f.astype(np.float32) * np.array([0.62, 0.95, 1.3]), 0, 255).astype(np.uint8),
}

def transformed(clip, name, fn):
    dst = OUT / f"{clip.name}-{name.replace(' ', '_')}"
    if dst.exists():
        return dst
    dst.mkdir()
    frames = read_video(clip / "video.avi")
    encode_video((fn(f) for f in frames), dst / "video.avi", fps=30.0)
    for f in ("truth.jsonl", "meta.json"):
        shutil.copy(clip / f, dst / f)
    shutil.copytree(clip / "labels", dst / "labels")
    return dst

def pixel_acc(table, clip):
    frames = read_video(clip / "video.avi")[::10]
    labels = [read_label_png(clip / "labels" / f"{i:06d}.png") for i in range(0, 10 * len(frames), 10)]
    return evaluate(table, frames, labels)["glove_pixel_accuracy"]

results = {}
user_file = ART / "colors_user.h5"
for cname, fn in CONDITIONS.items():
    uv, tc = transformed(user_video, cname, fn), transformed(test_clip, cname, fn)
    row = {}
    for method in METHODS:
        if user_file.exists():
            user_file.unlink()
        if method == "b_masks8":
            calibrate_colors.run(cfg, ART, [uv], n_train=8, n_test=4, user=True, overwrite=True)
        elif method == "c_video":
            calibrate_video.run(cfg, ART, str(uv / "video.avi"), empty_seconds=3.0,
                                review=OUT / f"review-{cname.replace(' ', '_')}.png")
        path = user_file if user_file.exists() else ART / "colors.h5"
        with art.open_artifact(path, "colorglove.colors") as a:
            table = ColorTable(a["table"])
        m = evaluate_clip(ART, tc, variants=("ik_smooth",))["ik_smooth"]
        row[method] = {"mpjpe_mm": round(m["mpjpe_mm"], 2), "found": round(m["found_rate"], 3),
                       "glove_pixel_accuracy": round(pixel_acc(table, tc), 4)}
        print(cname, method, row[method], flush=True)
    results[cname] = row
if user_file.exists():
    user_file.unlink()
(OUT / f"results-{'-'.join(METHODS)}.json").write_text(json.dumps(results, indent=1))
print(json.dumps(results, indent=1))
