"""``--rerun``: a recording read back with Rerun's own reader holds the frames' keypoints, skeleton
and timings.  Needs the ``rerun`` extra (rerun-sdk with ``rerun.chunk.RrdReader``); skipped without."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime.hand import default_skeleton, forward_kinematics
from colorglove.runtime.tracker import TrackResult

rr = pytest.importorskip("rerun", reason="needs the rerun extra (pip install 'colorglove[rerun]')")
chunk = pytest.importorskip("rerun.chunk", reason="needs rerun-sdk with rerun.chunk.RrdReader")


def found(seed: int) -> TrackResult:
    rng = np.random.default_rng(seed)
    q = np.zeros(26)
    q[0:3] = [10.0, 20.0, 450.0]
    q[3:6] = rng.normal(size=3) * 0.3
    q[6:] = rng.uniform(0.0, 0.6, 20)
    kp = forward_kinematics(q, default_skeleton())
    return TrackResult(found=True, pose=q, keypoints_mm=kp, keypoints_px=kp[:, :2] / kp[:, 2:] * 600 + 320,
                       reprojection_px=1.5, timings_ms={"normalize": 9.0, "search": 4.0 + seed, "total": 20.0})


def rows(path) -> dict[str, list[dict]]:
    """{entity path: its rows sorted by frame, each {column: value}} of every chunk in the file."""
    out: dict[str, list[dict]] = {}
    for c in chunk.RrdReader(path).stream():
        batch = c.to_record_batch()
        names = [k for k in batch.schema.names if k not in ("log_time", "rerun.controls.RowId", "time")]
        cols = {k: batch.column(k).to_pylist() for k in names}  # wall-clock and ids left out: not ours
        out.setdefault(c.entity_path, []).extend(dict(zip(cols, vals, strict=True)) for vals in zip(*cols.values(),
                                                                                                      strict=True))
    for v in out.values():
        v.sort(key=lambda r: r.get("frame") or -1)
    return out


def column(entity_rows: list[dict], name: str) -> tuple[list[int], list]:
    """(frames, values) of the rows of an entity that hold ``name``."""
    kept = [r for r in entity_rows if r.get(name) is not None]
    return [r["frame"] for r in kept], [r[name] for r in kept]


def test_recording_holds_keypoints_skeleton_and_timings(tmp_path):
    from colorglove.apps.sdk.rerun_log import RerunLog
    from colorglove.runtime.output import KEYPOINT_NAMES

    frame = np.full((480, 640, 3), 100, np.uint8)
    results = [found(0), TrackResult(found=False, timings_ms={"normalize": 8.0, "total": 8.0}), found(2)]
    path = tmp_path / "run" / "track.rrd"
    with RerunLog(path) as log:
        for i, r in enumerate(results):
            log.log(i, i / 30.0, frame, r)
    data = rows(path)
    frames, px = column(data["/camera/keypoints"], "Points2D:positions")
    assert frames == [0, 2]  # frame 1 had no hand: it cleared them instead
    np.testing.assert_allclose(np.array(px[1]), results[2].keypoints_px, atol=1e-3)
    assert column(data["/camera/keypoints"], "Points2D:labels")[1][0] == list(KEYPOINT_NAMES)
    frames, mm = column(data["/hand/keypoints"], "Points3D:positions")
    assert frames == [0, 2]
    np.testing.assert_allclose(np.array(mm[0]), results[0].keypoints_mm, atol=1e-3)
    assert [f for f, r in zip(*column(data["/hand/keypoints"], "Clear:is_recursive"), strict=True)] == [1]
    strips = column(data["/hand/skeleton"], "LineStrips3D:strips")[1][0]
    assert len(strips) == 21  # MediaPipe's 21 connections
    np.testing.assert_allclose(np.array(strips[0]), results[0].keypoints_mm[[0, 1]], atol=1e-3)
    assert column(data["/camera/image"], "EncodedImage:blob")[0] == [0, 1, 2]
    assert [v[0] for v in column(data["/status/found"], "Scalars:scalars")[1]] == [1.0, 0.0, 1.0]
    frames, search = column(data["/timings/search"], "Scalars:scalars")
    assert frames == [0, 2] and [v[0] for v in search] == [4.0, 6.0]
