"""colorglove.solutions.hands against a consumer written to MediaPipe Hands' documented attributes."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime.camera import Camera
from colorglove.runtime.errors import ConfigError, InputError
from colorglove.runtime.hand import default_skeleton, forward_kinematics
from colorglove.runtime.tracker import TrackResult
from colorglove.solutions import hands as mp_hands


def mediapipe_consumer(hands_module, frames_rgb, **options) -> list[dict]:
    """Code as MediaPipe's documentation writes it (only its names and attributes; no colorglove ones)."""
    out = []
    with hands_module.Hands(static_image_mode=False, max_num_hands=1, **options) as hands:
        for image in frames_rgb:
            h, w, _ = image.shape
            results = hands.process(image)
            frame = {"hands": []}
            if results.multi_hand_landmarks:
                for lms, world, handed in zip(results.multi_hand_landmarks, results.multi_hand_world_landmarks,
                                              results.multi_handedness, strict=True):
                    tip = lms.landmark[hands_module.HandLandmark.INDEX_FINGER_TIP]
                    bones = [(a, b) for a, b in hands_module.HAND_CONNECTIONS]
                    frame["hands"].append({
                        "label": handed.classification[0].label,
                        "score": handed.classification[0].score,
                        "tip_px": (tip.x * w, tip.y * h),
                        "xyz": [(lm.x, lm.y, lm.z) for lm in lms.landmark],
                        "world": [(lm.x, lm.y, lm.z) for lm in world.landmark],
                        "bones": bones,
                    })
            out.append(frame)
    return out


class StubTracker:
    """Stands in for Tracker: records the frames it is given and returns a fixed hand when the frame's
    first pixel's *blue* channel (BGR index 0) is 255, i.e. when it was handed BGR."""

    def __init__(self, confidence: float = 0.8):
        self.camera = Camera.default()
        self.min_confidence = 0.1
        self.seen = []
        self.resets = 0
        self.confidence = confidence
        q = np.zeros(26)
        q[:3] = (20.0, -10.0, 450.0)
        self.kp = forward_kinematics(q, default_skeleton())

    def reset(self):
        self.resets += 1

    def camera_for(self, width, height):
        from colorglove.runtime.live_setup import camera_for_size

        return camera_for_size(self.camera, width, height)

    def process(self, bgr):
        self.seen.append((bgr.copy(), self.min_confidence))
        ok = bgr[0, 0, 0] == 255 and self.confidence >= self.min_confidence
        if not ok:
            return TrackResult(found=False, confidence=self.confidence)
        cam = self.camera_for(bgr.shape[1], bgr.shape[0])  # as Tracker.process: the frame's own camera
        return TrackResult(found=True, pose=np.zeros(26), keypoints_mm=self.kp, keypoints_px=cam.project(self.kp),
                           confidence=self.confidence, image_size=(bgr.shape[1], bgr.shape[0]))


def _rgb_with_blue_corner(w=640, h=480) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[0, 0] = (0, 0, 255)  # RGB: pure blue
    return img


def test_process_takes_rgb_and_gives_mediapipe_landmarks():
    stub = StubTracker()
    with mp_hands.Hands(tracker=stub) as hands:
        res = hands.process(_rgb_with_blue_corner())
    assert stub.seen[0][0][0, 0].tolist() == [255, 0, 0]  # converted to BGR for the native tracker
    (lms,), (world,), (handed,) = res.multi_hand_landmarks, res.multi_hand_world_landmarks, res.multi_handedness
    assert len(lms.landmark) == 21 and len(world.landmark) == 21
    cam = stub.camera
    px = stub.camera.project(stub.kp)
    xy = np.array([(lm.x, lm.y) for lm in lms.landmark])
    np.testing.assert_allclose(xy * [cam.width, cam.height] - 0.5, px, atol=1e-9)
    z = np.array([lm.z for lm in lms.landmark])
    assert z[0] == 0.0
    nearer = stub.kp[:, 2] < stub.kp[0, 2]
    assert np.all(z[nearer] < 0) and np.all(z[~nearer] >= 0)  # MediaPipe: smaller z is nearer the camera
    w = np.array([(lm.x, lm.y, lm.z) for lm in world.landmark])
    np.testing.assert_allclose(np.linalg.norm(w[8] - w[7]), np.linalg.norm(stub.kp[8] - stub.kp[7]) / 1000.0)
    assert np.linalg.norm(w[[0, 5, 9, 13, 17]].mean(axis=0)) < 1e-12  # origin at the hand's centre
    c = handed.classification[0]
    assert (c.label, c.index, c.score) == ("Right", 1, 0.8)
    assert res.to_record(0, 0.0)["found"] is True


def test_a_1280x720_image_is_tracked_as_it_is_and_normalized_by_its_own_size():
    stub = StubTracker()
    with mp_hands.Hands(tracker=stub) as hands:
        res = hands.process(_rgb_with_blue_corner(1280, 720))
    assert stub.seen[0][0].shape == (720, 1280, 3)  # never stretched to the calibrated 640x480
    hd = stub.camera_for(1280, 720)
    xy = np.array([(lm.x, lm.y) for lm in res.multi_hand_landmarks[0].landmark])
    np.testing.assert_allclose(xy * [1280, 720] - 0.5, hd.project(stub.kp), atol=1e-9)


def test_no_hand_gives_none_and_thresholds_switch_with_tracking():
    stub = StubTracker(confidence=0.6)
    hands = mp_hands.Hands(min_detection_confidence=0.7, min_tracking_confidence=0.3, tracker=stub)
    bgr_by_mistake = np.zeros((480, 640, 3), np.uint8)  # blue corner missing after conversion
    res = hands.process(bgr_by_mistake)
    assert res.multi_hand_landmarks is None and res.multi_handedness is None and res.multi_hand_world_landmarks is None
    assert hands.process(_rgb_with_blue_corner()).multi_hand_landmarks is None  # 0.6 < detection threshold 0.7
    hands.min_detection_confidence = 0.5
    assert hands.process(_rgb_with_blue_corner()).multi_hand_landmarks is not None  # detected at 0.6 >= 0.5
    stub.confidence = 0.4
    assert hands.process(_rgb_with_blue_corner()).multi_hand_landmarks is not None  # tracking: 0.4 >= 0.3
    hands.process(bgr_by_mistake)  # lost
    assert hands.process(_rgb_with_blue_corner()).multi_hand_landmarks is None  # detecting again: 0.4 < 0.5
    assert stub.min_confidence == 0.1  # the tracker's own threshold is left alone


def test_static_image_mode_resets_every_image():
    stub = StubTracker(confidence=0.4)
    with mp_hands.Hands(static_image_mode=True, min_detection_confidence=0.3, min_tracking_confidence=0.1,
                        tracker=stub) as hands:
        found = [hands.process(_rgb_with_blue_corner()).multi_hand_landmarks is not None for _ in range(3)]
        hands.min_detection_confidence = 0.5
        again = [hands.process(_rgb_with_blue_corner()).multi_hand_landmarks is not None for _ in range(2)]
    assert stub.resets >= 5
    assert found == [True, True, True] and again == [False, False]  # never "tracking": always the detection threshold


def test_connections_are_mediapipes():
    assert len(mp_hands.HAND_CONNECTIONS) == 21
    assert {(0, 1), (0, 5), (0, 17), (5, 9), (9, 13), (13, 17), (3, 4), (19, 20)} <= mp_hands.HAND_CONNECTIONS
    assert (0, 9) not in mp_hands.HAND_CONNECTIONS
    assert mp_hands.HandLandmark.INDEX_FINGER_TIP == 8 and mp_hands.HandLandmark.PINKY_MCP == 17


def test_bad_input_and_options_are_typed_errors():
    with pytest.raises(InputError, match="expected an HxWx3 uint8 RGB image"):
        mp_hands.Hands(tracker=StubTracker()).process(np.zeros((480, 640), np.uint8))
    with pytest.raises(ConfigError, match="min_detection_confidence"):
        mp_hands.Hands(min_detection_confidence=1.5, tracker=StubTracker())
    with pytest.raises(ConfigError, match="max_num_hands"):
        mp_hands.Hands(max_num_hands=0, tracker=StubTracker())


def test_mediapipe_consumer_on_a_tracked_clip(tiny_config, tiny_artifacts, tmp_path, monkeypatch):
    """The consumer runs unchanged on a synthetic clip; what it reads matches the native tracker's keypoints."""
    from colorglove.pipeline.stages import synth
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import open_source

    clip = synth.run(tiny_config, tiny_artifacts, tmp_path / "clip", motion="medley", background="plain",
                     seconds=0.5)
    frames_bgr = [f for _, _, f in open_source(str(clip / "video.avi"))]
    monkeypatch.setenv("COLORGLOVE_ARTIFACTS", str(tiny_artifacts))
    # The tiny database is sparse, so its confidences are low: thresholds near 0 keep its frames.
    got = mediapipe_consumer(mp_hands, [f[..., ::-1].copy() for f in frames_bgr],
                             min_detection_confidence=0.01, min_tracking_confidence=0.01)
    native = Tracker.from_artifacts(tiny_artifacts, min_confidence=0.01)
    expected = [native.process(f) for f in frames_bgr]
    assert sum(bool(g["hands"]) for g in got) >= len(frames_bgr) // 2
    for g, e in zip(got, expected, strict=True):
        assert bool(g["hands"]) == e.found
        if e.found:
            hand = g["hands"][0]
            assert hand["label"] == "Right" and 0 <= hand["score"] <= 1
            np.testing.assert_allclose(np.array(hand["tip_px"]) - 0.5, e.keypoints_px[8], atol=1e-6)
            world = np.array(hand["world"]) * 1000.0
            np.testing.assert_allclose(world - world[0], e.keypoints_mm - e.keypoints_mm[0], atol=1e-6)
    # The same frames given as BGR by mistake: few or no hands.
    wrong = mediapipe_consumer(mp_hands, frames_bgr)
    assert sum(bool(g["hands"]) for g in wrong) <= len(frames_bgr) // 5
