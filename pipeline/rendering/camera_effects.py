"""Camera-realism effects for synthetic glove footage (numpy and OpenCV only).

Channel order: OpenCV's BGR for everything that is an image of the scene
(backgrounds, composites, noisy frames, video), because that is what
``cv2.VideoCapture`` gives the tracker.  The only RGB input is the
renderer's foreground (``colorglove.pipeline.rendering.gl`` returns RGB, as OpenGL does);
``composite`` converts it.  Images are ``(H, W, 3) uint8``; intensities are in
digital numbers (DN, 0..255).

A typical synthetic frame::

    bg = make_background("cluttered", rng)
    rgb, ids, mask = shaded.render(vertices, face_colors, random_lighting(rng))
    frame = composite(rgb, mask, bg, feather_px=0.6)
    frame = motion_blur(frame, velocity_px=(4.0, -1.0))   # or blend_subframes
    frame = add_sensor_noise(frame, rng)
    encode_video(frames, "seq.avi")

Webcam model, kept simple on purpose: a fixed white balance (no auto white
balance: the light's colour temperature simply tints the image, see
``color_temperature_rgb``), slight defocus, linear motion blur during the
exposure, signal-dependent Gaussian noise, MJPG/mp4v compression.

``WEBCAM_CONDITIONS`` (``apply_webcam``) go further, for test footage only: a
white-balance error from a 2,800 K to a 7,500 K cast, another colour matrix and
gamma, auto-exposure hunting, analog gain noise, 4:2:0 chroma subsampling and
heavy JPEG compression, and H.264 streaming (docs/webcam.md).  H.264 runs over
the whole clip (motion prediction smears across frames), through PyAV's
libx264 (``h264_roundtrip``): this OpenCV's FFmpeg has no H.264 encoder.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import cv2
import numpy as np

from colorglove.runtime.errors import InputError

# ---------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------

DEFAULT_WIDTH = 640  # pixels
DEFAULT_HEIGHT = 480  # pixels
READ_NOISE_DN = 1.5  # std of signal-independent read noise, DN
SHOT_NOISE_GAIN_DN = 0.04  # shot-noise variance per DN of signal (variance = gain * I), DN
KELVIN_RANGE = (1667.0, 25000.0)  # validity of the Kim et al. (2002) Planckian-locus fit, K
REFERENCE_WHITE_K = 6500.0  # colour temperature mapped to neutral (1, 1, 1)
LUMA_REC709 = np.array([0.2126, 0.7152, 0.0722])  # luminance of linear sRGB primaries
# Linear sRGB from CIE XYZ (D65), IEC 61966-2-1.
XYZ_TO_LINEAR_SRGB = np.array(
    [[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]]
)
# Skin-like chroma in OpenCV's 8-bit YCrCb (Chai and Ngan 1999): Cr, Cb ranges.
SKIN_CR_RANGE = (133, 173)
SKIN_CB_RANGE = (77, 127)
VIDEO_FOURCC = {".avi": "MJPG", ".mp4": "mp4v"}  # both write and read back in opencv-python-headless here


class BackgroundKind(StrEnum):
    PLAIN = "plain"  # smooth desaturated wall/desk colour with a gentle gradient
    CLUTTERED = "cluttered"  # desk scene: objects, skin, small saturated distractors, text
    IMAGE = "image"  # a given photo, resized to cover and randomly cropped


class EffectInputError(InputError):
    """An argument to an effect has the wrong shape, dtype or value."""


# ---------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------


def _check_image(img: np.ndarray, name: str = "img") -> np.ndarray:
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise EffectInputError(
            f"expected {name} as an HxWx3 uint8 image, got shape {img.shape} dtype {img.dtype}"
        )
    return img


def _to_u8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------
# Light colour
# ---------------------------------------------------------------------------


def _planckian_xy(kelvin: float) -> tuple[float, float]:
    """CIE 1931 xy of a blackbody (Kim et al. 2002 cubic-spline fit)."""
    t = float(kelvin)
    if t <= 4000.0:
        x = -0.2661239e9 / t**3 - 0.2343589e6 / t**2 + 0.8776956e3 / t + 0.179910
    else:
        x = -3.0258469e9 / t**3 + 2.1070379e6 / t**2 + 0.2226347e3 / t + 0.240390
    if t <= 2222.0:
        y = -1.1063814 * x**3 - 1.34811020 * x**2 + 2.18555832 * x - 0.20219683
    elif t <= 4000.0:
        y = -0.9549476 * x**3 - 1.37418593 * x**2 + 2.09137015 * x - 0.16748867
    else:
        y = 3.0817580 * x**3 - 5.87338670 * x**2 + 3.75112997 * x - 0.37001483
    return x, y


def _blackbody_linear_rgb(kelvin: float) -> np.ndarray:
    x, y = _planckian_xy(kelvin)
    xyz = np.array([x / y, 1.0, (1.0 - x - y) / y])
    return np.clip(XYZ_TO_LINEAR_SRGB @ xyz, 0.0, None)


def color_temperature_rgb(kelvin: float) -> np.ndarray:
    """Colour of a blackbody light as ``(3,) float32`` linear-sRGB multipliers, R, G, B.

    Normalized so that ``REFERENCE_WHITE_K`` (6500 K) is exactly (1, 1, 1)
    and every temperature has Rec. 709 luminance 1 (intensity is a separate
    knob): 2700 K is about (1.4, 0.95, 0.5), 10000 K bluish.  Multiply linear
    albedo by it to light a scene; a camera with fixed daylight white balance
    records that tint.  Divide by it for white-balance gains.
    """
    k = float(kelvin)
    if not KELVIN_RANGE[0] <= k <= KELVIN_RANGE[1]:
        raise EffectInputError(f"kelvin must be in [{KELVIN_RANGE[0]}, {KELVIN_RANGE[1]}], got {kelvin}")
    rgb = _blackbody_linear_rgb(k) / _blackbody_linear_rgb(REFERENCE_WHITE_K)
    return (rgb / float(LUMA_REC709 @ rgb)).astype(np.float32)


# ---------------------------------------------------------------------------
# Backgrounds
# ---------------------------------------------------------------------------


def _hsv_to_bgr(h: float, s: float, v: float) -> np.ndarray:
    """h in [0, 1), s, v in [0, 1] -> (3,) float BGR in DN."""
    # Float HSV in OpenCV: H in degrees [0, 360), S and V in [0, 1].
    hsv = np.array([[[h * 360.0, s, v]]], np.float32)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0].astype(np.float64) * 255.0


def _plain(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    base = _hsv_to_bgr(rng.uniform(0, 1), rng.uniform(0.03, 0.25), rng.uniform(0.35, 0.85))
    # Gentle linear gradient in a random direction (light falling off across
    # the wall) and a mild vignette: +-15 % brightness at most.
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    xx = (xx - width / 2) / max(width, height)
    yy = (yy - height / 2) / max(width, height)
    angle = rng.uniform(0, 2 * np.pi)
    ramp = np.cos(angle) * xx + np.sin(angle) * yy
    gain = 1.0 + rng.uniform(0.05, 0.3) * ramp - rng.uniform(0.0, 0.25) * (xx**2 + yy**2)
    return (gain[..., None] * base[None, None, :]).astype(np.float32)


def _skin_bgr(rng: np.random.Generator) -> np.ndarray:
    """A skin tone (BGR, DN) that passes ``skin_like_mask``, by rejection."""
    while True:
        ycrcb = np.array([[[rng.uniform(70, 215), rng.uniform(140, 166), rng.uniform(92, 120)]]], np.float32)
        bgr = cv2.cvtColor(ycrcb.astype(np.uint8), cv2.COLOR_YCrCb2BGR)
        if skin_like_mask(bgr)[0, 0]:
            return bgr[0, 0].astype(np.float64)


def _cluttered(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    img = _plain(rng, width, height)
    scale = min(width, height)

    def muted() -> tuple:
        return tuple(
            float(c) for c in _hsv_to_bgr(rng.uniform(0, 1), rng.uniform(0.0, 0.45), rng.uniform(0.15, 0.95))
        )

    # Soft out-of-focus blobs (shadows, far objects): drawn in a layer, blurred, blended.
    layer = np.zeros_like(img)
    alpha = np.zeros((height, width), np.float32)
    for _ in range(rng.integers(2, 6)):
        c = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        r = int(rng.uniform(0.08, 0.25) * scale)
        cv2.circle(layer, c, r, muted(), -1)
        cv2.circle(alpha, c, r, float(rng.uniform(0.3, 0.8)), -1)
    k = int(0.1 * scale) | 1
    layer, alpha = cv2.GaussianBlur(layer, (k, k), 0), cv2.GaussianBlur(alpha, (k, k), 0)[..., None]
    img = img * (1 - alpha) + layer * alpha
    # Desk objects: papers, books, a keyboard (rotated rectangles), mugs (ellipses).
    for _ in range(rng.integers(4, 10)):
        centre = (rng.uniform(0, width), rng.uniform(0, height))
        size = (rng.uniform(0.05, 0.4) * scale, rng.uniform(0.05, 0.3) * scale)
        box = cv2.boxPoints((centre, size, rng.uniform(0, 180))).astype(np.int32)
        cv2.fillPoly(img, [box], muted(), lineType=cv2.LINE_AA)
    for _ in range(rng.integers(2, 5)):
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        axes = (int(rng.uniform(0.03, 0.12) * scale), int(rng.uniform(0.03, 0.12) * scale))
        cv2.ellipse(img, centre, axes, rng.uniform(0, 180), 0, 360, muted(), -1, cv2.LINE_AA)
    # Skin: the user's other arm, a face at the edge of the view.
    for _ in range(rng.integers(1, 3)):
        centre = (int(rng.uniform(0.1, 0.9) * width), int(rng.uniform(0.1, 0.9) * height))
        axes = (int(rng.uniform(0.08, 0.2) * scale), int(rng.uniform(0.05, 0.12) * scale))
        cv2.ellipse(img, centre, axes, rng.uniform(0, 180), 0, 360, tuple(_skin_bgr(rng)), -1, cv2.LINE_AA)
    # Small saturated distractors, like glove colours but small (pens, stickers, LEDs).
    for _ in range(rng.integers(3, 8)):
        colour = tuple(
            float(c) for c in _hsv_to_bgr(rng.uniform(0, 1), rng.uniform(0.8, 1.0), rng.uniform(0.7, 1.0))
        )
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        if rng.uniform() < 0.5:
            cv2.circle(img, centre, int(rng.uniform(0.005, 0.025) * scale), colour, -1, cv2.LINE_AA)
        else:
            end = (
                centre[0] + int(rng.uniform(-0.08, 0.08) * scale),
                centre[1] + int(rng.uniform(-0.08, 0.08) * scale),
            )
            cv2.line(img, centre, end, colour, int(rng.integers(2, 5)), cv2.LINE_AA)
    # Text-like edges: printed lines of characters and ruled lines
    # (cv2.putText draws on 8-bit images only).
    img = _to_u8(img)
    letters = np.array(list("abcdefghijklmnopqrstuvwxyz0123456789  "))
    for _ in range(rng.integers(3, 9)):
        text = "".join(rng.choice(letters, size=int(rng.integers(4, 18))))
        org = (int(rng.integers(0, width)), int(rng.integers(10, height)))
        ink = float(rng.uniform(10, 70))
        cv2.putText(
            img,
            text,
            org,
            cv2.FONT_HERSHEY_SIMPLEX,
            float(rng.uniform(0.3, 0.8)),
            (ink, ink, ink),
            1,
            cv2.LINE_AA,
        )
    for _ in range(rng.integers(1, 4)):
        p0 = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        p1 = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.line(img, p0, p1, muted(), 1, cv2.LINE_AA)
    # Slight defocus of the whole scene (the camera focuses on the hand).
    return cv2.GaussianBlur(img.astype(np.float32), (0, 0), float(rng.uniform(0.4, 1.0)))


def _from_image(image: np.ndarray, rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    _check_image(image, "image")
    h0, w0 = image.shape[:2]
    scale = max(width / w0, height / h0) * rng.uniform(1.0, 1.25)  # cover, with a little random zoom
    w1, h1 = max(width, int(np.ceil(w0 * scale))), max(height, int(np.ceil(h0 * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (w1, h1), interpolation=interp)
    x0 = int(rng.integers(0, w1 - width + 1))
    y0 = int(rng.integers(0, h1 - height + 1))
    return resized[y0 : y0 + height, x0 : x0 + width].astype(np.float32)


def make_background(
    kind: str | BackgroundKind,
    rng: np.random.Generator,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    image: np.ndarray | None = None,
) -> np.ndarray:
    """A background frame, ``(height, width, 3) uint8`` BGR.

    ``kind``: ``"plain"``, ``"cluttered"`` or ``"image"`` (``BackgroundKind``);
    ``"image"`` needs ``image`` (``(h, w, 3)`` uint8 BGR or ``(h, w)`` gray),
    which is resized to cover the frame and randomly cropped.
    """
    try:
        kind = BackgroundKind(kind)
    except ValueError:
        raise EffectInputError(
            f"unknown background kind {kind!r}: expected one of {[k.value for k in BackgroundKind]}"
        ) from None
    if int(width) != width or int(height) != height or width < 8 or height < 8:
        raise EffectInputError(f"background size must be integers >= 8, got {width}x{height}")
    width, height = int(width), int(height)
    if kind is BackgroundKind.IMAGE:
        if image is None:
            raise EffectInputError("kind='image' needs an image")
        out = _from_image(image, rng, width, height)
    elif image is not None:
        raise EffectInputError(f"image is only used with kind='image', got kind={kind.value!r}")
    elif kind is BackgroundKind.PLAIN:
        out = _plain(rng, width, height)
    else:
        out = _cluttered(rng, width, height)
    return _to_u8(out)


def skin_like_mask(bgr: np.ndarray) -> np.ndarray:
    """``(H, W) bool``: pixels whose YCrCb chroma is in the skin range (Chai and Ngan)."""
    ycrcb = cv2.cvtColor(_check_image(bgr, "bgr"), cv2.COLOR_BGR2YCrCb)
    cr, cb = ycrcb[..., 1], ycrcb[..., 2]
    return (
        (cr >= SKIN_CR_RANGE[0])
        & (cr <= SKIN_CR_RANGE[1])
        & (cb >= SKIN_CB_RANGE[0])
        & (cb <= SKIN_CB_RANGE[1])
    )


# ---------------------------------------------------------------------------
# Compositing and camera effects
# ---------------------------------------------------------------------------


def composite(
    fg_rgb: np.ndarray, mask: np.ndarray, background_bgr: np.ndarray, *, feather_px: float = 0.0
) -> np.ndarray:
    """Put a rendered foreground over a background; returns ``(H, W, 3) uint8`` BGR.

    ``fg_rgb (H, W, 3) uint8`` RGB (the renderer's order); ``mask (H, W)``
    bool, or float alpha in [0, 1]; ``background_bgr (H, W, 3) uint8`` BGR.
    ``feather_px`` > 0 blurs a hard mask with a Gaussian of that sigma
    (pixels) so the silhouette is not unnaturally sharp; the glove's pixels
    then blend with the background at the edge as a real lens does.
    """
    fg = _check_image(fg_rgb, "fg_rgb")
    bg = _check_image(background_bgr, "background_bgr")
    mask = np.asarray(mask)
    if fg.shape != bg.shape or mask.shape != fg.shape[:2]:
        raise EffectInputError(f"shapes differ: fg {fg.shape}, mask {mask.shape}, background {bg.shape}")
    alpha = mask.astype(np.float32)
    if mask.dtype != bool and (alpha.min() < 0 or alpha.max() > 1):
        raise EffectInputError(f"alpha mask must be in [0, 1], got range [{alpha.min()}, {alpha.max()}]")
    if feather_px < 0:
        raise EffectInputError(f"feather_px must be >= 0, got {feather_px}")
    if feather_px > 0:
        alpha = cv2.GaussianBlur(alpha, (0, 0), float(feather_px))
    fg_bgr = fg[..., ::-1].astype(np.float32)
    a = alpha[..., None]
    return _to_u8(fg_bgr * a + bg.astype(np.float32) * (1.0 - a))


def add_sensor_noise(
    img: np.ndarray,
    rng: np.random.Generator,
    sigma: float = READ_NOISE_DN,
    shot_gain: float = SHOT_NOISE_GAIN_DN,
) -> np.ndarray:
    """Signal-dependent Gaussian sensor noise; ``(H, W, 3) uint8`` in and out.

    Per pixel and channel, noise ~ N(0, sigma^2 + shot_gain * I) with I the
    value in DN: ``sigma`` is the read noise (DN), ``shot_gain`` the
    shot-noise variance per DN (a Gaussian stand-in for Poisson photon
    noise after gain).  Defaults give about 1.5 DN in the dark and 3.5 DN at
    I = 250.
    """
    img = _check_image(img)
    if sigma < 0 or shot_gain < 0:
        raise EffectInputError(f"sigma and shot_gain must be >= 0, got {sigma}, {shot_gain}")
    x = img.astype(np.float32)
    std = np.sqrt(np.float32(sigma) ** 2 + np.float32(shot_gain) * x)
    return _to_u8(x + std * rng.standard_normal(x.shape, dtype=np.float32))


def motion_blur(img: np.ndarray, velocity_px: Sequence[float]) -> np.ndarray:
    """Linear motion blur: ``(H, W, 3) uint8`` in and out.

    ``velocity_px = (dx, dy)``: image displacement during the exposure, in
    pixels (x right, y down).  The kernel is a line segment of that length and
    direction centred on the pixel, drawn with sub-pixel accuracy.  This blurs
    the whole frame uniformly (as a camera pan does); for a hand moving over
    a still background, render two or three sub-frame poses and average them
    with ``blend_subframes`` instead.
    """
    img = _check_image(img)
    v = np.asarray(velocity_px, np.float64)
    if v.shape != (2,) or not np.isfinite(v).all():
        raise EffectInputError(f"velocity_px must be (dx, dy) finite pixels, got {velocity_px}")
    length = float(np.hypot(*v))
    if length < 0.5:  # under half a pixel: invisible
        return img.copy()
    half = int(np.ceil(length / 2)) + 1
    size = 2 * half + 1
    kernel = np.zeros((size, size), np.float32)
    # Bilinear splat of points spaced 0.25 px along the segment.
    n = max(2, int(np.ceil(length * 4)) + 1)
    t = np.linspace(-0.5, 0.5, n)
    xs, ys = half + t * v[0], half + t * v[1]
    x0, y0 = np.floor(xs).astype(int), np.floor(ys).astype(int)
    fx, fy = xs - x0, ys - y0
    for dx, dy, w in (
        (0, 0, (1 - fx) * (1 - fy)),
        (1, 0, fx * (1 - fy)),
        (0, 1, (1 - fx) * fy),
        (1, 1, fx * fy),
    ):
        np.add.at(kernel, (y0 + dy, x0 + dx), w.astype(np.float32))
    kernel /= kernel.sum()
    out = cv2.filter2D(img.astype(np.float32), -1, kernel, borderType=cv2.BORDER_REFLECT)
    return _to_u8(out)


def blend_subframes(frames: Sequence[np.ndarray]) -> np.ndarray:
    """Average sub-frame images (e.g. 2-3 composites of poses spread over the
    exposure) into one motion-blurred frame, ``(H, W, 3) uint8``."""
    if len(frames) == 0:
        raise EffectInputError("blend_subframes needs at least one frame")
    stack = [_check_image(f, "frame") for f in frames]
    if any(f.shape != stack[0].shape for f in stack):
        raise EffectInputError(f"sub-frames differ in shape: {[f.shape for f in stack]}")
    return _to_u8(np.mean(np.stack(stack).astype(np.float32), axis=0))


# ---------------------------------------------------------------------------
# Video
# ---------------------------------------------------------------------------


def encode_video(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float = 30.0) -> Path:
    """Write BGR frames to a video file and return its path.

    The codec follows the suffix: ``.avi`` -> MJPG (near-lossless at
    OpenCV's default quality, what most webcams deliver), ``.mp4`` -> mp4v.
    Both write and read back with ``cv2.VideoCapture`` in
    opencv-python-headless here (H.264 does not: no encoder).  All frames
    must be ``(H, W, 3) uint8`` of one size.  The file is written under a
    temporary name and renamed, so a killed run leaves no half video.
    """
    path = Path(path)
    fourcc = VIDEO_FOURCC.get(path.suffix.lower())
    if fourcc is None:
        raise EffectInputError(f"video suffix must be one of {sorted(VIDEO_FOURCC)}, got {path.name!r}")
    if not fps > 0:
        raise EffectInputError(f"fps must be > 0, got {fps}")
    tmp = path.with_name(path.stem + ".partial" + path.suffix)
    writer = None
    size = None
    n = 0
    try:
        for frame in frames:
            frame = _check_image(frame, "frame")
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*fourcc), float(fps), size)
                if not writer.isOpened():
                    raise EffectInputError(f"cv2.VideoWriter cannot open {tmp} with fourcc {fourcc}")
            elif (frame.shape[1], frame.shape[0]) != size:
                raise EffectInputError(
                    f"frame {n} is {frame.shape[1]}x{frame.shape[0]}, expected {size[0]}x{size[1]}"
                )
            writer.write(np.ascontiguousarray(frame))
            n += 1
        if writer is None:
            raise EffectInputError("encode_video got no frames")
        writer.release()
        writer = None
        os.replace(tmp, path)
    finally:
        if writer is not None:
            writer.release()
        if tmp.exists():
            tmp.unlink()
    return path


# ---------------------------------------------------------------------------
# Webcam colour (test conditions, never training material)
# ---------------------------------------------------------------------------

#: The camera colour matrix of the ``matrix`` condition (linear RGB -> linear RGB, rows sum to 1
#: so white stays white): strong over-saturation and a hue twist (red towards magenta, green
#: towards yellow), as cheap sensors' colour correction does; the default pipeline has none.
OTHER_COLOR_MATRIX = (
    (1.45, -0.30, -0.15),
    (-0.20, 1.35, -0.15),
    (0.05, -0.40, 1.35),
)
#: The rendered frames are sRGB encoded (IEC 61966-2-1); a webcam's own transfer curve differs.
SRGB_GAMMA_NOMINAL = 2.2


@dataclass(frozen=True)
class WebcamModel:
    """What one webcam does to colour, applied to a finished sRGB frame (``apply_webcam``).

    white_balance_k: a white-balance error, as the cast a light of K kelvin gives a camera
        balanced for daylight: the frame (already lit by the scene's own 2,700-6,500 K light) is
        multiplied by ``color_temperature_rgb(K)`` in linear RGB (6500 K: no change; 2800 K:
        orange, about (1.4, 0.95, 0.5); 7500 K: slightly blue), as a camera whose auto white
        balance settled on the wrong white does.
    color_matrix: (3, 3) linear-RGB matrix applied after white balance (None: identity).
    gamma: the camera's transfer curve, a pure power ``1 / gamma`` (None: the sRGB curve).
    exposure_ev: fixed exposure change, stops (EV; -1 halves the light).
    auto_exposure_ev / auto_exposure_period_s: auto exposure hunting: a sinusoidal exposure
        change of that amplitude (EV) and period (s), from a random phase.
    gain_noise: the sensor noise's standard deviation as a multiple of the default
        (``add_sensor_noise``): an analog gain raised in a dim room amplifies noise.
    chroma_subsampling: 4:2:0 (Cr and Cb at half resolution in both axes), as USB webcams' YUV modes.
    jpeg_quality: per-frame JPEG at this quality (1..100), what MJPG webcams send (None: none).
    h264_crf: the clip through H.264 at this constant rate factor (0..51, higher: coarser; None: none),
        what webcams streaming H.264 send.  Not per frame: ``h264_roundtrip`` over the clip's frames.
    """

    name: str
    white_balance_k: float = REFERENCE_WHITE_K
    color_matrix: tuple[tuple[float, float, float], ...] | None = None
    gamma: float | None = None
    exposure_ev: float = 0.0
    auto_exposure_ev: float = 0.0
    auto_exposure_period_s: float = 4.0
    gain_noise: float = 1.0
    chroma_subsampling: bool = False
    jpeg_quality: int | None = None
    h264_crf: int | None = None
    description: str = ""

    def __post_init__(self):
        if not KELVIN_RANGE[0] <= self.white_balance_k <= KELVIN_RANGE[1]:
            raise EffectInputError(f"white_balance_k must be in {KELVIN_RANGE} K, got {self.white_balance_k}")
        if self.color_matrix is not None and np.asarray(self.color_matrix).shape != (3, 3):
            raise EffectInputError(f"color_matrix must be 3x3, got {np.asarray(self.color_matrix).shape}")
        if self.gamma is not None and not 1.0 <= self.gamma <= 3.0:
            raise EffectInputError(f"gamma must be in [1, 3], got {self.gamma}")
        if self.gain_noise < 1.0:
            raise EffectInputError(f"gain_noise must be >= 1 (the default noise is already in), got {self.gain_noise}")
        if self.auto_exposure_period_s <= 0:
            raise EffectInputError(f"auto_exposure_period_s must be > 0, got {self.auto_exposure_period_s}")
        if self.jpeg_quality is not None and not 1 <= self.jpeg_quality <= 100:
            raise EffectInputError(f"jpeg_quality must be 1..100, got {self.jpeg_quality}")
        if self.h264_crf is not None and not 0 <= self.h264_crf <= 51:
            raise EffectInputError(f"h264_crf must be 0..51, got {self.h264_crf}")


#: The ``h264`` condition's rate factor: x264's default is 23 ("visually lossless"); 35 is what a
#: webcam streaming 640x480 at about 0.5 Mbit/s over a busy link looks like (blocky, smeared colour).
H264_CRF = 35

#: Named test conditions (``colorglove synth --webcam NAME``; the bench's webcam section).
#: Each also carries what every cheap webcam does (4:2:0, MJPG at quality ~85, a little
#: auto-exposure hunting) unless its point is to do more of it.
WEBCAM_CONDITIONS: dict[str, WebcamModel] = {
    m.name: m
    for m in (
        WebcamModel("warm", white_balance_k=2800.0, auto_exposure_ev=0.15, chroma_subsampling=True,
                    jpeg_quality=85, description="white balance off by a 2,800 K cast (orange)"),
        WebcamModel("cool", white_balance_k=7500.0, auto_exposure_ev=0.15, chroma_subsampling=True,
                    jpeg_quality=85, description="white balance off by a 7,500 K cast (blue)"),
        WebcamModel("dim", exposure_ev=-1.3, gain_noise=4.0, auto_exposure_ev=0.2, chroma_subsampling=True,
                    jpeg_quality=85, description="dim room: 1.3 stops under, 4x gain noise"),
        WebcamModel("matrix", color_matrix=OTHER_COLOR_MATRIX, gamma=1.8, chroma_subsampling=True,
                    jpeg_quality=85, description="another colour matrix (over-saturated, hue twist) and gamma 1.8"),
        WebcamModel("exposure", auto_exposure_ev=0.7, auto_exposure_period_s=3.0, chroma_subsampling=True,
                    jpeg_quality=85, description="auto exposure hunting +-0.7 EV over 3 s"),
        WebcamModel("compressed", chroma_subsampling=True, jpeg_quality=12,
                    description="heavy compression: 4:2:0 and JPEG quality 12"),
        WebcamModel("h264", auto_exposure_ev=0.15, h264_crf=H264_CRF,
                    description=f"H.264 streaming: x264 at CRF {H264_CRF}, 4:2:0, motion prediction"),
    )
}


def h264_roundtrip(frames: Iterable[np.ndarray], crf: int, fps: float = 30.0) -> Iterable[np.ndarray]:
    """Encode ``frames`` (BGR ``(H, W, 3) uint8``, one size) as H.264 and decode them again, in step:
    one frame out per frame in, in order (x264 ``zerolatency``: no B-frames, no look-ahead; one thread,
    so the same frames give the same bytes).  Needs PyAV (``av``, the ``build`` extra)."""
    try:
        import av
    except ImportError:
        raise EffectInputError("the h264 webcam condition needs PyAV: pip install av (the build extra)") from None
    from fractions import Fraction

    enc = dec = None
    for n, frame in enumerate(frames):
        frame = _check_image(frame, "frame")
        if enc is None:
            h, w = frame.shape[:2]
            if w % 2 or h % 2:
                raise EffectInputError(f"H.264 4:2:0 needs an even frame size, got {w}x{h}")
            enc = av.CodecContext.create("libx264", "w")
            enc.width, enc.height, enc.pix_fmt = w, h, "yuv420p"
            enc.time_base = Fraction(1, max(1, round(fps)))
            enc.options = {"crf": str(int(crf)), "preset": "veryfast", "tune": "zerolatency", "threads": "1"}
            enc.thread_count = 1
            dec = av.CodecContext.create("h264", "r")
            dec.thread_count = 1
        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="bgr24").reformat(format="yuv420p")
        vf.pts = n
        for packet in enc.encode(vf):
            for out in dec.decode(packet):
                yield out.to_ndarray(format="bgr24")
    if enc is not None:
        for packet in enc.encode(None):
            for out in dec.decode(packet):
                yield out.to_ndarray(format="bgr24")
        for out in dec.decode(None):
            yield out.to_ndarray(format="bgr24")


def webcam_condition(name: str) -> WebcamModel:
    """The ``WEBCAM_CONDITIONS`` entry called ``name``; ``EffectInputError`` naming the known ones."""
    try:
        return WEBCAM_CONDITIONS[name]
    except KeyError:
        raise EffectInputError(f"unknown webcam condition {name!r}; known: {', '.join(WEBCAM_CONDITIONS)}") from None


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] -> linear light in [0, 1] (IEC 61966-2-1), float32."""
    x = np.asarray(x, np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Linear light in [0, 1] -> sRGB-encoded values in [0, 1], float32."""
    x = np.clip(np.asarray(x, np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, x * 12.92, 1.055 * x ** (1 / 2.4) - 0.055).astype(np.float32)


def chroma_subsample(img: np.ndarray) -> np.ndarray:
    """4:2:0 chroma subsampling: ``(H, W, 3) uint8`` BGR in and out; Cr and Cb averaged over
    2x2 blocks and interpolated back, luma untouched (colour bleeds across sharp patch seams)."""
    img = _check_image(img)
    h, w = img.shape[:2]
    ycc = cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb)
    small = cv2.resize(ycc[..., 1:], ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA)
    ycc[..., 1:] = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    return cv2.cvtColor(ycc, cv2.COLOR_YCrCb2BGR)


def jpeg_roundtrip(img: np.ndarray, quality: int) -> np.ndarray:
    """Encode as JPEG at ``quality`` (1..100) and decode: ``(H, W, 3) uint8`` BGR in and out."""
    img = _check_image(img)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise EffectInputError(f"cv2.imencode failed at JPEG quality {quality}")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def apply_webcam(img: np.ndarray, model: WebcamModel, rng: np.random.Generator, time_s: float = 0.0,
                 phase: float = 0.0) -> np.ndarray:
    """One frame through ``model``'s webcam: ``(H, W, 3) uint8`` BGR (sRGB encoded) in and out.

    In linear RGB: exposure (fixed and hunting at ``time_s`` seconds, from ``phase`` radians),
    white-balance gains, colour matrix; then the camera's transfer curve, extra gain noise
    (``rng``), 4:2:0 chroma and JPEG.  A model with every knob at its default returns the frame
    unchanged (bit for bit).
    """
    img = _check_image(img)
    out = img
    ev = model.exposure_ev + model.auto_exposure_ev * np.sin(2 * np.pi * time_s / model.auto_exposure_period_s + phase)
    colour = (ev != 0.0 or model.white_balance_k != REFERENCE_WHITE_K or model.color_matrix is not None
              or model.gamma is not None)
    if colour:
        lin = srgb_to_linear(img[..., ::-1].astype(np.float32) / 255.0)  # RGB, linear
        gains = np.float32(2.0**ev) * color_temperature_rgb(model.white_balance_k)
        lin = lin * gains
        if model.color_matrix is not None:
            lin = lin @ np.asarray(model.color_matrix, np.float32).T
        lin = np.clip(lin, 0.0, 1.0)
        enc = linear_to_srgb(lin) if model.gamma is None else lin ** np.float32(1.0 / model.gamma)
        out = _to_u8(enc[..., ::-1] * 255.0)
    if model.gain_noise > 1.0:
        # The default noise is in the frame already; adding independent noise of variance
        # (k^2 - 1) times the default gives k times the default standard deviation in total.
        k2 = model.gain_noise**2 - 1.0
        out = add_sensor_noise(out, rng, sigma=READ_NOISE_DN * np.sqrt(k2), shot_gain=SHOT_NOISE_GAIN_DN * k2)
    if model.chroma_subsampling:
        out = chroma_subsample(out)
    if model.jpeg_quality is not None:
        out = jpeg_roundtrip(out, model.jpeg_quality)
    return out
