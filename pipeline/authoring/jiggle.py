"""Natural variation of finger configurations: coupled noise around one configuration
(``variations``) and smooth random finger motion with physiological coupling
(``jiggle_trajectories``: DIP follows PIP, neighbours flex together, abduction narrows as the
fingers flex).
"""

from __future__ import annotations

import math

import numpy as np

from colorglove.pipeline.authoring.fingers import (
    DIP_PIP_RATIO,
    FINGER_LOWER,
    FINGER_UPPER,
    PoseLibraryError,
    check_rng,
    clip_fingers,
    finger_slot,
)
from colorglove.runtime.hand import (
    N_FINGER_DOF,
    Finger,
    FingerDof,
)

#: Default frame rate of jiggle trajectories, frames per second (a webcam's 30 Hz).
JIGGLE_FPS = 30.0
#: Default length of one jiggle trajectory, seconds (the paper's test sequences are 10 s).
JIGGLE_SECONDS = 10.0
#: Band of the jiggle latent signals, Hz: slow enough to be smooth at 30 fps,
#: fast enough to sweep the joint range within a few seconds.
JIGGLE_FREQ_HZ = (0.04, 0.45)
#: Number of sinusoids summed per latent signal.
JIGGLE_N_SINES = 6
#: Correlation of the curl of adjacent fingers (index-middle, middle-ring, ring-little);
#: fingers k apart correlate rho**k.  Fingers share flexor tendons and muscle
#: (flexor digitorum profundus), so neighbours flex together.
NEIGHBOUR_CURL_CORRELATION = 0.65


#: Std of the DIP deviation from ratio * PIP, degrees.
DIP_NOISE_DEG = 4.0
#: Abduction narrows with MCP flexion: |abduction| scales by 1 - k * (MCP flexion / 90 deg)
#: (collateral ligaments tighten in flexion; a fist cannot spread).
ABDUCTION_NARROWING = 0.8


#: Default spread of ``variations``, degrees.
VARIATION_SIGMA_DEG = 6.0


_LONG_FINGERS = (Finger.INDEX, Finger.MIDDLE, Finger.RING, Finger.LITTLE)


def _neighbour_cholesky() -> np.ndarray:
    """(4, 4) Cholesky factor of the curl correlation of the four long fingers."""
    k = np.arange(4)
    corr = NEIGHBOUR_CURL_CORRELATION ** np.abs(k[:, None] - k[None, :])
    return np.linalg.cholesky(corr)


def variations(base: np.ndarray, n: int, rng: np.random.Generator, *, sigma_deg: float = VARIATION_SIGMA_DEG) -> np.ndarray:
    """Natural variations around one finger configuration.

    base: (20,) float, radians.  Returns (n, 20) float64, radians, within limits.

    The noise respects the hand's coupling: each long finger gets a curl
    offset shared by its MCP, PIP and DIP (neighbouring fingers' curls
    correlated, ``NEIGHBOUR_CURL_CORRELATION``), plus smaller independent
    per-joint noise; DIP noise follows 2/3 of the PIP noise; abduction noise
    shrinks as the finger flexes.  ``sigma_deg`` is the std of the per-finger
    curl offset; the per-joint and thumb terms are fractions of it.
    """
    check_rng(rng)
    base = np.asarray(base, dtype=np.float64)
    if base.shape != (N_FINGER_DOF,):
        raise PoseLibraryError(f"base must be a ({N_FINGER_DOF},) finger configuration, got shape {base.shape}")
    if int(n) != n or n < 0:
        raise PoseLibraryError(f"n must be a non-negative integer, got {n!r}")
    if not (sigma_deg >= 0.0 and math.isfinite(sigma_deg)):
        raise PoseLibraryError(f"sigma_deg must be finite and >= 0, got {sigma_deg!r}")
    n = int(n)
    sigma = math.radians(sigma_deg)
    out = np.repeat(base[None, :], n, axis=0)
    curl = (rng.standard_normal((n, 4)) @ _neighbour_cholesky().T) * sigma
    joint = rng.standard_normal((n, 4, 3)) * (0.5 * sigma)
    abd = rng.standard_normal((n, 4)) * (0.5 * sigma)
    for k, finger in enumerate(_LONG_FINGERS):
        i = finger_slot(finger, FingerDof.FLEX1)
        mcp_noise = curl[:, k] + joint[:, k, 0]
        pip_noise = curl[:, k] + joint[:, k, 1]
        dip_noise = DIP_PIP_RATIO * pip_noise + 0.5 * joint[:, k, 2]
        out[:, i + FingerDof.FLEX1] += mcp_noise
        out[:, i + FingerDof.FLEX2] += pip_noise
        out[:, i + FingerDof.FLEX3] += dip_noise
        flex_frac = np.clip(out[:, i + FingerDof.FLEX1] / (math.pi / 2.0), 0.0, 1.0)
        out[:, i + FingerDof.ABDUCT] += abd[:, k] * (1.0 - ABDUCTION_NARROWING * flex_frac)
    t = finger_slot(Finger.THUMB, FingerDof.FLEX1)
    out[:, t : t + 4] += rng.standard_normal((n, 4)) * (0.7 * sigma)
    return clip_fingers(out)


def _smooth_latents(n_frames: int, n_signals: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """(n_frames, n_signals) smooth signals of unit variance: sums of random low-frequency sinusoids."""
    t = np.arange(n_frames, dtype=np.float64) / fps
    lo, hi = JIGGLE_FREQ_HZ
    freq = rng.uniform(lo, hi, size=(n_signals, JIGGLE_N_SINES))
    phase = rng.uniform(0.0, 2.0 * math.pi, size=(n_signals, JIGGLE_N_SINES))
    amp = math.sqrt(2.0 / JIGGLE_N_SINES)  # each sinusoid has variance amp^2/2: the sum has 1
    arg = 2.0 * math.pi * t[:, None, None] * freq[None] + phase[None]
    return amp * np.sin(arg).sum(axis=2)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _one_jiggle(n_frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """One smooth coupled trajectory, (n_frames, 20) float64 radians within limits."""
    lat = _smooth_latents(n_frames, 18, fps, rng)
    lo, hi = FINGER_LOWER, FINGER_UPPER
    out = np.zeros((n_frames, N_FINGER_DOF))
    # Per-trajectory habits: how much this trajectory curls overall, how it spreads.
    bias = rng.normal(0.0, 0.8)
    gain = 1.8  # latent to logit; makes the extremes (fist, flat) common
    curl = lat[:, 0:4] @ _neighbour_cholesky().T  # neighbours flex together
    diff = lat[:, 4:8]  # MCP-vs-PIP: flat-hand bending vs hooking
    spread_common = lat[:, 8]
    spread_own = lat[:, 9:13]
    dip_noise = lat[:, 13:17] * math.radians(DIP_NOISE_DEG)
    # Fan pattern of a spread hand: index towards the thumb, ring and little away.
    fan = np.array([1.0, 0.15, -0.7, -1.0])
    for k, finger in enumerate(_LONG_FINGERS):
        i = finger_slot(finger, FingerDof.FLEX1)
        s = slice(i, i + 4)
        mcp_lo, abd_lo, pip_lo, dip_lo = lo[s]
        mcp_hi, abd_hi, pip_hi, dip_hi = hi[s]
        mcp = mcp_lo + (mcp_hi - mcp_lo) * _sigmoid(gain * (curl[:, k] + 0.6 * diff[:, k]) + bias)
        pip = pip_lo + (pip_hi - pip_lo) * _sigmoid(gain * (curl[:, k] - 0.6 * diff[:, k]) + bias)
        dip = DIP_PIP_RATIO * pip + dip_noise[:, k]
        flex_frac = np.clip(mcp / (math.pi / 2.0), 0.0, 1.0)
        half = 0.5 * (abd_hi - abd_lo)
        centre = 0.5 * (abd_hi + abd_lo)
        spread = np.tanh(0.8 * fan[k] * (spread_common + 0.5) + 0.35 * spread_own[:, k])
        abd = (centre + half * spread) * (1.0 - ABDUCTION_NARROWING * flex_frac)
        out[:, s] = np.stack([mcp, abd, pip, dip], axis=1)
    # Thumb: its own motion, partly in synergy with the overall curl (grasping).
    t = finger_slot(Finger.THUMB, FingerDof.FLEX1)
    mean_curl = curl.mean(axis=1)
    thumb_lat = lat[:, 14:18].copy()
    thumb_lat[:, 0] = 0.7 * thumb_lat[:, 0] + 0.5 * mean_curl
    thumb_lat[:, 2] = 0.7 * thumb_lat[:, 2] + 0.5 * mean_curl
    thumb_lat[:, 3] = 0.6 * thumb_lat[:, 3] + 0.6 * thumb_lat[:, 2]  # IP follows MCP
    ts = slice(t, t + 4)
    out[:, ts] = lo[ts] + (hi[ts] - lo[ts]) * _sigmoid(1.5 * thumb_lat)
    return clip_fingers(out)


def jiggle_trajectories(
    n_samples: int,
    rng: np.random.Generator,
    *,
    n_trajectories: int | None = None,
    fps: float = JIGGLE_FPS,
) -> np.ndarray:
    """Random jiggling of the fingers: smooth coupled trajectories within the limits.

    Returns (n_samples, 20) float64, radians: ``n_trajectories`` consecutive
    trajectories (default: one per ``JIGGLE_SECONDS`` of frames at ``fps``),
    each a run of frames ``1/fps`` seconds apart.  Every angle is driven by a
    latent signal that is a sum of low-frequency sinusoids
    (``JIGGLE_FREQ_HZ``), mapped through a sigmoid onto the joint range, with
    the coupling of a real hand: curls of neighbouring fingers correlated,
    MCP and PIP sharing most of a finger's curl, DIP = 2/3 PIP + small noise,
    abduction fanning the fingers and narrowing as the MCP flexes.
    """
    check_rng(rng)
    if int(n_samples) != n_samples or n_samples < 0:
        raise PoseLibraryError(f"n_samples must be a non-negative integer, got {n_samples!r}")
    if not (fps > 0.0 and math.isfinite(fps)):
        raise PoseLibraryError(f"fps must be finite and > 0, got {fps!r}")
    n_samples = int(n_samples)
    if n_trajectories is None:
        n_trajectories = max(1, int(round(n_samples / (JIGGLE_SECONDS * fps))))
    if int(n_trajectories) != n_trajectories or n_trajectories < 1:
        raise PoseLibraryError(f"n_trajectories must be a positive integer, got {n_trajectories!r}")
    n_trajectories = min(int(n_trajectories), max(n_samples, 1))
    lengths = np.full(n_trajectories, n_samples // n_trajectories)
    lengths[: n_samples % n_trajectories] += 1
    parts = [_one_jiggle(int(m), fps, rng) for m in lengths if m > 0]
    return np.concatenate(parts, axis=0) if parts else np.zeros((0, N_FINGER_DOF))


def trajectory_boundaries(n_samples: int, n_trajectories: int) -> np.ndarray:
    """Start index of each trajectory in ``jiggle_trajectories(n_samples, n_trajectories=...)``."""
    n_trajectories = min(int(n_trajectories), max(int(n_samples), 1))
    lengths = np.full(n_trajectories, n_samples // n_trajectories)
    lengths[: n_samples % n_trajectories] += 1
    return np.concatenate([[0], np.cumsum(lengths)[:-1]])
