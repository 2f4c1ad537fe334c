"""The 26-DOF hand, one import for its three parts.

* ``hand_layout``: the pose vector's layout (the one place it is written down), joint limits,
  fingers, keypoints and skinned parts.
* ``kinematics``: the skeleton, forward kinematics, skinning (``HandMesh``), calibration from keypoints.
* ``pose_distance``: RMS vertex distances between poses.

Every public name of the three is importable from here (``from colorglove.runtime.hand import ...``).
"""

from __future__ import annotations

from colorglove.runtime.hand_layout import (
    FINGER_SLICE,
    GLOBAL_SLICE,
    KEYPOINT_PARENT,
    LOWER_LIMITS,
    N_BONES,
    N_DOF,
    N_FINGER_DOF,
    N_KEYPOINTS,
    N_PARTS,
    PALM_KEYPOINTS,
    PART_PARENT,
    ROTATION,
    TRANSLATION,
    UPPER_LIMITS,
    Finger,
    FingerDof,
    Keypoint,
    Part,
    clip_to_limits,
    dof_index,
    finger_keypoints,
    finger_part,
)
from colorglove.runtime.kinematics import (
    CALIBRATION_MAX_ELEVATION,
    CALIBRATION_MIN_FRAMES,
    FAN_ORIGIN_FRACTION,
    THUMB_FLEX_TILT_DEG,
    THUMB_REST_ANGLE_DEG,
    HandMesh,
    Skeleton,
    bone_transforms,
    build_skeleton,
    calibrate_bone_lengths,
    calibrate_scale,
    default_skeleton,
    finger_joints,
    forward_kinematics,
    global_rotation_matrix,
    hand_frames,
    matrix_to_rotvec,
    measure_bone_lengths,
    rotvec_to_matrix,
    skin,
)
from colorglove.runtime.pose_distance import (
    pose_distance,
    rms_vertex_distance,
    select_vertex_subset,
    skinned_finger_vertices,
)

__all__ = [
    "CALIBRATION_MAX_ELEVATION", "CALIBRATION_MIN_FRAMES", "FAN_ORIGIN_FRACTION", "FINGER_SLICE",
    "Finger", "FingerDof", "GLOBAL_SLICE", "HandMesh", "KEYPOINT_PARENT", "Keypoint", "LOWER_LIMITS",
    "N_BONES", "N_DOF", "N_FINGER_DOF", "N_KEYPOINTS", "N_PARTS", "PALM_KEYPOINTS", "PART_PARENT",
    "Part", "ROTATION", "Skeleton", "THUMB_FLEX_TILT_DEG", "THUMB_REST_ANGLE_DEG", "TRANSLATION",
    "UPPER_LIMITS", "bone_transforms", "build_skeleton", "calibrate_bone_lengths", "calibrate_scale",
    "clip_to_limits", "default_skeleton", "global_rotation_matrix", "dof_index", "finger_joints", "finger_keypoints",
    "finger_part", "forward_kinematics", "hand_frames", "matrix_to_rotvec", "measure_bone_lengths",
    "pose_distance", "rms_vertex_distance", "rotvec_to_matrix", "select_vertex_subset", "skin",
    "skinned_finger_vertices",
]
