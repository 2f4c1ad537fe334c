"""The tracked hand as VMC protocol messages (OSC 1.0 over UDP), the format VTuber tools read.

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

import socket
import struct
from dataclasses import dataclass

import numpy as np

from colorglove.runtime.errors import ConfigError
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
    R = rotvec_to_matrix(skeleton.axes * qf[:, :, None])  # (5, 4, 3, 3), all twenty joints at once
    F1, AB, F2, F3 = (R[:, d] for d in FingerDof)
    base = AB @ F1
    base[Finger.THUMB] = F1[Finger.THUMB] @ AB[Finger.THUMB]
    mid = base @ F2
    return np.stack([base, mid, mid @ F3], axis=1)


def _unity_quats(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices already in Unity axes -> (..., 4) quaternions (x, y, z, w), VMC's order."""
    return matrix_to_quat(m)[..., [1, 2, 3, 0]]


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
    seg = segment_rotations(q, skeleton)  # (5, 3, 3, 3), relative to the rest pose
    parent = np.concatenate([np.broadcast_to(np.eye(3), (5, 1, 3, 3)), seg[:, :2]], axis=1)
    local = np.swapaxes(parent, -1, -2) @ seg  # each segment relative to its parent segment (or the hand)
    quats = _unity_quats(np.concatenate([(S @ R @ M.T)[None], (M @ local @ M.T).reshape(15, 3, 3)]))
    root = (*(S @ q[TRANSLATION] / 1000.0).tolist(), *quats[0].tolist())
    offsets = (_bone_offsets(skeleton) @ M.T / 1000.0).tolist()  # (15, 3) m, Unity axes
    bones = tuple((name, *offsets[i], *quats[1 + i].tolist()) for i, name in enumerate(_BONE_NAMES))
    return VmcFrame(True, root, bones, float(time_s))


#: The fifteen bone names in vmc_frame's order (finger by finger, proximal to distal).
_BONE_NAMES = tuple(name for finger in FINGER_BONES for name in finger)


def _bone_offsets(skeleton: Skeleton) -> np.ndarray:
    """(15, 3) rest offset of each bone's joint from its parent's joint, mm, hand frame (proximal
    bones: from the wrist)."""
    rest = skeleton.rest_keypoints
    out = []
    for f in Finger:
        chain = finger_keypoints(f)
        for s in range(3):
            out.append(rest[chain[s]] - rest[0 if s == 0 else chain[s - 1]])
    return np.array(out)


def _osc_string(s: str) -> bytes:
    """OSC 1.0 string: ASCII, NUL-terminated, padded with NULs to a multiple of 4 bytes."""
    b = s.encode("ascii") + b"\0"
    return b + b"\0" * (-len(b) % 4)


def osc_message(address: str, *args: str | int | float) -> bytes:
    """One OSC 1.0 message: address, type tags (s, i: int32, f: float32), big-endian arguments."""
    tags, data = ",", []
    for a in args:
        if isinstance(a, str):
            tags += "s"
            data.append(_osc_string(a))
        elif isinstance(a, (int, np.integer)) and not isinstance(a, bool):
            tags += "i"
            data.append(struct.pack(">i", int(a)))
        else:
            tags += "f"
            data.append(struct.pack(">f", float(a)))
    return _osc_string(address) + _osc_string(tags) + b"".join(data)


def osc_bundle(messages: list[bytes]) -> bytes:
    """An OSC bundle, time tag "immediately", of encoded messages."""
    return b"#bundle\0" + struct.pack(">Q", 1) + b"".join(struct.pack(">i", len(m)) + m for m in messages)


def vmc_bundle(frame: VmcFrame) -> bytes:
    """The OSC bundle of one ``VmcFrame``: Root/Pos and fifteen Bone/Pos (with a hand), OK, T."""
    msgs = []
    if frame.found:
        msgs.append(osc_message("/VMC/Ext/Root/Pos", "root", *frame.root))
        msgs += [osc_message("/VMC/Ext/Bone/Pos", *bone) for bone in frame.bones]
    msgs.append(osc_message("/VMC/Ext/OK", *_OK_PREFIX, int(frame.found)))
    msgs.append(osc_message("/VMC/Ext/T", frame.time_s))
    return osc_bundle(msgs)


class VmcSender:
    """Sends each frame to a VMC receiver as one OSC bundle in one UDP datagram (~1 kB).

    host, port: the receiver (VMC's usual port is 39539).  ``send`` never blocks on the receiver
    (UDP): a receiver that is not running loses the frames, the tracker carries on.  The OSC
    encoding is this module's (``osc_message``, a few struct.pack calls): python-osc's builder costs
    several milliseconds for the seventeen messages of a frame; the tests decode with python-osc.
    """

    def __init__(self, host: str, port: int, skeleton: Skeleton):
        self.host, self.port = host, int(port)
        self.skeleton = skeleton
        try:
            info = socket.getaddrinfo(host, self.port, type=socket.SOCK_DGRAM)[0]
        except socket.gaierror as exc:
            raise ConfigError(f"cannot resolve VMC receiver host {host!r}: {exc}") from exc
        self._address = info[4]
        self._sock = socket.socket(info[0], socket.SOCK_DGRAM)

    def send(self, result, time_s: float) -> None:
        """Send one frame (``vmc_frame``); a receiver that refuses (nothing listening) is ignored."""
        try:
            self._sock.sendto(vmc_bundle(vmc_frame(result, self.skeleton, time_s)), self._address)
        except ConnectionRefusedError:  # an ICMP "port unreachable" from an earlier datagram
            pass

    def close(self) -> None:
        """Release the socket."""
        self._sock.close()
