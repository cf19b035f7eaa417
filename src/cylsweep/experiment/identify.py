"""Parameter identification: nonlinear least squares through the differentiable diffrax solve.

The chosen parameters of θ are estimated for one model (the proposed one by default) from one
measurement, by Levenberg–Marquardt (`optimistix.LevenbergMarquardt`) on the residuals

    r_c(t_k) = (y_c^model(t_k) - y_c^measured(t_k)) / std(y_c^measured),   c in s, p_cap, p_rod

(the measured channels; v and f are derived from them and would count their noise twice). The
unknowns are log θ_i, which keeps them positive and makes the steps relative, and, as nuisance
parameters, offsets of the initial s, p_cap and p_rod from their estimate in `validate` (in
units of each channel's std). Without them the error of the initial estimate stays in every
later sample of s (an offset of s is never forgotten), a constant residual far above the
noise of the mean that LM would push into θ.
The model is driven as in `validate`; v(0) is the measured estimate. The Jacobian is forward
mode (`jac="fwd"` in optimistix, `diffrax.ForwardMode` in the solve): a handful of tangents
through one solve.
Where a trial point leaves the model's domain, the samples after t_e get a residual of
`OUTSIDE_RESIDUAL`, so such a step raises the cost and is rejected.

Standard errors: J is the Jacobian of the residuals in log θ at the optimum. With the
residual variance s_c^2 of each channel at the optimum (Σ = diag of s_c^2 per residual), the
covariance of log θ is the sandwich (J^T J)^-1 J^T Σ J (J^T J)^-1, which is s^2 (J^T J)^-1
when every channel has the same variance. SE(θ_i) = θ_i SE(log θ_i) (delta method). The
samples are treated as independent: true for white sensor noise, optimistic when the residual
holds unmodelled dynamics (friction), whose errors are correlated in time.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from cylsweep.errors import ExperimentError
from cylsweep.experiment.config import parse_free  # noqa: F401 (offered here too)
from cylsweep.experiment.data import Measurement
from cylsweep.experiment.drive import solve_on_times
from cylsweep.experiment.validate import (
    measured_initial_state,
    measured_input,
    measured_outputs,
)
from cylsweep.model.equations import CHANNELS, MODELS, State, formulation
from cylsweep.model.params import THETA_FIELDS, Theta
from cylsweep.solve.settings import SolverSettings

RESIDUAL_CHANNELS = ("s", "p_cap", "p_rod")
OUTSIDE_RESIDUAL = 10.0
DEFAULT_FREE = ("D", "b", "C")
#: Tighter than `drive.EXPERIMENT_SETTINGS`: at rtol 1e-8 the adaptive solver's step pattern
#: makes the cost jitter between nearby parameters, and Levenberg–Marquardt then spends its
#: steps rejecting that jitter (docs/performance.md, "Numbers kept out of the code").
IDENTIFY_SETTINGS = SolverSettings(method="tsit5", rtol=1e-10, atol=1e-12)


def with_values(theta: Theta, free: Sequence[str], values: Any) -> Theta:
    """θ with the fields `free` replaced by `values` (traced values are fine)."""
    return eqx.tree_at(lambda th: [getattr(th, n) for n in free], theta, list(values))


class Residuals(eqx.Module):
    """The weighted residual vector as a function of (log θ_free, initial offsets)."""

    model: str = eqx.field(static=True)
    free: tuple[str, ...] = eqx.field(static=True)
    theta: Theta
    signal: Any
    x0: Any
    ts: Any
    measured: Any  # (samples, channels) of RESIDUAL_CHANNELS
    scale: Any  # (channels,)
    settings: SolverSettings = eqx.field(static=True, default=IDENTIFY_SETTINGS)

    def __call__(self, unknowns: Any, args: Any = None) -> Any:
        k = len(self.free)
        theta = with_values(self.theta, self.free, jnp.exp(unknowns[:k]))
        shift = unknowns[k:] * self.scale  # initial s, p_cap, p_rod offsets
        s0, v0, p_cap0, p_rod0 = self.x0
        x0 = (s0 + shift[0], v0, p_cap0 + shift[1], p_rod0 + shift[2])
        form = formulation(self.model)
        raw = solve_on_times(form, theta, self.signal, x0, self.ts, self.settings)
        model = jnp.stack([raw.outputs[CHANNELS.index(c)] for c in RESIDUAL_CHANNELS], axis=-1)
        r = (model - self.measured) / self.scale
        return jnp.where(jnp.isfinite(r), r, OUTSIDE_RESIDUAL)


@dataclass(frozen=True)
class Identification:
    model: str
    free: tuple[str, ...]
    initial: dict[str, float]
    estimate: dict[str, float]
    standard_error: dict[str, float]
    correlation: np.ndarray
    theta: Theta
    iterations: int
    converged: bool
    cost_initial: float
    cost_final: float
    residual_std: dict[str, float]
    samples: int
    wall_s: float
    initial_state: dict[str, float]

    def summary(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "free": list(self.free),
            "initial": self.initial,
            "estimate": self.estimate,
            "standard_error": self.standard_error,
            "relative_standard_error": {
                k: self.standard_error[k] / self.estimate[k] for k in self.free
            },
            "correlation": np.asarray(self.correlation).tolist(),
            "iterations": self.iterations,
            "converged": self.converged,
            "cost_initial": self.cost_initial,
            "cost_final": self.cost_final,
            "residual_std_normalised": self.residual_std,
            "samples": self.samples,
            "wall_s": self.wall_s,
            "initial_state": self.initial_state,
        }


def _covariance(jac: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """Sandwich covariance of the parameters with one residual variance per channel."""
    n, channels = residual.shape
    k = jac.shape[-1]
    variance = np.sum(residual**2, axis=0) / (n - k / channels)
    J = jac.reshape(n * channels, k)
    weights = np.tile(variance, n)
    bread = np.linalg.inv(J.T @ J)
    return bread @ (J.T * weights) @ J @ bread


def identify(
    theta0: Theta,
    m: Measurement,
    free: Sequence[str] = DEFAULT_FREE,
    *,
    model: str = "proposed",
    max_steps: int = 50,
    rtol: float = 1e-6,
    atol: float = 1e-6,
    settings: SolverSettings | None = None,
) -> Identification:
    """Least-squares estimates of θ_free from `m`, starting at `theta0`."""
    if model not in MODELS:
        raise ExperimentError(f"unknown model {model!r}; choose one of {', '.join(MODELS)}")
    free = tuple(free)
    theta0 = jax.tree.map(lambda a: jnp.asarray(a, dtype=float), theta0)
    outputs = measured_outputs(m, theta0)
    measured = outputs[:, [CHANNELS.index(c) for c in RESIDUAL_CHANNELS]]
    scale = np.std(measured, axis=0)
    if np.any(scale <= 0):
        raise ExperimentError(f"{m.source}: a measured channel is constant; nothing to fit")
    x0 = tuple(jnp.asarray(x, dtype=float) for x in measured_initial_state(m, theta0))
    residuals = Residuals(
        model,
        free,
        theta0,
        measured_input(m),
        x0,
        jnp.asarray(m.time),
        jnp.asarray(measured),
        jnp.asarray(scale),
        settings or IDENTIFY_SETTINGS,
    )
    k = len(free)
    y0 = jnp.concatenate(
        [jnp.log(jnp.asarray([float(getattr(theta0, n)) for n in free])), jnp.zeros(3)]
    )
    start = time.perf_counter()
    solution = _solve(residuals, y0, rtol, atol, max_steps)
    log_hat = solution.value
    r = np.asarray(_residual(residuals, log_hat))
    jac = np.asarray(_jacobian(residuals, log_hat))
    wall = time.perf_counter() - start
    r0 = np.asarray(_residual(residuals, y0))
    cov = _covariance(jac, r)[:k, :k]
    se_log = np.sqrt(np.diag(cov))
    values = np.exp(np.asarray(log_hat[:k]))
    offsets = np.asarray(log_hat[k:]) * scale
    x_hat = [x0[0] + offsets[0], x0[1], x0[2] + offsets[1], x0[3] + offsets[2]]
    corr = cov / np.outer(se_log, se_log)
    return Identification(
        model=model,
        free=free,
        initial={n: float(getattr(theta0, n)) for n in free},
        estimate=dict(zip(free, map(float, values), strict=True)),
        standard_error=dict(zip(free, map(float, values * se_log), strict=True)),
        correlation=corr,
        theta=Theta.from_mapping(
            {n: float(getattr(with_values(theta0, free, values), n)) for n in THETA_FIELDS}
        ),
        iterations=int(solution.stats["num_steps"]),
        converged=bool(solution.result == optx.RESULTS.successful),
        cost_initial=float(0.5 * np.sum(r0**2)),
        cost_final=float(0.5 * np.sum(r**2)),
        residual_std=dict(zip(RESIDUAL_CHANNELS, map(float, np.std(r, axis=0)), strict=True)),
        samples=len(m.time),
        wall_s=wall,
        initial_state=dict(zip(State._fields, map(float, x_hat), strict=True)),
    )


@eqx.filter_jit
def _solve(residuals: Residuals, y0: Any, rtol: float, atol: float, max_steps: int):
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    return optx.least_squares(
        residuals, solver, y0, options={"jac": "fwd"}, max_steps=max_steps, throw=False
    )


@eqx.filter_jit
def _residual(residuals: Residuals, y: Any) -> Any:
    return residuals(y)


@eqx.filter_jit
def _jacobian(residuals: Residuals, y: Any) -> Any:
    return jax.jacfwd(residuals)(y)
