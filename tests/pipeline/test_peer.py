"""The bench's peer (MediaPipe Hands) and tracking-memory sections, and bare-hand clips.

The runner's pose conversion and the accuracy measures are checked on fixed inputs; the section
on the tiny preset without the peer environment says so and the bench goes on; with
``.venv-peer`` present (``make peer-setup``) MediaPipe runs on a short bare-hand clip; the
bare-hand render has no glove colours and the gloved render's silhouette.
"""

from __future__ import annotations

import importlib.util
import json

import cv2
import numpy as np
import pytest

from colorglove.pipeline.bench import peer
from colorglove.runtime.hand_layout import Keypoint

#: MediaPipe's HandLandmark names in its documented order (mediapipe/python/solutions/hands.py).
MEDIAPIPE_LANDMARKS = [
    "WRIST", "THUMB_CMC", "THUMB_MCP", "THUMB_IP", "THUMB_TIP",
    "INDEX_FINGER_MCP", "INDEX_FINGER_PIP", "INDEX_FINGER_DIP", "INDEX_FINGER_TIP",
    "MIDDLE_FINGER_MCP", "MIDDLE_FINGER_PIP", "MIDDLE_FINGER_DIP", "MIDDLE_FINGER_TIP",
    "RING_FINGER_MCP", "RING_FINGER_PIP", "RING_FINGER_DIP", "RING_FINGER_TIP",
    "PINKY_MCP", "PINKY_PIP", "PINKY_DIP", "PINKY_TIP",
]


def _runner():
    spec = importlib.util.spec_from_file_location("mediapipe_runner", peer.RUNNER)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_runner_imports_nothing_of_colorglove():
    # It runs in the peer's environment, where colorglove (and numpy >= 2) are not installed.
    import ast

    tree = ast.parse(peer.RUNNER.read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert imported <= {"__future__", "argparse", "json", "os", "sys", "time", "select", "numpy", "cv2",
                        "mediapipe"}, imported


def test_runner_joint_order_matches_mediapipe_names():
    runner = _runner()
    for mp_index, mp_name in enumerate(MEDIAPIPE_LANDMARKS):
        ours = Keypoint(runner.MP_TO_OURS[mp_index]).name
        assert ours == mp_name.replace("_FINGER", "").replace("PINKY", "LITTLE"), (mp_index, mp_name, ours)


def test_runner_converts_metres_order_and_handedness():
    runner = _runner()
    world = np.arange(63, dtype=float).reshape(21, 3) / 1000.0 - 0.03  # metres, distinct per joint
    kp, hand = runner.to_colorglove(world.tolist(), "Left", mirrored=False)
    np.testing.assert_allclose(kp, world * 1000.0)  # mm, MediaPipe's order is ours
    assert hand == "Right"  # unmirrored, MediaPipe names a right hand "Left"
    kp_m, hand_m = runner.to_colorglove(world.tolist(), "Right", mirrored=True)
    assert hand_m == "Right"
    np.testing.assert_allclose(kp_m[:, 0], -world[:, 0] * 1000.0)  # mirrored x back to the camera's
    np.testing.assert_allclose(kp_m[:, 1:], world[:, 1:] * 1000.0)
    with pytest.raises(ValueError):
        runner.to_colorglove(world[:20].tolist(), "Left", mirrored=False)


def test_procrustes_and_root_relative_errors():
    rng = np.random.default_rng(7)
    truth = rng.normal(scale=40.0, size=(21, 3)) + [0.0, 0.0, 500.0]
    angle = 0.7
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    moved = 0.9 * truth @ rot.T + [10.0, -20.0, 30.0]
    e = peer.pose_errors(moved, truth)
    assert e["pa"] < 1e-9 and abs(e["scale"] - 1 / 0.9) < 1e-9
    assert e["root"] > 5.0  # rotated and scaled: not aligned by moving to the wrist alone
    shifted = peer.pose_errors(truth + [3.0, 4.0, -100.0], truth)
    assert shifted["root"] < 1e-9 and shifted["pa"] < 1e-9
    # One joint off by 21 mm: root-relative mean over the 20 non-root joints is 21 / 20.
    off = truth.copy()
    off[8] += [21.0, 0.0, 0.0]
    assert abs(peer.pose_errors(off, truth)["root"] - 21.0 / 20) < 1e-9
    acc = peer.accuracy([{"found": True, "keypoints_mm": off.tolist()}, {"found": False, "keypoints_mm": None}],
                        [{"keypoints_mm": truth.tolist()}, {"keypoints_mm": truth.tolist()}])
    assert acc["found_rate"] == 0.5 and abs(acc["mpjpe_root_mm"] - 1.05) < 1e-9


def test_missing_peer_environment_is_a_reason(monkeypatch, tmp_path):
    monkeypatch.setenv(peer.PEER_PYTHON_ENV, str(tmp_path / "nowhere" / "python"))
    reason = peer.peer_unavailable()
    assert reason and "nowhere" in reason


@pytest.fixture(scope="module")
def clip_pair(tmp_path_factory, tiny_config, tiny_artifacts):
    from colorglove.pipeline.stages import synth

    out = tmp_path_factory.mktemp("bare")
    gloved = synth.run(tiny_config, tiny_artifacts, out / "gloved", motion="medley", seconds=0.4)
    bare = synth.run(tiny_config, tiny_artifacts, out / "bare", motion="medley", seconds=0.4, bare_hand=True)
    return gloved, bare


def _frames(video):
    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            return frames
        frames.append(f)


def test_bare_hand_clip_has_no_glove_colours_and_the_gloved_silhouette(clip_pair, tiny_artifacts):
    from colorglove.pipeline.stages.calibrate_colors import read_label_png
    from colorglove.runtime.tracker import Tracker

    gloved, bare = clip_pair
    table = Tracker.from_artifacts(tiny_artifacts).table
    assert json.loads((bare / "meta.json").read_text())["bare_hand"] is True
    assert json.loads((bare / "meta.json").read_text())["seed"] == json.loads((gloved / "meta.json").read_text())["seed"]
    assert (bare / "truth.jsonl").read_text() == (gloved / "truth.jsonl").read_text()
    assert not (bare / "labels").exists()
    g_frames, b_frames = _frames(gloved / "video.avi"), _frames(bare / "video.avi")
    assert len(g_frames) == len(b_frames) == 12
    kernel = np.ones((31, 31), np.uint8)
    for i, (g, b) in enumerate(zip(g_frames, b_frames, strict=True)):
        hand = read_label_png(gloved / "labels" / f"{i:06d}.png") > 0
        assert hand.sum() > 200
        glove_px_gloved = int((table.classify(g) > 0).sum())
        bare_labels = table.classify(b)
        assert glove_px_gloved > 0.5 * hand.sum()
        # Skin is background to the colour table, but for stray pixels where the blurred edge or the
        # noise happens to fall in a glove colour's cell (a few percent, as on the gloved clips'
        # bare forearm): no patch-sized blob of any colour.
        assert (bare_labels > 0).sum() < 0.05 * glove_px_gloved, (i, int((bare_labels > 0).sum()), glove_px_gloved)
        for c in range(1, int(bare_labels.max()) + 1):
            n, _, stats, _ = cv2.connectedComponentsWithStats((bare_labels == c).astype(np.uint8))
            assert n == 1 or stats[1:, cv2.CC_STAT_AREA].max() < 40, (i, c, stats[1:, cv2.CC_STAT_AREA].max())
        # Same background, light and noise: the frames differ only where the hand is (the label
        # mask is the exposure's last sub-frame; motion blur spreads the hand over the earlier one).
        near = cv2.dilate(hand.astype(np.uint8), kernel) > 0
        differs = np.abs(g.astype(int) - b.astype(int)).max(axis=2) > 40
        assert differs[~near].mean() < 0.001
        assert differs[hand].mean() > 0.3  # the glove's colours became skin inside the silhouette
        # ... and skin there: red above green above blue, like SKIN_RGB under any light.
        inner = cv2.erode(hand.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        px = b[inner].astype(int)  # BGR
        assert ((px[:, 2] > px[:, 1]) & (px[:, 1] > px[:, 0])).mean() > 0.9


def _peer_ready() -> str | None:
    reason = peer.peer_unavailable()
    if reason:
        return reason
    import subprocess

    probe = subprocess.run([str(peer.peer_python()), "-c", "import mediapipe"], capture_output=True, text=True)
    return None if probe.returncode == 0 else f"mediapipe does not import in {peer.peer_python()}: {probe.stderr[-200:]}"


def test_mediapipe_tracks_the_bare_hand_clip(clip_pair, tmp_path):
    why = _peer_ready()
    if why:
        pytest.skip(f"peer environment not available ({why}); `make peer-setup` makes it")
    from colorglove.pipeline.stages.synth import read_truth

    gloved, bare = clip_pair
    w = peer.start_mediapipe(1, peer.bench_core(), tmp_path / "mp.log")
    try:
        assert w.hello["ready"] and w.hello["mediapipe"] == "0.10.21"
        ans = w.request(cmd="clip", video=str(bare / "video.avi"))
        mem = w.request(cmd="loop", videos=[str(bare / "video.avi")], frames=30)
    finally:
        w.close()
    frames = ans["frames"]
    assert len(frames) == 12 and all(f["ms"] > 0 for f in frames)
    found = [f for f in frames if f["found"]]
    assert len(found) >= 6, "MediaPipe found the bare hand in fewer than half the frames"
    # The label is corrected (unmirrored, MediaPipe calls a right hand "Left"); on the tiny preset's
    # coarse mesh MediaPipe is unsure of some frames, so most, not all.
    assert sum(f["handedness"] == "Right" for f in found) >= 2 / 3 * len(found), [f["handedness"] for f in found]
    acc = peer.accuracy(frames, read_truth(gloved))
    assert acc["mpjpe_pa_mm"] < 30.0, acc  # a hand-shaped answer in mm, not metres or another joint order
    assert mem["frames"] == 30 and mem["rss_mb"] > 50


def test_peer_section_without_the_environment_says_so_and_the_bench_goes_on(
        tmp_path, monkeypatch, tiny_config, tiny_artifacts):
    from colorglove.pipeline.bench import report as bench_report

    monkeypatch.setenv(peer.PEER_PYTHON_ENV, str(tmp_path / "no-venv" / "bin" / "python"))
    r = bench_report.run_bench(tiny_config, tmp_path / "out", artifacts=tiny_artifacts, quick=True,
                               sections=(("peer", peer.section_peer), ("memory", peer.section_memory)))
    assert r["errors"] == {}
    assert r["peer"]["available"] is False and "no-venv" in r["peer"]["reason"]
    assert r["memory"]["tracking_frames"] == peer.MEMORY_FRAMES
    assert r["memory"]["tracking_rss_mb"] > 50
    assert r["memory"]["tracking_hwm_mb"] >= r["memory"]["tracking_rss_mb"]
    # the second process, which keeps LLVM's code pages, holds more than the tracker as users run it
    assert r["memory"]["tracking_rss_mb_compiler_kept"] > r["memory"]["tracking_rss_mb"]
    md = (tmp_path / "out" / "report.md").read_text()
    assert "Not measured: no peer environment" in md and "Tracking memory:" in md
