"""The glove: its colours, and the mesh, skinning and patches as loaded from ``glove.h5``.

Label images everywhere in the project use ``GloveColor`` values: 0 is
background, 1..10 are the glove's colours.  Patches are numbered 0..19; each
has one colour, and each colour is used by exactly two patches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np

from colorglove.runtime import artifacts as art


class GloveColor(IntEnum):
    """Label values of the glove's colours (0 is background)."""

    BACKGROUND = 0
    RED = 1
    ORANGE = 2
    YELLOW = 3
    LIME = 4
    GREEN = 5
    CYAN = 6
    BLUE = 7
    VIOLET = 8
    MAGENTA = 9
    PINK = 10


N_COLORS = 10

#: (11, 3) uint8 sRGB of each label; row 0 (background) is black.  Fully
#: saturated hues spread around the colour wheel, with pink lighter than
#: magenta and green darker than lime so neighbours differ in more than hue.
PALETTE_RGB = np.array(
    [
        (0, 0, 0),
        (230, 20, 20),  # red
        (255, 130, 0),  # orange
        (250, 230, 0),  # yellow
        (150, 240, 0),  # lime
        (0, 150, 60),  # green
        (0, 210, 240),  # cyan
        (20, 50, 230),  # blue
        (120, 30, 200),  # violet
        (230, 0, 170),  # magenta
        (255, 130, 200),  # pink
    ],
    dtype=np.uint8,
)

#: sRGB of bare skin, for the wrist beyond the cuff in synthetic footage.
SKIN_RGB = np.array((224, 172, 140), dtype=np.uint8)


@dataclass(frozen=True)
class Glove:
    """The designed glove.

    rest_vertices: (V, 3) float32, mm, hand frame, rest pose.
    faces: (F, 3) int32.  weights: (V, 16) float32 skinning weights (rows sum to 1).
    face_patch: (F,) int16 patch index 0..n_patches-1.
    patch_color: (n_patches,) uint8 GloveColor 1..n_colors.
    rest_keypoints: (21, 3) float64 mm, hand frame; joint_axes: (5, 4, 3): the
    skeleton the mesh was built for (``colorglove.runtime.hand.Skeleton``).
    """

    rest_vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    face_patch: np.ndarray
    patch_color: np.ndarray
    rest_keypoints: np.ndarray
    joint_axes: np.ndarray
    palette_rgb: np.ndarray = field(default_factory=lambda: PALETTE_RGB.copy())

    @property
    def skeleton(self):
        """The ``colorglove.runtime.hand.Skeleton`` of this glove."""
        from colorglove.runtime.hand import Skeleton

        return Skeleton(self.rest_keypoints, self.joint_axes)

    def skin(self, q: np.ndarray) -> np.ndarray:
        """Mesh vertices of poses q (N, 26) or (26,): (N, V, 3) or (V, 3) float32, mm, camera frame."""
        from colorglove.runtime.hand import bone_transforms, skin

        single = np.ndim(q) == 1
        v = skin(self.rest_vertices, self.weights, bone_transforms(np.atleast_2d(q), self.skeleton))
        return v[0] if single else v

    def scaled(self, scale: float) -> Glove:
        """The same glove on a hand ``scale`` times as long (mesh and skeleton about the wrist)."""
        from dataclasses import replace

        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive number, got {scale!r}")
        return replace(self, rest_vertices=(self.rest_vertices * float(scale)).astype(np.float32),
                       rest_keypoints=self.rest_keypoints * float(scale))

    @property
    def n_patches(self) -> int:
        return int(len(self.patch_color))

    @property
    def face_color(self) -> np.ndarray:
        """(F,) uint8 colour label of every triangle."""
        return self.patch_color[self.face_patch]

    @classmethod
    def load(cls, path: Path | str) -> Glove:
        with art.open_artifact(path, "colorglove.glove") as a:
            return cls(
                rest_vertices=a["mesh/rest_vertices"].astype(np.float32),
                faces=a["mesh/faces"].astype(np.int32),
                weights=a["mesh/weights"].astype(np.float32),
                face_patch=a["face_patch"].astype(np.int16),
                patch_color=a["patch_color"].astype(np.uint8),
                rest_keypoints=a["skeleton/rest_keypoints"].astype(np.float64),
                joint_axes=a["skeleton/axes"].astype(np.float64),
                palette_rgb=a["palette_rgb"].astype(np.uint8),
            )
