"""Pictures for people: the glove's reference sheet, contact sheets of poses.

Meshes are drawn with matplotlib as 2-D polygons in painter's order under an
orthographic view, lit by a simple headlight so that shape reads at a glance.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from colorglove.runtime.glove import PALETTE_RGB, Glove, GloveColor  # noqa: E402


def rotation_to_view(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose rows are screen right, screen up and towards-viewer axes.

    forward: direction the viewer looks along (from the viewer into the scene).
    """
    f = np.asarray(forward, float) / np.linalg.norm(forward)
    u = np.asarray(up, float) - np.dot(up, f) * f
    u /= np.linalg.norm(u)
    r = np.cross(f, u)
    return np.stack([r, u, -f])


# Views of a right hand in its own frame (+x thumb side, +y fingers, +z palm normal).
VIEWS = {
    "palm": rotation_to_view(forward=(0, 0, -1), up=(0, 1, 0)),
    "back": rotation_to_view(forward=(0, 0, 1), up=(0, 1, 0)),
    "thumb side": rotation_to_view(forward=(-1, 0, 0), up=(0, 1, 0)),
    "little-finger side": rotation_to_view(forward=(1, 0, 0), up=(0, 1, 0)),
}


def draw_mesh(ax, vertices: np.ndarray, faces: np.ndarray, face_rgb: np.ndarray, view: np.ndarray) -> None:
    """Draw a mesh on a 2-D axes: vertices (V,3), faces (F,3), face_rgb (F,3) in 0..1, view (3,3)."""
    v = vertices @ view.T
    tri = v[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
    facing = normals[:, 2] > 0  # back-face culling: the viewer looks along -z of view space
    shade = 0.35 + 0.65 * np.clip(normals[:, 2], 0, 1)
    order = np.argsort(tri[:, :, 2].mean(axis=1))
    order = order[facing[order]]
    colors = np.clip(face_rgb[order] * shade[order, None], 0, 1)
    ax.add_collection(PolyCollection(tri[order][:, :, :2], facecolors=colors, edgecolors=colors, linewidths=0.2))
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    pad = 0.05 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.axis("off")


def _patch_labels(ax, glove: Glove, view: np.ndarray) -> None:
    """Write each patch's number at its visible centre."""
    v = glove.rest_vertices @ view.T
    tri = v[glove.faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    for p in range(glove.n_patches):
        sel = (glove.face_patch == p) & (normals[:, 2] > 0)
        if sel.sum() < 15:
            continue
        c = tri[sel].mean(axis=(0, 1))
        ax.text(c[0], c[1], str(p + 1), ha="center", va="center", fontsize=7, color="black",
                bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.7))


def glove_sheet(glove: Glove, path: Path | str) -> Path:
    """The reference sheet: palm, back and both sides at rest, patch numbers, colour legend."""
    face_rgb = glove.palette_rgb[glove.face_color].astype(float) / 255.0
    fig, axes = plt.subplots(1, 5, figsize=(17, 6), gridspec_kw={"width_ratios": [1, 1, 0.6, 0.6, 0.7]})
    for ax, (name, view) in zip(axes[:4], VIEWS.items(), strict=True):
        draw_mesh(ax, glove.rest_vertices, glove.faces, face_rgb, view)
        _patch_labels(ax, glove, view)
        ax.set_title(name)
    leg = axes[4]
    leg.axis("off")
    leg.set_xlim(0, 1)
    leg.set_ylim(0, 1)
    n = len(glove.palette_rgb) - 1
    for i in range(1, n + 1):
        y = 1 - i / (n + 1)
        patches = [str(p + 1) for p in np.flatnonzero(glove.patch_color == i)]
        leg.add_patch(plt.Rectangle((0.02, y - 0.03), 0.18, 0.06, color=PALETTE_RGB[i] / 255.0))
        rgb = ",".join(str(int(c)) for c in glove.palette_rgb[i])
        leg.text(0.25, y, f"{GloveColor(i).name.lower()}  sRGB({rgb})\npatches {' & '.join(patches)}",
                 va="center", fontsize=9)
    leg.set_title("colours")
    fig.suptitle("colorglove reference sheet: right hand, rest pose (numbers are patches)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def dispersion_plot(dispersion_mm: np.ndarray, path: Path | str) -> Path:
    """Dispersion (covering radius, mm) after each farthest-point selection step, log-log."""
    fig, ax = plt.subplots(figsize=(6, 4))
    k = np.arange(1, len(dispersion_mm) + 1)
    ax.loglog(k, dispersion_mm)
    ax.set_xlabel("finger configurations selected")
    ax.set_ylabel("dispersion (mm, RMS vertex distance)")
    ax.set_title("low-dispersion selection of finger configurations")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def pose_contact_sheet(glove: Glove, finger_configs: np.ndarray, path: Path | str, *, columns: int = 8,
                       titles: list[str] | None = None) -> Path:
    """Meshes of finger configurations (N, 20) seen from a three-quarter palm view, in a grid."""
    from colorglove.runtime.hand import bone_transforms, skin

    n = len(finger_configs)
    rows = int(np.ceil(n / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(1.8 * columns, 2.2 * rows))
    axes = np.atleast_1d(axes).ravel()
    view = rotation_to_view(forward=(0.35, -0.25, -1.0), up=(0, 1, 0))
    face_rgb = glove.palette_rgb[glove.face_color].astype(float) / 255.0
    q = np.zeros((n, 26))
    q[:, 6:] = finger_configs
    verts = skin(glove.rest_vertices, glove.weights, bone_transforms(q, glove.skeleton))
    for i, ax in enumerate(axes):
        ax.axis("off")
        if i < n:
            draw_mesh(ax, verts[i], glove.faces, face_rgb, view)
            if titles is not None:
                ax.set_title(titles[i], fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)
