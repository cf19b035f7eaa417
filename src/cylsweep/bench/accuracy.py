"""Accuracy of the steady outputs against a tight scipy reference, and the gate on it.

A benchmark of a solver that is fast because it is wrong would be worthless, so the benchmark
checks what it timed: on a subsample of the steady points, each channel's error is
max_t |x(t) - x_ref(t)| per trajectory, in the model's non-dimensional units (L, L/T_s, b and
b A_cap: the units that `atol` is stated in), and the reported error of a channel is the
largest over the subsample. The reference is scipy DOP853 at rtol 1e-12, atol 1e-14 on the
right-hand side of `cylsweep.bench.baselines` (written from docs/physics.md, independently of
cylsweep's models). The gate fails the run if any of the five channels is over `GATE` = 1e-6.

The same errors relative to each channel's peak are reported beside them, and not gated,
because at the workload's prescribed tolerances no solver meets 1e-6 of the peak: the steady
states are about 1e-3 (P* between 10^-2.5 and 10^-2), so atol 1e-10 is 1e-7 of them, above
rtol 1e-8, and the error builds up over the run (the measured errors of each solver are in
bench.json and docs/performance.md). The force channel f = p_cap - A* p_rod, a difference of
the pressures, carries a multiple of their relative error.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cylsweep.bench.baselines import scipy_solve
from cylsweep.bench.workloads import STEADY, Steady
from cylsweep.errors import AccuracyError
from cylsweep.model.equations import CHANNELS

#: Largest accepted error, in non-dimensional units.
GATE = 1e-6
#: The channels the gate covers.
GATED = CHANNELS
#: Tolerances of the reference solve.
REFERENCE_RTOL = 1e-12
REFERENCE_ATOL = 1e-14


def reference_outputs(points: tuple[np.ndarray, ...], work: Steady = STEADY) -> np.ndarray:
    """The reference outputs (n, samples, 5) at `points`: DOP853 at rtol 1e-12, atol 1e-14."""
    return np.stack(
        [
            scipy_solve("DOP853", d, a, p, work, rtol=REFERENCE_RTOL, atol=REFERENCE_ATOL)[0]
            for d, a, p in zip(*points, strict=True)
        ]
    )


def channel_errors(
    outputs: np.ndarray, reference: np.ndarray, relative: bool = False
) -> dict[str, float]:
    """Max over points of max_t |x - x_ref| per channel (divided by max_t |x_ref| if relative).

    Samples where either side is NaN (after an early t_e) are left out; a point with no
    comparable sample at all counts as an infinite error, so it cannot pass unseen.
    """
    outputs = np.asarray(outputs, dtype=float)
    reference = np.asarray(reference, dtype=float)
    if outputs.shape != reference.shape:
        raise ValueError(f"outputs {outputs.shape} and reference {reference.shape} differ")
    both = np.isfinite(outputs) & np.isfinite(reference)
    diff = np.where(both, np.abs(outputs - reference), -np.inf).max(axis=1)
    peak = np.where(both, np.abs(reference), 0.0).max(axis=1)
    rel = np.where(peak > 0, diff / np.where(peak > 0, peak, 1.0), diff) if relative else diff
    rel = np.where(np.isneginf(diff), np.inf, rel)
    return {name: float(rel[:, i].max()) for i, name in enumerate(CHANNELS)}


def gate(errors: dict[str, float], bound: float = GATE, channels: tuple = GATED) -> None:
    """Raise `AccuracyError`, naming the worst channel and its error, if any is over `bound`."""
    failing = [c for c in channels if not errors[c] <= bound]  # NaN fails too
    if failing:
        worst = max(failing, key=lambda c: np.inf if np.isnan(errors[c]) else errors[c])
        raise AccuracyError(
            f"accuracy gate failed: channel {worst} error {errors[worst]:.3g} (non-dimensional "
            f"units) > {bound:.0e} (cylsweep's steady outputs against DOP853 at rtol "
            f"{REFERENCE_RTOL:.0e})"
        )


def summarise(
    errors: dict[str, float],
    others: dict[str, dict[str, float]],
    points: int,
    relative: dict[str, float] | None = None,
) -> dict[str, Any]:
    """The `accuracy` section of bench.json; `failure` is the gate's message or None."""
    try:
        gate(errors)
        failure = None
    except AccuracyError as exc:
        failure = str(exc)
    return {
        "points": points,
        "reference": f"scipy DOP853, rtol {REFERENCE_RTOL:g}, atol {REFERENCE_ATOL:g}",
        "norm": "max over points of max_t |x - x_ref| per channel, non-dimensional units",
        "bound": GATE,
        "gated_channels": list(GATED),
        "cylsweep": errors,
        "max_gated": max(errors[c] for c in GATED),
        "cylsweep_relative_to_peak": relative,
        "baselines": others,
        "passed": failure is None,
        "failure": failure,
    }
