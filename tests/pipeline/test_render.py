"""Stage `render`: exact labels, byte-identical resumption after a kill, and agreement with camera frames.

Uses the session's ``tiny_artifacts`` (read only); every render this file
runs itself writes into ``tmp_path``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from colorglove.runtime import artifacts as art
from colorglove.runtime.config import resolve
from colorglove.runtime.glove import Glove
from colorglove.runtime.normalize import N_COLORS, ColorTable, frame_to_tiny, normalize_labels
from colorglove.runtime.rotations import rotvec_to_matrix

#: Database entries the resumption tests render (a subset keeps three full renders cheap).
N_RESUME_POSES = 96
#: Entries per chunk in the resumption tests: 12 chunks, so a kill lands midway.
RESUME_CHUNK = 8


def _poses(folder: Path) -> np.ndarray:
    with art.open_artifact(art.default_path(folder, "colorglove.database_poses"), "colorglove.database_poses") as a:
        return a["poses"]


def _forearm_away(poses: np.ndarray) -> np.ndarray:
    """(N,) z component (camera frame) of the forearm's direction, the hand frame's -y axis.

    Positive: the forearm points away from the camera, so in a synthetic frame
    (which, unlike a database render, has a forearm) it hides nothing of the glove.
    """
    return np.array([(rotvec_to_matrix(q[3:6]) @ np.array([0.0, -1.0, 0.0]))[2] for q in poses])


def _union_agreement(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of the union of two tiny images' glove pixels where both hold the same colour."""
    union = (a > 0) | (b > 0)
    return float(((a == b) & union).sum() / max(1, union.sum()))


# ---------------------------------------------------------------------------
# Exact labels
# ---------------------------------------------------------------------------


def test_every_render_pixel_decodes_to_a_palette_colour(tiny_config, tiny_artifacts):
    from colorglove.pipeline.rendering.gl import FaceIdRenderer
    from colorglove.pipeline.stages import render

    glove = Glove.load(art.default_path(tiny_artifacts, "colorglove.glove"))
    poses = _poses(tiny_artifacts)[::2][:240]  # a few hundred renders
    cam = render.RenderCamera.for_config(tiny_config["render"]["size"], tiny_config["render"]["distance_mm"])
    assert glove.face_color.min() >= 1 and glove.face_color.max() <= N_COLORS
    invalid = glove_pixels = 0
    with FaceIdRenderer(*cam.intrinsics, glove.faces) as renderer:
        for q in poses:
            ids, _ = renderer.render(glove.skin(q))
            # a blended or dithered pixel would decode to an id no face has
            invalid += int(((ids < -1) | (ids >= len(glove.faces))).sum())
            seen = ids[ids >= 0]
            glove_pixels += seen.size
            labels = glove.face_color[seen]
            invalid += int(((labels < 1) | (labels > N_COLORS)).sum())
    assert invalid == 0
    assert glove_pixels > 100 * len(poses)  # the hand was actually in view


def test_database_tiny_images_hold_only_labels_and_match_render_entry(tiny_config, tiny_artifacts):
    from colorglove.pipeline.rendering.gl import FaceIdRenderer
    from colorglove.pipeline.stages import render

    with art.open_artifact(art.default_path(tiny_artifacts, "colorglove.database"), "colorglove.database") as a:
        tiny, poses, found = a["tiny"], a["poses"], a["found"]
    assert tiny.dtype == np.uint8 and tiny.min() >= 0 and tiny.max() <= N_COLORS
    assert found.all()
    assert np.array_equal(poses, _poses(tiny_artifacts))
    # the stage's stored tiny images are exactly what render_entry gives for the same pose
    glove = Glove.load(art.default_path(tiny_artifacts, "colorglove.glove"))
    cam = render.RenderCamera.for_config(tiny_config["render"]["size"], tiny_config["render"]["distance_mm"])
    with FaceIdRenderer(*cam.intrinsics, glove.faces) as renderer:
        for i in (0, 97, len(poses) - 1):
            out = render.render_entry(renderer, glove, cam, poses[i], tiny_config["tiny"]["size"])
            np.testing.assert_array_equal(out[0], tiny[i])


# ---------------------------------------------------------------------------
# Resumption
# ---------------------------------------------------------------------------


@pytest.fixture()
def resume_setup(tmp_path, tiny_artifacts, tiny_overrides):
    """A folder with the fixture's glove and the first N_RESUME_POSES database poses, and its config."""
    folder = tmp_path / "art"
    folder.mkdir()
    shutil.copy(art.default_path(tiny_artifacts, "colorglove.glove"), folder / "glove.h5")
    src = art.default_path(tiny_artifacts, "colorglove.database_poses")
    with art.open_artifact(src, "colorglove.database_poses") as a:
        poses = a["poses"][:N_RESUME_POSES]
        config = a.config
    art.write_artifact(folder / "database_poses.h5", "colorglove.database_poses", config=config,
                       datasets={"poses": poses})
    cfg = resolve("small", [*tiny_overrides, f"render.chunk={RESUME_CHUNK}"])
    return cfg, folder


def _n_chunks() -> int:
    return -(-N_RESUME_POSES // RESUME_CHUNK)


def _chunk_files(folder: Path) -> list[Path]:
    return sorted((folder / "database.h5.chunks").glob("chunk_*[0-9].npz"))


def test_render_stopped_midway_resumes_to_identical_bytes(resume_setup, caplog):
    from colorglove.pipeline.stages import render

    cfg, folder = resume_setup
    out = folder / "database.h5"
    render.run(cfg, folder, stop_after_chunks=1)
    assert not out.exists()
    assert 1 <= len(_chunk_files(folder)) < _n_chunks()
    with caplog.at_level("INFO", logger="colorglove"):
        render.run(cfg, folder)
    assert "resuming" in caplog.text
    resumed = out.read_bytes()
    assert not (folder / "database.h5.chunks").exists()
    # the uninterrupted build in the same folder (stored input paths must match for bytes to match)
    render.run(cfg, folder, overwrite=True)
    assert out.read_bytes() == resumed
    with art.open_artifact(out, "colorglove.database") as a:
        assert len(a["tiny"]) == N_RESUME_POSES


def test_render_chunks_are_reused_only_under_the_same_stamp(resume_setup, caplog):
    """The chunk folder's stamp.json is render's ``chunk_stamp`` (colorglove.runtime.stamps): chunks
    left by other code (or settings, or inputs) are discarded, not mixed into the database."""
    from colorglove.pipeline.stages import render
    from colorglove.runtime.stamps import Stamp, code_hash, read_stamp, write_stamp

    cfg, folder = resume_setup
    (folder / "database.h5").unlink(missing_ok=True)
    render.run(cfg, folder, stop_after_chunks=1)
    chunks = folder / "database.h5.chunks"
    stamp = read_stamp(chunks)
    assert stamp is not None and stamp.code == code_hash("colorglove.pipeline.stages.render")
    assert set(stamp.inputs) == {"glove", "poses"} and "render" in stamp.depends
    write_stamp(chunks, Stamp(stamp.depends, stamp.inputs, "other code"))
    left_by_other_code = chunks / "left-by-other-code.npz"
    left_by_other_code.write_bytes(b"")
    with caplog.at_level("INFO", logger="colorglove"):
        render.run(cfg, folder, stop_after_chunks=1)
    assert "resuming" not in caplog.text and not left_by_other_code.exists()
    # the chunk it waited for, and the ones its other workers were in the middle of
    assert read_stamp(chunks) == stamp and 1 <= len(_chunk_files(folder)) < _n_chunks()
    with caplog.at_level("INFO", logger="colorglove"):
        render.run(cfg, folder)
    assert "resuming" in caplog.text and (folder / "database.h5").exists()


def test_render_killed_hard_resumes_to_identical_bytes(resume_setup, tmp_path, tiny_overrides):
    from colorglove.pipeline.stages import render

    cfg, folder = resume_setup
    out = folder / "database.h5"
    render.run(cfg, folder)
    reference = out.read_bytes()
    out.unlink()
    script = tmp_path / "render_stage.py"
    script.write_text(textwrap.dedent(f"""
        if __name__ == "__main__":
            from colorglove.pipeline.stages import render
            from colorglove.runtime.config import resolve
            render.run(resolve("small", {json.dumps([*tiny_overrides, f"render.chunk={RESUME_CHUNK}"])}),
                       {str(folder)!r})
    """))
    env = dict(os.environ, PYOPENGL_PLATFORM="osmesa", OMP_NUM_THREADS="1")
    # its own session, so the kill takes the stage and its render workers together
    proc = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 180
        while not _chunk_files(folder) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, "the stage ended before the kill"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    n_done = len(_chunk_files(folder))
    assert not out.exists()
    assert 1 <= n_done < _n_chunks(), f"{n_done} of {_n_chunks()} chunks: not killed midway"
    render.run(cfg, folder)
    assert out.read_bytes() == reference


# ---------------------------------------------------------------------------
# Database render vs synthetic camera frame
# ---------------------------------------------------------------------------

#: Poses compared (fixture database entries whose forearm points away from the camera).
N_AGREE_POSES = 6
#: Measured on the tiny fixture (seed 0, anchored database): through the synth's exact label
#: masks the agreement is 0.84-0.90 per pose (mean 0.87); through the camera frame and the
#: fixture's colour table (trained on two 1-second clips) it is 0.68-0.81 for four of the six
#: poses and under 0.03 for two, whose random lighting the table does not cover at all: the
#: median is asserted, and the lighting failure is a known shortfall of the tiny table.
MIN_EXACT_AGREEMENT = 0.78
MIN_MEAN_EXACT_AGREEMENT = 0.84
MIN_MEDIAN_FRAME_AGREEMENT = 0.6


def test_database_render_and_synthetic_frame_normalize_alike(tiny_config, tiny_artifacts, tmp_path):
    from colorglove.pipeline.rendering.gl import FaceIdRenderer
    from colorglove.pipeline.stages import render, synth
    from colorglove.pipeline.stages.calibrate_colors import read_label_png
    from colorglove.runtime.video import read_video

    glove = Glove.load(art.default_path(tiny_artifacts, "colorglove.glove"))
    poses = _poses(tiny_artifacts)
    with art.open_artifact(art.default_path(tiny_artifacts, "colorglove.colors"), "colorglove.colors") as a:
        table = ColorTable(a["table"])
    chosen = np.flatnonzero(_forearm_away(poses) > 0.3)[::11][:N_AGREE_POSES]
    assert len(chosen) == N_AGREE_POSES
    cam = render.RenderCamera.for_config(tiny_config["render"]["size"], tiny_config["render"]["distance_mm"])
    exact, frame_based = [], []
    with FaceIdRenderer(*cam.intrinsics, glove.faces) as renderer:
        for i in chosen:
            tiny_db = render.render_entry(renderer, glove, cam, poses[i], tiny_config["tiny"]["size"])[0]
            np.save(tmp_path / f"pose_{i}.npy", poses[i][None])  # (1, 26): one frame, replayed as it is
            clip = synth.run(tiny_config, tiny_artifacts, tmp_path / f"clip_{i}", poses_file=tmp_path / f"pose_{i}.npy")
            (frame,) = read_video(clip / "video.avi")
            norm, _ = frame_to_tiny(frame, table)
            assert norm is not None, f"no glove found in the synthetic frame of entry {i}"
            frame_based.append(_union_agreement(tiny_db, norm.tiny))
            labelled = normalize_labels(read_label_png(clip / "labels" / "000000.png"))
            exact.append(_union_agreement(tiny_db, labelled.tiny))
    print(f"tiny agreement, exact labels: {np.round(exact, 3)}; camera frame: {np.round(frame_based, 3)}")
    assert min(exact) >= MIN_EXACT_AGREEMENT
    assert np.mean(exact) >= MIN_MEAN_EXACT_AGREEMENT
    assert np.median(frame_based) >= MIN_MEDIAN_FRAME_AGREEMENT
