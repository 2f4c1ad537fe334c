"""The applications' test motions: ``finger-walk`` (walk app) and ``stack`` (blocks app).

Both are ``(n, 26)`` pose sequences in the camera frame (mm, OpenCV axes: x right,
y down, z forward), like every motion of ``colorglove.pipeline.authoring.motions``.
"Down" is the camera's +y: the camera is assumed level, looking across the desk.

``finger-walk``: the right hand palm down, fingers pointing to the camera's left
(tilted up by ``WALK_TILT_DEG`` so the orientation stays inside the database's roll
range; hanging-down hands are not in it), index and middle walking.  Each
fingertip follows a gait cycle in its finger's plane, relative to its MCP joint:
stance, half of the cycle, the tip slides backwards at a constant depth below the
knuckles (as a tip planted on a table does); swing, it lifts by ``WALK_LIFT`` and
comes forward.  The two fingers are half a cycle apart; the pace (cycles per
second) varies smoothly, and the hand's heading turns about the vertical.  Finger
angles come from a planar two-angle IK of each finger (DIP coupled to PIP).

``stack``: a pinch grasp held palm down (tilted towards the camera), thumb on the
block's near face and index on its far face.  Three times: hover over a block, descend,
close, lift, carry over the stack place, lower it to just above its level, open,
rise.  The layout (``STACK_*``) is the blocks scene's, in the camera frame;
``colorglove.apps.blocks.scene`` holds the same numbers (a test checks them equal:
the pipeline may not import an application).  The clip needs about 12 s (``synth
--seconds 12``): a shorter one plays the same script faster.
"""

from __future__ import annotations

import numpy as np

from colorglove.pipeline.authoring import pose_library as lib
from colorglove.runtime.hand import (
    Finger,
    FingerDof,
    Keypoint,
    default_skeleton,
    dof_index,
    forward_kinematics,
    measure_bone_lengths,
)

# ---------------------------------------------------------------------------
# finger-walk
# ---------------------------------------------------------------------------

#: Where the knuckles (mean of index and middle MCP) sit, camera frame, mm.
WALK_CENTRE_MM = (0.0, 40.0, 600.0)
#: Stance depth of the tip below its MCP, stride half-length, stance centre (forward
#: of the MCP) and swing lift, as fractions of the index finger's length (MCP to tip).
WALK_DEPTH, WALK_STRIDE, WALK_OFFSET, WALK_LIFT = 0.84, 0.26, 0.06, 0.22
#: Gait cycles per second (one cycle = two steps): mean and half-range of the pace.
WALK_PACE_HZ = (0.75, 0.35)
#: Heading turns about the vertical, degrees (half-range), and the fingers' upward tilt.
WALK_TURN_DEG = 35.0
WALK_TILT_DEG = 12.0
#: DIP flexion as a fraction of PIP flexion (the two are coupled in a real finger).
DIP_COUPLING = 0.7


def skeleton_for(rest_keypoints: np.ndarray):
    """The glove's skeleton from its rest keypoints (the default layout and axes with
    these bone lengths: the glove is built that way)."""
    return default_skeleton().with_bone_lengths(measure_bone_lengths(rest_keypoints))


def _smooth(n: int, fps: float, rng: np.random.Generator, freq=(0.05, 0.25), n_sines=3) -> np.ndarray:
    t = np.arange(n) / fps
    f = rng.uniform(*freq, size=n_sines)
    ph = rng.uniform(0, 2 * np.pi, size=n_sines)
    a = rng.uniform(0.5, 1.0, size=n_sines)
    return (a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None])).sum(0) / a.sum()


def _plane_fk(lengths: np.ndarray, mcp: np.ndarray, pip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tip (forward, down) mm of a planar finger at MCP and PIP flexion (radians, any shape)."""
    a1, a2 = mcp, mcp + pip
    a3 = a2 + DIP_COUPLING * pip
    fx = lengths[0] * np.cos(a1) + lengths[1] * np.cos(a2) + lengths[2] * np.cos(a3)
    fz = lengths[0] * np.sin(a1) + lengths[1] * np.sin(a2) + lengths[2] * np.sin(a3)
    return fx, fz


def finger_plane_ik(lengths: np.ndarray, forward: np.ndarray, down: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(MCP flexion (n,), PIP flexion (n,)) radians putting a finger's tip at ``forward``,
    ``down`` (n,) mm from its MCP in the finger's flexion plane (DIP = DIP_COUPLING * PIP).

    lengths: (3,) mm, MCP-PIP, PIP-DIP, DIP-tip.  The nearest point of a 1-degree grid over
    the joint limits, then Gauss-Newton steps (numerical Jacobian) kept within the limits.
    """
    lo, hi = np.deg2rad([-20.0, 0.0]), np.deg2rad([90.0, 110.0])
    g1, g2 = np.meshgrid(np.deg2rad(np.arange(-20.0, 90.5, 1.0)), np.deg2rad(np.arange(0.0, 110.5, 1.0)),
                         indexing="ij")
    fx, fz = _plane_fk(lengths, g1.ravel(), g2.ravel())
    tgt = np.stack([forward, down], 1)
    d = (tgt[:, None, 0] - fx[None]) ** 2 + (tgt[:, None, 1] - fz[None]) ** 2
    best = d.argmin(1)
    x = np.stack([g1.ravel()[best], g2.ravel()[best]], 1)
    eps = 1e-5
    for _ in range(6):
        f0 = np.stack(_plane_fk(lengths, x[:, 0], x[:, 1]), 1)
        j = np.stack([(np.stack(_plane_fk(lengths, x[:, 0] + eps * (k == 0), x[:, 1] + eps * (k == 1)), 1) - f0) / eps
                      for k in range(2)], 2)  # (n, 2 outputs, 2 angles)
        step = np.linalg.solve(np.einsum("nji,njk->nik", j, j) + 1e-6 * np.eye(2),
                               np.einsum("nji,nj->ni", j, tgt - f0)[..., None])[..., 0]
        x = np.clip(x + step, lo, hi)
    return x[:, 0], x[:, 1]


def gait(u: np.ndarray, stride: float, offset: float, depth: float, lift: float) -> tuple[np.ndarray, np.ndarray]:
    """Tip (forward, down) mm relative to the MCP at gait phase ``u`` in [0, 1): stance
    for u < 0.5 (front to back at constant depth), then the swing arc (back to front)."""
    u = np.mod(u, 1.0)
    st = u < 0.5
    s = np.where(st, u / 0.5, (u - 0.5) / 0.5)
    ss = s * s * (3 - 2 * s)
    fwd = np.where(st, offset + stride - 2 * stride * s, offset - stride + 2 * stride * ss)
    dn = np.where(st, depth, depth - lift * np.sin(np.pi * s))
    return fwd, dn


def finger_walk(n: int, fps: float, rng: np.random.Generator, rest_keypoints: np.ndarray) -> np.ndarray:
    """(n, 26) poses of the ``finger-walk`` motion (see the module notes)."""
    sk = skeleton_for(rest_keypoints)
    kp0 = sk.rest_keypoints
    base = lib.GESTURES["victory"].copy()  # ring and little held by the thumb
    q = np.zeros((n, 26))
    q[:, 6:26] = base
    length = float(np.linalg.norm(np.diff(kp0[[Keypoint.INDEX_MCP, Keypoint.INDEX_PIP, Keypoint.INDEX_DIP,
                                               Keypoint.INDEX_TIP]], axis=0), axis=1).sum())
    pace = np.clip(WALK_PACE_HZ[0] + WALK_PACE_HZ[1] * _smooth(n, fps, rng), 0.2, None)
    phase = np.concatenate([[0.0], np.cumsum(pace[1:] / fps)]) + rng.uniform(0, 1)
    for finger, shift in ((Finger.INDEX, 0.0), (Finger.MIDDLE, 0.5)):
        ch = [Keypoint.INDEX_MCP + 4 * (finger - 1) + k for k in range(4)]
        lengths = np.linalg.norm(np.diff(kp0[ch], axis=0), axis=1)
        fwd, dn = gait(phase + shift, WALK_STRIDE * length, WALK_OFFSET * length, WALK_DEPTH * length,
                       WALK_LIFT * length)
        mcp, pip = finger_plane_ik(lengths, fwd, dn)
        q[:, dof_index(finger, FingerDof.FLEX1)] = mcp
        q[:, dof_index(finger, FingerDof.ABDUCT)] = 0.0
        q[:, dof_index(finger, FingerDof.FLEX2)] = pip
        q[:, dof_index(finger, FingerDof.FLEX3)] = DIP_COUPLING * pip
    heading = np.deg2rad(WALK_TURN_DEG) * _smooth(n, fps, rng, freq=(0.04, 0.15))
    tilt = np.deg2rad(WALK_TILT_DEG)
    mid = 0.5 * (kp0[Keypoint.INDEX_MCP] + kp0[Keypoint.MIDDLE_MCP])
    centre = np.asarray(WALK_CENTRE_MM) + np.stack([15 * _smooth(n, fps, rng), 5 * _smooth(n, fps, rng),
                                                    15 * _smooth(n, fps, rng)], 1)
    down = np.array([0.0, 1.0, 0.0])
    for t in range(n):
        fwd = np.array([-np.cos(heading[t]), -np.tan(tilt), np.sin(heading[t])])
        r = _frame(fwd, down)
        q[t, 3:6] = _rotvec(r)
        q[t, 0:3] = centre[t] - r @ mid
    return q


def _frame(y_axis: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """(3, 3) hand-to-camera rotation with hand +y along ``y_axis`` and +z as near ``z_hint`` as it goes."""
    y = y_axis / np.linalg.norm(y_axis)
    z = z_hint - (z_hint @ y) * y
    z /= np.linalg.norm(z)
    return np.stack([np.cross(y, z), y, z], axis=1)


def _rotvec(r: np.ndarray) -> np.ndarray:
    from colorglove.runtime.rotations import matrix_to_rotvec

    return matrix_to_rotvec(r[None])[0]


# ---------------------------------------------------------------------------
# stack
# ---------------------------------------------------------------------------

#: The blocks scene in the camera frame (mm): the table top's height (camera +y is down),
#: the cube blocks' side, the six blocks' centres at the start, and where the stack goes
#: (centre of its bottom block).  The first three blocks are the ones stacked.
STACK_TABLE_Y_MM = 150.0
STACK_BLOCK_MM = 50.0
STACK_BLOCKS_MM = (
    (120.0, 125.0, 600.0), (40.0, 125.0, 660.0), (140.0, 125.0, 700.0),
    (-40.0, 125.0, 720.0), (60.0, 125.0, 560.0), (-150.0, 125.0, 720.0),
)
STACK_PLACE_MM = (-110.0, 125.0, 610.0)
#: The blocks stand turned about the vertical by this, degrees (camera frame, from +z towards +x).
STACK_BLOCK_YAW_DEG = 45.0
#: Tip-to-tip aperture of the thumb and index, mm: open, and closed on a block (the
#: fingertip keypoints lie on the finger's axis, about 7 mm inside the skin).
STACK_OPEN_MM = 110.0
STACK_CLOSED_MM = STACK_BLOCK_MM + 12.0
#: Hand heights over the table, mm: the hover before descending, and the block's bottom
#: above its resting level at release.
STACK_HOVER_MM = 90.0
STACK_RELEASE_MM = 8.0


def _pinch(w: float) -> np.ndarray:
    """(20,) finger angles from open (w = 0) to the pose library's pinch (w = 1)."""
    pin = lib.GESTURES["pinch"]
    op = pin.copy()
    op[0:4] = np.deg2rad([-10.0, 30.0, 0.0, 0.0])
    op[4:8] = np.deg2rad([10.0, 10.0, 10.0, 5.0])
    return op * (1 - w) + pin * w


def _aperture_weight(sk, aperture_mm: float) -> float:
    """The ``_pinch`` weight whose thumb-index tip distance is ``aperture_mm``."""
    ws = np.linspace(0, 1, 201)
    q = np.zeros((len(ws), 26))
    q[:, 6:26] = np.stack([_pinch(w) for w in ws])
    kp = forward_kinematics(q, sk)
    ap = np.linalg.norm(kp[:, Keypoint.THUMB_TIP] - kp[:, Keypoint.INDEX_TIP], axis=1)
    return float(np.interp(-aperture_mm, -ap, ws))  # aperture falls as w grows


def _key_sequence(times: np.ndarray, values: np.ndarray, n: int, fps: float) -> np.ndarray:
    """(n, D) smoothstep interpolation through keyframes ``values (K, D)`` at ``times (K,)`` s."""
    t = np.arange(n) / fps
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    s = np.clip((t - times[k]) / np.maximum(times[k + 1] - times[k], 1e-9), 0, 1)
    s = s * s * (3 - 2 * s)
    return values[k] * (1 - s[:, None]) + values[k + 1] * s[:, None]


def stack_script(rng: np.random.Generator) -> list[tuple[float, np.ndarray, float]]:
    """The keyframes of ``stack``: (duration s, grasp-point target (3,) mm camera frame,
    hand closure in [0, 1]) each, timings and targets jittered by ``rng``."""
    keys: list[tuple[float, np.ndarray, float]] = []
    up = np.array([0.0, -1.0, 0.0])
    place = np.asarray(STACK_PLACE_MM)
    pos = np.asarray(STACK_BLOCKS_MM[0]) + up * 140.0
    keys.append((0.0, pos, 0.0))
    for k in range(3):
        src = np.asarray(STACK_BLOCKS_MM[k]) + np.r_[rng.uniform(-3, 3), 0.0, rng.uniform(-3, 3)]
        dst = place + up * (STACK_BLOCK_MM * k + STACK_RELEASE_MM) + np.r_[rng.uniform(-3, 3), 0.0,
                                                                           rng.uniform(-3, 3)]
        clear = STACK_BLOCK_MM * (k + 1) + STACK_HOVER_MM * rng.uniform(0.7, 1.0)
        j = lambda d: d * rng.uniform(0.85, 1.15)  # noqa: E731 - timing jitter, seconds
        keys += [
            (j(0.8), src + up * STACK_HOVER_MM, 0.0),   # reach over the block
            (j(0.5), src, 0.0),                          # descend around it
            (j(0.4), src, 1.0),                          # close on it
            (j(0.5), src + up * clear, 1.0),             # lift
            (j(0.9), place + up * clear, 1.0),           # carry over the stack
            (j(0.6), dst, 1.0),                          # lower onto it
            (j(0.4), dst, 0.0),                          # open: release
            (j(0.4), dst + up * STACK_HOVER_MM, 0.0),    # rise
        ]
    return keys


def stack(n: int, fps: float, rng: np.random.Generator, rest_keypoints: np.ndarray) -> np.ndarray:
    """(n, 26) poses of the ``stack`` motion (see the module notes); the script is
    stretched or squeezed to ``n`` frames."""
    sk = skeleton_for(rest_keypoints)
    keys = stack_script(rng)
    dur = np.array([d for d, _, _ in keys])
    times = np.cumsum(dur)
    times *= (n - 1) / fps / times[-1]
    targets = np.stack([p for _, p, _ in keys])
    closure = np.array([[c] for _, _, c in keys])
    w_open, w_closed = _aperture_weight(sk, STACK_OPEN_MM), _aperture_weight(sk, STACK_CLOSED_MM)
    seq = _key_sequence(times, np.concatenate([targets, closure], 1), n, fps)
    yaw = np.deg2rad(8.0) * _smooth(n, fps, rng)
    q = np.zeros((n, 26))
    # The thumb-to-index direction of the closed grasp along a face normal of the blocks
    # (which stand turned by STACK_BLOCK_YAW_DEG), the palm facing down and tilted
    # towards the camera: so the orientation stays inside the database's range
    # (roll 89, pitch -11 degrees; straight down with the thumb towards the camera is at
    # roll 107, outside it) and the camera sees the thumb and index.
    qc = np.zeros(26)
    qc[6:26] = _pinch(w_closed)
    kpc = forward_kinematics(qc, sk)
    v = kpc[Keypoint.INDEX_TIP] - kpc[Keypoint.THUMB_TIP]
    grip_hand = 0.5 * (kpc[Keypoint.INDEX_TIP] + kpc[Keypoint.THUMB_TIP])
    e = _frame(v, np.array([0.0, 0.0, 1.0]))  # hand-frame basis: (., v, ~palm normal)
    for t in range(n):
        ang = np.deg2rad(-STACK_BLOCK_YAW_DEG) + yaw[t]
        a = np.array([np.sin(ang), 0.0, np.cos(ang)])
        f = _frame(a, np.array([0.0, 1.0, -0.5]))
        r = f @ e.T
        w = w_open + (w_closed - w_open) * seq[t, 3]
        q[t, 6:26] = _pinch(w)
        q[t, 3:6] = _rotvec(r)
        q[t, 0:3] = seq[t, :3] - r @ grip_hand
    return q
