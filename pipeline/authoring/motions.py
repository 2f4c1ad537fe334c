"""Synthetic motions after the paper's test sequences (Figure 11), as pose sequences.

Each motion is a ``(T, 26)`` pose sequence at the camera's frame rate.  The
global part moves the palm centre smoothly through a capture volume in
front of a desk webcam (docs/method.md section 8: about 60 x 50 x 30 cm, here centred 600 mm
from the camera and kept inside the field of view), the orientation varying
smoothly around an upright, palm-towards-the-camera hand within the same
range the database covers (``colorglove.pipeline.stages.sample_poses``).

- ``rigid``: global motion only, fingers relaxed;
- ``open-close``: the hand opening and closing, slow global drift;
- ``free``: gestures and free finger motion with global motion;
- ``jiggle``: random physiological finger jiggling, modest global motion;
- ``alphabet``: the ASL letters in turn, each at its signing orientation;
- ``poses``: the gestures in turn;
- ``medley``: a bit of everything in one clip;
- ``finger-walk``: palm down, index and middle fingertips stepping alternately on an
  imaginary table (stance: the tip slides backwards at a constant depth below the
  knuckles; swing: it lifts and comes forward) at a varying pace, the hand turning
  about the vertical (the walk application's test material);
- ``stack``: reach, grasp, lift, carry and release three times, stacking three blocks
  of the blocks application's scene.  Both are written in
  ``colorglove.pipeline.authoring.app_motions``.
"""

from __future__ import annotations

import numpy as np

from colorglove.pipeline.authoring import pose_library as lib
from colorglove.pipeline.stages.sample_poses import UPRIGHT_PALM_TO_CAMERA, palm_centre
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import FINGER_SLICE
from colorglove.runtime.rotations import matrix_to_rotvec, rotvec_to_matrix

MOTIONS = ("rigid", "open-close", "free", "jiggle", "alphabet", "poses", "medley", "finger-walk", "stack")

#: Capture volume of the palm centre, camera frame, mm: x, y half-ranges and z range.
VOLUME_HALF_X_MM = 200.0
VOLUME_HALF_Y_MM = 140.0
VOLUME_Z_MM = (480.0, 780.0)


def _smooth_signal(n: int, fps: float, rng: np.random.Generator, *, freq=(0.05, 0.35), n_sines=4) -> np.ndarray:
    """(n,) smooth signal in [-1, 1]: a normalized sum of random low-frequency sinusoids."""
    t = np.arange(n) / fps
    f = rng.uniform(*freq, size=n_sines)
    ph = rng.uniform(0, 2 * np.pi, size=n_sines)
    a = rng.uniform(0.5, 1.0, size=n_sines)
    s = (a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None])).sum(axis=0)
    return s / a.sum()


def global_trajectory(
    n: int, fps: float, rng: np.random.Generator, *, amount: float = 1.0, spin: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """(centres (n, 3) mm, rotations (n, 3, 3)) of the palm centre and hand orientation.

    ``amount`` scales the translation range, ``spin`` the rotation range
    (1.0: yaw +-80 deg, roll +-45, pitch +-35: palm, side and part of the back views).
    """
    z0, z1 = VOLUME_Z_MM
    x = VOLUME_HALF_X_MM * amount * _smooth_signal(n, fps, rng)
    y = VOLUME_HALF_Y_MM * amount * _smooth_signal(n, fps, rng)
    z = 0.5 * (z0 + z1) + 0.5 * (z1 - z0) * amount * _smooth_signal(n, fps, rng)
    yaw = np.deg2rad(80) * spin * _smooth_signal(n, fps, rng, freq=(0.03, 0.2))
    roll = np.deg2rad(45) * spin * _smooth_signal(n, fps, rng, freq=(0.03, 0.2))
    pitch = np.deg2rad(35) * spin * _smooth_signal(n, fps, rng, freq=(0.03, 0.2))
    rots = np.stack([UPRIGHT_PALM_TO_CAMERA @ _rzxy(r, p, w) for r, p, w in zip(roll, pitch, yaw, strict=True)])
    return np.stack([x, y, z], axis=1), rots


def _rzxy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rz(roll) Rx(pitch) Ry(yaw) in the upright hand's frame (see sample_poses._yaw_roll_pitch)."""
    cz, sz, cx, sx, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return rz @ rx @ ry


def key_pose_sequence(keys: list[np.ndarray], n: int, *, hold: float = 0.5) -> np.ndarray:
    """(n, D) sequence visiting key poses in turn: each held for ``hold`` of its slot,
    then a smoothstep transition to the next."""
    keys = np.asarray(keys, dtype=np.float64)
    m = len(keys)
    u = np.arange(n) / n * m
    i = np.minimum(u.astype(int), m - 1)
    frac = u - i
    s = np.clip((frac - hold) / max(1e-9, 1 - hold), 0, 1)
    s = s * s * (3 - 2 * s)
    nxt = np.minimum(i + 1, m - 1)
    return keys[i] * (1 - s[:, None]) + keys[nxt] * s[:, None]


def assemble(fingers: np.ndarray, centres: np.ndarray, rots: np.ndarray, rest_keypoints: np.ndarray) -> np.ndarray:
    """(n, 26) poses with the palm centre at ``centres`` and orientations ``rots``."""
    pc = palm_centre(rest_keypoints)
    q = np.zeros((len(fingers), 26))
    q[:, FINGER_SLICE] = lib.clip_fingers(fingers)
    q[:, 3:6] = matrix_to_rotvec(rots)
    q[:, 0:3] = centres - rots @ pc
    return q


def make_motion(name: str, n: int, fps: float, rng: np.random.Generator, rest_keypoints: np.ndarray) -> np.ndarray:
    """The named motion as (n, 26) poses."""
    if name == "rigid":
        fingers = np.repeat(lib.GESTURES["rest"][None], n, axis=0)
        c, r = global_trajectory(n, fps, rng, amount=1.0, spin=1.0)
    elif name == "open-close":
        cycles = max(1, int(round(n / fps / 2.5)))
        keys = [lib.GESTURES["spread"], lib.GESTURES["fist"]] * cycles + [lib.GESTURES["spread"]]
        fingers = key_pose_sequence(keys, n, hold=0.3)
        c, r = global_trajectory(n, fps, rng, amount=0.3, spin=0.4)
    elif name == "free":
        names = list(lib.GESTURES)
        keys = [lib.GESTURES[names[i]] for i in rng.choice(len(names), size=max(2, int(n / fps)), replace=True)]
        fingers = key_pose_sequence(keys, n, hold=0.2)
        c, r = global_trajectory(n, fps, rng, amount=0.8, spin=0.8)
    elif name == "jiggle":
        fingers = lib.jiggle_trajectories(n, rng, n_trajectories=1, fps=fps)
        c, r = global_trajectory(n, fps, rng, amount=0.3, spin=0.3)
    elif name == "alphabet":
        letters = sorted(lib.ASL_LETTERS)
        fingers = key_pose_sequence([lib.ASL_LETTERS[k] for k in letters], n, hold=0.6)
        c, _ = global_trajectory(n, fps, rng, amount=0.15, spin=0.0)
        rots_keys = [rotvec_to_matrix(lib.asl_global_rotation(k)) for k in letters]
        r = _key_rotations(rots_keys, n, hold=0.6)
    elif name == "poses":
        keys = list(lib.GESTURES.values())
        fingers = key_pose_sequence(keys, n, hold=0.6)
        c, r = global_trajectory(n, fps, rng, amount=0.3, spin=0.5)
    elif name == "medley":
        # Finger motion of each part in turn, cross-faded over a second; one continuous global
        # trajectory, so the hand never jumps between parts (the alphabet keeps its letters'
        # shapes but not their signing orientations here).
        parts = ("rigid", "open-close", "jiggle", "alphabet", "poses")
        sizes = np.diff(np.linspace(0, n, len(parts) + 1).astype(int))
        segs = [make_motion(p, int(s), fps, rng, rest_keypoints)[:, FINGER_SLICE] for p, s in zip(parts, sizes, strict=True)]
        fingers = _join_fingers(segs, int(fps))
        c, r = global_trajectory(n, fps, rng, amount=0.7, spin=0.7)
    elif name == "finger-walk":
        from colorglove.pipeline.authoring.app_motions import finger_walk

        return finger_walk(n, fps, rng, rest_keypoints)
    elif name == "stack":
        from colorglove.pipeline.authoring.app_motions import stack

        return stack(n, fps, rng, rest_keypoints)
    else:
        raise InputError(f"unknown motion {name!r}; known: {', '.join(MOTIONS)}")
    return assemble(fingers, c, r, rest_keypoints)


def _key_rotations(rots: list[np.ndarray], n: int, hold: float) -> np.ndarray:
    """Rotations visiting key rotations in turn (component-wise blend of rotation vectors
    relative to the first key, fine for the modest differences between letters)."""
    base = rots[0]
    rel = np.stack([matrix_to_rotvec(base.T @ r) for r in rots])
    seq = key_pose_sequence(list(rel), n, hold=hold)
    return base[None] @ rotvec_to_matrix(seq)


def _join_fingers(segments: list[np.ndarray], blend_frames: int) -> np.ndarray:
    """Concatenate finger-angle sequences, cross-fading (smoothstep) each boundary over ``blend_frames``."""
    out = segments[0]
    for seg in segments[1:]:
        k = min(blend_frames, len(out), len(seg))
        if k > 1:
            w = np.linspace(0, 1, k)[:, None]
            w = w * w * (3 - 2 * w)
            seg = seg.copy()
            seg[:k] = out[-k:] * (1 - w) + seg[:k] * w
        out = np.concatenate([out, seg])
    return out
