"""The FIT ratio of the seed (section IV.B, physics.md §4).

    FIT(y_i) = 100 * (1 - ||ŷ_i - y_i||_2 / ||y_i - mean(y_i)||_2)

per channel i, over the samples in [0, T_e]. y is the reference (experiment, or the reference
model), ŷ the candidate. FIT is 100 for a perfect match and can be negative. It is undefined
(NaN) when the reference is constant over the window, and when the window holds fewer than
two samples. The same function serves model-to-model maps and comparisons with measured data.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any

import jax.numpy as jnp

#: A reference whose spread is below this fraction of its magnitude counts as constant.
CONSTANT_TOLERANCE = 1e-12


class FitReason(IntEnum):
    """Why a FIT value is what it is. Stored beside the FIT in result files."""

    OK = 0
    CONSTANT_REFERENCE = 1
    TOO_FEW_SAMPLES = 2


def fit_ratio(reference: Any, candidate: Any, mask: Any = None) -> tuple[Any, Any]:
    """FIT per channel of `candidate` against `reference`, over the samples where `mask` holds.

    **Arguments:**

    - `reference`, `candidate`: arrays of shape (..., samples, channels).
    - `mask`: boolean array of shape (..., samples), True for samples inside [0, T_e]; by
      default the samples where both signals are finite.

    **Returns:** `(fit, reason)`, each of shape (..., channels): FIT in percent (NaN where
    undefined) and a `FitReason` code.
    """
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
        int(FitReason.TOO_FEW_SAMPLES),
        jnp.where(constant, int(FitReason.CONSTANT_REFERENCE), int(FitReason.OK)),
    )
    fit = 100.0 * (1.0 - error / jnp.where(constant | few, 1.0, spread))
    return jnp.where(reason == int(FitReason.OK), fit, jnp.nan), reason.astype(jnp.uint8)
