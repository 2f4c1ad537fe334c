"""Overlays for people: the tracked skeleton and glove outline over the frame, tiny images inset."""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

from colorglove.runtime.glove import PALETTE_RGB

_PALETTE_BGR = PALETTE_RGB[:, ::-1].copy()

# MediaPipe Hands' default drawing style (mediapipe.python.solutions.drawing_styles), BGR: the palm's
# connections grey and its landmarks red, each finger its own colour, landmarks white-ringed dots.
MP_RED = (48, 48, 255)
MP_GREEN = (48, 255, 48)
MP_BLUE = (192, 101, 21)
MP_YELLOW = (0, 204, 255)
MP_GRAY = (128, 128, 128)
MP_PURPLE = (128, 64, 128)
MP_PEACH = (180, 229, 255)
MP_WHITE = (224, 224, 224)
#: BGR colour of each finger, thumb .. little (MediaPipe: peach, purple, yellow, green, blue).
FINGER_BGR = (MP_PEACH, MP_PURPLE, MP_YELLOW, MP_GREEN, MP_BLUE)
#: MediaPipe's HAND_PALM_CONNECTIONS (keypoint index pairs, MediaPipe order).
PALM_CONNECTIONS = ((0, 1), (0, 5), (9, 13), (13, 17), (5, 9), (0, 17))
#: Each finger's three connections, base to tip, thumb .. little.
FINGER_CONNECTIONS = tuple(tuple((b + i, b + i + 1) for i in range(3)) for b in (1, 5, 9, 13, 17))
#: Every connection with its BGR colour and line thickness (px), drawn in this order.
STYLED_CONNECTIONS = tuple((a, b, MP_GRAY, 3) for a, b in PALM_CONNECTIONS) + tuple(
    (a, b, FINGER_BGR[f], 2) for f, conns in enumerate(FINGER_CONNECTIONS) for a, b in conns
)
#: BGR colour of each of the 21 keypoints (the palm's six red, the rest their finger's).
KEYPOINT_BGR = tuple(MP_RED if k in (0, 1, 5, 9, 13, 17) else FINGER_BGR[(k - 1) // 4] for k in range(21))


def tiny_to_bgr(tiny: np.ndarray, scale: int = 3) -> np.ndarray:
    """(40, 40) labels -> (40*scale, 40*scale, 3) BGR picture (background dark grey)."""
    img = _PALETTE_BGR[tiny].copy()
    img[tiny == 0] = (40, 40, 40)
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def draw_result(frame: np.ndarray, result, glove=None, matched_tiny: np.ndarray | None = None,
                camera=None) -> np.ndarray:
    """A copy of ``frame`` with the result drawn on it: skeleton, the glove model's outline (with
    ``glove`` and ``camera``), the crop, and the query and matched tiny images inset."""
    out = frame.copy()
    h, w = out.shape[:2]
    if not result.found:
        cv2.putText(out, "no hand", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (0, 0, 255), 2, cv2.LINE_AA)
        return out
    if glove is not None and camera is not None and result.pose is not None:
        outline = model_outline(camera.project(glove.skin(result.pose).astype(np.float64)))
        cv2.polylines(out, [np.round(outline).astype(np.int32)], True, (255, 255, 0), 1, cv2.LINE_AA)
    draw_skeleton(out, result.keypoints_px)
    c = result.crop
    if c is not None:
        x0, y0 = int(c.cx - c.half_size), int(c.cy - c.half_size)
        x1, y1 = int(c.cx + c.half_size), int(c.cy + c.half_size)
        cv2.rectangle(out, (x0, y0), (x1, y1), (200, 200, 200), 1)
    insets = [tiny_to_bgr(result.tiny)] if result.tiny is not None else []
    if matched_tiny is not None:
        insets.append(tiny_to_bgr(matched_tiny))
    x = w - 4
    for img in insets:
        ih, iw = img.shape[:2]
        x -= iw
        if x >= 0 and ih + 4 <= h:
            out[4 : 4 + ih, x : x + iw] = img
        x -= 4
    ms = result.timings_ms.get("total", float("nan"))
    cv2.putText(out, f"{ms:.0f} ms", (10, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def model_outline(vertices_px: np.ndarray) -> np.ndarray:
    """(M, 2) convex outline of projected mesh vertices (a cheap silhouette for the overlay)."""
    pts = np.asarray(vertices_px, dtype=np.float32)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 3:
        return pts
    return cv2.convexHull(pts).reshape(-1, 2)


#: The skeleton as polylines, one per colour (palm: 1-0-5-9-13-17-0 covers the six palm connections
#: once each; each finger base to tip), with its BGR colour and line width (px): one OpenCV call per
#: colour instead of one per bone, the same segments as ``STYLED_CONNECTIONS``.
_SKELETON_POLYLINES = (((1, 0, 5, 9, 13, 17, 0), MP_GRAY, 3),) + tuple(
    (tuple(range(b, b + 4)), FINGER_BGR[f], 2) for f, b in enumerate((1, 5, 9, 13, 17)))
#: Keypoint indices of each dot colour (the palm's six red, then each finger's three), with the colour.
_DOT_GROUPS = tuple((tuple(k for k in range(21) if KEYPOINT_BGR[k] == c), c) for c in dict.fromkeys(KEYPOINT_BGR))
#: One gather of the keypoints puts every polyline's and dot group's points one after the other, so
#: each call gets a slice (a view) instead of a fancy-indexed copy: (order, line slices, dot slices).
_ORDER = np.array([k for index, _, _ in _SKELETON_POLYLINES for k in index] + [k for index, _ in _DOT_GROUPS for k in index])


def _slices(lengths, start=0):
    out = []
    for n in lengths:
        out.append(slice(start, start + n))
        start += n
    return tuple(out)


_LINE_SLICES = _slices(len(index) for index, _, _ in _SKELETON_POLYLINES)
_DOT_SLICES = _slices((len(index) for index, _ in _DOT_GROUPS), start=_LINE_SLICES[-1].stop)


#: The keypoints' dot radius (px) on a frame; the white rings are 1 px wider.
DOT_RADIUS = 4


def draw_skeleton(image: np.ndarray, keypoints_px: np.ndarray, *, radius: int = DOT_RADIUS, scale: float = 1.0,
                  ringed: bool = True, antialiased: bool = True) -> np.ndarray:
    """Draw the 21 keypoints (21, 2) (OpenCV pixels of ``image``) in place as MediaPipe Hands draws them:
    grey palm, one colour per finger (``FINGER_BGR``), dots of ``radius`` px ringed in white (unless
    not ``ringed``).  ``scale`` multiplies the line widths (small insets use < 1).  Keypoints that
    are not finite are skipped with their connections.  ``antialiased``: smooth edges at 1/16 px
    (``track --overlay``); False draws as MediaPipe's ``drawing_utils`` does (OpenCV's default 8-connected
    lines and discs at whole pixels), 3-5 times cheaper, which the live window uses.  ``image``:
    (H, W, 3) BGR or (H, W, 4) BGRA / BGRX uint8 (the colours' fourth channel is 0).  Returns ``image``."""
    kp = np.asarray(keypoints_px, dtype=np.float64)
    if kp.shape != (21, 2):
        return _draw_skeleton_partial(image, kp, radius=radius, scale=scale, ringed=ringed, antialiased=antialiased)
    if not antialiased and image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] in (3, 4):
        widths = _SEG_WIDTHS.get(scale)
        if widths is None:
            widths = _SEG_WIDTHS[scale] = _SEG_WIDTH * scale
        # One compiled call (a picture's few NumPy calls cost more than its painting); it checks that
        # every keypoint is finite first, and paints nothing if not.
        if _paint_skeleton(image, kp, _SEG_A, _SEG_B, _SEG_COLOR, widths, _DOT_COLOR, float(radius),
                           float(radius + 1) if ringed else 0.0, _WHITE):
            return image
        return _draw_skeleton_partial(image, kp, radius=radius, scale=scale, ringed=ringed, antialiased=antialiased)
    if not np.isfinite(kp).all():
        return _draw_skeleton_partial(image, kp, radius=radius, scale=scale, ringed=ringed, antialiased=antialiased)
    # Antialiased: integer pixels with 4 bits of sub-pixel precision (shift=4), smoother lines at the
    # same cost.  One polylines call per colour (13 calls instead of 63): a one-point closed polyline
    # is a disc of half the thickness, pixel for pixel cv2.circle's.
    shift, line = (4, cv2.LINE_AA) if antialiased else (0, cv2.LINE_8)
    fixed = np.rint(kp[_ORDER] * (1 << shift)).astype(np.int32)
    for part, (_, color, width) in zip(_LINE_SLICES, _SKELETON_POLYLINES, strict=True):
        cv2.polylines(image, [fixed[part]], False, color, max(1, round(width * scale)), line, shift)
    dots = fixed[_DOT_SLICES[0].start:, None, :]
    start = _DOT_SLICES[0].start
    if ringed:
        cv2.polylines(image, dots, True, MP_WHITE, 2 * (radius + 1), line, shift)
    for part, (_, color) in zip(_DOT_SLICES, _DOT_GROUPS, strict=True):
        cv2.polylines(image, dots[part.start - start:part.stop - start], True, color, 2 * radius, line, shift)
    return image


#: ``STYLED_CONNECTIONS`` as arrays for ``_paint_skeleton``: each bone's ends, BGR colour and width (px).
_SEG_A = np.array([a for a, _, _, _ in STYLED_CONNECTIONS], np.int64)
_SEG_B = np.array([b for _, b, _, _ in STYLED_CONNECTIONS], np.int64)
_SEG_COLOR = np.array([c for _, _, c, _ in STYLED_CONNECTIONS], np.uint8)
_SEG_WIDTH = np.array([w for _, _, _, w in STYLED_CONNECTIONS], np.float64)
_DOT_COLOR = np.array(KEYPOINT_BGR, np.uint8)
_WHITE = np.array(MP_WHITE, np.uint8)
#: ``_SEG_WIDTH`` times each scale asked for, made once.
_SEG_WIDTHS: dict[float, np.ndarray] = {}


@numba.njit(cache=True, nogil=True)
def _paint_capsule(img, xa, ya, xb, yb, r, color):
    """Set the pixels whose centres lie within ``r`` px of the segment (xa, ya)-(xb, yb) to ``color``
    (3 channels; a fourth is left as it is): a line with round ends, or a disc when the ends meet.
    Row by row: the shape is convex, so each row holds one run of pixels, the hull of the two end
    discs' and the band's runs, each found in closed form (no per-pixel distance)."""
    h, w = img.shape[0], img.shape[1]
    y0 = max(int(np.ceil(min(ya, yb) - r)), 0)
    y1 = min(int(np.floor(max(ya, yb) + r)), h - 1)
    dx, dy = xb - xa, yb - ya
    length2 = dx * dx + dy * dy
    rl = r * np.sqrt(length2)
    for y in range(y0, y1 + 1):
        lo, hi = np.inf, -np.inf
        for cx, cy in ((xa, ya), (xb, yb)):  # the end discs
            d2 = r * r - (y - cy) * (y - cy)
            if d2 >= 0.0:
                half = np.sqrt(d2)
                lo, hi = min(lo, cx - half), max(hi, cx + half)
        if length2 > 0.0:  # the band: |cross| <= r * length and 0 <= dot <= length^2
            oy = y - ya
            blo, bhi = -np.inf, np.inf
            if dy != 0.0:
                u, v = xa + (oy * dx - rl) / dy, xa + (oy * dx + rl) / dy
                blo, bhi = max(blo, min(u, v)), min(bhi, max(u, v))
            elif abs(oy * dx) > rl:
                blo, bhi = np.inf, -np.inf
            if dx != 0.0:
                u, v = xa - oy * dy / dx, xa + (length2 - oy * dy) / dx
                blo, bhi = max(blo, min(u, v)), min(bhi, max(u, v))
            elif not 0.0 <= oy * dy <= length2:
                blo, bhi = np.inf, -np.inf
            if blo <= bhi:
                lo, hi = min(lo, blo), max(hi, bhi)
        if lo > hi:
            continue
        x0, x1 = max(int(np.ceil(lo)), 0), min(int(np.floor(hi)), w - 1)
        for x in range(x0, x1 + 1):
            img[y, x, 0] = color[0]
            img[y, x, 1] = color[1]
            img[y, x, 2] = color[2]


@numba.njit(cache=True, nogil=True)
def _paint_skeleton(img, kp, seg_a, seg_b, seg_color, seg_width, dot_color, radius, ring, ring_color):
    """``draw_skeleton`` without antialiasing, in one compiled call: every bone (``seg_*``: ends,
    colour, width px), then white rings of ``ring`` px (0: none), then dots of ``radius`` px in
    ``dot_color`` (21, 3), all at whole pixels (keypoints rounded), as MediaPipe's drawing_utils
    draws with OpenCV's default 8-connected lines (a pixel is painted when its centre is within half
    the width, or the radius, plus half a pixel: about the pixels the shape covers half of).  On a live window a picture's ~60 OpenCV calls
    cost ~5-10 us each, as every cache is cold when a picture is drawn; this one call costs
    ~0.03 ms (docs/live.md).  ``kp`` (21, 2) finite pixels; far-off points are clipped.  Returns False
    (nothing painted) when a keypoint is not finite."""
    for k in range(kp.shape[0]):
        if not (np.isfinite(kp[k, 0]) and np.isfinite(kp[k, 1])):
            return False
    h, w = img.shape[0], img.shape[1]
    pts = np.empty((kp.shape[0], 2))
    for k in range(kp.shape[0]):  # whole pixels, kept within a frame's reach of the image
        pts[k, 0] = np.rint(min(max(kp[k, 0], -w), 2.0 * w))
        pts[k, 1] = np.rint(min(max(kp[k, 1], -h), 2.0 * h))
    for s in range(seg_a.shape[0]):
        a, b = seg_a[s], seg_b[s]
        _paint_capsule(img, pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1], max(seg_width[s], 1.0) / 2.0 + 0.5,
                       seg_color[s])
    if ring > 0.0:
        for k in range(pts.shape[0]):
            _paint_capsule(img, pts[k, 0], pts[k, 1], pts[k, 0], pts[k, 1], ring + 0.5, ring_color)
    for k in range(pts.shape[0]):
        _paint_capsule(img, pts[k, 0], pts[k, 1], pts[k, 0], pts[k, 1], radius + 0.5, dot_color[k])
    return True


@numba.njit(cache=True, nogil=True)
def _bgr_rows_to_bgrx(src, dst):
    """Each row of ``src`` (H, 3W) uint8, BGR pixels, into the same row of ``dst`` (H, >= 4W) uint8 as
    BGRX with X 255 (what ``cv2.cvtColor(..., COLOR_BGR2BGRA)`` writes)."""
    n = src.shape[1] // 3
    for y in range(src.shape[0]):
        s, d = src[y], dst[y]
        for i in range(n):
            d[4 * i] = s[3 * i]
            d[4 * i + 1] = s[3 * i + 1]
            d[4 * i + 2] = s[3 * i + 2]
            d[4 * i + 3] = 255


def bgr_to_bgrx(frame: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Copy ``frame`` (H, W, 3) uint8 BGR into ``out`` (H, W, 4) uint8 as BGRX (X 255), in this thread.

    Not ``cv2.cvtColor``: OpenCV splits a frame this size over its thread pool, whose worker then
    busy-waits for the next job; on the live window, 30 times a second, that worker cost as much CPU
    as the whole window thread (docs/live.md), and this one-thread loop is faster than OpenCV's on
    one thread too.  ``out`` may have padded rows (a window surface's pitch)."""
    h, w = frame.shape[:2]
    # copy=False: the rows of out itself (a ValueError, never a silent copy, for a layout with no such view)
    _bgr_rows_to_bgrx(frame.reshape(h, 3 * w), out.reshape(h, 4 * w, copy=False))
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) the drawing ``draw_live`` uses, so that the first picture is
    not late by it: the live window calls this before it opens."""
    from types import SimpleNamespace

    size = SIDE_VIEW_PX + 16  # room for the side view, so that its drawing is compiled too
    hand = SimpleNamespace(found=True, keypoints_px=np.full((21, 2), 4.0), keypoints_mm=np.full((21, 3), 500.0),
                           crop=SimpleNamespace(cx=8.0, cy=8.0, half_size=4.0))
    frame = np.zeros((size, size, 3), np.uint8)
    for channels in (3, 4):
        draw_skeleton(np.zeros((8, 8, channels), np.uint8), np.full((21, 2), 4.0), antialiased=False)
        draw_live(frame, hand, out=np.zeros((size, size, channels), np.uint8))
    bgr_to_bgrx(frame, np.zeros((size, size, 4), np.uint8))


def _draw_skeleton_partial(image: np.ndarray, kp: np.ndarray, *, radius: int, scale: float, ringed: bool,
                           antialiased: bool) -> np.ndarray:
    """``draw_skeleton`` for keypoints some of which are not finite: bone by bone, dot by dot."""
    ok = np.all(np.isfinite(kp), axis=1) if kp.ndim == 2 and kp.shape[1:] == (2,) else np.zeros(len(kp), bool)
    shift, line = (4, cv2.LINE_AA) if antialiased else (0, cv2.LINE_8)
    # As Python ints (tolist): OpenCV parses those several times faster than NumPy scalars.
    fixed = [tuple(p) for p in np.rint(np.where(ok[:, None], kp, 0.0) * (1 << shift)).astype(np.int64).tolist()]
    ok = ok.tolist()
    for a, b, color, width in STYLED_CONNECTIONS:
        if a < len(ok) and b < len(ok) and ok[a] and ok[b]:
            cv2.line(image, fixed[a], fixed[b], color, max(1, round(width * scale)), line, shift)
    ring, dot = (radius + 1) << shift, radius << shift
    for k, p in enumerate(fixed[:21]):
        if ok[k]:
            if ringed:
                cv2.circle(image, p, ring, MP_WHITE, -1, line, shift)
            cv2.circle(image, p, dot, KEYPOINT_BGR[k], -1, line, shift)
    return image


#: Side-view inset: size (px) and how many millimetres its height spans.
SIDE_VIEW_PX = 160
SIDE_VIEW_SPAN_MM = 260.0
#: How many times a second the live window draws the side view anew (``draw_live``'s ``reuse_inset``
#: in between): a small picture read at a glance, which half the rate of a 30 fps camera keeps current.
INSET_FPS = 15.0
#: The side view's line widths (a scale of the frame's) and dot radius (px); its dots have no white rings.
_INSET_SCALE, _INSET_RADIUS = 0.7, 2
_INSET_SEG_WIDTH = _SEG_WIDTH * _INSET_SCALE


def side_view_points(keypoints_mm: np.ndarray, size_px: int = SIDE_VIEW_PX,
                     span_mm: float = SIDE_VIEW_SPAN_MM) -> np.ndarray:
    """Orthographic side view of (21, 3) camera-frame keypoints (mm): (21, 2) inset pixels.

    Seen from the camera's right (+x), looking along -x: depth (camera z, growing away from the
    camera) runs left to right, image down (camera y) stays down, both at ``size_px / span_mm``
    px per mm about the keypoints' centre (the mean of the finite ones), so the hand's depth relief
    is what the inset shows.  Keypoints that are not finite stay so.
    """
    kp = np.ascontiguousarray(keypoints_mm, dtype=np.float64)
    out = np.empty((len(kp), 2))
    _side_view_points(kp, size_px / span_mm, size_px / 2, out)
    return out


@numba.njit(cache=True, nogil=True)
def _side_view_points(kp, px_per_mm, half, out):
    """``side_view_points`` into ``out`` (N, 2); returns whether every keypoint was finite."""
    n, cz, cy = 0, 0.0, 0.0
    for k in range(kp.shape[0]):
        if np.isfinite(kp[k, 1]) and np.isfinite(kp[k, 2]):
            cz += kp[k, 2]
            cy += kp[k, 1]
            n += 1
    if n:
        cz, cy = cz / n, cy / n
    for k in range(kp.shape[0]):
        out[k, 0] = (kp[k, 2] - cz) * px_per_mm + half
        out[k, 1] = (kp[k, 1] - cy) * px_per_mm + half
    return n == kp.shape[0]


#: The side view's background (BGR) and label.
_SIDE_LABEL_BG = (36, 36, 36)
_SIDE_LABEL_TEXT = "side (depth ->)"
_FONT = cv2.FONT_HERSHEY_SIMPLEX


class LiveDrawCache:
    """What ``draw_live`` can keep from one picture to the next: the text strips (the status line, the
    side view's label, the spelled text), each an opaque (rows, columns, channels) uint8 patch pasted
    where it goes, drawn again only when its text changes.  One per window; not thread-safe."""

    #: Most strips kept (a status line's fps changes a few times a second; old ones are dropped).
    MAX_STRIPS = 64

    def __init__(self):
        self._strips: dict[tuple, np.ndarray] = {}
        #: The side view's box as last drawn, by (size px, channels) (``draw_side_view``).
        self.inset: dict[tuple, np.ndarray] = {}

    def strip(self, key: tuple, make) -> np.ndarray:
        """The strip of ``key``, made by ``make()`` the first time."""
        got = self._strips.get(key)
        if got is None:
            if len(self._strips) >= self.MAX_STRIPS:
                self._strips.clear()
            got = self._strips[key] = make()
        return got


def _text_strip(text: str, rows: int, width: int, baseline: int, scale: float, color, channels: int) -> np.ndarray:
    """``text`` at (6, baseline) px on a black strip of ``rows`` x ``width`` px (the box it is shown in)."""
    strip = np.zeros((rows, width, channels), np.uint8)
    cv2.putText(strip, text, (6, baseline), _FONT, scale, color, 1, cv2.LINE_AA)
    return strip


def _side_box(size_px: int, channels: int) -> np.ndarray:
    """The side view's empty box: dark, a grey border, the label at the top."""
    box = np.empty((size_px, size_px, channels), np.uint8)
    box[:] = _SIDE_LABEL_BG + (0,) * (channels - 3)
    cv2.putText(box, _SIDE_LABEL_TEXT, (4, 13), _FONT, 0.4, (220, 220, 220), 1, cv2.LINE_AA)
    cv2.rectangle(box, (0, 0), (size_px - 1, size_px - 1), (160, 160, 160), 1)
    return box


def draw_side_view(image: np.ndarray, keypoints_mm: np.ndarray | None, origin: tuple[int, int],
                   size_px: int = SIDE_VIEW_PX, *, antialiased: bool = True,
                   cache: LiveDrawCache | None = None) -> None:
    """Draw the side view (``side_view_points``) into ``image`` (BGR or BGRA) in place: a dark box of
    ``size_px`` whose top-left corner is ``origin`` (x, y) px, under a label bar saying where depth
    grows.  ``keypoints_mm`` None: the box ``cache`` kept from its last drawing (``LiveDrawCache.inset``)
    is pasted again, as it was (the live window redraws the inset at a lower rate than the frame)."""
    x0, y0 = origin
    h, w = image.shape[:2]
    x1, y1 = min(x0 + size_px, w), min(y0 + size_px, h)
    if x0 < 0 or y0 < 0 or x1 <= x0 or y1 <= y0:
        return
    cache = cache or LiveDrawCache()
    channels = image.shape[2]
    key = (size_px, channels)
    box = cache.inset.get(key)
    if keypoints_mm is not None or box is None:
        empty = cache.strip(("side", size_px, channels), lambda: _side_box(size_px, channels))
        if box is None:
            box = cache.inset[key] = empty.copy()
        else:
            np.copyto(box, empty)
        if keypoints_mm is not None:
            # Dots without the white rings: at this size they would hide the bones.
            draw_skeleton(box, side_view_points(keypoints_mm, size_px), radius=_INSET_RADIUS, scale=_INSET_SCALE,
                          ringed=False, antialiased=antialiased)
    image[y0:y1, x0:x1] = box[: y1 - y0, : x1 - x0]


@numba.njit(cache=True, nogil=True)
def _paint_outline(img, x0, y0, x1, y1, color):
    """``cv2.rectangle(img, (x0, y0), (x1, y1), color, 1)`` pixel for pixel: the 1-px outline, clipped
    (``color`` BGR; a fourth channel is set to 0, as OpenCV pads a 3-value colour)."""
    h, w = img.shape[0], img.shape[1]
    x0, x1 = min(x0, x1), max(x0, x1)
    y0, y1 = min(y0, y1), max(y0, y1)
    for y in (y0, y1):
        if 0 <= y < h:
            for x in range(max(x0, 0), min(x1, w - 1) + 1):
                for c in range(img.shape[2]):
                    img[y, x, c] = color[c] if c < 3 else 0
    for x in (x0, x1):
        if 0 <= x < w:
            for y in range(max(y0, 0), min(y1, h - 1) + 1):
                for c in range(img.shape[2]):
                    img[y, x, c] = color[c] if c < 3 else 0


@numba.njit(cache=True, nogil=True)
def _paste(img_rows, channels, patch, x0, y0):
    """``patch`` (rows, columns, ``channels``; C-contiguous) into the picture whose rows are ``img_rows``
    (H, >= W * channels), its top-left corner at (x0, y0) px, clipped: row by row, byte by byte."""
    rows = patch.reshape((patch.shape[0], patch.shape[1] * channels))
    h, w = img_rows.shape[0], img_rows.shape[1] // channels
    xa, xb = max(x0, 0), min(x0 + patch.shape[1], w)
    if xa >= xb:
        return
    n, offset = (xb - xa) * channels, (xa - x0) * channels
    for y in range(max(y0, 0), min(y0 + patch.shape[0], h)):
        # Views first, then a plain loop from 0: compiled to a vector copy (offsets inside the loop
        # were 20 times slower).
        d, s = img_rows[y, xa * channels:xa * channels + n], rows[y - y0, offset:offset + n]
        for i in range(n):
            d[i] = s[i]


#: The crop square's BGR colour on the live picture.
_CROP_BGR = (200, 200, 200)
_CROP_COLOR = np.array(_CROP_BGR, np.uint8)


@numba.njit(cache=True, nogil=True)
def _paint_live(frame_rows, out_rows, out, skeleton, kp_px, crop, box_x0, box_y0, box_x1, box_y1, inset_x,
                inset_y, redraw_inset, inset, inset_empty, kp_mm, strip):
    """``draw_live``'s picture but the letter and text, in one compiled call (a window's picture is drawn
    with every cache cold, where each of the ~20 NumPy and OpenCV calls it replaces costs 5-50 us):
    the frame into ``out`` (``frame_rows`` (H, 3W) into ``out_rows``, the same memory as ``out``
    (H, W, 3 or 4)); with ``skeleton``, the crop square (if ``crop``: corners (box_x0, box_y0) and
    (box_x1, box_y1)), the skeleton at ``kp_px`` (21, 2) and, with ``inset_x`` >= 0, the side view ``inset`` pasted at
    (inset_x, inset_y), first drawn anew from ``inset_empty`` and ``kp_mm`` (21, 3) if
    ``redraw_inset``; then the status ``strip`` at the top left.  Returns False, having painted
    nothing, when a keypoint it would draw is not finite (``draw_live`` then draws it the general way)."""
    if skeleton:
        for k in range(kp_px.shape[0]):
            if not (np.isfinite(kp_px[k, 0]) and np.isfinite(kp_px[k, 1])):
                return False
        if inset_x >= 0 and redraw_inset:
            for k in range(kp_mm.shape[0]):
                for j in range(3):
                    if not np.isfinite(kp_mm[k, j]):
                        return False
    if out.shape[2] == 4:
        _bgr_rows_to_bgrx(frame_rows, out_rows)
    else:  # row by row through views (a 2-D slice assignment compiles to a loop several times slower)
        n = frame_rows.shape[1]
        for y in range(frame_rows.shape[0]):
            d, s = out_rows[y, :n], frame_rows[y]
            for i in range(n):
                d[i] = s[i]
    if skeleton:
        if crop:
            _paint_outline(out, box_x0, box_y0, box_x1, box_y1, _CROP_COLOR)
        _paint_skeleton(out, kp_px, _SEG_A, _SEG_B, _SEG_COLOR, _SEG_WIDTH, _DOT_COLOR, float(DOT_RADIUS),
                        float(DOT_RADIUS + 1), _WHITE)
        if inset_x >= 0:
            if redraw_inset:
                flat, empty = inset.reshape(-1), inset_empty.reshape(-1)
                for i in range(flat.shape[0]):
                    flat[i] = empty[i]
                pts = np.empty((kp_mm.shape[0], 2))
                _side_view_points(kp_mm, inset.shape[0] / SIDE_VIEW_SPAN_MM, inset.shape[0] / 2, pts)
                _paint_skeleton(inset, pts, _SEG_A, _SEG_B, _SEG_COLOR, _INSET_SEG_WIDTH, _DOT_COLOR,
                                float(_INSET_RADIUS), 0.0, _WHITE)
            _paste(out_rows, out.shape[2], inset, inset_x, inset_y)
    _paste(out_rows, out.shape[2], strip, 0, 0)
    return True


def draw_live(frame: np.ndarray, result, *, fps: float | None = None, latency_ms: float | None = None,
              confidence: float | None = None, letter: str | None = None, text: str | None = None,
              out: np.ndarray | None = None, antialiased: bool = False,
              cache: LiveDrawCache | None = None, reuse_inset: bool = False) -> np.ndarray:
    """The live window's picture: a copy of ``frame`` (H, W, 3) uint8 BGR with the skeleton in
    MediaPipe's colours, the crop, a status line (fps, latency ms, found / confidence), the
    finger-spelling letter and text when given, and the side-view inset (bottom right).

    The frame's pixels keep their place (keypoints_px land where they were tracked), so the window
    can be compared with the tracked keypoints pixel for pixel.  ``out``: an array to draw into, not
    ``frame`` itself: (H, W, 3) uint8 (BGR, the frame copied in) or (H, W, 4) uint8 (BGRA / BGRX, e.g.
    a window's own 32-bit pixels: the frame converted in; the fourth channel means nothing), reused
    by the live window (a fresh 0.9 MB picture per frame costs page faults and one more pass).
    ``antialiased``: the skeleton's edges (``draw_skeleton``; off by default, as MediaPipe draws it,
    3-5 times cheaper); text is always smooth.  ``cache``: a ``LiveDrawCache`` kept between pictures
    (the text strips are then drawn only when they change; the picture is the same either way).
    ``reuse_inset``: paste the side view ``cache`` drew last instead of drawing it for this result
    (the live window does so between its redraws, at ``INSET_FPS``).
    """
    if out is None or out.shape[:2] != frame.shape[:2] or out.dtype != frame.dtype \
            or out.ndim != 3 or out.shape[2] not in (3, 4) or np.may_share_memory(out, frame):
        out = np.empty(frame.shape, frame.dtype)  # (C order: its rows are what _paint_live writes)
    cache = cache or LiveDrawCache()
    h, w, channels = out.shape
    found = bool(result.found)
    skeleton = found and result.keypoints_px is not None
    inset_at = (w - SIDE_VIEW_PX - 4, h - SIDE_VIEW_PX - 4) \
        if skeleton and result.keypoints_mm is not None and h > SIDE_VIEW_PX + 8 and w > SIDE_VIEW_PX + 8 else None

    def status_strip() -> np.ndarray:  # by its text (figures that differ can read the same)
        status = _status_text(fps, latency_ms, confidence, found)
        return cache.strip(("status", status, found, w, channels), lambda: _text_strip(
            status, 27, min(w, cv2.getTextSize(status, _FONT, 0.55, 1)[0][0] + 13), 18, 0.55,
            (255, 255, 255) if found else (80, 80, 255), channels))

    # By the figures first: the text is not even formatted again while they stay (the window changes
    # them a few times a second; formatting costs ~30 us on a picture drawn with cold caches).
    strip = cache.strip(("status of", fps, latency_ms, confidence, found, w, channels), status_strip)
    # Usually one compiled call; the general way (OpenCV's calls, draw_skeleton's partial drawing) when
    # antialiased or when a keypoint is not finite: the same picture (tests/apps/test_show.py).
    if antialiased or not _paint_live_compiled(frame, out, result, skeleton, inset_at, reuse_inset, strip, cache):
        if channels == 4:
            bgr_to_bgrx(frame, out)
        else:
            np.copyto(out, frame)
        if skeleton:
            c = result.crop
            if c is not None:
                cv2.rectangle(out, (int(c.cx - c.half_size), int(c.cy - c.half_size)),
                              (int(c.cx + c.half_size), int(c.cy + c.half_size)), _CROP_BGR, 1)
            draw_skeleton(out, result.keypoints_px, antialiased=antialiased)
            if inset_at is not None:
                draw_side_view(out, None if reuse_inset else result.keypoints_mm, inset_at, antialiased=antialiased,
                               cache=cache)
        out[:strip.shape[0], :strip.shape[1]] = strip
    if letter:
        cv2.putText(out, letter, (10, 80), _FONT, 2.0, (0, 0, 0), 6, cv2.LINE_AA)
        cv2.putText(out, letter, (10, 80), _FONT, 2.0, (255, 255, 255), 2, cv2.LINE_AA)
    if text:
        shown = text[-40:]

        def text_strip() -> np.ndarray:
            (tw, _), _ = cv2.getTextSize(shown, _FONT, 0.65, 1)
            return _text_strip(shown, 30, min(w, tw + 13), 21, 0.65, (255, 255, 255), channels)

        strip = cache.strip(("text", shown, w, channels), text_strip)
        out[h - strip.shape[0]:, :strip.shape[1]] = strip
    return out


def _status_text(fps, latency_ms, confidence, found: bool) -> str:
    """The status line: fps, latency ms, found and the confidence, or no hand.  (``math.isfinite``: on a
    picture drawn with cold caches each ``np.isfinite`` of a number costs ~10 us.)"""
    parts = [f"{fps:4.1f} fps" if fps is not None and math.isfinite(fps) else "-- fps"]
    if latency_ms is not None and math.isfinite(latency_ms):
        parts.append(f"{latency_ms:3.0f} ms")
    if found:
        parts.append("found" + (f" {confidence:.2f}" if confidence is not None and math.isfinite(confidence) else ""))
    else:
        parts.append("no hand")
    return "  ".join(parts)


#: Stand-ins for what a picture without a skeleton (or without a side view) does not draw.
_NO_KEYPOINTS_PX, _NO_KEYPOINTS_MM = np.zeros((21, 2)), np.zeros((21, 3))
_NO_INSET = {channels: np.zeros((1, 1, channels), np.uint8) for channels in (3, 4)}


def _paint_live_compiled(frame, out, result, skeleton: bool, inset_at, reuse_inset: bool, strip, cache) -> bool:
    """``draw_live``'s picture (but the letter and text) by ``_paint_live``; False, nothing drawn, when it
    cannot (keypoints that are not (21, 2) / (21, 3) or not finite)."""
    h, w, channels = out.shape
    kp_px, kp_mm, box = _NO_KEYPOINTS_PX, _NO_KEYPOINTS_MM, (0, 0, 0, 0)
    inset = empty = _NO_INSET[channels]
    redraw = False
    if skeleton:
        kp_px = np.ascontiguousarray(result.keypoints_px, dtype=np.float64)
        if kp_px.shape != (21, 2):
            return False
        c = result.crop
        if c is not None:
            box = (int(c.cx - c.half_size), int(c.cy - c.half_size), int(c.cx + c.half_size), int(c.cy + c.half_size))
        if inset_at is not None:
            key = (SIDE_VIEW_PX, channels)
            empty = cache.strip(("side", SIDE_VIEW_PX, channels), lambda: _side_box(SIDE_VIEW_PX, channels))
            inset = cache.inset.get(key)
            if inset is None:  # the first side view: drawn now, or (reuse_inset) the empty box
                inset = cache.inset[key] = empty.copy()
            redraw = not reuse_inset
            if redraw:
                kp_mm = np.ascontiguousarray(result.keypoints_mm, dtype=np.float64)
                if kp_mm.shape != (21, 3):
                    return False
    crop = skeleton and result.crop is not None
    return _paint_live(frame.reshape(h, 3 * w), out.reshape(h, channels * w, copy=False), out, skeleton, kp_px, crop,
                       *box, -1 if inset_at is None else inset_at[0], 0 if inset_at is None else inset_at[1], redraw,
                       inset, empty, kp_mm, strip)
