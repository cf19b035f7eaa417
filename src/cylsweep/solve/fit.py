"""The FIT ratio of the seed (section IV.B, physics.md §4).

    FIT(y_i) = 100 * (1 - ||ŷ_i - y_i||_2 / ||y_i - mean(y_i)||_2)

per channel i, over the samples in [0, T_e]. y is the reference (experiment, or the reference
model), ŷ the candidate. FIT is 100 for a perfect match and can be negative. It is undefined
(NaN) when the reference is constant over the window, and when the window holds fewer than
two samples. The same function serves model-to-model maps and comparisons with measured data.

`fit_from_integrals` is the same ratio in continuous time: the squared 2-norms become time
integrals, the limit of the sampled ratio as the sampling is refined. The sweep uses it.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from cylsweep.codes import FitReason
from cylsweep.names import CHANNELS

if TYPE_CHECKING:  # jaxtyping's names import JAX, which reading a file does not need
    from cylsweep.model.arraytypes import BoolLike, HostArray, IntArray, Outputs, RealArray, Value

#: A reference whose spread is below this fraction of its magnitude counts as constant.
CONSTANT_TOLERANCE = 1e-12


def fit_ratio(
    reference: Outputs, candidate: Outputs, mask: BoolLike | None = None
) -> tuple[RealArray, IntArray]:
    """FIT per channel of `candidate` against `reference`, over the samples where `mask` holds.

    **Arguments:**

    - `reference`, `candidate`: arrays of shape (..., samples, channels).
    - `mask`: boolean array of shape (..., samples), True for samples inside [0, T_e]; by
      default the samples where both signals are finite.

    **Returns:** `(fit, reason)`, each of shape (..., channels): FIT in percent (NaN where
    undefined) and a `FitReason` code.
    """
    import jax.numpy as jnp  # here: the reader uses this module's host functions, without JAX

    reference = jnp.asarray(reference)
    candidate = jnp.asarray(candidate)
    if mask is None:
        mask = jnp.all(jnp.isfinite(reference) & jnp.isfinite(candidate), axis=-1)
    weight = jnp.asarray(mask, dtype=reference.dtype)[..., None]
    count = jnp.sum(weight, axis=-2)
    ref = jnp.where(weight > 0, reference, 0.0)
    cand = jnp.where(weight > 0, candidate, 0.0)
    mean = jnp.sum(ref, axis=-2) / jnp.maximum(count, 1.0)
    spread = jnp.sqrt(jnp.sum(weight * (ref - mean[..., None, :]) ** 2, axis=-2))
    error = jnp.sqrt(jnp.sum(weight * (cand - ref) ** 2, axis=-2))
    magnitude = jnp.sqrt(jnp.sum(weight * ref**2, axis=-2))
    constant = spread <= CONSTANT_TOLERANCE * magnitude
    few = count < 2
    reason = jnp.where(
        few,
        int(FitReason.EMPTY_WINDOW),
        jnp.where(constant, int(FitReason.CONSTANT_REFERENCE), int(FitReason.OK)),
    )
    fit = 100.0 * (1.0 - error / jnp.where(constant | few, 1.0, spread))
    return jnp.where(reason == int(FitReason.OK), fit, jnp.nan), reason.astype(jnp.uint8)


def fit_from_integrals(
    s1: Value, s2: Value, err: Value, offset: Value, duration: Value
) -> tuple[HostArray, np.ndarray]:
    """FIT in continuous time over [0, T_e] from time integrals (see `cylsweep.solve.pair`).

    **Arguments:**

    - `s1`, `s2`: ∫ (y - c) dt and ∫ (y - c)^2 dt of the reference, for a constant shift c.
    - `err`: ∫ (ŷ - y)^2 dt.
    - `offset`: the shift c (only used to judge whether the reference is constant).
    - `duration`: T_e.

    `s1`, `s2`, `err` and `offset` share a shape (..., channels); `duration` is (...).

    **Returns:** `(fit, reason)` as `fit_ratio`, as numpy arrays: this runs on the host, on
    what the sweep's kernels returned (eager JAX ops would compile a small program for every
    new pool size). A negative or NaN `err` gives `UNRESOLVED_INTEGRAL`, not a FIT.
    """
    s1, s2, err, offset = (np.asarray(x, dtype=float) for x in (s1, s2, err, offset))
    duration = np.asarray(duration)[..., None]
    empty = duration <= 0
    safe_t = np.where(empty, 1.0, duration)
    mean_dev = s1 / safe_t
    spread2 = np.maximum(s2 - s1 * mean_dev, 0.0)
    # ∫ y² dt, which rounding can take below zero where y is tiny beside the shift (P* = 1e-9).
    magnitude2 = np.maximum(s2 + 2 * offset * s1 + offset**2 * safe_t, 0.0)
    constant = spread2 <= CONSTANT_TOLERANCE**2 * magnitude2  # a spread of 0 always is
    reason = np.where(
        empty,
        int(FitReason.EMPTY_WINDOW),
        np.where(
            constant,
            int(FitReason.CONSTANT_REFERENCE),
            np.where(err >= 0, int(FitReason.OK), int(FitReason.UNRESOLVED_INTEGRAL)),
        ),
    )
    ok = reason == int(FitReason.OK)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        fit = 100.0 * (1.0 - np.sqrt(np.where(ok, err, 0.0) / np.where(ok, spread2, 1.0)))
    # A spread so small that the ratio overflows resolves nothing: never ±inf flagged ok.
    reason = np.where(ok & ~np.isfinite(fit), int(FitReason.UNRESOLVED_INTEGRAL), reason)
    ok = reason == int(FitReason.OK)
    return np.where(ok, fit, np.nan), reason.astype(np.uint8)


def min_over_channels(fit: Outputs) -> HostArray:
    """The lowest FIT over the channels: the "min" channel of every map, summary and search.

    **Arguments:**

    - `fit`: FIT values in %, channels on the last axis; NaN where undefined (±inf, in a
      file written before those were marked undefined, counts as undefined too).

    **Returns:** a numpy array of the shape of `fit` less its last axis: the lowest defined
    FIT, ignoring undefined channels; NaN where every channel is undefined.
    """
    fit = np.asarray(fit, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all channels undefined
        return np.nanmin(np.where(np.isfinite(fit), fit, np.nan), axis=-1)


def fit_tangent(
    s1: Value,
    s2: Value,
    err: Value,
    duration: Value,
    d_s1: Value,
    d_s2: Value,
    d_err: Value,
    d_duration: Value,
) -> HostArray:
    """The derivative of `fit_from_integrals`'s FIT along tangents of its integrals.

    FIT = 100 (1 - sqrt(E / V)) with V = S2 - S1^2 / T_e, so

        dFIT = -50 sqrt(E / V) (dE / E - dV / V),  dV = dS2 - 2 S1 dS1 / T_e + S1^2 dT_e / T_e^2.

    **Arguments:** the integrals and T_e as `fit_from_integrals` takes them, shapes
    (..., channels) and (...); their tangents with one more axis last (..., channels, k) and
    (..., k).

    **Returns:** (..., channels, k) in percent per unit of each tangent's coordinate; NaN where
    the FIT is undefined or E = 0 (a perfect match: sqrt has no derivative at 0).
    """
    s1, s2, err, d_s1, d_s2, d_err = (
        np.asarray(x, dtype=float) for x in (s1, s2, err, d_s1, d_s2, d_err)
    )
    t = np.asarray(duration, dtype=float)[..., None]
    dt = np.asarray(d_duration, dtype=float)[..., None, :]
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        spread2 = s2 - s1**2 / t
        d_spread2 = d_s2 - 2 * (s1 / t)[..., None] * d_s1 + (s1**2 / t**2)[..., None] * dt
        ratio = np.sqrt(err / spread2)
        d_fit = -50.0 * ratio[..., None] * (d_err / err[..., None] - d_spread2 / spread2[..., None])
    defined = (err > 0) & (spread2 > 0) & np.isfinite(ratio)
    return np.where(defined[..., None] & np.isfinite(d_fit), d_fit, np.nan)


def channel_and_gradient(
    fit: Outputs, fit_gradient: Value, channel: str
) -> tuple[HostArray, HostArray]:
    """(FIT (...), its gradient (..., k)) of one channel, or of "min": the lowest defined FIT
    (`min_over_channels`) and the gradient of the channel that has it, the derivative of the
    minimum where that channel is the only lowest one (NaN where no FIT is defined).

    **Arguments:** `fit` (..., channels) and `fit_gradient` (..., channels, k), as a result
    file's `fit` and `fit_gradient`; `channel` of `CHANNELS` or "min".
    """
    fit = np.asarray(fit, dtype=float)
    fit_gradient = np.asarray(fit_gradient, dtype=float)
    if channel != "min":
        k = CHANNELS.index(channel)
        return fit[..., k], fit_gradient[..., k, :]
    value = min_over_channels(fit)
    lowest = np.argmin(np.where(np.isfinite(fit), fit, np.inf), axis=-1)
    grad = np.take_along_axis(fit_gradient, lowest[..., None, None], axis=-2)[..., 0, :]
    return value, np.where(np.isfinite(value)[..., None], grad, np.nan)
