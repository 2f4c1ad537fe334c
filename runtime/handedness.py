"""A left hand, tracked with the right-hand database by mirroring (issue 15, item 2).

A left glove is the mirror image of the right one (``colorglove glove-guide --hand left``), so
the frame flipped left to right shows a right hand: it is tracked as one, and the result is
mirrored back into the left hand's own image.

Frames of the output (``mirror_result``):

- ``keypoints_px``: the left hand's keypoints in the frame as captured (never the flipped one),
  OpenCV pixels: ``u = width - 1 - u_flipped``.
- ``keypoints_mm``: camera frame, the mirror ``X -> -X`` of the right hand's, plus the small
  shear ``c * Z`` with ``c = (width - 1 - 2 cx) / fx`` that keeps them on the rays of
  ``keypoints_px`` when the principal point is not at the image centre (c = 0 at the centre).
- ``pose``: the 26 parameters of the right hand the flipped frame shows, mirrored: translation
  ``(-tx + c tz, ty, tz)``, rotation ``M R M`` with ``M = diag(-1, 1, 1)`` (an axis-angle
  ``(rx, ry, rz)`` becomes ``(rx, -ry, -rz)``), finger angles unchanged.  The left hand's
  keypoints are the right-hand model's forward kinematics of that pose with the hand frame's x
  negated (the left hand is the mirrored model).
- ``labels``, ``crop``: mirrored into the captured frame too; ``tiny`` and ``neighbours`` stay
  the database's (right-hand) images.

The JSONL header of a left-hand run says ``"handedness": "Left"`` and ``"mirrored": true``.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from colorglove.runtime.errors import InputError

#: The hands ``--hand`` accepts.
HANDS = ("right", "left")
#: x -> -x: the mirror of the camera frame (and of the hand frame) that the flipped image is.
MIRROR = np.diag([-1.0, 1.0, 1.0])


def check_hand(hand: str) -> str:
    """``hand`` lower-cased if it is one of ``HANDS``; ``InputError`` otherwise."""
    h = str(hand).lower()
    if h not in HANDS:
        raise InputError(f"--hand must be right or left, got {hand!r}")
    return h


def mirror_frame(frame_bgr: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR flipped left to right (a lossless copy)."""
    return cv2.flip(frame_bgr, 1)


def shear(camera) -> float:
    """c = (width - 1 - 2 cx) / fx: how far the image mirror is from the camera frame's X -> -X."""
    return (camera.width - 1 - 2.0 * camera.cx) / camera.fx


def mirror_keypoints_mm(kp: np.ndarray, camera) -> np.ndarray:
    """(..., 3) camera-frame mm of the flipped image -> of the captured one (see the module doc)."""
    kp = np.asarray(kp, dtype=np.float64)
    out = kp @ MIRROR
    out[..., 0] += shear(camera) * kp[..., 2]
    return out


def mirror_keypoints_px(px: np.ndarray, width: int) -> np.ndarray:
    """(..., 2) OpenCV pixels of the flipped image -> of the captured one: u -> width - 1 - u."""
    out = np.array(px, dtype=np.float64)
    out[..., 0] = width - 1 - out[..., 0]
    return out


def mirror_pose(pose: np.ndarray, camera) -> np.ndarray:
    """(26,) or (N, 26) pose of the flipped image's right hand -> the left hand's (module doc)."""
    q = np.array(pose, dtype=np.float64)
    q[..., 0] = -q[..., 0] + shear(camera) * q[..., 2]
    q[..., 4] = -q[..., 4]  # M R M with M = diag(-1, 1, 1): axis-angle (rx, ry, rz) -> (rx, -ry, -rz)
    q[..., 5] = -q[..., 5]
    return q


def mirror_result(result, camera, width: int):
    """A ``TrackResult`` of the flipped frame -> the left hand's in the captured frame (module doc).

    camera: the ``Camera`` of the frame's size (``Tracker.camera_for``); width: the frame's, px.
    """
    changes = {}
    if result.pose is not None:
        changes["pose"] = mirror_pose(result.pose, camera)
    if result.pose_nn is not None:
        changes["pose_nn"] = mirror_pose(result.pose_nn, camera)
    if result.keypoints_mm is not None:
        changes["keypoints_mm"] = mirror_keypoints_mm(result.keypoints_mm, camera)
    if result.keypoints_px is not None:
        changes["keypoints_px"] = mirror_keypoints_px(result.keypoints_px, width)
    if result.labels is not None:
        changes["labels"] = np.ascontiguousarray(result.labels[:, ::-1])
    if result.crop is not None:
        # the crop's centre is in continuous coordinates (pixel u covers [u, u + 1)): x -> width - x
        changes["crop"] = dataclasses.replace(result.crop, cx=width - result.crop.cx)
    return dataclasses.replace(result, **changes)


class LeftHandTracker:
    """A ``Tracker`` for a left hand: ``process(frame)`` flips the frame, tracks the right hand it
    shows and returns ``mirror_result`` of it.  Every other attribute is the wrapped tracker's.

    ``LeftHandTracker(Tracker.from_artifacts("artifacts/small")).process(frame)``
    """

    hand = "left"

    def __init__(self, tracker) -> None:
        self.tracker = tracker

    def process(self, frame_bgr: np.ndarray):
        """Track one (H, W, 3) uint8 BGR frame showing a left glove; the result is in this frame."""
        if not isinstance(frame_bgr, np.ndarray) or frame_bgr.ndim != 3:
            return self.tracker.process(frame_bgr)  # the tracker's own message for a bad frame
        result = self.tracker.process(mirror_frame(frame_bgr))
        h, w = frame_bgr.shape[:2]
        return mirror_result(result, self.tracker.camera_for(w, h), w)

    def reset(self) -> None:
        self.tracker.reset()

    def __enter__(self) -> LeftHandTracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.tracker.reset()

    def __getattr__(self, name: str):
        return getattr(self.tracker, name)


def for_hand(tracker, hand: str):
    """``tracker`` itself for the right hand, a ``LeftHandTracker`` around it for the left."""
    return LeftHandTracker(tracker) if check_hand(hand) == "left" else tracker
