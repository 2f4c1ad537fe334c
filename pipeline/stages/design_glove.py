"""Stage `design-glove`: the hand mesh, the one fixed glove realised on it, and a reference sheet.

The glove is not a build output: its design (20 patch seeds on the rest hand's
surface and one colour per patch, ``configs/glove_v1.json``, read by
``colorglove.runtime.glove_design``) is fixed and the same for every preset.
``run`` realises it on the preset's mesh: each seed goes to the triangle whose
centroid is nearest (positions divided by ``hand.scale``, so the design is
size-free), and every other triangle to its nearest seed by surface distance
(so a patch never jumps through the hand from palm to back).  On the default
preset's mesh this reproduces the layout the design was generated on exactly
(its ``canonical.face_patch_sha256``); on other meshes the boundaries move by
under a triangle.

``generate_design`` is how the design was made, and re-makes it byte for byte
(docs/method.md section 1): farthest-point seeds under surface distance on the default
preset's mesh, then each of the 10 colours given to two patches at random
(seeded), an assignment rejected when two patches of one colour lie closer
than ``glove.min_same_color_gap_mm`` over the surface, so that a colour's
pixels split cleanly into its two patches by connected components.
``colorglove design-glove --write-design FILE`` writes it; a new glove is a new
file with a new version, never an edit of ``glove_v1.json``.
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
from colorglove.runtime.config import Config, resolve, seed_for
from colorglove.runtime.errors import ColorgloveError, ConfigError
from colorglove.runtime.glove import PALETTE_RGB, GloveColor
from colorglove.runtime.glove_design import design_id, glove_of_path, layout_hash, load_design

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



def _canonical_mesh(cfg: Config):
    """The default preset's mesh at hand.scale 1: where the design's seeds were chosen."""
    from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh
    from colorglove.runtime.hand import default_skeleton

    return build_hand_mesh(default_skeleton(1.0), target_faces=cfg["hand"]["mesh_faces"])


def _patch_region(mesh, face: int) -> str:
    """A name for where a seed triangle lies: the part it is skinned to and, on the palm, the side."""
    from colorglove.runtime.hand import Part

    verts = mesh.faces[face]
    part = Part(int(np.argmax(mesh.weights[verts].sum(axis=0))))
    name = part.name.lower().replace("_", " ")
    if part == Part.PALM:
        normal = mesh.vertex_normals[verts].mean(axis=0)
        name = "palm side" if normal[2] > 0.5 else "back of the hand" if normal[2] < -0.5 else "hand edge"
        if mesh.rest_vertices[verts].mean(axis=0)[1] < 0:
            name += ", wrist cuff"
    return name


def generate_design(cfg: Config | None = None, *, name: str = "colorglove", version: int = 1) -> dict:
    """Make a glove design from scratch (the default preset's mesh and seed unless ``cfg`` says otherwise).

    Returns the design dict written to ``configs/glove_v1.json``: ``patches`` (seed_mm (3,) mm,
    hand frame, rest pose, hand.scale 1; color 1..10; region), ``colors`` (label, name, srgb) and
    ``canonical`` (the mesh it was made on and the hash of the layout realised there).
    """
    cfg = cfg or resolve("default")
    g = cfg["glove"]
    mesh = _canonical_mesh(cfg)
    graph = face_adjacency_graph(mesh.rest_vertices, mesh.faces)
    seeds = farthest_point_faces(graph, g["n_patches"])
    face_patch = nearest_seed_labels(graph, seeds).astype(np.int16)
    patch_dist = region_distances(graph, face_patch, g["n_patches"])
    rng = np.random.default_rng(seed_for(cfg, "design-glove"))
    patch_color, tries = assign_colors(patch_dist, g["n_colors"], g["min_same_color_gap_mm"], rng, g["max_tries"])
    centroids = mesh.rest_vertices[mesh.faces].astype(np.float64).mean(axis=1)
    return {
        "name": name,
        "version": version,
        "about": "The colorglove glove: 20 patches in 10 colours, each colour on two patches far apart. "
                 "seed_mm: the patch's seed on the rest-pose right hand's surface (mm, hand frame: origin "
                 "at the wrist, +y to the fingers, +x to the thumb, +z out of the palm; hand.scale 1, "
                 "190 mm wrist crease to middle fingertip); every point of the glove belongs to the "
                 "patch whose seed is nearest over the surface.  Made by "
                 "colorglove.pipeline.stages.design_glove.generate_design; never edit, add a new version.",
        "patches": [
            {"id": i, "color": int(patch_color[i]), "color_name": GloveColor(int(patch_color[i])).name.lower(),
             "region": _patch_region(mesh, int(seeds[i])),
             "seed_mm": [round(float(x), 3) for x in centroids[seeds[i]]]}
            for i in range(g["n_patches"])
        ],
        "colors": [
            {"label": c, "name": GloveColor(c).name.lower(), "srgb": [int(x) for x in PALETTE_RGB[c]]}
            for c in range(1, g["n_colors"] + 1)
        ],
        "canonical": {
            "preset": "default", "mesh_faces": int(cfg["hand"]["mesh_faces"]), "n_faces": int(len(mesh.faces)),
            "seed_faces": [int(s) for s in seeds],
            "face_patch_sha256": layout_hash(face_patch, patch_color),
        },
        "generator": {"project_seed": int(cfg["project"]["seed"]), "color_tries": int(tries),
                      "min_same_color_gap_mm": float(g["min_same_color_gap_mm"])},
    }


def realize_design(design: dict, vertices: np.ndarray, faces: np.ndarray, scale: float = 1.0) -> tuple[
        np.ndarray, np.ndarray, np.ndarray]:
    """The design on one mesh.

    vertices: (V, 3) mm, hand frame, rest pose, of a hand of ``scale``; faces: (F, 3) int.
    Returns (face_patch (F,) int16, patch_color (P,) uint8, patch_distances (P, P) float mm over the surface).
    """
    centroids = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)].mean(axis=1) / scale
    seeds_mm = np.array([p["seed_mm"] for p in design["patches"]], dtype=np.float64)
    seed_faces = np.argmin(((centroids[None, :, :] - seeds_mm[:, None, :]) ** 2).sum(axis=2), axis=1)
    if len(np.unique(seed_faces)) != len(seed_faces):
        raise GloveDesignError(f"the mesh ({len(faces)} faces) is too coarse: two glove seeds share a triangle")
    graph = face_adjacency_graph(vertices, faces)
    face_patch = nearest_seed_labels(graph, seed_faces).astype(np.int16)
    patch_color = np.array([p["color"] for p in design["patches"]], dtype=np.uint8)
    return face_patch, patch_color, region_distances(graph, face_patch, len(patch_color))


def run(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Build the mesh for the configured hand, realise the shipped glove on it, write glove.h5."""
    design = load_design()
    g = cfg["glove"]
    if (g["n_patches"], g["n_colors"]) != (len(design["patches"]), len(design["colors"])):
        raise ConfigError(
            f"the glove is fixed ({design_id(design)}: {len(design['patches'])} patches, "
            f"{len(design['colors'])} colours); glove.n_patches = {g['n_patches']} and glove.n_colors = "
            f"{g['n_colors']} only apply to a new design (`colorglove design-glove --write-design FILE`)"
        )
    p = stages.plan(cfg, artifacts, "colorglove.glove", sections=("hand", "glove"), overwrite=overwrite)
    if p.current:
        # The stamp predates glove versioning, so a glove.h5 of an older design can look current;
        # rebuilding it here makes every stage below it stale, which is what the user needs.
        held, shipped = glove_of_path(p.out), design_id(design)
        if held is not None and held.same_glove(shipped):
            return p.out
        log.warning("%s holds %s, not this colorglove's %s: rebuilding it and what depends on it",
                    p.out, held, shipped)
        p = stages.plan(cfg, artifacts, "colorglove.glove", sections=("hand", "glove"), overwrite=True)
    from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh
    from colorglove.runtime.hand import default_skeleton

    skeleton = default_skeleton(cfg["hand"]["scale"])
    mesh = build_hand_mesh(skeleton, target_faces=cfg["hand"]["mesh_faces"])
    face_patch, patch_color, patch_dist = realize_design(design, mesh.rest_vertices, mesh.faces,
                                                         cfg["hand"]["scale"])
    gid = design_id(design)
    same = [patch_dist[np.ix_(patch_color == c, patch_color == c)].max() for c in range(1, g["n_colors"] + 1)]
    canonical = layout_hash(face_patch, patch_color) == design["canonical"]["face_patch_sha256"]
    log.info(
        "glove: %s on %d faces (%s); closest same-colour pair %.0f mm apart", gid, len(mesh.faces),
        "the canonical mesh, exact" if canonical else "transferred from the canonical mesh", min(same),
    )
    if min(same) < g["min_same_color_gap_mm"]:
        log.warning("glove: on this mesh two patches of one colour are only %.0f mm apart (design: %.0f mm)",
                    min(same), g["min_same_color_gap_mm"])
    # The datasets are exactly what glove.h5 held before gloves were versioned, so a database
    # built then on the default preset stays current; the glove's name goes in an attribute.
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
        attrs={"color_tries": int(design["generator"]["color_tries"]), "glove": gid.to_json()},
    )
    try:
        from colorglove.pipeline.rendering.pictures import glove_sheet
        from colorglove.runtime.glove import Glove

        glove_sheet(Glove.load(p.out), Path(artifacts) / "glove_sheet.png")
    except ImportError:  # pictures need matplotlib (the build extra)
        log.warning("matplotlib is missing: no glove_sheet.png")
    return p.out


def write_design(path: Path | str, cfg: Config | None = None) -> Path:
    """Generate a design (``generate_design``) and write it as JSON (temp file, then rename)."""
    import json

    path = Path(path)
    design = generate_design(cfg)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(design, indent=1) + "\n")
    tmp.replace(path)
    return path
