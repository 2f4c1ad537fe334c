"""The blocks scene: a table, six cube blocks, and a kinematic hand proxy, as a MuJoCo model.

Frames.  The tracker's poses are in the camera frame (mm, OpenCV axes: x right, y down,
z forward).  The scene's world frame is MuJoCo's usual one: metres, +z up, the table
top at z = 0, +y away from the user (the camera's depth), +x to the right.  The
mapping (``camera_to_world``) is rigid apart from ``depth_gain``, which scales the
camera's depth about ``DEPTH_ORIGIN_MM``: depth is what one camera measures worst
(SPEC 7: 5-10 cm errors), and a gain below 1 trades reach for steadiness.

Layout.  The table top lies ``TABLE_Y_MM`` below the camera's optical axis; blocks
stand on it at ``BLOCKS_MM`` (camera frame), turned by ``BLOCK_YAW_DEG`` about the
vertical; the first three are stacked at ``PLACE_MM`` by the ``stack`` motion
(``colorglove.pipeline.authoring.app_motions``, which holds the same numbers: the
pipeline may not import an application, so a test checks that both agree).

Hand proxy: a capsule per finger segment between consecutive keypoints, a box for the
palm; mocap bodies, set from the tracked keypoints each frame.  They do not collide:
a kinematic hand driven by noisy poses would push blocks by penetration, and the
paper's interaction model is the grasp springs (``colorglove.apps.blocks.grasp``).
The light casts shadows (the paper's depth cue for the user).
"""

from __future__ import annotations

import numpy as np

from colorglove.runtime.hand import Keypoint

# --- layout, camera frame, mm (mirrored in pipeline/authoring/app_motions.py STACK_*) ---
TABLE_Y_MM = 150.0
BLOCK_MM = 50.0
BLOCKS_MM = (
    (120.0, 125.0, 600.0), (40.0, 125.0, 660.0), (140.0, 125.0, 700.0),
    (-40.0, 125.0, 720.0), (60.0, 125.0, 560.0), (-150.0, 125.0, 720.0),
)
PLACE_MM = (-110.0, 125.0, 610.0)
BLOCK_YAW_DEG = 45.0
#: Camera depth that maps to the world's y = 0, mm.
DEPTH_ORIGIN_MM = 640.0
#: Block density, kg/m^3 (wood): a 50 mm cube weighs 75 g.
BLOCK_DENSITY = 600.0
#: Hand proxy capsule radii, m (the glove's fingers are about 18 mm thick, the thumb 20).
FINGER_RADIUS_M = 0.009
THUMB_RADIUS_M = 0.010
PALM_THICKNESS_M = 0.024
#: Physics time step, s.
TIMESTEP_S = 0.002

BLOCK_RGBA = ("0.86 0.24 0.2 1", "0.22 0.5 0.86 1", "0.95 0.75 0.2 1", "0.3 0.7 0.35 1",
              "0.6 0.35 0.75 1", "0.9 0.5 0.2 1")
#: Finger segments of the proxy: (from keypoint, to keypoint).
SEGMENTS = tuple((a, a + 1) for f in range(5) for a in range(1 + 4 * f, 4 + 4 * f))
#: Camera-to-world rotation (x stays, camera z -> world y, camera y -> world -z).
CAM_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def camera_to_world(p_mm: np.ndarray, depth_gain: float = 1.0) -> np.ndarray:
    """(..., 3) camera-frame mm -> (..., 3) world m (see the module notes)."""
    p = np.asarray(p_mm, dtype=np.float64)
    q = np.stack([p[..., 0], DEPTH_ORIGIN_MM + depth_gain * (p[..., 2] - DEPTH_ORIGIN_MM), p[..., 1]], -1)
    w = np.stack([q[..., 0], q[..., 1] - DEPTH_ORIGIN_MM, TABLE_Y_MM - q[..., 2]], -1)
    return w / 1000.0


def block_start_world() -> np.ndarray:
    """(6, 3) block centres at the start, world m."""
    return camera_to_world(np.asarray(BLOCKS_MM))


def place_world(level: int) -> np.ndarray:
    """(3,) world m: where the centre of the stack's block ``level`` (0 = bottom) belongs."""
    return camera_to_world(np.asarray(PLACE_MM)) + np.array([0.0, 0.0, level * BLOCK_MM / 1000.0])


def _yaw_quat(deg: float) -> str:
    a = np.deg2rad(deg) / 2
    return f"{np.cos(a):.6f} 0 0 {np.sin(a):.6f}"


def scene_xml(segment_lengths_m: np.ndarray) -> str:
    """The MJCF of the scene; ``segment_lengths_m`` (15,): the proxy's finger segments (``SEGMENTS`` order)."""
    h = BLOCK_MM / 2000.0
    blocks = "\n".join(
        f'<body name="block{i}" pos="{p[0]:.4f} {p[1]:.4f} {p[2] + 0.0005:.4f}" quat="{_yaw_quat(BLOCK_YAW_DEG)}">'
        f'<freejoint/><geom type="box" size="{h} {h} {h}" density="{BLOCK_DENSITY}" rgba="{BLOCK_RGBA[i]}" '
        f'friction="0.9 0.01 0.001" solref="0.004 1"/></body>'
        for i, p in enumerate(block_start_world()))
    hand = ""
    for j, ((a, _), length) in enumerate(zip(SEGMENTS, segment_lengths_m, strict=True)):
        r = THUMB_RADIUS_M if a <= Keypoint.THUMB_TIP else FINGER_RADIUS_M
        hand += (f'<body name="seg{j}" mocap="true"><geom type="capsule" size="{r} {max(length / 2, 1e-3):.4f}" '
                 f'rgba="0.93 0.8 0.68 1" contype="0" conaffinity="0"/></body>\n')
    hand += ('<body name="palm" mocap="true"><geom name="palm" type="box" size="0.04 0.045 '
             f'{PALM_THICKNESS_M / 2}" rgba="0.93 0.8 0.68 1" contype="0" conaffinity="0"/></body>\n')
    place = place_world(0)
    return f"""<mujoco model="blocks">
  <option timestep="{TIMESTEP_S}" gravity="0 0 -9.81"/>
  <statistic extent="1" center="0 0 0.1"/>
  <visual><quality shadowsize="2048"/><global offwidth="1280" offheight="960"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.35 0.35 0.35"/></visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.62 0.74 0.88" rgb2="0.95 0.96 0.98"
             width="256" height="256"/>
    <texture name="wood" type="2d" builtin="flat" rgb1="0.62 0.47 0.33" width="64" height="64"/>
    <material name="wood" texture="wood"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.75 0.75 0.75" rgb2="0.65 0.65 0.67"
             width="256" height="256"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0.25 -0.35 1.1" dir="-0.2 0.3 -1" castshadow="true" diffuse="0.75 0.75 0.75" cutoff="70"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor"/>
    <geom name="table" type="box" pos="0 0.02 -0.02" size="0.36 0.26 0.02" material="wood" friction="0.9 0.01 0.001"/>
    <geom name="place" type="cylinder" pos="{place[0]:.4f} {place[1]:.4f} 0.0002" size="0.032 0.0002"
          rgba="1 1 1 0.6" contype="0" conaffinity="0"/>
    {blocks}
    {hand}
  </worldbody>
</mujoco>"""
