"""The measured velocity: differentiation of the displacement with a documented filter.

The seed differentiates s with "the first or second difference approximation and the standard
moving average (20-order, cut-off 50 Hz)". Here that is a 20-tap centred moving average of the
first differences. A moving average of the first differences telescopes, so it is the wide
central difference

    v[k] = (s[k + h] - s[k - h]) / (t[k + h] - t[k - h]),   h = 10 samples,

which is zero-phase (no delay), exact for polynomials of degree two, and has the gain
sin(ω h Δt) / (ω h Δt) for a sine of angular frequency ω (Δt the sampling interval). At 1 ms
its first zero is at 1 / (2 h Δt) = 50 Hz, the seed's cut-off; the gain is 0.98 at 5 Hz and
0.64 at 25 Hz. Near the ends the window shrinks symmetrically to the samples that exist, and
the first and last samples use one-sided first differences.
"""

from __future__ import annotations

import numpy as np

#: Half-width h of the filter, in samples: 2 h = 20 taps of first differences.
HALF_WIDTH = 10


def differentiate(t: np.ndarray, s: np.ndarray, half_width: int = HALF_WIDTH) -> np.ndarray:
    """ds/dt by the wide central difference described in the module docstring."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(s, dtype=float)
    n = len(t)
    k = np.arange(n)
    h = np.minimum(np.minimum(k, n - 1 - k), half_width)
    lo = np.where(h > 0, k - h, np.maximum(k - 1, 0))
    hi = np.where(h > 0, k + h, np.minimum(k + 1, n - 1))
    return (s[hi] - s[lo]) / (t[hi] - t[lo])


def gain(frequency: float, dt: float, half_width: int = HALF_WIDTH) -> float:
    """The filter's gain at `frequency` [Hz] for sampling interval `dt` [s] (interior samples)."""
    x = 2 * np.pi * frequency * half_width * dt
    return float(np.sinc(x / np.pi))
