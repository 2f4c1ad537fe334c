"""Stage `calibrate-camera`: checkerboard views -> intrinsics, distortion and the desk plane.

docs/method.md section 8 ("geometric calibration to the desk plane"): the tracker
projects mesh vertices through a calibrated camera (docs/method.md section 7), so the
intrinsics and OpenCV's five distortion coefficients (k1 k2 p1 p2 k3) come
from Zhang's method (``cv2.calibrateCamera``) on views of a printed planar
checkerboard.  Optionally one designated view shows the board lying flat on
the desk; its pose gives the desk plane in the camera frame.

Conventions are ``colorglove.runtime.camera``'s (OpenCV's): camera frame x right, y
down, z forward, millimetres; pixel (0, 0)'s centre at (0, 0).  The board
frame has its origin at the first inner corner, x along a row of inner
corners, y down the columns, z = 0 on the board, millimetres.

``pattern = (cols, rows)`` counts *inner* corners (OpenCV's convention): a
9x6 pattern is a board of 10 x 7 squares.

camera.h5 (schema ``colorglove.camera``)
----------------------------------------
- ``K``: (3, 3) float64, pixels; ``distortion``: (5,) float64, k1 k2 p1 p2 k3
  (unitless, normalised image coordinates); ``image_size``: (2,) int64,
  (width, height) pixels.  ``colorglove.runtime.camera.Camera.load`` reads these three.
- ``rms_px``: () float64, RMS reprojection error over all corners of all
  used views, pixels (NaN for the uncalibrated default camera).
- ``per_view_errors_px``: (V,) float64, RMS reprojection error of each used
  view, pixels (absent for the default camera).
- ``desk_plane`` (group, only when a desk view was given): ``normal`` (3,)
  float64 unit vector, camera frame, pointing away from the camera into the
  desk; ``offset_mm`` () float64 > 0, the distance from the camera centre to
  the desk.  Desk points X satisfy ``normal . X == offset_mm``.
- Root attributes: ``source`` (what was read, or "default"),
  ``n_frames_read``, ``n_views_used``, ``pattern`` "COLSxROWS",
  ``square_mm``, ``desk_view`` (-1 when none).

With no source the stage writes ``Camera.default()`` (the documented 640x480
webcam with fx = fy = 533 px) and logs that it did.

The board to print: ``print_board`` (``colorglove calibrate-camera --print-board board.pdf``)
writes it to scale, with a 100 mm scale bar to check that the printer did not scale the page.
A camera index is opened at ``size`` (``--size WxH``, requested from the driver; the size it
delivers is what is calibrated, and a different one is refused); a video or a folder keeps its
own size.  Every calibration ends with a verdict on its RMS reprojection error
(``verdict``: good under 0.5 px, usable under 1 px, else redo) saying what to do.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from colorglove.pipeline.stages.glove_guide import PAPERS  # the glove guide's paper sizes, mm
from colorglove.runtime.camera import Camera
from colorglove.runtime.errors import InputError

log = logging.getLogger("colorglove")

# ---------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------

#: Default checkerboard: inner corners (cols, rows) and square side (mm).
DEFAULT_PATTERN = (9, 6)
DEFAULT_SQUARE_MM = 25.0
#: Fewest views with a detected board that calibrateCamera gets (views);
#: fewer leave focal length and distortion poorly constrained.
MIN_VIEWS = 5
#: Video / camera sources: keep every k-th frame (frames; consecutive video
#: frames show nearly the same board pose and add nothing) ...
DEFAULT_FRAME_STEP = 10
#: ... and at most this many frames (frames; bounds detection time, ~20 ms each).
DEFAULT_MAX_FRAMES = 60
#: cornerSubPix half window (pixels): an 11 x 11 search window, smaller than
#: a square of a board seen at arm's length (~15 px) so neighbours do not leak in.
SUBPIX_HALF_WINDOW_PX = 5
#: cornerSubPix stopping rule: at most 50 iterations or a move below 1e-3 px.
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
#: Detection flags: adaptive threshold and normalisation cope with uneven
#: light; the fast check rejects frames without a board in a few ms.
FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE + cv2.CALIB_CB_FAST_CHECK
#: calibrateCamera stopping rule (iterations, parameter change).
CALIB_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-9)

# Synthetic views (render_checkerboard_views)
#: Supersampling factor of the polygon fill (per axis): antialiased edges, so
#: that sub-pixel corner refinement has grey levels to work with.
RENDER_SUPERSAMPLE = 4
#: Fractional bits of the polygon vertex coordinates handed to cv2.fillPoly.
RENDER_SHIFT_BITS = 4
#: Points per square side projected with distortion: with distortion a
#: straight board edge images as a curve, drawn as this many chords.
RENDER_EDGE_SEGMENTS = 4
#: White margin around the outer squares (squares): the detector needs a
#: light quiet zone around the board.
RENDER_MARGIN_SQUARES = 1.0
#: Apparent board width as a fraction of the image width (uniform range).
RENDER_WIDTH_FRACTION = (0.35, 0.7)
#: Board tilt away from facing the camera (degrees, uniform range): tilted
#: views are what separates focal length from distance.
RENDER_TILT_DEG = (10.0, 45.0)
#: Board spin about its own normal (degrees, uniform in +-).
RENDER_SPIN_DEG = 30.0
#: Pixels every board corner keeps from the image border.
RENDER_BORDER_PX = 8.0
#: Gaussian blur sigma (pixels) and additive noise sigma (grey levels, 0..255).
RENDER_BLUR_SIGMA_PX = 0.6
RENDER_NOISE_SIGMA = 2.0
#: Pose draws per view before giving up on fitting the board in the image.
RENDER_MAX_TRIES = 200

# The printed board (print_board)
#: Unprinted page margin most printers need, mm.
BOARD_PAGE_MARGIN_MM = 10.0
#: Room below the board for the scale bar and instructions, mm.
BOARD_FOOTER_MM = 22.0
#: Length of the printed scale bar, mm.
BOARD_SCALE_BAR_MM = 100.0
#: Verdict thresholds on the RMS reprojection error, px: under the first "good", under the second "usable".
RMS_GOOD_PX = 0.5
RMS_USABLE_PX = 1.0


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class DeskPlane:
    """The desk in the camera frame: points X with ``normal . X == offset_mm``.

    normal: (3,) float64 unit vector, camera frame, pointing away from the camera.
    offset_mm: float, > 0, distance from the camera centre to the plane, mm.
    """

    normal: np.ndarray
    offset_mm: float

    def distance_mm(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points (mm) -> (...,) signed height above the desk, mm (camera side > 0)."""
        return self.offset_mm - np.asarray(points, dtype=np.float64) @ self.normal


@dataclass(frozen=True)
class CalibrationResult:
    """What ``calibrate`` found.

    camera: the calibrated ``Camera`` (image size of the views).
    rms_px: RMS reprojection error over all corners of the used views, pixels.
    n_used: number of views with a detected board (those calibrated on).
    per_view_errors: (n_used,) float64, RMS reprojection error per used view, pixels.
    desk_plane: ``DeskPlane`` of the designated desk view, or None.
    used: indices (into the images given) of the used views, ascending.
    """

    camera: Camera
    rms_px: float
    n_used: int
    per_view_errors: np.ndarray
    desk_plane: DeskPlane | None = None
    used: tuple[int, ...] = field(default_factory=tuple)


# ---------------------------------------------------------------------------
# Detection and calibration
# ---------------------------------------------------------------------------


def _check_pattern(pattern: Sequence[int]) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in pattern)
    except (TypeError, ValueError) as exc:
        raise InputError(f"pattern must be (cols, rows) inner-corner counts, got {pattern!r}") from exc
    if cols < 2 or rows < 2:
        raise InputError(f"pattern needs at least 2 x 2 inner corners, got {cols}x{rows}")
    return cols, rows


def parse_pattern(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6): inner corners along a row and down a column."""
    parts = str(text).lower().replace("*", "x").split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise InputError(f"pattern must look like COLSxROWS (e.g. 9x6), got {text!r}")
    return _check_pattern((int(parts[0]), int(parts[1])))


def board_points(pattern: Sequence[int], square_mm: float) -> np.ndarray:
    """(cols * rows, 3) float32 inner-corner positions, board frame, mm, in OpenCV's row-major order."""
    cols, rows = _check_pattern(pattern)
    if not square_mm > 0:
        raise InputError(f"square_mm must be positive, got {square_mm!r}")
    grid = np.zeros((rows * cols, 3), dtype=np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * float(square_mm)
    return grid


def _as_gray(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (1, 3))):
        raise InputError(f"expected an HxWx3 uint8 BGR (or HxW grey) image, got shape {img.shape} {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img.reshape(img.shape[:2])


def find_checkerboard(image_bgr: np.ndarray, pattern: Sequence[int] = DEFAULT_PATTERN) -> np.ndarray | None:
    """Inner corners of a checkerboard, refined to sub-pixel precision, or None when not found.

    image_bgr: (H, W, 3) uint8 BGR (or (H, W) grey).
    pattern: (cols, rows) inner corners.
    Returns (cols * rows, 2) float32 pixels (OpenCV's convention, pixel centres
    at integers), in the detector's row-major order.
    """
    cols, rows = _check_pattern(pattern)
    gray = _as_gray(image_bgr)
    found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=FIND_FLAGS)
    if not found or corners is None:
        return None
    w = SUBPIX_HALF_WINDOW_PX
    corners = cv2.cornerSubPix(gray, corners.astype(np.float32), (w, w), (-1, -1), SUBPIX_CRITERIA)
    return corners.reshape(-1, 2).astype(np.float32)


def desk_plane_from_pose(rvec: np.ndarray, tvec: np.ndarray) -> DeskPlane:
    """The board plane (z = 0 of the board frame) in the camera frame, from its pose.

    rvec: (3,) Rodrigues rotation board -> camera; tvec: (3,) mm, board origin in the camera frame.
    """
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    normal = R[:, 2] / np.linalg.norm(R[:, 2])
    offset = float(normal @ t)
    # The detector may order the corners so that the board's z points either
    # way; orient the normal away from the camera so the offset is a distance.
    if offset < 0:
        normal, offset = -normal, -offset
    return DeskPlane(normal=normal, offset_mm=offset)


def calibrate(
    images: Sequence[np.ndarray],
    pattern: Sequence[int] = DEFAULT_PATTERN,
    square_mm: float = DEFAULT_SQUARE_MM,
    *,
    desk_view: int | None = None,
    source_name: str = "the images",
) -> CalibrationResult:
    """Calibrate intrinsics and distortion (k1 k2 p1 p2 k3) from views of a checkerboard.

    images: (H, W, 3) uint8 BGR views, all the same size.
    pattern: (cols, rows) inner corners; square_mm: side of one square, mm.
    desk_view: index into ``images`` of a view showing the board lying on the
        desk; its pose gives ``desk_plane``.  It must have a detected board.
    source_name: named in error messages.
    Raises ``InputError`` when fewer than ``MIN_VIEWS`` views show a board,
    the images differ in size, or the desk view has no board.
    """
    obj = board_points(pattern, square_mm)
    n = len(images)
    if n == 0:
        raise InputError(f"{source_name}: no frames to calibrate from")
    sizes = {np.asarray(im).shape[:2] for im in images}
    if len(sizes) != 1:
        raise InputError(f"{source_name}: frames differ in size {sorted(sizes)}; calibrate one camera mode at a time")
    (height, width) = sizes.pop()
    if desk_view is not None and not 0 <= desk_view < n:
        raise InputError(f"desk_view {desk_view} is out of range: {source_name} gave {n} frames")
    used: list[int] = []
    img_pts: list[np.ndarray] = []
    for i, im in enumerate(images):
        corners = find_checkerboard(im, pattern)
        if corners is not None:
            used.append(i)
            img_pts.append(corners.reshape(-1, 1, 2))
    cols, rows = _check_pattern(pattern)
    log.info("checkerboard %dx%d found in %d of %d frames of %s", cols, rows, len(used), n, source_name)
    if len(used) < MIN_VIEWS:
        raise InputError(
            f"{source_name}: read {n} frames, {len(used)} had a {cols}x{rows} checkerboard; "
            f"calibration needs at least {MIN_VIEWS} (is the pattern size right? it counts inner corners)"
        )
    if desk_view is not None and desk_view not in used:
        raise InputError(f"{source_name}: desk view {desk_view} has no detectable {cols}x{rows} checkerboard")
    obj_pts = [obj.reshape(-1, 1, 3)] * len(used)
    rms, K, dist, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(
        obj_pts, img_pts, (width, height), None, None, flags=0, criteria=CALIB_CRITERIA
    )[:8]
    camera = Camera(width, height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                    np.asarray(dist, dtype=np.float64).reshape(-1)[:5])
    plane = None
    if desk_view is not None:
        j = used.index(desk_view)
        plane = desk_plane_from_pose(rvecs[j], tvecs[j])
    return CalibrationResult(
        camera=camera,
        rms_px=float(rms),
        n_used=len(used),
        per_view_errors=np.asarray(per_view, dtype=np.float64).reshape(-1),
        desk_plane=plane,
        used=tuple(used),
    )


# ---------------------------------------------------------------------------
# Sources
# ---------------------------------------------------------------------------


def parse_size(text: str | None) -> tuple[int, int] | None:
    """'1280x720' -> (1280, 720) pixels (None passes through)."""
    if text is None:
        return None
    parts = str(text).lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts) or min(int(p) for p in parts) < 16:
        raise InputError(f"--size must look like WIDTHxHEIGHT in pixels (e.g. 1280x720), got {text!r}")
    return int(parts[0]), int(parts[1])


def open_camera(index: int, size: tuple[int, int] | None):
    """``cv2.VideoCapture`` of camera ``index``, asked for ``size`` (width, height) px when given.

    The driver may answer with another mode; the first frame's size is checked against the
    request and a mismatch is an ``InputError`` naming both (a calibration is only valid at the
    size it was made at, so it must be the size ``track`` will see).
    """
    cap = cv2.VideoCapture(int(index))
    if not cap.isOpened():
        raise InputError(f"no camera at index {index} (is one connected, and free?)")
    if size is not None:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(size[0]))
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(size[1]))
    ok, frame = cap.read()
    if not ok or frame is None:
        cap.release()
        raise InputError(f"camera {index} opened but delivered no frame")
    got = (frame.shape[1], frame.shape[0])
    if size is not None and got != tuple(size):
        cap.release()
        raise InputError(f"camera {index} was asked for {size[0]}x{size[1]} and delivers {got[0]}x{got[1]}; "
                         f"give a size it supports (e.g. --size {got[0]}x{got[1]})")
    log.info("camera %d delivers %dx%d frames%s", index, got[0], got[1],
             "" if size is not None else " (its default mode; --size WxH asks for another)")
    return cap


def _camera_frames(index: int, size: tuple[int, int] | None):
    cap = open_camera(index, size)
    i = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                raise InputError(f"camera {index} stopped delivering frames after {i} frames")
            yield i, 0.0, frame
            i += 1
    finally:
        cap.release()


def frames_from(
    source: str | Path | int, *, step: int = DEFAULT_FRAME_STEP, max_frames: int = DEFAULT_MAX_FRAMES,
    size: tuple[int, int] | None = None,
) -> list[np.ndarray]:
    """Frames to calibrate from: every image of a folder, or every ``step``-th frame of a video / camera.

    source: a folder of images (read in name order, all of them), a video
        file, or a camera index (``0``; frames are taken as they come, so move
        the board between them).
    step: keep frames 0, step, 2 step, ... of a video or camera (frames).
    max_frames: stop after this many kept frames (video or camera).
    size: (width, height) px to ask a camera index for (``open_camera``); a video or a folder
        has its own size, and giving one is an ``InputError``.
    Returns (H, W, 3) uint8 BGR frames.  A video that ends short of its
    announced length keeps the frames read before (logged).
    """
    from colorglove.runtime.video import open_source

    if step < 1:
        raise InputError(f"step must be >= 1 frame, got {step}")
    if max_frames < 1:
        raise InputError(f"max_frames must be >= 1, got {max_frames}")
    is_folder = not isinstance(source, int) and Path(source).is_dir()
    live = isinstance(source, int) or str(source).isdigit()
    src = source if isinstance(source, int) else str(source)
    if size is not None and not live:
        raise InputError(f"--size is for a camera index; {source} has its own frame size")
    frames: list[np.ndarray] = []
    it = _camera_frames(int(src), size) if live else open_source(src)
    try:
        for i, _t, frame in it:
            if is_folder:
                frames.append(frame)
                continue
            if i % step == 0:
                frames.append(frame)
                if len(frames) >= max_frames:
                    break
    except InputError as exc:
        # A folder's unreadable image or an empty video is the user's to fix;
        # a video truncated after some frames still calibrates from those.
        if is_folder or not frames:
            raise
        log.warning("%s; calibrating from the %d frames kept", exc, len(frames))
    finally:
        close = getattr(it, "close", None)
        if close is not None:
            close()
    return frames


def source_hash(source: str | Path) -> str:
    """SHA-256 over a video file's bytes, or a folder's image names and bytes (what a rerun compares)."""
    from colorglove.runtime.video import IMAGE_SUFFIXES

    path = Path(source)
    h = hashlib.sha256()
    files = (
        sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if path.is_dir() else [path]
    )
    for f in files:
        h.update(f.name.encode() + b"\0")
        with f.open("rb") as fh:
            for chunk in iter(lambda fh=fh: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def verdict(rms_px: float) -> tuple[str, str]:
    """(word, what to do) for an RMS reprojection error in pixels: good, usable or redo."""
    if not np.isfinite(rms_px):
        return "none", "no calibration (the default webcam): calibrate with checkerboard views for accurate depth"
    if rms_px < RMS_GOOD_PX:
        return "good", f"under {RMS_GOOD_PX} px: nothing to do"
    if rms_px < RMS_USABLE_PX:
        return "usable", (f"under {RMS_USABLE_PX} px but above {RMS_GOOD_PX} px: tracking works; for better "
                          "depth redo it with the board flat (taped to a board), well lit and held still")
    return "redo", (f"{RMS_USABLE_PX} px or more: redo it: the board must be flat and printed at 100 % (check the "
                    "scale bar), --pattern must count inner corners, hold it still (motion blur) and show it "
                    "tilted in every part of the image, near and far; the worst views are listed above")


def summary(path: str | Path) -> str:
    """One line about a camera.h5: size, focal length, RMS error and its verdict."""
    from colorglove.runtime import artifacts as art

    with art.open_artifact(path, "colorglove.camera") as a:
        rms = float(np.asarray(a["rms_px"]))
        w, h = (int(v) for v in np.asarray(a["image_size"]))
        fx = float(np.asarray(a["K"])[0, 0])
    word, advice = verdict(rms)
    err = "no reprojection error" if not np.isfinite(rms) else f"RMS reprojection error {rms:.3f} px"
    return f"{path}: {w}x{h}, fx {fx:.1f} px, {err}: {word} ({advice})"


# ---------------------------------------------------------------------------
# The printed board
# ---------------------------------------------------------------------------


def print_board(out: str | Path, *, paper: str = "a4", pattern: Sequence[int] = DEFAULT_PATTERN,
                square_mm: float = DEFAULT_SQUARE_MM) -> Path:
    """Write a to-scale checkerboard PDF of ``pattern`` inner corners and ``square_mm`` squares.

    One page of ``paper`` (``PAPERS``): (cols + 1) x (rows + 1) squares at 1:1, turned to fit the
    page, a white quiet zone around them, a ``BOARD_SCALE_BAR_MM`` scale bar with 10 mm ticks
    and what to do with it.  Written to a temporary name and renamed.  Raises ``InputError``
    when the board does not fit on the paper.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    cols, rows = _check_pattern(pattern)
    if paper not in PAPERS:
        raise InputError(f"--paper must be one of {', '.join(PAPERS)}, got {paper!r}")
    if not square_mm > 0:
        raise InputError(f"--square-mm must be positive, got {square_mm!r}")
    w, h = PAPERS[paper]
    nx, ny = cols + 1, rows + 1  # squares
    room_w, room_h = w - 2 * BOARD_PAGE_MARGIN_MM, h - 2 * BOARD_PAGE_MARGIN_MM - BOARD_FOOTER_MM
    fits = [(a, b) for a, b in ((nx, ny), (ny, nx)) if a * square_mm <= room_w and b * square_mm <= room_h]
    if not fits:
        largest = max(min(room_w / a, room_h / b) for a, b in ((nx, ny), (ny, nx)))
        raise InputError(f"a {cols}x{rows} board of {square_mm:g} mm squares ({nx * square_mm:g} x {ny * square_mm:g} mm) "
                         f"does not fit on {paper}; use smaller squares (--square-mm {np.floor(largest):g} fits) "
                         f"or --paper a3")
    gx, gy = fits[0]
    out = Path(out)
    tmp = out.with_name(out.name + ".partial")
    fig = plt.figure(figsize=(w / 25.4, h / 25.4))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    ax.axis("off")
    x0 = (w - gx * square_mm) / 2
    y0 = BOARD_PAGE_MARGIN_MM + BOARD_FOOTER_MM + (room_h - gy * square_mm) / 2
    for i in range(gx):
        for j in range(gy):
            if (i + j) % 2 == 0:
                ax.add_patch(Rectangle((x0 + i * square_mm, y0 + j * square_mm), square_mm, square_mm,
                                       facecolor="black", edgecolor="none", antialiased=False))
    bx, by = (w - BOARD_SCALE_BAR_MM) / 2, BOARD_PAGE_MARGIN_MM + 14.0
    ax.plot([bx, bx + BOARD_SCALE_BAR_MM], [by, by], color="black", lw=1.2, solid_capstyle="butt")
    for t in range(0, int(BOARD_SCALE_BAR_MM) + 1, 10):
        ax.plot([bx + t, bx + t], [by, by + (4.0 if t % 50 == 0 else 2.0)], color="black", lw=0.6)
    ax.text(w / 2, by - 2.5, f"this bar must measure {BOARD_SCALE_BAR_MM:.0f} mm and each square {square_mm:g} mm: "
            "print at 100 %, no 'fit to page'", ha="center", va="top", fontsize=7)
    ax.text(w / 2, BOARD_PAGE_MARGIN_MM + 3.0,
            f"colorglove calibrate-camera --pattern {cols}x{rows} --square-mm {square_mm:g}   "
            "(tape it flat to a board; show it tilted, in every part of the image)",
            ha="center", va="top", fontsize=6.5)
    try:
        fig.savefig(tmp, format="pdf")
    finally:
        plt.close(fig)
    tmp.replace(out)
    log.info("wrote a %dx%d-corner board of %g mm squares on %s: %s", cols, rows, square_mm, paper, out)
    return out


# ---------------------------------------------------------------------------
# Synthetic views (tests and demos)
# ---------------------------------------------------------------------------


def _rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    R, _ = cv2.Rodrigues((np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis) * angle_rad).reshape(3, 1))
    return R


def _board_outline(pattern: tuple[int, int], square_mm: float) -> np.ndarray:
    """(4, 3) board-frame corners of the white sheet (squares plus margin), mm."""
    cols, rows = pattern
    m = (1.0 + RENDER_MARGIN_SQUARES) * square_mm
    x0, x1 = -m, (cols - 1) * square_mm + m
    y0, y1 = -m, (rows - 1) * square_mm + m
    return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], dtype=np.float64)


def _project(camera: Camera, pts: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    out, _ = cv2.projectPoints(np.asarray(pts, dtype=np.float64).reshape(-1, 1, 3), rvec, tvec, camera.K,
                               np.asarray(camera.distortion, dtype=np.float64))
    return out.reshape(-1, 2)


def random_board_poses(
    camera: Camera, pattern: Sequence[int], square_mm: float, n_views: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random board poses (rvec (3,), tvec (3,) mm; board -> camera) with the whole sheet in view.

    Apparent width, tilt, spin and image position are drawn uniformly from
    the ``RENDER_*`` ranges, so the views cover the image (which is what
    pins down the distortion) and tilt the board (which pins down the focal length).
    """
    cols, rows = pat = _check_pattern(pattern)
    outline = _board_outline(pat, square_mm)
    centre_b = np.array([(cols - 1) / 2 * square_mm, (rows - 1) / 2 * square_mm, 0.0])
    sheet_w = outline[1, 0] - outline[0, 0]
    b = RENDER_BORDER_PX
    poses = []
    for v in range(n_views):
        for _ in range(RENDER_MAX_TRIES):
            frac = rng.uniform(*RENDER_WIDTH_FRACTION)
            z = camera.fx * sheet_w / (frac * camera.width)
            phi = rng.uniform(0, 2 * np.pi)
            tilt = np.deg2rad(rng.uniform(*RENDER_TILT_DEG))
            spin = np.deg2rad(rng.uniform(-RENDER_SPIN_DEG, RENDER_SPIN_DEG))
            R = _rotation(np.array([np.cos(phi), np.sin(phi), 0.0]), tilt) @ _rotation(np.array([0, 0, 1.0]), spin)
            px = np.array([rng.uniform(0, camera.width - 1), rng.uniform(0, camera.height - 1)])
            centre_c = camera.backproject(px, z)
            t = centre_c - R @ centre_b
            rvec = cv2.Rodrigues(R)[0].reshape(3)
            corners = _project(camera, outline, rvec, t)
            inside = (corners[:, 0] >= b) & (corners[:, 0] <= camera.width - 1 - b)
            inside &= (corners[:, 1] >= b) & (corners[:, 1] <= camera.height - 1 - b)
            if inside.all() and np.all((outline @ R.T + t)[:, 2] > 0):
                poses.append((rvec, t))
                break
        else:
            raise InputError(
                f"cannot fit a {cols}x{rows} board of {square_mm} mm squares in a {camera.width}x{camera.height} "
                f"view after {RENDER_MAX_TRIES} tries (view {v})"
            )
    return poses


def _edge_points(corners_b: np.ndarray, segments: int) -> np.ndarray:
    """(4, 3) polygon corners -> (4 * segments, 3) points along its edges, in order."""
    pts = []
    for k in range(4):
        a, c = corners_b[k], corners_b[(k + 1) % 4]
        for s in range(segments):
            pts.append(a + (c - a) * (s / segments))
    return np.asarray(pts)


def render_checkerboard(
    camera: Camera,
    pattern: Sequence[int],
    square_mm: float,
    rvec: np.ndarray,
    tvec: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """One view of a checkerboard at pose (rvec, tvec), through ``camera`` (with its distortion).

    Board squares are projected with ``cv2.projectPoints`` and filled as
    polygons at ``RENDER_SUPERSAMPLE`` times the resolution, then area-averaged
    down (antialiasing), blurred and given noise; random background and
    contrast.  Returns (H, W, 3) uint8 BGR.
    """
    cols, rows = pat = _check_pattern(pattern)
    S = RENDER_SUPERSAMPLE
    scale = float(1 << RENDER_SHIFT_BITS)
    H, W = camera.height * S, camera.width * S

    def to_poly(board_pts: np.ndarray) -> np.ndarray:
        uv = _project(camera, board_pts, rvec, tvec)
        # pixel centre u (pixel units) -> supersampled pixel centre (u + 0.5) S - 0.5
        hi = (uv + 0.5) * S - 0.5
        return np.round(hi * scale).astype(np.int32).reshape(-1, 1, 2)

    bg = rng.uniform(70, 170)
    white = rng.uniform(200, 245)
    black = rng.uniform(15, 50)
    img = np.full((H, W), bg, dtype=np.float32)
    # a gentle brightness ramp across the image, like uneven room light
    ramp = rng.uniform(-25, 25, size=2)
    img += (np.linspace(-0.5, 0.5, W)[None, :] * ramp[0] + np.linspace(-0.5, 0.5, H)[:, None] * ramp[1]).astype(
        np.float32
    )
    seg = RENDER_EDGE_SEGMENTS
    cv2.fillPoly(img, [to_poly(_edge_points(_board_outline(pat, square_mm), seg))], float(white),
                 lineType=cv2.LINE_8, shift=RENDER_SHIFT_BITS)
    polys = []
    for i in range(rows + 1):
        for j in range(cols + 1):
            if (i + j) % 2:
                continue
            x0, y0 = (j - 1) * square_mm, (i - 1) * square_mm
            sq = np.array([[x0, y0, 0], [x0 + square_mm, y0, 0], [x0 + square_mm, y0 + square_mm, 0],
                           [x0, y0 + square_mm, 0]], dtype=np.float64)
            polys.append(to_poly(_edge_points(sq, seg)))
    cv2.fillPoly(img, polys, float(black), lineType=cv2.LINE_8, shift=RENDER_SHIFT_BITS)
    small = cv2.resize(img, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), RENDER_BLUR_SIGMA_PX)
    small = small + rng.normal(0.0, RENDER_NOISE_SIGMA, size=small.shape).astype(np.float32)
    gray = np.clip(np.round(small), 0, 255).astype(np.uint8)
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


def render_checkerboard_views(
    camera: Camera,
    pattern: Sequence[int],
    square_mm: float,
    n_views: int,
    rng: np.random.Generator,
) -> list[np.ndarray]:
    """``n_views`` synthetic (H, W, 3) uint8 BGR views of a planar board at random poses (see ``random_board_poses``)."""
    poses = random_board_poses(camera, pattern, square_mm, n_views, rng)
    return [render_checkerboard(camera, pattern, square_mm, r, t, rng) for r, t in poses]


# ---------------------------------------------------------------------------
# Stage
# ---------------------------------------------------------------------------


def run(
    cfg,
    artifacts: str | Path,
    source: str | Path | int | None = None,
    *,
    pattern: Sequence[int] = DEFAULT_PATTERN,
    square_mm: float = DEFAULT_SQUARE_MM,
    desk_view: int | None = None,
    step: int = DEFAULT_FRAME_STEP,
    max_frames: int = DEFAULT_MAX_FRAMES,
    overwrite: bool = False,
    size: tuple[int, int] | None = None,
) -> Path:
    """Calibrate from ``source`` (folder of images, video file, camera index) and write camera.h5.

    ``source=None`` writes the documented default webcam (``Camera.default()``).
    A folder or video is hashed, so a rerun on the same frames with the same
    settings is skipped; a live camera is always recalibrated, at ``size`` (width, height) px
    when given (``open_camera``).  The RMS error's ``verdict`` is logged and stored (``verdict``).
    Raises ``InputError`` when the source is unreadable or shows too few boards.
    """
    import json

    from colorglove.pipeline import stages
    from colorglove.runtime import artifacts as art

    cols, rows = _check_pattern(pattern)
    if not square_mm > 0:
        raise InputError(f"square_mm must be positive, got {square_mm!r}")
    live = source is not None and (isinstance(source, int) or str(source).isdigit())
    if source is None:
        src_key: dict = {"source": "default"}
    elif live:
        src_key = {"source": f"camera {source}", "size": None if size is None else list(size)}
    else:
        path = Path(source)
        if not path.exists():
            raise InputError(f"calibration source {str(source)!r} is neither a folder of images nor a video file")
        src_key = {"source": str(path.resolve()), "source_hash": source_hash(path)}
    extra = {**src_key, "pattern": [cols, rows], "square_mm": float(square_mm), "desk_view": desk_view}
    if source is not None and not (Path(str(source)).is_dir()):
        extra.update(step=step, max_frames=max_frames)
    p = stages.plan(cfg, artifacts, "colorglove.camera", sections=(), extra=extra, overwrite=overwrite or live)
    if p.current:
        return p.out

    attrs = {"pattern": f"{cols}x{rows}", "square_mm": float(square_mm),
             "desk_view": -1 if desk_view is None else int(desk_view)}
    if source is None:
        camera = Camera.default()
        log.info(
            "no calibration source given: writing the documented default webcam "
            "(%dx%d, 4 mm lens on a 4.8 mm wide sensor, fx=fy=%.1f px, principal point at the centre, "
            "no distortion)", camera.width, camera.height, camera.fx,
        )
        datasets = {**camera.to_datasets(), "rms_px": np.float64(np.nan)}
        attrs.update(source="default", n_frames_read=0, n_views_used=0)
    else:
        name = f"camera {source}" if live else str(source)
        frames = frames_from(source, step=step, max_frames=max_frames, size=size)
        res = calibrate(frames, (cols, rows), square_mm, desk_view=desk_view, source_name=name)
        c = res.camera
        log.info(
            "camera: fx=%.1f fy=%.1f cx=%.1f cy=%.1f px, distortion %s; RMS %.3f px over %d views (worst %.3f px)",
            c.fx, c.fy, c.cx, c.cy, np.array2string(c.distortion, precision=4), res.rms_px, res.n_used,
            float(res.per_view_errors.max()),
        )
        datasets = {**c.to_datasets(), "rms_px": np.float64(res.rms_px),
                    "per_view_errors_px": res.per_view_errors}
        if res.desk_plane is not None:
            datasets["desk_plane"] = {"normal": res.desk_plane.normal,
                                      "offset_mm": np.float64(res.desk_plane.offset_mm)}
            log.info("desk plane: normal %s, %.1f mm from the camera",
                     np.array2string(res.desk_plane.normal, precision=4), res.desk_plane.offset_mm)
        word, advice = verdict(res.rms_px)
        worst = np.argsort(res.per_view_errors)[::-1][:3]
        log.log(logging.WARNING if word == "redo" else logging.INFO,
                "%dx%d frames: RMS reprojection error %.3f px: %s (%s); worst views (frame: px) %s",
                c.width, c.height, res.rms_px, word, advice,
                ", ".join(f"{res.used[k]}: {res.per_view_errors[k]:.2f}" for k in worst))
        attrs.update(source=name, n_frames_read=len(frames), n_views_used=res.n_used,
                     used_views=json.dumps(list(res.used)), verdict=word)
    art.write_artifact(p.out, "colorglove.camera", config=cfg, depends=p.depends, datasets=datasets, attrs=attrs)
    return p.out


def load_desk_plane(path: str | Path) -> DeskPlane | None:
    """The desk plane stored in a camera.h5, or None when it was calibrated without a desk view."""
    from colorglove.runtime import artifacts as art

    with art.open_artifact(path, "colorglove.camera") as a:
        if "desk_plane" not in a:
            return None
        d = a["desk_plane"]
        return DeskPlane(normal=np.asarray(d["normal"], dtype=np.float64), offset_mm=float(d["offset_mm"]))


__all__ = [
    "DEFAULT_PATTERN",
    "DEFAULT_SQUARE_MM",
    "MIN_VIEWS",
    "CalibrationResult",
    "DeskPlane",
    "board_points",
    "calibrate",
    "desk_plane_from_pose",
    "find_checkerboard",
    "frames_from",
    "load_desk_plane",
    "open_camera",
    "parse_pattern",
    "parse_size",
    "print_board",
    "summary",
    "verdict",
    "random_board_poses",
    "render_checkerboard",
    "render_checkerboard_views",
    "run",
    "source_hash",
]
