"""The tracked hand as VMC protocol messages (OSC over UDP), the format VTuber tools read.

VMC (Virtual Motion Capture protocol) carries a Unity humanoid's pose: ``/VMC/Ext/Root/Pos`` for the
root and one ``/VMC/Ext/Bone/Pos`` per bone, named as Unity's ``HumanBodyBones``, each with a
*local* position (metres) and a *local* rotation (quaternion x, y, z, w) in Unity's axes.  This
tracker sees one right hand, so it sends:

- ``/VMC/Ext/Root/Pos "root" px py pz qx qy qz qw``: the hand itself: the wrist (keypoint 0) in
  metres and the hand's orientation relative to the T-pose hand, in the *Unity camera frame*
  (``UNITY_FROM_CAMERA``: the camera at the origin looking along +z, y up: OpenCV's y flipped);
- fifteen ``/VMC/Ext/Bone/Pos`` (``FINGER_BONES``: ``RightThumbProximal`` .. ``RightLittleDistal``;
  the thumb's metacarpal is Unity's ThumbProximal), each the rotation of that finger segment
  relative to its parent segment (the proximal ones: relative to the hand) and the rest-pose offset
  from the parent joint, metres;
- ``/VMC/Ext/OK 1 3 0 found`` (loaded, calibrated, normal mode, tracking status) and
  ``/VMC/Ext/T seconds``.

A frame without a hand sends only ``OK`` (tracking status 0) and ``T``: receivers keep the last pose.

Rotations are relative to this project's rest pose (fingers straight and together, palm flat,
thumb in the palm plane), expressed in Unity's axes with the hand in the humanoid T-pose: fingers
along +x, palm facing -y (down), thumb towards +z (``UNITY_FROM_HAND``).  That is the convention
of a VRM "normalized" humanoid, whose bones all have identity rotations in the T-pose, so a
receiver applies them as local rotations unchanged.  Unity is left-handed; conjugating by a
reflection keeps rotation matrices proper, so the quaternions are ordinary unit quaternions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from colorglove.runtime.hand import (
    FINGER_SLICE,
    ROTATION,
    TRANSLATION,
    Finger,
    FingerDof,
    Skeleton,
    finger_keypoints,
)
from colorglove.runtime.rotations import matrix_to_quat, rotvec_to_matrix

#: Unity HumanBodyBones names of the finger segments, [finger][segment], segment 0 = proximal.
FINGER_BONES = tuple(
    tuple(f"Right{name}{seg}" for seg in ("Proximal", "Intermediate", "Distal"))
    for name in ("Thumb", "Index", "Middle", "Ring", "Little")
)
#: Hand frame -> Unity axes of the T-pose right hand: columns are where the hand's x (thumb side),
#: y (towards the fingers) and z (out of the palm) go: +z (forward), +x (the arm's direction), -y (down).
UNITY_FROM_HAND = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
#: OpenCV camera frame (x right, y down, z forward) -> Unity camera frame (x right, y up, z forward).
UNITY_FROM_CAMERA = np.diag([1.0, -1.0, 1.0])
#: VMC ``/VMC/Ext/OK`` fields before the tracking status: loaded, calibration state (3: calibrated), mode.
_OK_PREFIX = (1, 3, 0)


def segment_rotations(q: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """(5, 3, 3, 3): rotation of each finger segment relative to the rest pose, hand frame, for pose
    ``q`` (26,) (colorglove.runtime.hand layout): [finger, segment 0 proximal .. 2 distal].

    The same chain as ``forward_kinematics``: a finger's base rotation is abduction after flexion
    (the thumb: flexion after abduction), then each further flexion about its own axis.
    """
    qf = np.asarray(q, dtype=np.float64)[FINGER_SLICE].reshape(5, 4)
    out = np.empty((5, 3, 3, 3))
    for f in Finger:
        R = [rotvec_to_matrix(skeleton.axes[f, d] * qf[f, d]) for d in FingerDof]
        F1, AB, F2, F3 = R
        base = F1 @ AB if f == Finger.THUMB else AB @ F1
        out[f, 0] = base
        out[f, 1] = base @ F2
        out[f, 2] = base @ F2 @ F3
    return out


def _unity_quat(m: np.ndarray) -> tuple[float, float, float, float]:
    """A rotation matrix already in Unity axes -> (x, y, z, w), VMC's order."""
    w, x, y, z = matrix_to_quat(m)
    return float(x), float(y), float(z), float(w)


@dataclass(frozen=True)
class VmcFrame:
    """One frame as VMC values.

    found: a hand was seen (else ``root`` and ``bones`` are empty).
    root: (px, py, pz, qx, qy, qz, qw): wrist, metres, and hand orientation, Unity camera frame.
    bones: (name, px, py, pz, qx, qy, qz, qw) per finger segment, local to the parent, Unity axes.
    time_s: the frame's timestamp, seconds.
    """

    found: bool
    root: tuple[float, ...]
    bones: tuple[tuple, ...]
    time_s: float


def vmc_frame(result, skeleton: Skeleton, time_s: float) -> VmcFrame:
    """The VMC values of a ``TrackResult`` (its ``pose`` (26,)) with the tracker's ``skeleton``."""
    if not result.found or result.pose is None:
        return VmcFrame(False, (), (), float(time_s))
    q = np.asarray(result.pose, dtype=np.float64)
    M, S = UNITY_FROM_HAND, UNITY_FROM_CAMERA
    # The hand's camera-frame rotation R maps hand axes to camera axes; in Unity the T-pose hand has
    # axes M, so the rotation taking the T-pose hand to the tracked one is S R M^T.
    R = rotvec_to_matrix(q[ROTATION])
    pos = S @ q[TRANSLATION] / 1000.0
    root = (*map(float, pos), *_unity_quat(S @ R @ M.T))
    seg = segment_rotations(q, skeleton)
    rest = skeleton.rest_keypoints
    bones = []
    for f in Finger:
        chain = finger_keypoints(f)
        parent = np.eye(3)
        for s in range(3):
            local = parent.T @ seg[f, s]
            joint_parent = 0 if s == 0 else chain[s - 1]
            offset = M @ (rest[chain[s]] - rest[joint_parent]) / 1000.0
            bones.append((FINGER_BONES[f][s], *map(float, offset), *_unity_quat(M @ local @ M.T)))
            parent = seg[f, s]
    return VmcFrame(True, root, tuple(bones), float(time_s))


class VmcSender:
    """Sends each frame to a VMC receiver as one OSC bundle over UDP (python-osc).

    host, port: the receiver (VMC's usual port is 39539).  ``send`` never blocks on the receiver
    (UDP): a receiver that is not running loses the frames, the tracker carries on.
    """

    def __init__(self, host: str, port: int, skeleton: Skeleton):
        from pythonosc.udp_client import SimpleUDPClient

        self.host, self.port = host, int(port)
        self.skeleton = skeleton
        self._client = SimpleUDPClient(host, self.port)

    def send(self, result, time_s: float) -> None:
        """Send one frame (``vmc_frame``)."""
        from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
        from pythonosc.osc_message_builder import OscMessageBuilder

        frame = vmc_frame(result, self.skeleton, time_s)
        bundle = OscBundleBuilder(IMMEDIATELY)

        def add(address: str, *args) -> None:
            msg = OscMessageBuilder(address=address)
            for a in args:
                msg.add_arg(a)
            bundle.add_content(msg.build())

        if frame.found:
            add("/VMC/Ext/Root/Pos", "root", *frame.root)
            for bone in frame.bones:
                add("/VMC/Ext/Bone/Pos", *bone)
        add("/VMC/Ext/OK", *_OK_PREFIX, int(frame.found))
        add("/VMC/Ext/T", frame.time_s)
        self._client.send(bundle.build())

    def close(self) -> None:
        """Release the socket."""
        self._client._sock.close()
