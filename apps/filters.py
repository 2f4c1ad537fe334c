"""A one-euro filter (Casiez, Roussel and Vogel, CHI 2012) for the applications' hand input.

The tracker's keypoints jitter from frame to frame (SPEC 7: millimetres across the image,
centimetres in depth); an application that thresholds them (a foot landing, a grasp
closing) sees every wobble as an event.  The one-euro filter is a first-order low-pass
whose cutoff rises with the signal's speed: slow, jittery motion is smoothed hard
(cutoff ``min_cutoff_hz``), fast motion passes with little lag (the cutoff grows by
``beta`` Hz per unit of speed).  It needs no knowledge of the truth, only of the signal's
own units, so ``beta`` is per unit of the filtered quantity per second.
"""

from __future__ import annotations

import numpy as np


def _alpha(cutoff_hz: np.ndarray | float, dt_s: float) -> np.ndarray | float:
    """Smoothing factor of an exponential low-pass with ``cutoff_hz`` at sample period ``dt_s``."""
    tau = 1.0 / (2.0 * np.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt_s)


class OneEuro:
    """One-euro filter of an array signal of any fixed shape, element-wise.

    min_cutoff_hz: cutoff at rest, Hz (lower: smoother and laggier).  beta: cutoff
    increase per unit of speed (signal units per second), Hz.  d_cutoff_hz: cutoff of
    the speed estimate, Hz.
    """

    def __init__(self, min_cutoff_hz: float, beta: float, d_cutoff_hz: float = 1.0):
        if min_cutoff_hz <= 0 or beta < 0 or d_cutoff_hz <= 0:
            raise ValueError("one-euro filter: cutoffs must be > 0 and beta >= 0")
        self.min_cutoff_hz = float(min_cutoff_hz)
        self.beta = float(beta)
        self.d_cutoff_hz = float(d_cutoff_hz)
        self.reset()

    def reset(self) -> None:
        """Forget the past (the next sample passes unfiltered)."""
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t = 0.0

    def __call__(self, x: np.ndarray, t_s: float) -> np.ndarray:
        """The filtered value of sample ``x`` taken at time ``t_s`` (seconds, increasing)."""
        x = np.asarray(x, dtype=np.float64)
        if self._x is None:
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), float(t_s)
            return self._x.copy()
        if t_s <= self._t:
            # a clock that did not advance (a replayed track with repeated stamps): keep the
            # estimate rather than divide by a zero period
            return self._x.copy()
        dt = t_s - self._t
        dx = (x - self._x) / dt
        self._dx = self._dx + _alpha(self.d_cutoff_hz, dt) * (dx - self._dx)
        cutoff = self.min_cutoff_hz + self.beta * np.abs(self._dx)
        self._x = self._x + _alpha(cutoff, dt) * (x - self._x)
        self._t = t_s
        return self._x.copy()
