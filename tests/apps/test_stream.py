"""The streams received on localhost: VMC over OSC/UDP (python-osc server) and the WebSocket (websockets
client), checked against the tracked pose; the viewer's HTTP files; the live picture's pixels.

The poses are seeded random hands run through ``forward_kinematics`` (what the tracker reports for
a pose), so these tests need no database; tests/apps/test_viewer.py and test_show.py run the real
tracker on a synthetic clip.
"""

from __future__ import annotations

import json
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from colorglove.apps.sdk import stream as st
from colorglove.apps.sdk import vmc
from colorglove.runtime.errors import ConfigError
from colorglove.runtime.hand import (
    LOWER_LIMITS,
    UPPER_LIMITS,
    Finger,
    FingerDof,
    default_skeleton,
    dof_index,
    finger_keypoints,
    forward_kinematics,
)
from colorglove.runtime.rotations import quat_to_matrix, rotvec_to_matrix
from colorglove.runtime.tracker import TrackResult

SKELETON = default_skeleton()


def random_result(rng: np.random.Generator) -> TrackResult:
    """A found TrackResult of a random in-limits pose 300-600 mm in front of the camera."""
    q = np.zeros(26)
    q[0:3] = rng.uniform([-100, -80, 300], [100, 80, 600])
    q[3:6] = rng.normal(size=3) * 1.2
    q[6:] = rng.uniform(LOWER_LIMITS[6:], UPPER_LIMITS[6:])
    kp = forward_kinematics(q, SKELETON)
    return TrackResult(found=True, pose=q, keypoints_mm=kp, keypoints_px=kp[:, :2] / kp[:, 2:] * 500 + 320,
                       timings_ms={"total": 20.0})


# ---------------------------------------------------------------------------
# VMC
# ---------------------------------------------------------------------------


class OscReceiver:
    """A python-osc UDP server on 127.0.0.1 (a free port) recording every VMC message in order.

    The blocking server handles one datagram at a time, in arrival order; the threading server ran
    each bundle in its own thread, and two frames' messages interleaved (a CI failure)."""

    def __init__(self):
        from pythonosc.dispatcher import Dispatcher
        from pythonosc.osc_server import BlockingOSCUDPServer

        self.messages: list[tuple] = []
        self.frames = threading.Semaphore(0)
        d = Dispatcher()
        d.set_default_handler(self._on)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def _on(self, address, *args):
        self.messages.append((address, *args))
        if address == "/VMC/Ext/T":  # the last message of a frame's bundle
            self.frames.release()

    def wait_frames(self, n: int) -> None:
        for _ in range(n):
            assert self.frames.acquire(timeout=10), f"VMC frames received: {len(self.messages)} messages"

    def close(self):
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(5)


@pytest.fixture
def receiver():
    r = OscReceiver()
    yield r
    r.close()


def unity_to_matrix(x, y, z, w) -> np.ndarray:
    return quat_to_matrix(np.array([w, x, y, z]))


def keypoints_from_vmc(root: tuple, bones: dict[str, tuple]) -> np.ndarray:
    """Forward kinematics on what a VMC receiver got: (21, 3) mm, OpenCV camera frame.

    Undoes the documented conventions with nothing from the sender but its two axis constants:
    bone rotations are local, in Unity's T-pose axes (M = UNITY_FROM_HAND), the root is the hand's
    rotation from the T-pose hand and the wrist, metres, Unity camera frame (S = UNITY_FROM_CAMERA).
    """
    M, S = vmc.UNITY_FROM_HAND, vmc.UNITY_FROM_CAMERA
    R = S.T @ unity_to_matrix(*root[3:]) @ M
    t = S.T @ np.array(root[:3]) * 1000.0
    rest = SKELETON.rest_keypoints
    joints = rest.copy()
    for f in Finger:
        chain = finger_keypoints(f)
        D = np.eye(3)
        for s in range(3):
            D = D @ (M.T @ unity_to_matrix(*bones[vmc.FINGER_BONES[f][s]][3:]) @ M)
            joints[chain[s + 1]] = joints[chain[s]] + D @ (rest[chain[s + 1]] - rest[chain[s]])
    return joints @ R.T + t


def split_frames(messages: list[tuple]) -> list[list[tuple]]:
    frames, cur = [], []
    for m in messages:
        cur.append(m)
        if m[0] == "/VMC/Ext/T":
            frames.append(cur)
            cur = []
    return frames


def test_vmc_received_pose_gives_the_tracked_keypoints(receiver):
    rng = np.random.default_rng(16)
    results = [random_result(rng) for _ in range(5)]
    sender = vmc.VmcSender("127.0.0.1", receiver.port, SKELETON)
    try:
        for i, r in enumerate(results):
            sender.send(r, i / 30.0)
        receiver.wait_frames(len(results))
    finally:
        sender.close()
    frames = split_frames(receiver.messages)
    assert len(frames) == len(results)
    for r, (i, msgs) in zip(results, enumerate(frames), strict=True):
        roots = [m[1:] for m in msgs if m[0] == "/VMC/Ext/Root/Pos"]
        bones = {m[1]: m[2:] for m in msgs if m[0] == "/VMC/Ext/Bone/Pos"}
        assert [m[1] for m in msgs if m[0] == "/VMC/Ext/Root/Pos"] == ["root"]
        assert sorted(bones) == sorted(name for finger in vmc.FINGER_BONES for name in finger)
        assert len(bones) == 15
        kp = keypoints_from_vmc(roots[0][1:], bones)
        # float32 on the wire: ~1e-4 mm at arm's length
        np.testing.assert_allclose(kp, r.keypoints_mm, atol=0.01)
        assert [m for m in msgs if m[0] == "/VMC/Ext/OK"] == [("/VMC/Ext/OK", 1, 3, 0, 1)]
        assert msgs[-1][0] == "/VMC/Ext/T" and msgs[-1][1] == pytest.approx(i / 30.0)


def test_vmc_index_flexion_curls_the_unity_bone_towards_the_palm(receiver):
    # Unity T-pose right hand: fingers along +x, palm down (-y).  Bending the index MCP by 90 degrees
    # must turn RightIndexProximal's bone direction from +x to -y, and leave the other fingers alone.
    q = np.zeros(26)
    q[2] = 400.0
    q[dof_index(Finger.INDEX, FingerDof.FLEX1)] = np.pi / 2
    kp = forward_kinematics(q, SKELETON)
    result = TrackResult(found=True, pose=q, keypoints_mm=kp, keypoints_px=kp[:, :2])
    frame = vmc.vmc_frame(result, SKELETON, 0.0)
    bones = {b[0]: b[1:] for b in frame.bones}
    R = unity_to_matrix(*bones["RightIndexProximal"][3:])
    rest = SKELETON.rest_keypoints
    # The joint axes follow the anatomy (tilted a few degrees), so compare directions, not exact axes.
    bone = vmc.UNITY_FROM_HAND @ (rest[6] - rest[5])
    bone /= np.linalg.norm(bone)
    assert bone[0] > 0.95  # at rest: along the arm
    assert (R @ bone)[1] < -0.95  # bent: down, into the palm
    for name in ("RightIndexIntermediate", "RightMiddleProximal", "RightThumbDistal"):
        np.testing.assert_allclose(unity_to_matrix(*bones[name][3:]), np.eye(3), atol=1e-9)
    # Bone offsets: the index's proximal bone hangs off the wrist towards +x (the fingers' direction).
    assert bones["RightIndexProximal"][0] > 0.05
    # Root: the wrist 0.4 m in front of the camera; the rest hand is the T-pose hand seen through S
    np.testing.assert_allclose(frame.root[:3], [0.0, 0.0, 0.4], atol=1e-12)
    np.testing.assert_allclose(unity_to_matrix(*frame.root[3:]), vmc.UNITY_FROM_CAMERA @ vmc.UNITY_FROM_HAND.T,
                               atol=1e-9)


def test_vmc_segment_rotations_match_forward_kinematics():
    rng = np.random.default_rng(3)
    r = random_result(rng)
    seg = vmc.segment_rotations(r.pose, SKELETON)
    rest = SKELETON.rest_keypoints
    Rg = rotvec_to_matrix(r.pose[3:6])
    for f in Finger:
        chain = finger_keypoints(f)
        for s in range(3):
            bone = r.keypoints_mm[chain[s + 1]] - r.keypoints_mm[chain[s]]
            np.testing.assert_allclose(bone, Rg @ seg[f, s] @ (rest[chain[s + 1]] - rest[chain[s]]), atol=1e-9)


def test_vmc_no_hand_sends_only_status_and_time(receiver):
    sender = vmc.VmcSender("127.0.0.1", receiver.port, SKELETON)
    try:
        sender.send(TrackResult(found=False), 1.5)
        receiver.wait_frames(1)
    finally:
        sender.close()
    assert receiver.messages == [("/VMC/Ext/OK", 1, 3, 0, 0), ("/VMC/Ext/T", 1.5)]


@pytest.mark.parametrize("value", ["39539", "host:", "host:0", "host:70000", "host:x"])
def test_bad_host_port_is_a_config_error(value):
    with pytest.raises(ConfigError, match="HOST:PORT"):
        st.parse_host_port(value)


def test_host_port_default_host():
    assert st.parse_host_port(":39539") == ("127.0.0.1", 39539)
    assert st.parse_host_port("10.0.0.2:9000") == ("10.0.0.2", 9000)


# ---------------------------------------------------------------------------
# WebSocket
# ---------------------------------------------------------------------------


def test_websocket_client_receives_the_header_then_every_frame_in_order():
    from websockets.sync.client import connect

    rng = np.random.default_rng(7)
    from colorglove.runtime.camera import Camera
    from colorglove.runtime.output import validator

    rng = np.random.default_rng(7)
    results = [random_result(rng) for _ in range(4)] + [TrackResult(found=False, timings_ms={"total": 3.0})]
    header = st.stream_header(Camera.default(), "clip.avi")
    with st.WebSocketStream(0, header=header) as ws, connect(f"ws://127.0.0.1:{ws.port}{st.STREAM_PATH}") as client:
        got_header = json.loads(client.recv(timeout=10))
        assert ws.wait_for_clients(1)
        for i, r in enumerate(results):
            ws.send(st.frame_record(i, i / 30.0, r, letter="A" if i == 1 else None, text="A" * (i >= 1)))
        got = [json.loads(client.recv(timeout=10)) for _ in results]
    assert got_header == header
    validator("header").validate(got_header)
    for g in got:
        validator("frame").validate(g)
    assert [g["index"] for g in got] == list(range(len(results)))
    assert [g["letter"] for g in got] == [None, "A", None, None, None] and got[2]["text"] == "A"
    for g, r in zip(got[:-1], results[:-1], strict=True):
        assert g["found"] is True
        np.testing.assert_allclose(g["pose"], r.pose, atol=1e-6)
        np.testing.assert_allclose(g["keypoints_mm"], r.keypoints_mm, atol=1e-3)
        # the rotation in the message is the tracked one
        np.testing.assert_allclose(rotvec_to_matrix(np.array(g["pose"][3:6])), rotvec_to_matrix(r.pose[3:6]),
                                   atol=1e-5)
    assert got[-1]["found"] is False and got[-1]["pose"] is None


def test_websocket_send_refuses_nan():
    with st.WebSocketStream(0) as ws, pytest.raises(ValueError):
        ws.send({"x": float("nan")})


def test_viewer_is_served_on_the_websocket_port():
    with st.WebSocketStream(0, serve_viewer=True) as ws:
        page = urllib.request.urlopen(ws.url, timeout=10)
        assert page.headers["Content-Type"].startswith("text/html")
        assert b'src="viewer.js"' in page.read()
        js = urllib.request.urlopen(ws.url + "viewer.js", timeout=10).read()
        assert b"/stream" in js and b"colorgloveViewer" in js
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(ws.url + "secret.txt", timeout=10)
    with st.WebSocketStream(0) as ws, pytest.raises(urllib.error.HTTPError, match="404"):
        urllib.request.urlopen(ws.url, timeout=10)


def test_port_in_use_is_a_config_error():
    with st.WebSocketStream(0) as ws, pytest.raises(ConfigError, match="cannot serve"):
        st.WebSocketStream(ws.port).start()


def test_stream_needs_an_output(tmp_path):
    with pytest.raises(ConfigError, match="nothing to stream"):
        st.stream_source("clip.avi", tmp_path)
    with pytest.raises(ConfigError, match="--serve"):
        st.stream_source("clip.avi", tmp_path, vmc="127.0.0.1:9", serve=True)


def test_live_bench_measures_every_output():
    from colorglove.apps.sdk.live_bench import WARM_UP, measure_live_costs

    r = measure_live_costs(n_frames=5, display=False)
    assert set(r) == {"show_draw", "show_display", "vmc", "websocket"}
    assert r["show_display"] == {"skipped": "not asked"}
    for key in ("show_draw", "vmc", "websocket"):
        assert r[key]["frames"] == 5 and r[key]["median_ms"] > 0 and r[key]["thread_cpu_ms"] > 0
    assert r["websocket"]["received"] == 5 + WARM_UP  # every message reached the client


def test_frames_are_streamed_at_their_own_size_never_stretched(monkeypatch, tmp_path):
    """A 1280x720 file reaches the tracker as 1280x720 (it resized to the calibrated 640x480 before)."""
    from colorglove.runtime import tracker as tracker_mod
    from colorglove.runtime import video
    from colorglove.runtime.camera import Camera
    from colorglove.runtime.tracker import TrackResult

    seen = []

    class SizeTracker:
        camera = Camera.default()  # calibrated at 640x480

        def process(self, frame):
            seen.append(frame.shape)
            return TrackResult(found=False, image_size=(frame.shape[1], frame.shape[0]))

    monkeypatch.setattr(tracker_mod.Tracker, "from_artifacts", classmethod(lambda cls, *a, **k: SizeTracker()))
    hd = np.zeros((720, 1280, 3), np.uint8)
    monkeypatch.setattr(video, "open_source", lambda source: ((i, i / 1000.0, hd) for i in range(3)))
    records = list(st.iter_tracked("clip.avi", tmp_path, pipelined=False))
    assert len(records) == 3 and seen == [(720, 1280, 3)] * 3
    assert records[0][2].image_size == (1280, 720)


def test_a_client_that_connects_before_the_first_frame_waits_for_its_header():
    from websockets.sync.client import connect

    from colorglove.runtime.camera import Camera

    header = st.stream_header(Camera.default(), "clip.avi")
    with st.WebSocketStream(0, header_later=True) as ws, connect(f"ws://127.0.0.1:{ws.port}{st.STREAM_PATH}") as client:
        ws.send(st.frame_record(0, 0.0, TrackResult(found=False)))  # before the header: nobody has it
        with pytest.raises(TimeoutError):
            client.recv(timeout=0.3)
        ws.set_header(header)
        assert json.loads(client.recv(timeout=10)) == header
        assert ws.wait_for_clients(1)
        ws.send(st.frame_record(1, 1 / 30, TrackResult(found=False)))
        assert json.loads(client.recv(timeout=10))["index"] == 1
        with pytest.raises(ValueError):
            ws.set_header({"x": float("nan")})


def test_the_stream_header_gives_the_camera_of_the_frames_own_size(tiny_artifacts, monkeypatch):
    """A 1280x720 source's WebSocket header says 1280x720 and the scaled camera (as track's JSONL does)."""
    from websockets.sync.client import connect

    from colorglove.runtime.live_setup import camera_for_size
    from colorglove.runtime.tracker import Tracker

    tracker = Tracker.from_artifacts(tiny_artifacts)
    connected = threading.Event()

    def fake_iter_tracked(source, artifacts, **kw):
        assert connected.wait(10)
        for i in range(3):
            # paced, as iter_tracked paces a file (and a camera is): the client, waiting for the header,
            # joins the broadcast once it has it, so frames sent in the same instant may pass it by
            time.sleep(0.3 * (i > 0))
            yield i, i / 30.0, TrackResult(found=False, image_size=(1280, 720)), None, tracker

    monkeypatch.setattr(st, "iter_tracked", fake_iter_tracked)
    got: list[dict] = []

    def on_ready(message):
        port = int(message.split("ws://127.0.0.1:", 1)[1].split("/", 1)[0])
        client = connect(f"ws://127.0.0.1:{port}{st.STREAM_PATH}")

        def listen():
            with client:
                try:
                    while True:
                        got.append(json.loads(client.recv(timeout=10)))
                except Exception:  # noqa: BLE001 - the server closing ends the listening
                    pass

        threading.Thread(target=listen, daemon=True).start()
        connected.set()

    summary = st.stream_source("hd.avi", tiny_artifacts, websocket=0, on_ready=on_ready)
    assert summary.startswith("3 frames streamed")
    deadline = time.monotonic() + 10
    while (not got or got[-1].get("index") != 2) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert got[0]["type"] == "header" and got[0]["image_size"] == [1280, 720]
    want = camera_for_size(tracker.camera, 1280, 720)
    assert (got[0]["camera"]["width"], got[0]["camera"]["fx"]) == (1280, pytest.approx(want.fx))
    assert [g["type"] for g in got[1:]] == ["frame"] * (len(got) - 1) and got[-1]["index"] == 2
