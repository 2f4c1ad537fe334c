"""A MediaPipe-compatible hands API on the colour-glove tracker.

    from colorglove.solutions import hands as mp_hands     # instead of mediapipe.solutions.hands

    with mp_hands.Hands(artifacts="artifacts") as hands:
        results = hands.process(frame_rgb)                  # RGB, like MediaPipe
        if results.multi_hand_landmarks:
            for lms, handed in zip(results.multi_hand_landmarks, results.multi_handedness):
                tip = lms.landmark[mp_hands.HandLandmark.INDEX_FINGER_TIP]
                print(handed.classification[0].label, tip.x, tip.y, tip.z)

Colour order: ``Hands.process`` takes an **RGB** image, as MediaPipe's does; the native
``colorglove.runtime.tracker.Tracker.process`` takes **BGR** (OpenCV's order).  An image of
another size than the calibrated camera's is resized to it first (as ``colorglove track`` does).

What the result holds (MediaPipe's documented attributes; ``None`` when no hand is found):

- ``multi_hand_landmarks``: one ``NormalizedLandmarkList`` per hand; ``landmark[i].x`` and ``.y``
  are the keypoint's image position divided by the image width and height (0..1, continuous
  coordinates: the left edge of the image is 0); ``.z`` is the depth relative to the wrist on
  about the same scale as x (``(Z - Z_wrist) / Z_wrist * fx / width``; negative: nearer the
  camera).  Keypoint order and names: MediaPipe's ``HandLandmark``.
- ``multi_hand_world_landmarks``: one ``LandmarkList`` per hand in metres, axes of the camera
  (x right, y down, z forward), origin at the hand's approximate geometric centre (the mean of
  the wrist and the four finger MCP joints).
- ``multi_handedness``: one ``ClassificationList`` per hand; ``classification[0]`` has ``label``
  ("Right": the glove is a right-hand glove; MediaPipe's label assumes a mirrored selfie image,
  this one does not), ``index`` (1 for Right, as MediaPipe) and ``score``: the tracker's
  confidence (the chance that the frame's mean keypoint error is under 20 mm,
  ``colorglove.runtime.confidence``).

Extras beyond MediaPipe: ``results.track_result`` (the native ``TrackResult``: 26-DOF pose,
keypoints in mm, timings) and ``results.to_record(index, timestamp_s)`` (the frame record of
the output schema, docs/output.md).

Thresholds: a hand is reported when its confidence is at least ``min_detection_confidence``
(no hand in the previous frame) or ``min_tracking_confidence`` (a hand in the previous frame);
below ``min_tracking_confidence`` the tracker also drops its temporal prior.
``static_image_mode=True`` treats every image as unrelated (no temporal prior at all).
``max_num_hands`` is accepted for compatibility; one glove gives at most one hand.
The artifacts folder: ``artifacts=``, else the environment variable ``COLORGLOVE_ARTIFACTS``,
else ``./artifacts`` (so MediaPipe code, which passes none, runs unchanged).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np

from colorglove.runtime.errors import ConfigError, InputError
from colorglove.runtime.hand import KEYPOINT_PARENT
from colorglove.runtime.output import HANDEDNESS, KEYPOINT_NAMES

#: MediaPipe's HandLandmark: the 21 keypoints, same order and names.
HandLandmark = IntEnum("HandLandmark", [(name, i) for i, name in enumerate(KEYPOINT_NAMES)])

#: MediaPipe's HAND_CONNECTIONS, the same 21 (start, end) pairs: the palm's outline (wrist to thumb
#: CMC, index and little MCPs, and the knuckle line) and each finger's three bones.
HAND_PALM_CONNECTIONS = frozenset({(0, 1), (0, 5), (9, 13), (13, 17), (5, 9), (0, 17)})
HAND_CONNECTIONS = HAND_PALM_CONNECTIONS | frozenset(
    (int(KEYPOINT_PARENT[k]), k) for k in range(2, 21) if KEYPOINT_PARENT[k] != 0
)
#: Keypoints averaged for the world landmarks' origin (wrist and the four finger MCPs).
_CENTRE = (HandLandmark.WRIST, HandLandmark.INDEX_FINGER_MCP, HandLandmark.MIDDLE_FINGER_MCP,
           HandLandmark.RING_FINGER_MCP, HandLandmark.PINKY_MCP)


@dataclass
class NormalizedLandmark:
    x: float
    y: float
    z: float
    visibility: float = 0.0
    presence: float = 0.0


@dataclass
class NormalizedLandmarkList:
    landmark: list[NormalizedLandmark] = field(default_factory=list)


@dataclass
class Landmark:
    x: float
    y: float
    z: float
    visibility: float = 0.0
    presence: float = 0.0


@dataclass
class LandmarkList:
    landmark: list[Landmark] = field(default_factory=list)


@dataclass
class Classification:
    index: int
    score: float
    label: str
    display_name: str = ""


@dataclass
class ClassificationList:
    classification: list[Classification] = field(default_factory=list)


@dataclass
class HandsResult:
    """What ``Hands.process`` returns (MediaPipe's ``SolutionOutputs`` attributes; None without a hand)."""

    multi_hand_landmarks: list[NormalizedLandmarkList] | None
    multi_hand_world_landmarks: list[LandmarkList] | None
    multi_handedness: list[ClassificationList] | None
    track_result: object = field(default=None, repr=False)

    def to_record(self, index: int, timestamp_s: float) -> dict:
        """This frame as the output schema's frame record (``colorglove.runtime.output.frame_record``)."""
        from colorglove.runtime.output import frame_record

        return frame_record(index, timestamp_s, self.track_result)


def normalized_landmarks(keypoints_mm: np.ndarray, keypoints_px: np.ndarray, camera) -> np.ndarray:
    """(21, 3) MediaPipe normalized landmarks from keypoints (21, 3) mm camera frame and (21, 2) OpenCV
    pixels: x, y in 0..1 of the image width and height, z relative depth (see the module notes)."""
    kp = np.asarray(keypoints_mm, dtype=np.float64)
    px = np.asarray(keypoints_px, dtype=np.float64)
    x = (px[:, 0] + 0.5) / camera.width  # OpenCV's pixel centres at integers -> continuous coordinates
    y = (px[:, 1] + 0.5) / camera.height
    zw = max(float(kp[0, 2]), 1e-6)
    z = (kp[:, 2] - zw) / zw * camera.fx / camera.width
    return np.stack([x, y, z], axis=1)


def world_landmarks(keypoints_mm: np.ndarray) -> np.ndarray:
    """(21, 3) metres, camera axes, origin at the hand's centre (mean of wrist and finger MCPs)."""
    kp = np.asarray(keypoints_mm, dtype=np.float64)
    return (kp - kp[list(_CENTRE)].mean(axis=0)) / 1000.0


class Hands:
    """MediaPipe Hands on the glove tracker (see the module notes).  Use as a context manager or call
    ``close()``."""

    def __init__(
        self,
        static_image_mode: bool = False,
        max_num_hands: int = 1,
        model_complexity: int = 1,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        *,
        artifacts: Path | str | None = None,
        tracker=None,
    ):
        for name, v in (("min_detection_confidence", min_detection_confidence),
                        ("min_tracking_confidence", min_tracking_confidence)):
            if not (isinstance(v, (int, float)) and 0.0 <= float(v) <= 1.0):
                raise ConfigError(f"{name} must be a number in [0, 1], got {v!r}")
        if not (isinstance(max_num_hands, int) and max_num_hands >= 1):
            raise ConfigError(f"max_num_hands must be an integer >= 1, got {max_num_hands!r}")
        self.static_image_mode = bool(static_image_mode)
        self.max_num_hands = max_num_hands
        self.model_complexity = model_complexity  # accepted for compatibility; there is one model
        self.min_detection_confidence = float(min_detection_confidence)
        self.min_tracking_confidence = float(min_tracking_confidence)
        if tracker is None:
            from colorglove.runtime.tracker import Tracker

            if artifacts is None:  # MediaPipe code passes no artifacts: the environment says where they are
                artifacts = os.environ.get("COLORGLOVE_ARTIFACTS", "artifacts")
            tracker = Tracker.from_artifacts(artifacts)
        self._tracker = tracker
        self._tracking = False

    def __enter__(self) -> Hands:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Forget the temporal state (MediaPipe's ``close``); the object may be used again."""
        self._tracker.reset()
        self._tracking = False

    def reset(self) -> None:
        self.close()

    def process(self, image: np.ndarray) -> HandsResult:
        """Track one **RGB** image, (H, W, 3) uint8 (MediaPipe's order; the native Tracker takes BGR)."""
        import cv2

        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            shape = getattr(image, "shape", None)
            dtype = getattr(image, "dtype", type(image).__name__)
            raise InputError(f"expected an HxWx3 uint8 RGB image, got shape {shape} and dtype {dtype}")
        tr = self._tracker
        # any image size is tracked as it is, never stretched: its own camera (Tracker.camera_for)
        cam = tr.camera_for(image.shape[1], image.shape[0])
        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        if self.static_image_mode:
            tr.reset()
        # "Found" at the threshold of this API (detection or tracking), on top of the tracker's own
        # checks (its threshold and the plausibility of the pose).
        threshold = self.min_tracking_confidence if self._tracking else self.min_detection_confidence
        result = tr.process(bgr)
        if result.found and result.confidence < threshold:
            result = dataclasses.replace(result, found=False)
        self._tracking = bool(result.found) and not self.static_image_mode
        if not result.found:
            return HandsResult(None, None, None, result)
        norm = normalized_landmarks(result.keypoints_mm, result.keypoints_px, cam)
        world = world_landmarks(result.keypoints_mm)
        score = float(result.confidence)
        return HandsResult(
            multi_hand_landmarks=[NormalizedLandmarkList([NormalizedLandmark(*map(float, p), visibility=score,
                                                                             presence=score) for p in norm])],
            multi_hand_world_landmarks=[LandmarkList([Landmark(*map(float, p), visibility=score, presence=score)
                                                      for p in world])],
            multi_handedness=[ClassificationList([Classification(index=1 if HANDEDNESS == "Right" else 0,
                                                                 score=score, label=HANDEDNESS,
                                                                 display_name=HANDEDNESS)])],
            track_result=result,
        )
