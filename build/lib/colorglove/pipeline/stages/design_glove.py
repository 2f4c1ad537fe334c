"""Stage `design-glove`: the hand mesh, 20 patches, 10 colours, and a reference sheet.

Patches (SPEC section 1): 20 seed triangles chosen by farthest-point
selection under surface distance, every other triangle assigned to its
nearest seed, again by surface distance (so a patch never jumps through the
hand from palm to back).  Colours: each of the 10 colours used by two
patches, assigned at random (seeded); beyond the paper, an assignment is
rejected when two patches of one colour touch or lie closer than
``glove.min_same_color_gap_mm`` over the surface, so that a colour's pixels
split cleanly into its two patches by connected components.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from colorglove.pipeline import stages
from colorglove.pipeline.geometry.surface import (
    face_adjacency_graph,
    farthest_point_faces,
    nearest_seed_labels,
    region_distances,
)
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config, seed_for
from colorglove.runtime.errors import ColorgloveError
from colorglove.runtime.glove import PALETTE_RGB

log = logging.getLogger("colorglove")


class GloveDesignError(ColorgloveError):
    """No colour assignment satisfies the separation constraint."""


def make_patches(vertices: np.ndarray, faces: np.ndarray, n_patches: int) -> tuple[np.ndarray, np.ndarray]:
    """Farthest-point seeds and nearest-seed assignment over the surface.

    Returns (face_patch (F,) int16, patch_distances (P, P) mm surface distance between patches).
    """
    graph = face_adjacency_graph(vertices, faces)
    seeds = farthest_point_faces(graph, n_patches)
    face_patch = nearest_seed_labels(graph, seeds).astype(np.int16)
    return face_patch, region_distances(graph, face_patch, n_patches)


def assign_colors(
    patch_distances: np.ndarray, n_colors: int, min_gap_mm: float, rng: np.random.Generator, max_tries: int
) -> tuple[np.ndarray, int]:
    """Random colours, each used equally often, with same-coloured patches at least ``min_gap_mm`` apart.

    Returns (patch_color (P,) uint8 in 1..n_colors, number of assignments tried).
    """
    n_patches = len(patch_distances)
    per_color = n_patches // n_colors
    base = np.repeat(np.arange(1, n_colors + 1), per_color).astype(np.uint8)
    best_gap = -1.0
    for attempt in range(1, max_tries + 1):
        colors = rng.permutation(base)
        gap = min(
            patch_distances[np.ix_(colors == c, colors == c)][~np.eye(per_color, dtype=bool)].min()
            for c in range(1, n_colors + 1)
        )
        if gap >= min_gap_mm:
            return colors, attempt
        best_gap = max(best_gap, gap)
    raise GloveDesignError(
        f"no colour assignment keeps same-coloured patches {min_gap_mm:.0f} mm apart after {max_tries} tries "
        f"(best found: {best_gap:.1f} mm); lower glove.min_same_color_gap_mm or raise glove.max_tries"
    )


def run(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Build the mesh for the configured hand, design the patches and colours, write glove.h5."""
    p = stages.plan(cfg, artifacts, "colorglove.glove", sections=("hand", "glove"), overwrite=overwrite)
    if p.current:
        return p.out
    from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh
    from colorglove.runtime.hand import default_skeleton

    g = cfg["glove"]
    skeleton = default_skeleton(cfg["hand"]["scale"])
    mesh = build_hand_mesh(skeleton, target_faces=cfg["hand"]["mesh_faces"])
    face_patch, patch_dist = make_patches(mesh.rest_vertices, mesh.faces, g["n_patches"])
    rng = np.random.default_rng(seed_for(cfg, "design-glove"))
    patch_color, tries = assign_colors(patch_dist, g["n_colors"], g["min_same_color_gap_mm"], rng, g["max_tries"])
    same = [
        patch_dist[np.ix_(patch_color == c, patch_color == c)].max() for c in range(1, g["n_colors"] + 1)
    ]
    log.info(
        "glove: %d faces, %d patches, colours found after %d tries; closest same-colour pair %.0f mm apart",
        len(mesh.faces), g["n_patches"], tries, min(same),
    )
    datasets = {
        "mesh": {
            "rest_vertices": mesh.rest_vertices.astype(np.float32),
            "faces": mesh.faces.astype(np.int32),
            "weights": mesh.weights.astype(np.float32),
        },
        "skeleton": {
            "rest_keypoints": skeleton.rest_keypoints.astype(np.float64),
            "axes": skeleton.axes.astype(np.float64),
        },
        "face_patch": face_patch,
        "patch_color": patch_color,
        "patch_distance_mm": patch_dist.astype(np.float32),
        "palette_rgb": PALETTE_RGB,
    }
    art.write_artifact(
        p.out, "colorglove.glove", config=cfg, depends=p.depends, datasets=datasets,
        attrs={"color_tries": tries},
    )
    try:
        from colorglove.pipeline.rendering.pictures import glove_sheet
        from colorglove.runtime.glove import Glove

        glove_sheet(Glove.load(p.out), Path(artifacts) / "glove_sheet.png")
    except ImportError:  # pictures need matplotlib (the build extra)
        log.warning("matplotlib is missing: no glove_sheet.png")
    return p.out
