"""Overlays for people: the tracked skeleton and glove outline over the frame, tiny images inset."""

from __future__ import annotations

import cv2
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
_SKELETON_POLYLINES = ((np.array([1, 0, 5, 9, 13, 17, 0]), MP_GRAY, 3),) + tuple(
    (np.arange(b, b + 4), FINGER_BGR[f], 2) for f, b in enumerate((1, 5, 9, 13, 17)))
#: Keypoint indices of each dot colour (the palm's six red, then each finger's three), with the colour.
_DOT_GROUPS = tuple((np.array([k for k in range(21) if KEYPOINT_BGR[k] == c]), c)
                    for c in dict.fromkeys(KEYPOINT_BGR))


def draw_skeleton(image: np.ndarray, keypoints_px: np.ndarray, *, radius: int = 4, scale: float = 1.0,
                  ringed: bool = True, antialiased: bool = True) -> np.ndarray:
    """Draw the 21 keypoints (21, 2) (OpenCV pixels of ``image``) in place as MediaPipe Hands draws them:
    grey palm, one colour per finger (``FINGER_BGR``), dots of ``radius`` px ringed in white (unless
    not ``ringed``).  ``scale`` multiplies the line widths (small insets use < 1).  Keypoints that
    are not finite are skipped with their connections.  ``antialiased``: smooth edges at 1/16 px
    (``track --overlay``); False draws as MediaPipe's ``drawing_utils`` does (OpenCV's default 8-connected
    lines and discs at whole pixels), 3-5 times cheaper, which the live window uses.  ``image``:
    (H, W, 3) BGR or (H, W, 4) BGRA / BGRX uint8 (the colours' fourth channel is 0).  Returns ``image``."""
    kp = np.asarray(keypoints_px, dtype=np.float64)
    if kp.shape != (21, 2) or not np.isfinite(kp).all():
        return _draw_skeleton_partial(image, kp, radius=radius, scale=scale, ringed=ringed, antialiased=antialiased)
    # Antialiased: integer pixels with 4 bits of sub-pixel precision (shift=4), smoother lines at the
    # same cost.  One polylines call per colour (13 calls instead of 63): a one-point closed polyline
    # is a disc of half the thickness, pixel for pixel cv2.circle's.
    shift, line = (4, cv2.LINE_AA) if antialiased else (0, cv2.LINE_8)
    fixed = np.rint(kp * (1 << shift)).astype(np.int32)
    for index, color, width in _SKELETON_POLYLINES:
        cv2.polylines(image, [fixed[index]], False, color, max(1, round(width * scale)), line, shift)
    dots = fixed[:, None, :]
    if ringed:
        cv2.polylines(image, dots, True, MP_WHITE, 2 * (radius + 1), line, shift)
    for index, color in _DOT_GROUPS:
        cv2.polylines(image, dots[index], True, color, 2 * radius, line, shift)
    return image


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


def side_view_points(keypoints_mm: np.ndarray, size_px: int = SIDE_VIEW_PX,
                     span_mm: float = SIDE_VIEW_SPAN_MM) -> np.ndarray:
    """Orthographic side view of (21, 3) camera-frame keypoints (mm): (21, 2) inset pixels.

    Seen from the camera's right (+x), looking along -x: depth (camera z, growing away from the
    camera) runs left to right, image down (camera y) stays down, both at ``size_px / span_mm``
    px per mm about the keypoints' centre, so the hand's depth relief is what the inset shows.
    """
    zy = np.asarray(keypoints_mm, dtype=np.float64)[:, (2, 1)]
    finite = np.isfinite(zy).all(axis=1)
    centre = zy.mean(axis=0) if finite.all() else zy[finite].mean(axis=0) if finite.any() else np.zeros(2)
    return (zy - centre) * (size_px / span_mm) + size_px / 2


#: The side view's label bar: its height (px), background and text BGR colours.
SIDE_LABEL_PX = 18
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


def _side_label(size_px: int, channels: int) -> np.ndarray:
    strip = np.empty((SIDE_LABEL_PX, size_px, channels), np.uint8)
    strip[:] = _SIDE_LABEL_BG + (0,) * (channels - 3)
    cv2.putText(strip, _SIDE_LABEL_TEXT, (4, 13), _FONT, 0.4, (220, 220, 220), 1, cv2.LINE_AA)
    return strip


def draw_side_view(image: np.ndarray, keypoints_mm: np.ndarray, origin: tuple[int, int],
                   size_px: int = SIDE_VIEW_PX, *, antialiased: bool = True,
                   cache: LiveDrawCache | None = None) -> None:
    """Draw the side view (``side_view_points``) into ``image`` (BGR or BGRA) in place, in a dark box
    whose top-left corner is ``origin`` (x, y) px, under a label bar saying where depth grows."""
    x0, y0 = origin
    h, w = image.shape[:2]
    x1, y1 = min(x0 + size_px, w), min(y0 + size_px, h)
    if x0 < 0 or y0 < 0 or x1 <= x0 or y1 <= y0:
        return
    roi = image[y0:y1, x0:x1]
    roi //= 3  # darken in place (no temporary), the frame stays faintly visible
    channels = image.shape[2]
    label = (cache or LiveDrawCache()).strip(("side", size_px, channels), lambda: _side_label(size_px, channels))
    rows, cols = min(SIDE_LABEL_PX, y1 - y0), x1 - x0
    roi[:rows] = label[:rows, :cols]
    cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), (160, 160, 160), 1)
    # Dots without the white rings: at this size they would hide the bones (and cost 21 more discs).
    draw_skeleton(roi, side_view_points(keypoints_mm, size_px), radius=2, scale=0.7, ringed=False,
                  antialiased=antialiased)


def draw_live(frame: np.ndarray, result, *, fps: float | None = None, latency_ms: float | None = None,
              confidence: float | None = None, letter: str | None = None, text: str | None = None,
              out: np.ndarray | None = None, antialiased: bool = False,
              cache: LiveDrawCache | None = None) -> np.ndarray:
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
    """
    if out is None or out.shape[:2] != frame.shape[:2] or out.dtype != frame.dtype \
            or out.ndim != 3 or out.shape[2] not in (3, 4) or np.shares_memory(out, frame):
        out = frame.copy()
    elif out.shape[2] == 4:
        cv2.cvtColor(frame, cv2.COLOR_BGR2BGRA, dst=out)
    else:
        np.copyto(out, frame)
    cache = cache or LiveDrawCache()
    h, w, channels = out.shape
    found = bool(result.found)
    if found and result.keypoints_px is not None:
        c = result.crop
        if c is not None:
            cv2.rectangle(out, (int(c.cx - c.half_size), int(c.cy - c.half_size)),
                          (int(c.cx + c.half_size), int(c.cy + c.half_size)), (200, 200, 200), 1)
        draw_skeleton(out, result.keypoints_px, antialiased=antialiased)
        if result.keypoints_mm is not None and h > SIDE_VIEW_PX + 8 and w > SIDE_VIEW_PX + 8:
            draw_side_view(out, result.keypoints_mm, (w - SIDE_VIEW_PX - 4, h - SIDE_VIEW_PX - 4),
                           antialiased=antialiased, cache=cache)
    parts = [f"{fps:4.1f} fps" if fps is not None and np.isfinite(fps) else "-- fps"]
    if latency_ms is not None and np.isfinite(latency_ms):
        parts.append(f"{latency_ms:3.0f} ms")
    if found:
        parts.append("found" + (f" {confidence:.2f}" if confidence is not None and np.isfinite(confidence) else ""))
    else:
        parts.append("no hand")
    status = "  ".join(parts)

    def status_strip() -> np.ndarray:
        (tw, _), _ = cv2.getTextSize(status, _FONT, 0.55, 1)
        return _text_strip(status, 27, min(w, tw + 13), 18, 0.55, (255, 255, 255) if found else (80, 80, 255),
                           channels)

    strip = cache.strip(("status", status, found, w, channels), status_strip)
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
