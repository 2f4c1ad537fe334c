"""Hybrid hand inputs for the applications' benchmarks: the ground truth with one part of the
tracking error put in at a time, to say which part of the error an application suffers from.

On the frames where the tracker found the hand (else the truth, or no hand for ``dropouts``):

- ``depth``: the truth scaled about the camera centre to the tracked hand's mean depth
  (the projection is unchanged: exactly the error one camera cannot see);
- ``thumb``: the tracked thumb, in the hand frame, on the true hand;
- ``fingers``: the tracked index and middle fingers, in the hand frame, on the true hand;
- ``articulation``: every tracked finger and the thumb, in the hand frame, on the true hand;
- ``global``: the true articulation carried by the tracked hand frame (position, depth
  and orientation);
- ``dropouts``: the truth, with no hand where the tracker found none.

Hand frames are estimated from the palm keypoints (``colorglove.runtime.hand.hand_frames``).
"""

from __future__ import annotations

import numpy as np

from colorglove.apps.hand_input import HandFrame
from colorglove.runtime.hand import Keypoint, hand_frames

KINDS = ("depth", "thumb", "fingers", "articulation", "global", "dropouts")
#: Keypoints each articulation hybrid takes from the tracked hand.
PARTS = {
    "thumb": [Keypoint.THUMB_CMC, Keypoint.THUMB_MCP, Keypoint.THUMB_IP, Keypoint.THUMB_TIP],
    "fingers": list(range(Keypoint.INDEX_MCP, Keypoint.MIDDLE_TIP + 1)),
    "articulation": list(range(21)),
}


def to_frame(T: np.ndarray, kp: np.ndarray) -> np.ndarray:
    """Keypoints (21, 3) in the hand frame of the 4x4 transform T (hand -> camera)."""
    return (kp - T[:3, 3]) @ T[:3, :3]


def from_frame(T: np.ndarray, local: np.ndarray) -> np.ndarray:
    return local @ T[:3, :3].T + T[:3, 3]


def hybrid(kind: str, truth: list[HandFrame], tracked: list[HandFrame]) -> list[HandFrame]:
    """The truth with one part of the tracking error put in, on the frames the tracker found
    a hand (see the module notes); ``kind`` one of ``KINDS``."""
    if kind not in KINDS:
        raise ValueError(f"unknown hybrid {kind!r}; known: {', '.join(KINDS)}")
    out = []
    for a, b in zip(truth, tracked, strict=False):
        if not b.found:
            out.append(HandFrame(a.index, a.time_s, False, None) if kind == "dropouts" else a)
            continue
        t, r = a.keypoints_mm, b.keypoints_mm
        if kind == "dropouts":
            kp = t
        elif kind == "depth":
            kp = t * (r[:, 2].mean() / t[:, 2].mean())
        else:
            Ta, Tb = hand_frames(np.stack([t, r]))
            if kind == "global":
                kp = from_frame(Tb, to_frame(Ta, t))
            else:
                kp = t.copy()
                sel = PARTS[kind]
                kp[sel] = from_frame(Ta, to_frame(Tb, r))[sel]
        out.append(HandFrame(a.index, a.time_s, True, kp))
    return out


