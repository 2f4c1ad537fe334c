"""The glove's skinned triangle mesh, built from the skeleton by implicit modelling.

The surface is the zero set of one signed distance function (mm, hand
frame, negative inside): a palm slab made of flattened metacarpal capsules
and a thicker heel, tapering round-cone segments for the fingers, a thenar
bulge along the thumb metacarpal, and a capped elliptical cuff reaching
CUFF_LENGTH_MM proximal of the wrist.  Palm pieces are blended with a smooth
minimum; fingers join the palm with a smaller one and each other with a hard
minimum, so neighbouring fingers stay separate.  Marching cubes on an
anisotropic grid (fine across the fingers, coarse along them) gives the
triangle budget directly, without a decimation step; vertices are then pulled
onto the exact zero set and Taubin-smoothed.

Skinning weights come from the same primitives: each vertex takes the part
whose primitive surface is nearest, and blends with that part's kinematic
neighbours by ``exp(-(s_p - s_min) / WEIGHT_FALLOFF_MM)``, s_p being the
signed distance to part p's primitive.  Everything is deterministic: the same
skeleton gives the same mesh byte for byte.

``python -m colorglove.pipeline.geometry.hand_mesh out.png`` writes a preview picture.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from skimage.measure import marching_cubes

from colorglove.runtime.hand import (
    N_DOF,
    N_PARTS,
    PART_PARENT,
    Finger,
    FingerDof,
    HandMesh,
    Keypoint,
    Part,
    Skeleton,
    bone_transforms,
    default_skeleton,
    dof_index,
    finger_keypoints,
    finger_part,
    skin,
)

# -- shape constants, mm at scale 1 (scaled with the skeleton's hand length) --
#: Glove finger radii at (base joint, middle joint, distal joint, tip), mm.
FINGER_RADII_MM = {
    Finger.THUMB: (12.0, 10.5, 9.5, 8.5),
    Finger.INDEX: (9.2, 8.6, 7.9, 7.1),
    Finger.MIDDLE: (9.4, 8.8, 8.1, 7.3),
    Finger.RING: (8.9, 8.3, 7.6, 6.9),
    Finger.LITTLE: (8.0, 7.4, 6.9, 6.3),
}
#: Metacarpal capsules of the palm: radius across (x, y) and half-thickness (z), mm.
PALM_RADIUS_MM = 13.0
PALM_HALF_THICKNESS_MM = 11.5
#: Heel of the palm (thenar + hypothenar region): ellipsoid radii (x, y, z), mm.
HEEL_RADII_MM = (36.0, 28.0, 15.5)
#: Cuff: elliptical cylinder radii (x, z), mm, and length proximal of the wrist, mm.
CUFF_RADII_MM = (33.0, 24.0)
CUFF_LENGTH_MM = 50.0
#: Smooth-minimum widths, mm: within the palm, and where fingers join it.
PALM_BLEND_MM = 10.0
FINGER_BLEND_MM = 5.0
#: Skinning-weight falloff, mm of surface distance, and the smallest weight kept.
WEIGHT_FALLOFF_MM = 1.3
#: The thumb metacarpal's influence spreads wider, over the thenar, so CMC motion
#: stretches the whole ball of the thumb instead of a narrow seam.
THENAR_FALLOFF_MM = 4.0
MIN_WEIGHT = 0.02
MAX_INFLUENCES = 4
#: Grid spacing ratios (x, y, z): fine across fingers (x), coarse along them (y).
_SPACING_RATIO = np.array([0.75, 1.35, 0.9])
#: Reference hand length, mm: wrist to middle fingertip of default_skeleton(1).
_REFERENCE_LENGTH_MM = 190.0


@dataclass(frozen=True)
class _Primitives:
    """Capsule-like pieces, mm, hand frame; ``owner`` is each piece's Part."""

    a: np.ndarray  # (P, 3) segment start
    b: np.ndarray  # (P, 3) segment end
    ra: np.ndarray  # (P,) radius at a
    rb: np.ndarray  # (P,) radius at b
    zscale: np.ndarray  # (P,) flattening of the cross-section along z (1 = round)
    owner: np.ndarray  # (P,) Part
    finger: np.ndarray  # (P,) Finger, or -1 for palm pieces


def _hand_scale(sk: Skeleton) -> float:
    tip = sk.rest_keypoints[Keypoint.MIDDLE_TIP]
    return float(np.linalg.norm(tip) / _REFERENCE_LENGTH_MM)


def _primitives(sk: Skeleton) -> _Primitives:
    kp = sk.rest_keypoints
    s = _hand_scale(sk)
    a, b, ra, rb, zs, owner, fing = [], [], [], [], [], [], []

    def add(p0, p1, r0, r1, z, part, finger):
        a.append(p0), b.append(p1), ra.append(r0), rb.append(r1), zs.append(z), owner.append(part)
        fing.append(finger)

    flat = PALM_HALF_THICKNESS_MM / PALM_RADIUS_MM
    base = np.array([0.0, 8.0 * s, 0.0])  # metacarpals start a little distal of the wrist
    for f in (Finger.INDEX, Finger.MIDDLE, Finger.RING, Finger.LITTLE):
        mcp = kp[finger_keypoints(f)[0]]
        start = base + 0.45 * np.array([mcp[0], 0.0, 0.0])
        add(start, mcp, PALM_RADIUS_MM * s, PALM_RADIUS_MM * s * 0.92, flat, Part.PALM, -1)
    for f in Finger:
        chain = finger_keypoints(f)
        radii = np.array(FINGER_RADII_MM[f]) * s
        for seg in range(3):
            p0, p1 = kp[chain[seg]].copy(), kp[chain[seg + 1]].copy()
            if seg == 2:  # end the surface at the tip keypoint, not a radius beyond it
                d = p1 - p0
                p1 = p1 - d / np.linalg.norm(d) * radii[3]
            add(p0, p1, radii[seg], radii[seg + 1], 1.0, finger_part(f, seg), int(f))
    return _Primitives(*(np.array(x, dtype=np.float64) for x in (a, b, ra, rb, zs)),
                       np.array(owner, dtype=np.int64), np.array(fing, dtype=np.int64))


def _round_cone(p: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float, zscale: float) -> np.ndarray:
    """Approximate signed distance of points ``p (M, 3)`` to a tapered capsule (linear radius)."""
    q = p - a
    if zscale != 1.0:
        q = q * np.array([1.0, 1.0, 1.0 / zscale])
        ab = (b - a) * np.array([1.0, 1.0, 1.0 / zscale])
    else:
        ab = b - a
    t = np.clip((q @ ab) / (ab @ ab), 0.0, 1.0)
    d = np.linalg.norm(q - t[:, None] * ab, axis=1) - (ra + (rb - ra) * t)
    return d * (zscale if zscale < 1.0 else 1.0)  # keep it a lower bound on the true distance


def _ellipsoid(p: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Approximate signed distance to an axis-aligned ellipsoid (first-order correction)."""
    q = (p - c) / r
    k0 = np.linalg.norm(q, axis=1)
    k1 = np.linalg.norm(q / r, axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _cuff(p: np.ndarray, s: float) -> np.ndarray:
    """Capped elliptical cylinder along y from the wrist to CUFF_LENGTH_MM proximal of it."""
    rx, rz = CUFF_RADII_MM[0] * s, CUFF_RADII_MM[1] * s
    half = 0.5 * CUFF_LENGTH_MM * s
    cy = -half + 4.0 * s  # overlap the palm a little so the blend has something to hold
    q = p - np.array([0.0, cy, 2.0 * s])
    radial = np.sqrt((q[:, 0] / rx) ** 2 + (q[:, 2] / rz) ** 2)
    dr = (radial - 1.0) * min(rx, rz)
    dy = np.abs(q[:, 1]) - half - 2.0 * s
    # Rounded rim (2 mm) so marching cubes does not alias the cap's edge.
    rim = 3.0 * s
    outside = np.linalg.norm(np.maximum(np.stack([dr + rim, dy + rim], 1), 0.0), axis=1)
    return outside + np.minimum(np.maximum(dr + rim, dy + rim), 0.0) - rim


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of width k (mm)."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def _part_distances(p: np.ndarray, sk: Skeleton, *, for_weights: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance of points ``p (M, 3)`` to the surface (M,) and to each part's pieces (M, 16).

    for_weights: the part distances used for skinning (thenar counted with the
    palm); the surface distance is then not meaningful.
    """
    prim = _primitives(sk)
    s = _hand_scale(sk)
    kp = sk.rest_keypoints
    part_d = np.full((p.shape[0], N_PARTS), np.inf)
    # Palm: metacarpals, heel and cuff, smoothly merged.
    palm = _cuff(p, s)
    for i in np.flatnonzero(prim.owner == Part.PALM):
        palm = _smin(palm, _round_cone(p, prim.a[i], prim.b[i], prim.ra[i], prim.rb[i], prim.zscale[i]),
                     PALM_BLEND_MM * s)
    heel_c = np.array([0.5 * (kp[Keypoint.THUMB_CMC, 0] + kp[Keypoint.LITTLE_MCP, 0]) * 0.6,
                       0.3 * kp[Keypoint.MIDDLE_MCP, 1], 3.5 * s])
    palm = _smin(palm, _ellipsoid(p, heel_c, np.array(HEEL_RADII_MM) * s), PALM_BLEND_MM * s)
    part_d[:, Part.PALM] = palm
    # Thenar bulge along the thumb metacarpal, on the palmar side: moves with the thumb.
    cmc, mcp = kp[Keypoint.THUMB_CMC], kp[Keypoint.THUMB_MCP]
    thenar = _round_cone(p, cmc + np.array([0, 0, 3.0 * s]), cmc + 0.7 * (mcp - cmc) + np.array([0, 0, 2.0 * s]),
                         15.0 * s, 12.0 * s, 1.0)
    part_d[:, Part.THUMB_METACARPAL] = thenar
    if for_weights:
        # The thenar's root stays with the palm (it is muscle on the fixed carpals);
        # only the distal metacarpal moves fully with the thumb.
        root = _round_cone(p, cmc + np.array([0, 0, 3.0 * s]), cmc + 0.4 * (mcp - cmc) + np.array([0, 0, 2.0 * s]),
                           15.0 * s, 13.5 * s, 1.0)
        part_d[:, Part.PALM] = _smin(palm, root, PALM_BLEND_MM * s)
        part_d[:, Part.THUMB_METACARPAL] = _round_cone(
            p, cmc + 0.15 * (mcp - cmc) + np.array([0, 0, 3.0 * s]), mcp, 15.0 * s, FINGER_RADII_MM[Finger.THUMB][1] * s, 1.0)
    for i in np.flatnonzero(prim.owner != Part.PALM):
        d = _round_cone(p, prim.a[i], prim.b[i], prim.ra[i], prim.rb[i], prim.zscale[i])
        part_d[:, prim.owner[i]] = np.minimum(part_d[:, prim.owner[i]], d)
    # The surface: palm smoothly joined with the thenar, then each finger (hard min across fingers).
    surf = _smin(palm, part_d[:, Part.THUMB_METACARPAL], PALM_BLEND_MM * s)
    fingers = np.full(p.shape[0], np.inf)
    for f in Finger:
        parts = [finger_part(f, seg) for seg in range(3)]
        if f == Finger.THUMB:
            parts = parts[1:]  # the metacarpal already joined the palm
        fd = part_d[:, parts].min(axis=1)
        fingers = np.minimum(fingers, _smin(surf, fd, FINGER_BLEND_MM * s))
    return fingers, part_d


def _sdf(p: np.ndarray, sk: Skeleton) -> np.ndarray:
    return _part_distances(p, sk)[0]


def _grid_bounds(sk: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    s = _hand_scale(sk)
    kp = sk.rest_keypoints
    margin = 18.0 * s
    lo = kp.min(0) - margin
    hi = kp.max(0) + margin
    lo[1] = min(lo[1], -(CUFF_LENGTH_MM + 8.0) * s)
    lo[2] = min(lo[2], -30.0 * s)
    hi[2] = max(hi[2], 30.0 * s)
    return lo, hi


def _extract(sk: Skeleton, h: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = _grid_bounds(sk)
    spacing = _SPACING_RATIO * h
    axes = [np.arange(lo[i], hi[i] + spacing[i], spacing[i]) for i in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    vol = _sdf(pts, sk).reshape(X.shape)
    # Pad with "outside" so the surface is closed even if it grazed the box.
    vol = np.pad(vol, 1, constant_values=float(np.abs(vol).max()))
    verts, faces, _, _ = marching_cubes(vol, level=0.0, spacing=tuple(spacing))
    verts = verts + (lo - spacing)
    # skimage orients faces by the gradient: outward for a "negative inside" field means flipping.
    return verts, faces[:, ::-1].copy()


def _project_to_surface(v: np.ndarray, sk: Skeleton, iterations: int = 3) -> np.ndarray:
    eps = 0.05
    for _ in range(iterations):
        d = _sdf(v, sk)
        g = np.stack([(_sdf(v + e, sk) - _sdf(v - e, sk)) / (2 * eps) for e in np.eye(3) * eps], 1)
        v = v - (d / np.maximum((g * g).sum(1), 1e-6))[:, None] * g
    return v


def _clean(verts: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(verts, faces, process=True, validate=True)
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:  # keep the hand, drop any speck marching cubes left behind
        mesh = max(parts, key=lambda m: len(m.faces))
    return mesh


def skinning_weights(vertices: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Weights ``(V, 16)`` float32 (rows sum to 1) for rest vertices ``(V, 3)`` mm, hand frame."""
    _, part_d = _part_distances(np.asarray(vertices, dtype=np.float64), skeleton, for_weights=True)
    s = _hand_scale(skeleton)
    nearest = np.argmin(part_d, axis=1)
    allowed = np.zeros((N_PARTS, N_PARTS), dtype=bool)
    for p in range(N_PARTS):
        allowed[p, p] = allowed[p, PART_PARENT[p]] = allowed[PART_PARENT[p], p] = True
    d_min = part_d[np.arange(len(nearest)), nearest][:, None]
    falloff = np.full(N_PARTS, WEIGHT_FALLOFF_MM * s)
    falloff[Part.THUMB_METACARPAL] = THENAR_FALLOFF_MM * s
    w = np.exp(-(part_d - d_min) / falloff) * allowed[nearest]
    w /= w.sum(1, keepdims=True)
    # Keep the strongest few influences, drop the faint ones, renormalize.
    order = np.argsort(-w, axis=1, kind="stable")
    keep = np.zeros_like(w, dtype=bool)
    np.put_along_axis(keep, order[:, :MAX_INFLUENCES], True, axis=1)
    w = np.where(keep & (w >= MIN_WEIGHT), w, 0.0)
    return (w / w.sum(1, keepdims=True)).astype(np.float32)


def _faces_for(sk: Skeleton, h: float) -> trimesh.Trimesh:
    v, f = _extract(sk, h)
    return _clean(v, f)


def build_hand_mesh(skeleton: Skeleton, *, target_faces: int = 4000) -> HandMesh:
    """The glove's closed, manifold, skinned mesh for ``skeleton`` (rest pose, mm, hand frame).

    target_faces: wanted triangle count (1,000..20,000); the grid spacing is
    chosen so that marching cubes lands near it (within ~15%).
    """
    if not (1000 <= int(target_faces) <= 20000):
        raise ValueError(f"target_faces must be in 1000..20000, got {target_faces!r}")
    s = _hand_scale(skeleton)
    h = 3.4 * s * np.sqrt(4000.0 / target_faces)
    mesh = _faces_for(skeleton, h)
    for _ in range(2):  # faces scale like 1/h^2: two secant steps are plenty
        ratio = len(mesh.faces) / target_faces
        if abs(ratio - 1.0) < 0.08:
            break
        h *= np.sqrt(ratio)
        mesh = _faces_for(skeleton, h)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    # Alternate Taubin smoothing (removes marching-cubes terracing) with projection
    # back onto the implicit surface (keeps the shape and the size).
    for _ in range(2):
        tm = trimesh.Trimesh(v, f, process=False)
        trimesh.smoothing.filter_taubin(tm, lamb=0.5, nu=0.53, iterations=6)
        v = _project_to_surface(np.asarray(tm.vertices, dtype=np.float64), skeleton)
    tm = trimesh.Trimesh(v, f, process=False)
    if not tm.is_watertight or not tm.is_winding_consistent:
        raise RuntimeError("hand mesh is not watertight after extraction (a bug in the shape constants)")
    if tm.volume < 0:
        tm.invert()
    weights = skinning_weights(tm.vertices, skeleton)
    return HandMesh(
        rest_vertices=np.asarray(tm.vertices, dtype=np.float32),
        faces=np.asarray(tm.faces, dtype=np.int32),
        weights=weights,
        vertex_normals=np.asarray(tm.vertex_normals, dtype=np.float32),
    )


# ---------------------------------------------------------------------------
# Preview
# ---------------------------------------------------------------------------


def example_poses() -> dict[str, np.ndarray]:
    """A few named (26,) poses (global part identity) for previews and tests."""
    deg = np.deg2rad

    def pose(**angles: tuple[float, float, float, float]) -> np.ndarray:
        q = np.zeros(N_DOF)
        for name, vals in angles.items():
            f = Finger[name.upper()]
            for dof, a in zip(FingerDof, vals, strict=True):
                q[dof_index(f, dof)] = deg(a)
        return q

    fist = dict(index=(85, 0, 95, 60), middle=(85, 0, 95, 60), ring=(85, 0, 95, 60), little=(85, 0, 95, 60))
    return {
        "rest": pose(),
        "spread": pose(thumb=(-10, 0, 0, 0), index=(0, 15, 0, 0), ring=(0, -12, 0, 0), little=(0, -20, 0, 0)),
        "asl_a": pose(thumb=(35, 15, 0, 5), **fist),
        "asl_s": pose(thumb=(40, 35, 40, 60), **fist),
        "point": pose(thumb=(40, 40, 30, 30), middle=(85, 0, 95, 60), ring=(85, 0, 95, 60),
                      little=(85, 0, 95, 60)),
    }


def save_mesh_preview(mesh: HandMesh, skeleton: Skeleton, path_png: str | Path,
                      poses: dict[str, np.ndarray] | None = None) -> Path:
    """Draw the mesh in each pose (26-vectors; only fingers used) from the front (palm) and the side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    poses = example_poses() if poses is None else poses
    names = list(poses)
    q = np.stack([poses[n] for n in names]).astype(np.float64)
    q[:, :6] = 0.0
    verts = skin(mesh.rest_vertices, mesh.weights, bone_transforms(q, skeleton))
    dominant = np.argmax(mesh.weights, axis=1)
    palette = plt.get_cmap("tab20")(np.arange(N_PARTS) % 20)[:, :3]
    light = np.array([0.3, -0.4, 0.87])
    views = [("palm (front)", 90, -90), ("side", 0, 0), ("oblique", 30, -50)]
    fig = plt.figure(figsize=(3.0 * len(names), 3.0 * len(views)))
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.93, wspace=0, hspace=0.05)
    for r, (vname, elev, azim) in enumerate(views):
        for c, name in enumerate(names):
            ax = fig.add_subplot(len(views), len(names), r * len(names) + c + 1, projection="3d")
            v = verts[c].astype(np.float64)
            tri = v[mesh.faces]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
            shade = 0.35 + 0.65 * np.abs(n @ light)
            col = np.clip(palette[dominant[mesh.faces[:, 0]]] * shade[:, None], 0.0, 1.0)
            ax.add_collection3d(Poly3DCollection(tri, facecolors=col, edgecolors="none"))
            ctr = 0.5 * (v.min(0) + v.max(0))
            half = 0.5 * (v.max(0) - v.min(0)).max()
            ax.set_xlim(ctr[0] - half, ctr[0] + half)
            ax.set_ylim(ctr[1] - half, ctr[1] + half)
            ax.set_zlim(ctr[2] - half, ctr[2] + half)
            ax.set_box_aspect((1, 1, 1), zoom=1.35)
            ax.view_init(elev=elev, azim=azim)
            ax.set_axis_off()
            ax.set_title(f"{name} / {vname}", fontsize=8)
    fig.suptitle(f"hand mesh: {len(mesh.faces)} faces, {len(mesh.rest_vertices)} vertices")
    path = Path(path_png)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path("hand_mesh_preview.png")
    sk = default_skeleton()
    mesh = build_hand_mesh(sk)
    save_mesh_preview(mesh, sk, out)
    print(f"{len(mesh.faces)} faces, {len(mesh.rest_vertices)} vertices -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
