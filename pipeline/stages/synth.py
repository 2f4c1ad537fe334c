"""Stage `synth`: synthetic webcam footage of the gloved hand, with ground truth.

For one motion (``colorglove.pipeline.authoring.motions``) and one background kind it writes a
folder:

- ``video.avi``: 640x480 MJPG at 30 fps (what most webcams deliver);
- ``truth.jsonl``: the output schema's header (``colorglove.runtime.output``), then one
  frame record per frame: index, timestamp_s, the 26 pose parameters, the 21
  keypoints in mm (camera frame) and in pixels, per-patch pixel counts and visibility;
- ``labels/NNNNNN.png``: the exact per-pixel label mask of each frame
  (0 background, 1..10 glove colours), in the palette PNG format that
  ``calibrate-colors`` reads (``colorglove.pipeline.stages.calibrate_colors``);
- ``meta.json``: camera intrinsics, fps, motion, background, seed, glove hash;
- ``stamp.json``: what made it (``clip_stamp``; ``colorglove.runtime.stamps``): the clip is
  current, and skipped, while that is unchanged.

Each frame: the glove mesh (plus a skin-coloured forearm past the cuff) is
skinned at two sub-frame poses spread over the exposure, shaded under a
lighting that drifts slowly through the clip, composited over the
background, averaged (motion blur), and given signal-dependent sensor noise.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from colorglove.pipeline.authoring.motions import MOTIONS, make_motion
from colorglove.pipeline.rendering import camera_effects as fx
from colorglove.pipeline.stages.calibrate_colors import write_label_png
from colorglove.runtime import artifacts as art
from colorglove.runtime import output
from colorglove.runtime.camera import Camera
from colorglove.runtime.config import Config, seed_for
from colorglove.runtime.errors import InputError
from colorglove.runtime.glove import SKIN_RGB, Glove
from colorglove.runtime.hand import Part, forward_kinematics
from colorglove.runtime.stamps import Stamp, code_hash, file_sha256, write_stamp
from colorglove.runtime.stamps import is_current as stamp_is_current

log = logging.getLogger("colorglove")

FOREARM_LENGTH_MM = 160.0
MIN_VISIBLE_PIXELS = 3


#: The ``[synth]`` keys a clip is made with (besides its length: ``frames``).
CLIP_KEYS = ("width", "height", "focal_mm", "sensor_width_mm", "fps")


def camera_for(cfg: Config) -> Camera:
    """The synthetic webcam of ``[synth]`` (what the build also writes as the tracker's camera.h5)."""
    s = cfg["synth"]
    return Camera.from_lens(s["width"], s["height"], s["focal_mm"], s["sensor_width_mm"])


def forearm_mesh(glove: Glove, segments: int = 24) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A skin-coloured cylinder continuing the cuff proximally: (vertices, faces, weights) in the hand frame.

    It starts 10 mm inside the cuff (so no gap shows) and is rigid with the palm.
    """
    v = glove.rest_vertices
    y0 = float(v[:, 1].min())
    ring = v[v[:, 1] < y0 + 12.0]
    centre = ring[:, [0, 2]].mean(axis=0)
    radii = np.linalg.norm(ring[:, [0, 2]] - centre, axis=1)
    rx = float(np.abs(ring[:, 0] - centre[0]).max()) * 0.97
    rz = float(np.abs(ring[:, 2] - centre[1]).max()) * 0.97
    if not np.isfinite(radii).all():
        raise InputError("glove mesh has no cuff to attach a forearm to")
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ys = [y0 + 10.0, y0 - FOREARM_LENGTH_MM]
    verts = np.array([(centre[0] + rx * np.cos(a), y, centre[1] + rz * np.sin(a)) for y in ys for a in ang])
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [(i, j, segments + i), (j, segments + j, segments + i)]
    weights = np.zeros((len(verts), 16), np.float32)
    weights[:, Part.PALM] = 1.0
    return verts.astype(np.float32), np.array(faces, np.int32), weights


def run(
    cfg: Config,
    artifacts: Path | str,
    out: Path | str,
    *,
    motion: str = "medley",
    background: str | None = None,
    poses_file: Path | str | None = None,
    background_image: Path | str | None = None,
    seconds: float | None = None,
    seed_name: str | None = None,
    overwrite: bool = False,
    bare_hand: bool = False,
    webcam: str | None = None,
) -> Path:
    """Render one clip into folder ``out``; returns it.

    ``webcam``: a ``camera_effects.WEBCAM_CONDITIONS`` name (docs/webcam.md): the same clip (same
    seed, motion, light, background) seen through that webcam's colour; test material only.

    The clip's randomness (motion, lighting, background, noise) is seeded from
    the config's seed and ``seed_name`` (default ``synth:<motion>:<background>``),
    so training clips pass their own name and never repeat a test clip.

    bare_hand: render the glove's faces in the skin tone of the forearm (``SKIN_RGB``) instead of
    its colours: the same motion, lighting, background, noise and seed (the seed does not depend
    on it, and every random draw happens in the same order), so the clip is the gloved one's
    twin for a bare-hand tracker (MediaPipe in the bench's ``peer`` section).  Its truth.jsonl is
    the gloved clip's; it writes no ``labels/`` (there are no glove colours to label) and its
    meta.json says ``"bare_hand": true``.
    """
    from colorglove.pipeline.rendering.gl import ShadedRenderer, random_lighting

    out = Path(out)
    background = background or cfg["synth"]["background"]
    if motion not in MOTIONS and poses_file is None:
        raise InputError(f"unknown motion {motion!r}; known: {', '.join(MOTIONS)} (or give --poses FILE)")
    cam_model = fx.webcam_condition(webcam) if webcam else None  # an unknown name fails before any work
    glove_path = art.default_path(artifacts, "colorglove.glove")
    glove = Glove.load(glove_path)
    camera = camera_for(cfg)
    fps = cfg["synth"]["fps"]
    n = int(round((seconds or cfg["synth"]["seconds"]) * fps))
    name = Path(poses_file).stem if poses_file else motion
    seed = seed_for(cfg, seed_name or f"synth:{name}:{background}")
    meta = {
        "motion": name, "background": background, "fps": fps, "frames": n, "seed": seed,
        "camera": {"width": camera.width, "height": camera.height, "fx": camera.fx, "fy": camera.fy,
                   "cx": camera.cx, "cy": camera.cy},
        "glove_hash": art.read_content_hash(glove_path),
        **({"bare_hand": True} if bare_hand else {}),  # absent when gloved: older clips stay current
    }
    inputs = {"glove": meta["glove_hash"]}
    if poses_file is not None:
        if not Path(poses_file).exists():
            raise InputError(f"pose file {poses_file} does not exist")
        meta["poses_sha256"] = inputs["poses"] = file_sha256(poses_file)
    if background_image is not None and Path(background_image).is_file():
        inputs["background_image"] = file_sha256(background_image)
    # A replayed clip's length is its sequence's (known once loaded), so it is not in its stamp.
    extra = {"motion": name, "background": background, "seed": seed,
             **({"frames": n} if poses_file is None else {}), **({"bare_hand": True} if bare_hand else {})}
    if cam_model is not None:  # only then, so clips without one keep their meta and stamp
        meta["webcam"] = extra["webcam"] = webcam
    stamp = clip_stamp(cfg, extra, inputs)
    if not overwrite and stamp_is_current(out, stamp):
        log.info("%s is current; skipping (use --overwrite to rebuild)", out)
        return out
    if not overwrite and _made_before_stamps(out, meta, replayed=poses_file is not None):
        write_stamp(out / "stamp.json", stamp)
        log.info("%s is current (made before clips had a stamp; stamp added)", out)
        return out
    rng = np.random.default_rng(seed)
    if poses_file is not None:
        poses = load_pose_sequence(poses_file, n, fps, rng, glove)
        n = len(poses)
        meta["frames"] = n
    else:
        poses = make_motion(motion, n, fps, rng, glove.rest_keypoints)
    # Sub-frame poses a third of a frame earlier: motion blur over an exposure of
    # about 1/90 s (a webcam in a lit room); rotations interpolate component-wise,
    # fine for the few degrees between frames.
    earlier = np.concatenate([poses[:1], poses[1:] - (poses[1:] - poses[:-1]) / 3.0])
    fa_v, fa_f, fa_w = forearm_mesh(glove)
    n_glove_v = len(glove.rest_vertices)
    rest = np.concatenate([glove.rest_vertices, fa_v])
    weights = np.concatenate([glove.weights, fa_w])
    faces = np.concatenate([glove.faces, fa_f + n_glove_v])
    glove_rgb = (np.repeat(SKIN_RGB[None], len(glove.faces), axis=0) if bare_hand
                 else glove.palette_rgb[glove.face_color])
    face_rgb = np.concatenate([glove_rgb, np.repeat(SKIN_RGB[None], len(fa_f), axis=0)])
    face_label = np.concatenate([glove.face_color, np.zeros(len(fa_f), np.uint8)]).astype(np.uint8)
    face_patch = np.concatenate([glove.face_patch, np.full(len(fa_f), -1, np.int16)])
    image = cv2.imread(str(background_image)) if background_image else None
    if background == "image" and image is None:
        raise InputError(f"background 'image' needs a readable --background-image, got {background_image}")
    bg = fx.make_background(background, rng, camera.width, camera.height, image=image)
    light_a, light_b = random_lighting(rng), random_lighting(rng)
    # The webcam's own randomness (gain noise, exposure phase) has its own stream, so the scene
    # and its default noise are those of the clip without --webcam.
    cam_rng = np.random.default_rng(seed_for(cfg, f"webcam:{webcam}:{name}:{background}")) if cam_model else None
    cam_phase = float(cam_rng.uniform(0, 2 * np.pi)) if cam_model else 0.0

    _refuse_foreign(out)
    tmp = out.with_name(out.name + ".partial")
    _refuse_foreign(tmp, need_meta=False)  # a ".partial" folder is removed only when it is a clip this stage left
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp if bare_hand else tmp / "labels").mkdir(parents=True)
    renderer = ShadedRenderer(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy, faces)
    from colorglove.pipeline.rendering.gl import Lighting
    from colorglove.runtime.hand import bone_transforms, skin

    skeleton = glove.skeleton
    truth_lines = []

    def frames():
        from colorglove.runtime.progress import progress

        for i in progress(range(n), desc=f"synth {name}/{background}", unit="frame", leave=False):
            s = i / max(1, n - 1)
            light = Lighting(
                key_direction=tuple(np.asarray(light_a.key_direction) * (1 - s) + np.asarray(light_b.key_direction) * s),
                key_intensity=light_a.key_intensity * (1 - s) + light_b.key_intensity * s,
                color_temperature_k=light_a.color_temperature_k * (1 - s) + light_b.color_temperature_k * s,
                ambient=light_a.ambient * (1 - s) + light_b.ambient * s,
                specular=light_a.specular,
            )
            subframes = []
            ids_now = None
            for q in (earlier[i], poses[i]):
                verts = skin(rest, weights, bone_transforms(q, skeleton))
                rgb, ids, mask = renderer.render(verts, face_rgb, light)
                subframes.append(fx.composite(rgb, mask, bg, feather_px=0.6))
                ids_now = ids
            frame = fx.add_sensor_noise(fx.blend_subframes(subframes), rng)
            if cam_model is not None:
                frame = fx.apply_webcam(frame, cam_model, cam_rng, i / fps, cam_phase)
            labels = np.where(ids_now >= 0, face_label[np.maximum(ids_now, 0)], 0).astype(np.uint8)
            if not bare_hand:
                write_label_png(tmp / "labels" / f"{i:06d}.png", labels, glove.palette_rgb[1:])
            truth_lines.append(truth_record(i, fps, poses[i], ids_now, face_patch, glove.n_patches, skeleton, camera))
            yield frame

    stream = frames()
    if cam_model is not None and cam_model.h264_crf is not None:  # over the clip, not per frame
        stream = fx.h264_roundtrip(stream, cam_model.h264_crf, fps=fps)
    fx.encode_video(stream, tmp / "video.avi", fps=fps)
    renderer.close()
    with (tmp / "truth.jsonl").open("w") as f:
        f.write(output.dumps(output.header_record(camera, fmt="colorglove.truth", source=name, fps=fps,
                                                  motion=name, background=background, seed=seed)) + "\n")
        for line in truth_lines:
            f.write(output.dumps(line) + "\n")
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    write_stamp(tmp / "stamp.json", stamp)
    _refuse_foreign(out)  # checked again: a user may have put files there while we rendered
    if out.exists():
        old = out.with_name(f"{out.name}.old-{os.getpid()}")
        os.replace(out, old)  # the new clip replaces the old one only once it is complete
        os.replace(tmp, out)
        shutil.rmtree(old)
    else:
        os.replace(tmp, out)
    return out


def _made_before_stamps(out: Path, meta: dict, *, replayed: bool) -> bool:
    """A clip written before clips had a ``stamp.json`` whose ``meta.json`` is the one this call
    would write: current by the rule of that time (so the build does not re-render every clip
    once after the stamps came in: an hour for the full letter library)."""
    if (out / "stamp.json").exists() or not (out / "meta.json").is_file() or not (out / "video.avi").is_file():
        return False
    try:
        old = json.loads((out / "meta.json").read_text())
    except ValueError:
        return False
    if replayed and isinstance(old, dict):
        old["frames"] = meta["frames"]  # a replayed clip's length is its sequence's
    return old == meta


def clip_stamp(cfg: Config, extra: dict, inputs: dict[str, str]) -> Stamp:
    """A clip's stamp: the ``CLIP_KEYS`` of ``[synth]``, ``extra`` (motion, background, seed, frames),
    the content hashes ``inputs`` (glove, pose file, background image) and the code of this module
    and what it imports."""
    return Stamp(depends={"synth": {k: cfg["synth"][k] for k in CLIP_KEYS}, "extra": extra}, inputs=inputs,
                 code=code_hash(__name__))


#: What a clip folder holds (everything ``run`` writes); nothing else is ever deleted.
CLIP_FILES = frozenset({"video.avi", "video.partial.avi",  # encode_video's own temporary, left by a kill
                        "truth.jsonl", "labels", "meta.json", "stamp.json",
                        "tracked.npz", "tracked.partial.npz"})  # the letter library's cache of the tracked clip


def _refuse_foreign(folder: Path, need_meta: bool = True) -> None:
    """Refuse to replace ``folder`` when it holds anything this stage did not write (a finished
    clip has meta.json, written last; a killed run's ``.partial`` folder need not)."""
    if not folder.exists():
        return
    if not folder.is_dir():
        raise InputError(f"{folder} exists and is not a folder; synth writes a clip folder there")
    foreign = sorted(p.name for p in folder.iterdir() if p.name not in CLIP_FILES)
    labels = folder / "labels"
    if labels.is_dir():
        foreign += [f"labels/{p.name}" for p in labels.iterdir() if not (p.suffix == ".png" and p.stem.isdigit())]
    if foreign or (need_meta and any(folder.iterdir()) and not (folder / "meta.json").exists()):
        shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "") if foreign else "no meta.json"
        raise InputError(f"{folder} holds files synth did not write ({shown}); refusing to replace it "
                         f"(give a new or empty folder)")


def truth_record(i, fps, q, face_ids, face_patch, n_patches, skeleton, camera) -> dict:
    """One frame record of truth.jsonl: the schema's frame fields (``colorglove.runtime.output``) plus
    per-patch pixel counts and visibility."""
    kp = forward_kinematics(q, skeleton)
    ids = face_ids[face_ids >= 0]
    patch = face_patch[ids]
    count = np.bincount(patch[patch >= 0].astype(np.int64), minlength=n_patches)
    return {
        "type": "frame",
        "index": i,
        "timestamp_s": round(i / fps, 6),
        "found": True,
        **output.pose_fields(q, kp, camera.project(kp)),
        "patch_pixels": count.tolist(),
        "patch_visible": (count >= MIN_VISIBLE_PIXELS).tolist(),
    }


def load_pose_sequence(path: Path | str, n: int | None, fps: float, rng, glove: Glove) -> np.ndarray:
    """Poses to replay: a fitted-poses artifact (``fit-keypoints``), or .npy of (T, 26) or (T, 20).

    Finger-only sequences (T, 20) and fitted sequences (whose global pose is
    in another camera's frame) get this project's global motion at a desk
    distance; a (T, 26) .npy is replayed as it is.
    """
    from colorglove.pipeline.authoring.motions import assemble, global_trajectory

    path = Path(path)
    if not path.exists():
        raise InputError(f"pose file {path} does not exist")
    if path.suffix == ".h5":
        with art.open_artifact(path, "colorglove.fitted_poses") as a:
            fingers = a["poses"][:, 6:26]
    else:
        arr = np.load(path)
        if arr.ndim != 2 or arr.shape[1] not in (20, 26):
            raise InputError(f"{path}: expected a (T, 26) or (T, 20) array of poses, got shape {arr.shape}")
        if arr.shape[1] == 26:
            return arr.astype(np.float64)
        fingers = arr
    if n:
        fingers = fingers[:n]
    c, r = global_trajectory(len(fingers), fps, rng, amount=0.4, spin=0.5)
    return assemble(fingers, c, r, glove.rest_keypoints)


def read_truth(folder: Path | str) -> list[dict]:
    """The frame records of a clip's truth.jsonl (its header skipped; clips from before the header read too)."""
    return output.read_jsonl(Path(folder) / "truth.jsonl")[1]
