"""Pictures to check the pose library by eye: ``letter_sheet`` and ``gesture_sheet``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from colorglove.pipeline.authoring.gestures import GESTURES
from colorglove.pipeline.authoring.intersection import (
    fk_keypoints,
)
from colorglove.pipeline.authoring.letters import (
    ASL_LETTERS,
    ASL_ORIENTATION,
    MOTION_LETTERS,
    PALM_FACING_CAMERA,
)
from colorglove.runtime.hand import (
    FINGER_SLICE,
    N_DOF,
    Keypoint,
)

_BONES: tuple[tuple[Keypoint, Keypoint], ...] = (
    (Keypoint.WRIST, Keypoint.THUMB_CMC),
    (Keypoint.THUMB_CMC, Keypoint.THUMB_MCP),
    (Keypoint.THUMB_MCP, Keypoint.THUMB_IP),
    (Keypoint.THUMB_IP, Keypoint.THUMB_TIP),
    (Keypoint.WRIST, Keypoint.INDEX_MCP),
    (Keypoint.INDEX_MCP, Keypoint.INDEX_PIP),
    (Keypoint.INDEX_PIP, Keypoint.INDEX_DIP),
    (Keypoint.INDEX_DIP, Keypoint.INDEX_TIP),
    (Keypoint.MIDDLE_MCP, Keypoint.MIDDLE_PIP),
    (Keypoint.MIDDLE_PIP, Keypoint.MIDDLE_DIP),
    (Keypoint.MIDDLE_DIP, Keypoint.MIDDLE_TIP),
    (Keypoint.RING_MCP, Keypoint.RING_PIP),
    (Keypoint.RING_PIP, Keypoint.RING_DIP),
    (Keypoint.RING_DIP, Keypoint.RING_TIP),
    (Keypoint.WRIST, Keypoint.LITTLE_MCP),
    (Keypoint.LITTLE_MCP, Keypoint.LITTLE_PIP),
    (Keypoint.LITTLE_PIP, Keypoint.LITTLE_DIP),
    (Keypoint.LITTLE_DIP, Keypoint.LITTLE_TIP),
    (Keypoint.INDEX_MCP, Keypoint.MIDDLE_MCP),
    (Keypoint.MIDDLE_MCP, Keypoint.RING_MCP),
    (Keypoint.RING_MCP, Keypoint.LITTLE_MCP),
)
_FINGER_COLOURS = ("tab:red", "tab:orange", "tab:green", "tab:blue", "tab:purple")


def _bone_colour(a: Keypoint, b: Keypoint) -> str:
    if b <= Keypoint.THUMB_TIP and b != Keypoint.WRIST:
        return _FINGER_COLOURS[0]
    if a in (Keypoint.INDEX_MCP, Keypoint.MIDDLE_MCP, Keypoint.RING_MCP) and b in (
        Keypoint.MIDDLE_MCP,
        Keypoint.RING_MCP,
        Keypoint.LITTLE_MCP,
    ):
        return "0.4"
    return _FINGER_COLOURS[1 + (int(b) - 5) // 4]


def _view_points(points: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Hand-frame points (..., 3) to plot axes: x = image right, y = depth, z = image up."""
    cam = points @ (PALM_FACING_CAMERA @ rotation).T  # camera frame: x right, y down, z forward
    return np.stack([cam[..., 0], cam[..., 2], -cam[..., 1]], axis=-1)


def _mesh_or_none(skeleton: object) -> object | None:
    try:
        from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh  # noqa: F401
        from colorglove.runtime.hand import skin  # noqa: F401
    except ImportError:
        return None
    try:
        return build_hand_mesh(skeleton, target_faces=2000)  # coarse: matplotlib draws every face
    except Exception:  # a mesh module still being written must not break the sheet
        return None


def _skinned_vertices(mesh: object, config: np.ndarray, skeleton: object) -> tuple[np.ndarray, np.ndarray] | None:
    """(V, 3) vertices and (F, 3) faces of the skinned mesh at ``config``, or None."""
    try:
        from colorglove.runtime.hand import bone_transforms, skin

        q = np.zeros(N_DOF)
        q[FINGER_SLICE] = config
        verts = skin(mesh.rest_vertices, mesh.weights, bone_transforms(q, skeleton))
        faces = mesh.faces
        return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces)
    except Exception:  # API not settled yet: fall back to the skeleton drawing
        return None


def _draw_sheet(
    path_png: str | Path,
    poses: Mapping[str, np.ndarray],
    skeleton: object,
    *,
    rotations: Mapping[str, np.ndarray] | None,
    n_cols: int,
    title: str,
    mesh: bool,
    elev: float,
    azim: float,
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    path = Path(path_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(poses)
    configs = np.stack([poses[n] for n in names])
    kps = fk_keypoints(configs, skeleton)
    hand_mesh = _mesh_or_none(skeleton) if mesh else None
    n_rows = int(math.ceil(len(names) / n_cols))
    fig = plt.figure(figsize=(2.6 * n_cols, 2.8 * n_rows))
    for k, name in enumerate(names):
        ax = fig.add_subplot(n_rows, n_cols, k + 1, projection="3d")
        rot = Rotation.from_rotvec(np.asarray(rotations[name], dtype=np.float64)).as_matrix() if rotations is not None else np.eye(3)
        pts = _view_points(kps[k], rot)
        skinned = _skinned_vertices(hand_mesh, configs[k], skeleton) if hand_mesh is not None else None
        if skinned is not None:
            verts, faces = skinned
            v = _view_points(verts, rot)
            poly = Poly3DCollection(v[faces], facecolor="0.85", edgecolor="0.55", linewidths=0.1, alpha=0.6)
            ax.add_collection3d(poly)
        for a, b in _BONES:
            seg = pts[[a, b]]
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=_bone_colour(a, b), lw=2.2)
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=5, c="k", depthshade=False)
        centre = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
        half = 0.5 * float((pts.max(axis=0) - pts.min(axis=0)).max()) + 10.0
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
        label = name + (" (motion: start)" if name in MOTION_LETTERS and rotations is not None else "")
        ax.set_title(label, fontsize=12)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def letter_sheet(
    path_png: str | Path,
    skeleton: object,
    *,
    oriented: bool = True,
    mesh: bool = True,
    elev: float = 10.0,
    azim: float = -75.0,
) -> Path:
    """Draw the 26 canonical letters, labelled, and return the PNG's path.

    Skeleton lines (thumb red, index orange, middle green, ring blue, little
    purple) from the viewer's side (the camera looks at the palm, a little
    from the right), with the skinned mesh under them when
    ``colorglove.pipeline.geometry.hand_mesh.build_hand_mesh`` is available.  ``oriented`` turns
    each hand to its ``ASL_ORIENTATION``.
    """
    rotations = ASL_ORIENTATION if oriented else {k: np.zeros(3) for k in ASL_LETTERS}
    return _draw_sheet(
        path_png, ASL_LETTERS, skeleton, rotations=rotations, n_cols=7,
        title="ASL finger-spelling alphabet (right hand, viewer's side)", mesh=mesh, elev=elev, azim=azim,
    )


def gesture_sheet(
    path_png: str | Path,
    skeleton: object,
    *,
    mesh: bool = True,
    elev: float = 10.0,
    azim: float = -75.0,
) -> Path:
    """Draw every gesture of ``GESTURES``, palm towards the viewer, labelled; return the PNG's path."""
    return _draw_sheet(
        path_png, GESTURES, skeleton, rotations=None, n_cols=6,
        title="Gestures and grasps (right hand, palm side)", mesh=mesh, elev=elev, azim=azim,
    )
