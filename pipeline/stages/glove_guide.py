"""`colorglove glove-guide`: a to-scale PDF for painting the glove on a plain white cotton glove.

Page 1 and 2: the palm and the back of the hand at 1:1 (orthographic views of the rest-pose
mesh of a hand of the given length, the shipped glove design realised on it), every patch
filled with its colour and outlined, numbered and named, the hand's outline in grey, and a
printed 100 mm scale bar to check that the printer did not scale the page.  Page 3: the ten
colours (names, sRGB, hex, which patches) and, per finger and side, where every patch
boundary lies along the finger, in mm from the fingertip and from the nearest knuckle crease.

A left glove is the mirror image (x negated): the left hand is tracked by mirroring the frame,
so its glove must be the right glove's mirror.

Conventions: the hand frame (``colorglove.runtime.hand``), mm; page coordinates are mm from the
page's bottom-left corner.  The creases are taken at the skeleton's joint centres (DIP, PIP,
MCP / thumb IP, MCP), projected on the finger's axis: on a real finger the palm-side creases lie
within a few mm of those.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from colorglove.runtime.errors import InputError
from colorglove.runtime.glove import GloveColor
from colorglove.runtime.glove_design import design_id, load_design

log = logging.getLogger("colorglove")

#: Paper sizes, mm (portrait width, height).
PAPERS = {"a4": (210.0, 297.0), "letter": (215.9, 279.4), "a3": (297.0, 420.0)}
#: Unprintable border a printer leaves, mm (the drawing stays inside it).
MARGIN_MM = 12.0
#: Width kept free on each side of the hand for an upright scale bar (``write_guide``), mm.
SIDE_BAR_MM = 12.0
#: Length of the printed scale bar, mm.
SCALE_BAR_MM = 100.0
#: Hand length of the design (hand.scale 1): wrist crease to middle fingertip, mm.
DESIGN_LENGTH_MM = 190.0
#: Mesh triangles of the guide's hand (the default preset's: the design's own layout at 190 mm).
GUIDE_MESH_FACES = 4000
#: Bin width along a finger when finding patch boundaries, mm; runs shorter than MIN_RUN_MM are merged.
AXIS_BIN_MM = 1.0
MIN_RUN_MM = 3.0
_FINGERS = ("thumb", "index", "middle", "ring", "little")


def _hand(size_mm: float):
    """(mesh, face_patch, patch_color, skeleton) of the design on a hand ``size_mm`` long."""
    from colorglove.pipeline.geometry.hand_mesh import build_hand_mesh
    from colorglove.pipeline.stages.design_glove import realize_design
    from colorglove.runtime.hand import default_skeleton

    scale = size_mm / DESIGN_LENGTH_MM
    skeleton = default_skeleton(scale)
    mesh = build_hand_mesh(skeleton, target_faces=GUIDE_MESH_FACES)
    face_patch, patch_color, _ = realize_design(load_design(), mesh.rest_vertices, mesh.faces, scale)
    return mesh, face_patch, patch_color, skeleton


def finger_boundaries(mesh, face_patch: np.ndarray, patch_color: np.ndarray, skeleton) -> dict:
    """Where the patches change along each finger, per side.

    Returns {finger name: {"length_mm": float, "creases_mm": {joint: mm from tip},
    "palm"/"back": [(from_mm, to_mm, patch, colour), ...] from the tip down}}.  Distances are
    along the finger's straight rest axis (base joint to tip), from the mesh's fingertip.
    """
    from colorglove.runtime.hand import Finger, Part, finger_keypoints, finger_part

    v = np.asarray(mesh.rest_vertices, dtype=np.float64)
    tri = v[mesh.faces]
    centroid = tri.mean(axis=1)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-12
    part = np.argmax(np.asarray(mesh.weights)[mesh.faces].sum(axis=1), axis=1)
    kp = skeleton.rest_keypoints
    out = {}
    for finger in Finger:
        chain = finger_keypoints(finger)
        base, tip = kp[chain[0]], kp[chain[3]]
        axis = (tip - base) / np.linalg.norm(tip - base)
        palmar = np.array([0.0, 0.0, 1.0]) - axis[2] * axis
        palmar /= np.linalg.norm(palmar)
        parts = [int(finger_part(finger, s)) for s in range(3)]
        if finger == Finger.THUMB:
            parts = [int(Part.THUMB_METACARPAL), int(Part.THUMB_PROXIMAL), int(Part.THUMB_DISTAL)]
        mine = np.isin(part, parts)
        along = (centroid - base) @ axis
        end = float(along[mine].max())
        from_tip = end - along
        joints = ("CMC", "MCP", "IP") if finger == Finger.THUMB else ("MCP", "PIP", "DIP")
        creases = {name: round(float(end - (kp[k] - base) @ axis), 1) for name, k in zip(joints, chain[:3],
                                                                                          strict=True)}
        rec = {"length_mm": round(end, 1), "creases_mm": creases}
        for side, sign in (("palm", 1.0), ("back", -1.0)):
            sel = mine & (sign * (normal @ palmar) > 0.5)
            bins = np.floor(from_tip[sel] / AXIS_BIN_MM).astype(int)
            labels = face_patch[sel]
            runs: list[list] = []
            for b in range(int(bins.max()) + 1 if len(bins) else 0):
                here = labels[bins == b]
                if not len(here):
                    continue
                p = int(np.bincount(here).argmax())
                if runs and runs[-1][2] == p:
                    runs[-1][1] = (b + 1) * AXIS_BIN_MM
                else:  # an empty bin before it (a coarse triangle) is split at its start
                    runs.append([runs[-1][1] if runs else b * AXIS_BIN_MM, (b + 1) * AXIS_BIN_MM, p])
            merged: list[list] = []
            for r in runs:  # a sliver shorter than MIN_RUN_MM is noise of the binning: give it to its neighbour
                if merged and (r[1] - r[0] < MIN_RUN_MM or merged[-1][2] == r[2]):
                    merged[-1][1] = r[1]
                else:
                    merged.append(r)
            rec[side] = [(round(a, 1), round(b, 1), p, int(patch_color[p])) for a, b, p in merged]
        out[_FINGERS[int(finger)]] = rec
    return out


def _nearest_crease(mm: float, creases: dict[str, float]) -> str:
    name, at = min(creases.items(), key=lambda kv: abs(kv[1] - mm))
    d = mm - at
    return f"{name} crease {'+' if d >= 0 else '-'}{abs(d):.0f}"


def _view(ax, mesh, face_patch, patch_color, palette, view: str, mirror: bool) -> None:
    """Draw one side at 1:1 on an axes whose data units are mm."""
    from matplotlib.collections import LineCollection, PolyCollection

    v = np.asarray(mesh.rest_vertices, dtype=np.float64).copy()
    # Page x: the palm seen from the palm side has the thumb (+x) on the right; the back, on the left.
    sx = 1.0 if view == "palm" else -1.0
    if mirror:
        sx = -sx
    depth = v[:, 2] if view == "palm" else -v[:, 2]
    xy = np.stack([sx * v[:, 0], v[:, 1]], axis=1)
    faces = np.asarray(mesh.faces)
    tri3 = v[faces]
    n = np.cross(tri3[:, 1] - tri3[:, 0], tri3[:, 2] - tri3[:, 0])
    facing = (n[:, 2] if view == "palm" else -n[:, 2]) > 0
    order = np.argsort(depth[faces].mean(axis=1))
    order = order[facing[order]]
    rgb = palette[patch_color[face_patch]] / 255.0
    ax.add_collection(PolyCollection(xy[faces[order]], facecolors=rgb[order], edgecolors=rgb[order],
                                     linewidths=0.15))
    # Patch outlines: edges between two visible triangles of different patches (the seams to paint along).
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(len(faces)), 3)
    key = np.sort(e, axis=1)
    idx = np.lexsort((key[:, 1], key[:, 0]))
    key, owner = key[idx], owner[idx]
    pair = np.flatnonzero((key[1:] == key[:-1]).all(axis=1))
    a, b = owner[pair], owner[pair + 1]
    seam = (face_patch[a] != face_patch[b]) & facing[a] & facing[b]
    rim = facing[a] != facing[b]
    for mask, color, width in ((seam, "black", 0.7), (rim, "0.45", 0.5)):
        segs = xy[key[pair[mask]]]
        ax.add_collection(LineCollection(segs, colors=color, linewidths=width))
    for p in range(len(patch_color)):
        sel = (face_patch == p) & facing
        if sel.sum() < 8:
            continue
        c = xy[faces[sel]].mean(axis=(0, 1))
        ax.text(c[0], c[1], f"{p + 1}\n{GloveColor(int(patch_color[p])).name.lower()}", ha="center",
                va="center", fontsize=5.5, color="black", linespacing=0.9,
                bbox=dict(boxstyle="round,pad=0.12", fc="white", ec="none", alpha=0.75))


def _scale_bar(ax, x0: float, y0: float, vertical: bool = False) -> None:
    """A SCALE_BAR_MM bar with 10 mm ticks, drawn in page mm from (x0, y0): along x, or up along y."""
    def line(a, b, lw, **kw):  # (along, across) pairs in the bar's own frame
        (a0, c0), (a1, c1) = a, b
        xs, ys = ([x0 + c0, x0 + c1], [y0 + a0, y0 + a1]) if vertical else ([x0 + a0, x0 + a1], [y0 + c0, y0 + c1])
        ax.plot(xs, ys, color="black", lw=lw, **kw)

    line((0, 0), (SCALE_BAR_MM, 0), 1.2, solid_capstyle="butt")
    for t in range(0, int(SCALE_BAR_MM) + 1, 10):
        line((t, 0), (t, 4.0 if t % 50 == 0 else 2.0), 0.6)
    note = f"this bar must measure {SCALE_BAR_MM:.0f} mm: print at 100 %, no 'fit to page'"
    if vertical:
        ax.text(x0 - 2.5, y0 + SCALE_BAR_MM / 2, note, ha="right", va="center", rotation=90, fontsize=7)
    else:
        ax.text(x0 + SCALE_BAR_MM / 2, y0 - 2.5, note, ha="center", va="top", fontsize=7)


def _page(paper: tuple[float, float]):
    import matplotlib.pyplot as plt

    w, h = paper
    fig = plt.figure(figsize=(w / 25.4, h / 25.4))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    ax.axis("off")
    return fig, ax


def write_guide(out: Path | str, *, size_mm: float = 190.0, hand: str = "right", paper: str = "a4") -> Path:
    """Write the painting guide PDF (three pages, see the module doc); returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    if hand not in ("right", "left"):
        raise InputError(f"--hand must be right or left, got {hand!r}")
    if paper not in PAPERS:
        raise InputError(f"--paper must be one of {', '.join(PAPERS)}, got {paper!r}")
    if not 120.0 <= size_mm <= 260.0:
        raise InputError(f"--size is the hand length, wrist crease to middle fingertip, 120..260 mm; got {size_mm}")
    design = load_design()
    palette = np.zeros((11, 3))
    for c in design["colors"]:
        palette[c["label"]] = c["srgb"]
    mesh, face_patch, patch_color, skeleton = _hand(size_mm)
    w, h = PAPERS[paper]
    v = np.asarray(mesh.rest_vertices)
    extent = v[:, :2].max(axis=0) - v[:, :2].min(axis=0)
    # The scale bar goes below the hand (title and bar: 30 mm), or, where the hand is too long for
    # that (a 190 mm hand on US letter), upright beside it (title: 16 mm; the bar and its note take
    # SIDE_BAR_MM of the width on each side, so the hand stays centred).
    room = np.array([w, h]) - 2 * MARGIN_MM
    bar_below = bool(np.all(extent <= room - (0.0, 30.0)))
    if not bar_below and np.any(extent > room - (2 * SIDE_BAR_MM, 16.0)):
        raise InputError(f"a {size_mm:.0f} mm hand ({extent[0]:.0f} x {extent[1]:.0f} mm with the cuff) does not "
                         f"fit on {paper} at 1:1; use --paper a3")
    gid = design_id(design)
    out = Path(out)
    tmp = out.with_name(out.name + ".partial")
    mirror = hand == "left"
    with PdfPages(tmp) as pdf:
        for view in ("palm", "back"):
            fig, ax = _page((w, h))
            # place the hand: its bounding box centred horizontally, above the scale bar
            sx = (1.0 if view == "palm" else -1.0) * (-1.0 if mirror else 1.0)
            xs = sx * v[:, 0]
            ox = w / 2 - (xs.max() + xs.min()) / 2
            oy = (MARGIN_MM + 22.0 if bar_below else MARGIN_MM) - v[:, 1].min()
            sub = fig.add_axes((0, 0, 1, 1))
            sub.set_xlim(-ox, w - ox)
            sub.set_ylim(-oy, h - oy)
            sub.set_aspect("equal")
            sub.axis("off")
            _view(sub, mesh, face_patch, patch_color, palette, view, mirror)
            ax.text(MARGIN_MM, h - MARGIN_MM, f"colorglove painting guide: {hand} hand, "
                    f"{'palm' if view == 'palm' else 'back of the hand'} side, 1:1", fontsize=11, va="top",
                    fontweight="bold")
            ax.text(MARGIN_MM, h - MARGIN_MM - 6, f"{gid}; hand length {size_mm:.0f} mm (wrist crease to middle "
                    "fingertip).\nLay the glove on the print, trace the black seams onto it, paint each patch in "
                    "its colour (names and sRGB values on page 3).", fontsize=6.5, va="top")
            if bar_below:
                _scale_bar(ax, (w - SCALE_BAR_MM) / 2, MARGIN_MM + 8.0)
            else:
                _scale_bar(ax, MARGIN_MM + SIDE_BAR_MM - 4.0, MARGIN_MM, vertical=True)
            pdf.savefig(fig)
            plt.close(fig)
        _legend_page(pdf, (w, h), design, patch_color, finger_boundaries(mesh, face_patch, patch_color, skeleton),
                     size_mm, hand, gid)
    tmp.replace(out)
    return out


def _legend_page(pdf, paper, design, patch_color, fingers, size_mm, hand, gid) -> None:
    import matplotlib.pyplot as plt

    w, h = paper
    fig, ax = _page(paper)
    y = h - MARGIN_MM
    ax.text(MARGIN_MM, y, f"colorglove painting guide: colours and finger seams ({hand} hand, {size_mm:.0f} mm)",
            fontsize=11, va="top", fontweight="bold")
    y -= 9
    ax.text(MARGIN_MM, y, f"{gid}. Materials: a plain white cotton glove, fabric paint in the ten colours "
            "below (match the swatches by eye;\nexact values matter less than keeping the ten apart), a "
            "fine brush. Paint the cuff too. Then `colorglove calibrate-colors`.", fontsize=7, va="top")
    y -= 12
    for c in design["colors"]:
        rgb = np.array(c["srgb"]) / 255.0
        ax.add_patch(plt.Rectangle((MARGIN_MM, y - 5), 12, 5, color=rgb))
        patches = " & ".join(str(p + 1) for p in np.flatnonzero(patch_color == c["label"]))
        hexv = "#" + "".join(f"{int(x):02X}" for x in c["srgb"])
        ax.text(MARGIN_MM + 15, y - 2.5, f"{c['label']:2d}  {c['name']:8s} sRGB {tuple(c['srgb'])}  {hexv}   "
                f"patches {patches}", fontsize=7.5, va="center", family="monospace")
        y -= 6.5
    y -= 4
    ax.text(MARGIN_MM, y, "Seams along each finger: mm from the fingertip (and from the nearest crease, + "
            "towards the palm); from the tip downwards.", fontsize=7.2, va="top", fontweight="bold")  # fits A4 and letter
    y -= 4.5
    ax.text(MARGIN_MM, y, "Measured along the middle of each side of the straight finger; the patch numbers "
            "and colours are those of pages 1 and 2.", fontsize=6.5, va="top")
    y -= 5
    for name, rec in fingers.items():
        creases = ", ".join(f"{k} {v:.0f}" for k, v in rec["creases_mm"].items())
        ax.text(MARGIN_MM, y, f"{name}: {rec['length_mm']:.0f} mm from tip to base joint; creases at {creases} mm "
                "from the tip", fontsize=7, va="top", fontweight="bold")
        y -= 4.2
        for side in ("palm", "back"):
            parts = []
            for i, (a, b, p, col) in enumerate(rec[side]):
                seam = "" if i == len(rec[side]) - 1 else \
                    f" | seam at {b:.0f} mm ({_nearest_crease(b, rec['creases_mm'])})"
                parts.append(f"{a:.0f}-{b:.0f}: {p + 1} {GloveColor(col).name.lower()}{seam}")
            text = f"  {side:4s} side: " + "; ".join(parts)
            ax.text(MARGIN_MM, y, text, fontsize=6, va="top", family="monospace", wrap=True)
            y -= 3.8 * (1 + len(text) // 150)
        y -= 1.5
    pdf.savefig(fig)
    plt.close(fig)
