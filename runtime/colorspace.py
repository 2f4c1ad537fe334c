"""Colour spaces: sRGB (8-bit camera values) -> linear RGB -> CIE XYZ -> Chong.

The glove's colours are classified in the perceptual colour space of Chong,
Gortler and Zickler (SIGGRAPH 2008), in which a change of illuminant
brightness or colour is (nearly) a translation.  From CIE XYZ (column vector
``x``, D65 white, Y of the white point = 1)::

    c = A @ ln(max(B @ x, CHONG_EPS))

with the matrices ``CHONG_A`` and ``CHONG_B`` below, exactly as restated in
docs/method.md section 3.  ``B @ x`` can be zero (black) or, for colours outside the
camera gamut, slightly negative; it is clamped to ``CHONG_EPS`` before the
logarithm.

Conventions
-----------
- 8-bit images are OpenCV's BGR channel order, ``uint8``; every other array
  here is RGB order, channels last, ``float32`` unless stated.
- Linear RGB and XYZ are relative: 0 = black, 1 = the display's white
  (sRGB code 255 on every channel), dimensionless.
- Chong coordinates are dimensionless; for 8-bit sRGB input they lie within
  roughly +-250 (the log is clamped at ``ln(CHONG_EPS)``).

Only numpy is used here (this module is on the runtime floor).
"""

from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------

#: Largest 8-bit code value (sRGB white), dimensionless.
U8_MAX = 255.0

#: sRGB transfer function (IEC 61966-2-1): encoded value at which the curve
#: switches from linear to the power law (encoded units, 0..1).
SRGB_LINEAR_THRESHOLD = 0.04045
#: Slope of the linear toe of the sRGB curve (encoded / linear).
SRGB_LINEAR_SLOPE = 12.92
#: Offset and exponent of the power-law part of the sRGB curve.
SRGB_OFFSET = 0.055
SRGB_GAMMA = 2.4

#: Linear sRGB (D65) -> CIE XYZ (D65, Y_white = 1); rows X, Y, Z, columns R, G, B.
#: IEC 61966-2-1 primaries, the usual 7-digit form (Lindbloom).
SRGB_TO_XYZ = np.array(
    [
        [0.4124564, 0.3575761, 0.1804375],
        [0.2126729, 0.7151522, 0.0721750],
        [0.0193339, 0.1191920, 0.9503041],
    ],
    dtype=np.float64,
)

#: Chong et al. 2008: XYZ -> a sensor-like basis in which illuminant changes
#: are diagonal (dimensionless).
CHONG_B = np.array(
    [
        [0.9465229, 0.2946927, -0.1313419],
        [-0.1179179, 0.9929960, 0.007371554],
        [0.09230461, -0.04645794, 0.9946464],
    ],
    dtype=np.float64,
)

#: Chong et al. 2008: log-sensor responses -> perceptual coordinates
#: (dimensionless).
CHONG_A = np.array(
    [
        [27.07439, -22.80783, -1.806681],
        [-5.646736, -7.722125, 12.86503],
        [-4.163133, -4.579428, -4.576049],
    ],
    dtype=np.float64,
)

#: Clamp applied to ``B @ x`` before the log (relative XYZ units, white = 1).
#: 1e-3 is about the linear value of sRGB code 3/255 (1/255 is 3e-4): below
#: it an 8-bit camera reports sensor noise, not colour, so every darker
#: response is treated alike instead of letting ln() blow noise up towards
#: -inf.  It also keeps Chong coordinates bounded (|c| < ~250).
CHONG_EPS = 1e-3


def _srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """sRGB transfer function inverse on floats in 0..1 (any shape)."""
    return np.where(
        encoded <= SRGB_LINEAR_THRESHOLD,
        encoded / SRGB_LINEAR_SLOPE,
        ((encoded + SRGB_OFFSET) / (1.0 + SRGB_OFFSET)) ** SRGB_GAMMA,
    )


#: Linear value of every 8-bit code, (256,) float32: uint8 input is decoded
#: by table lookup (exactly the float formula, evaluated once).
_SRGB_U8_TO_LINEAR = _srgb_decode(np.arange(256, dtype=np.float64) / U8_MAX).astype(np.float32)


def srgb_to_linear(values: np.ndarray) -> np.ndarray:
    """Decode sRGB values to linear light.

    values: any shape; ``uint8`` codes 0..255, or floats with 1.0 = white
        (values outside 0..1 follow the same formula).
    Returns: same shape, float32 linear values, 0 = black, 1 = white.
    """
    values = np.asarray(values)
    if values.dtype == np.uint8:
        return _SRGB_U8_TO_LINEAR[values]
    if not np.issubdtype(values.dtype, np.floating):
        raise TypeError(f"expected uint8 codes or floats in 0..1, got dtype {values.dtype}")
    return _srgb_decode(values.astype(np.float64)).astype(np.float32)


def _check_last_axis3(name: str, arr: np.ndarray) -> None:
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f"expected {name} with a last axis of length 3, got shape {arr.shape}")


def linear_rgb_to_xyz(rgb: np.ndarray) -> np.ndarray:
    """Linear sRGB (D65) -> CIE XYZ (D65).

    rgb: (..., 3) float, linear RGB order, white = (1, 1, 1).
    Returns: (..., 3) float32 XYZ, Y of white = 1.
    """
    rgb = np.asarray(rgb, dtype=np.float32)
    _check_last_axis3("rgb", rgb)
    return rgb @ SRGB_TO_XYZ.T.astype(np.float32)


def xyz_to_chong(xyz: np.ndarray, *, eps: float = CHONG_EPS) -> np.ndarray:
    """CIE XYZ -> Chong et al. 2008 coordinates: ``c = A @ ln(max(B @ x, eps))``.

    xyz: (..., 3) float, relative XYZ (Y of white = 1).
    eps: clamp on ``B @ x`` before the log, same units as ``xyz``; must be > 0.
    Returns: (..., 3) float32 Chong coordinates (dimensionless).
    """
    if not eps > 0:
        raise ValueError(f"eps must be > 0, got {eps!r}")
    xyz = np.asarray(xyz, dtype=np.float32)
    _check_last_axis3("xyz", xyz)
    sensor = xyz @ CHONG_B.T.astype(np.float32)
    np.maximum(sensor, np.float32(eps), out=sensor)
    np.log(sensor, out=sensor)
    return sensor @ CHONG_A.T.astype(np.float32)


def bgr_to_chong(image_bgr: np.ndarray, *, eps: float = CHONG_EPS) -> np.ndarray:
    """8-bit BGR pixels (an image or a list of pixels) -> Chong coordinates.

    image_bgr: (H, W, 3) or (M, 3) uint8, OpenCV BGR order, sRGB-encoded.
    Returns: same leading shape, (..., 3) float32 Chong coordinates.
    """
    image_bgr = np.asarray(image_bgr)
    if image_bgr.dtype != np.uint8 or image_bgr.ndim not in (2, 3) or image_bgr.shape[-1] != 3:
        raise ValueError(
            f"expected an HxWx3 (or Mx3) uint8 BGR array, got shape {image_bgr.shape} dtype {image_bgr.dtype}"
        )
    rgb_linear = srgb_to_linear(image_bgr[..., ::-1])
    return xyz_to_chong(linear_rgb_to_xyz(rgb_linear), eps=eps)
