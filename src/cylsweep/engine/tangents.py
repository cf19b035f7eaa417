"""The sweep's sensitivities: the derivatives of each point's FIT and exit times.

With `sensitivities: true` and `group` batching (CPUs), the grouped solve itself is
differentiated (`cylsweep.solve.group_tangent`): each point is solved once, its three
tangents riding the group's steps, and its derivatives are those of the values the sweep
stores. `grouped_sensitivities` forms them from that solve.

Otherwise (`map` or `vmap` batching) a window's points are solved once more after the
sweep's own solve, each on its own, by `cylsweep.engine.kernels.tangent_kernel`: the same
formulations, method, tolerances and primary step budget, with three forward-mode tangents
(`solve_tangents`). Those derivatives are of that per-point solve, which agrees with the
sweep's within the tolerances; a point whose differentiated solve ends otherwise than the
sweep's says so (`GradientReason.DIFFERS_FROM_SWEEP`).

Either way, points the sweep gave to the implicit fallback are not differentiated
(`STIFF_FALLBACK`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from cylsweep.engine.batching import padded
from cylsweep.engine.kernels import tangent_kernel
from cylsweep.model.equations import State
from cylsweep.model.params import ThetaStar
from cylsweep.plan.resolve import initial_state_of
from cylsweep.solve import group_tangent
from cylsweep.solve.fit import FitReason, fit_from_integrals, fit_tangent
from cylsweep.solve.settings import Controls
from cylsweep.solve.status import FIRST_LEFT_DOMAIN, Status
from cylsweep.solve.tangent import GradientReason, gradient_reasons, second_margin

if TYPE_CHECKING:
    from cylsweep.engine.engine import Engine, PointResults


@dataclass
class Sensitivities:
    """Per-point derivatives along (log10 D*, A*, log10 P*) (last axis); per-model arrays in
    (reference, candidate) order, as `PointResults`. NaN where `reason` is not OK, where the
    FIT is undefined, and (t_e) where a model did not leave the domain."""

    fit_gradient: np.ndarray  # (n, channel, 3) percent per unit
    t_e_gradient: np.ndarray  # (n, 2, 3) T_s per unit
    gradient_reason: np.ndarray  # (n,) `GradientReason`
    fit: np.ndarray  # (n, channel) the differentiated solve's own FIT

    def rows(self, rows: slice) -> Sensitivities:
        return Sensitivities(*(getattr(self, k)[rows] for k in self.__dataclass_fields__))


@partial(jax.jit, static_argnums=0)
def _initial_tangents(initial: str | tuple[float, ...], D: Any, A: Any, P: Any) -> Any:
    _, d_x0, _, d_shift = group_tangent.initial_tangents(initial, ThetaStar(D, A, P))
    return d_x0, d_shift


def initial_tangents(
    initial: str | tuple[float, ...], D: np.ndarray, A: np.ndarray, P: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(d_x0 (n, 2, 4, 3), d_shift (n, 5, 3)): the tangents of the initial state `initial`
    of both models and of the FIT's shift, at the points (D*, A*, P*)."""
    d_x0, d_shift = _initial_tangents(initial, *(np.asarray(x, dtype=float) for x in (D, A, P)))
    return np.asarray(d_x0), np.asarray(d_shift)


def grouped_sensitivities(
    solved: dict[str, np.ndarray], res: PointResults, t_u: float, theta: Any
) -> Sensitivities:
    """`Sensitivities` from the differentiated grouped solve's values and derivatives
    `solved` (`Engine._solve_groups`) and the sweep's results `res` (the same solve, then the
    fallback's), at the points of θ `theta`."""
    x = solved["x_end"]  # (n, 2, 4): each model where it ended
    near = np.stack([second_margin(State(*x[:, k].T), theta) for k in range(2)], 1)
    out = {**solved, "second_margin": near}
    sens = sensitivities_of(out, res, t_u)
    fallback = np.asarray(res.solver_pass) != 0
    sens.gradient_reason[fallback] = int(GradientReason.STIFF_FALLBACK)
    return sens


def solve_tangents(
    engine: Engine, input_index: int, points: tuple, res: PointResults
) -> Sensitivities:
    """The derivatives at `points` (D, A, P arrays), which `res` holds the sweep's results of."""
    from cylsweep.engine.engine import FIRST_STEP

    plan = engine.plan
    D, A, P = (np.asarray(x, dtype=float) for x in points)
    n = len(D)
    t_u = float(plan.durations[input_index])
    budget = plan.fallback_after if plan.fallback_after is not None else plan.settings.max_steps
    kernel = tangent_kernel(
        plan.forms,
        plan.settings.method,
        int(budget),
        initial_state_of(plan.job),
        engine.point_batching,
    )
    u = np.stack([np.log10(D), A, np.log10(P)], -1)
    # A point of the fallback, and a padding lane, get t_u = 0: nothing to solve.
    lane_t_u = np.where(res.solver_pass == 0, t_u, 0.0)
    size = engine.call_size
    calls = []
    for start in range(0, n, size):
        rows = np.arange(start, min(start + size, n))
        idx = padded(rows, size)
        t = np.where(np.arange(size) < len(rows), lane_t_u[idx], 0.0)
        calls.append((u[idx], t, np.full(size, FIRST_STEP * t_u)))
    controls = Controls.from_settings(plan.settings, t_u)
    raw = engine.queue.map(kernel, (plan.signals[input_index],), calls, (controls,))
    out = {k: np.concatenate([np.asarray(getattr(r, k)) for r in raw])[:n] for k in _FIELDS}
    return sensitivities_of(out, res, t_u)


_FIELDS = (
    "s1", "s2", "err", "shift", "t_fit", "t_e", "status",
    "d_s1", "d_s2", "d_err", "d_t_fit", "d_t_e", "second_margin",
)  # fmt: skip


def sensitivities_of(out: dict[str, np.ndarray], res: PointResults, t_u: float) -> Sensitivities:
    """`Sensitivities` from the tangent kernel's lanes `out` and the sweep's results `res`."""
    fit, _ = fit_from_integrals(out["s1"], out["s2"], out["err"], out["shift"], out["t_fit"])
    d_fit = fit_tangent(
        out["s1"], out["s2"], out["err"], out["t_fit"],
        out["d_s1"], out["d_s2"], out["d_err"], out["d_t_fit"],
    )  # fmt: skip
    defined = res.fit_reason == int(FitReason.OK)  # (n, channel)
    d_fit = np.where(defined[..., None], d_fit, np.nan)
    status = out["status"].astype(np.uint8)
    left = (status >= FIRST_LEFT_DOMAIN) & (status < int(Status.STALLED))
    d_t_e = np.where(left[..., None], out["d_t_e"], np.nan)
    finite = np.all(np.isfinite(d_fit) | ~defined[..., None], axis=(1, 2)) & np.all(
        np.isfinite(d_t_e) | ~left[..., None], axis=(1, 2)
    )
    reason = gradient_reasons(
        status, res.status, out["t_e"], t_u, out["second_margin"], res.solver_pass, finite
    )
    bad = reason != int(GradientReason.OK)
    return Sensitivities(
        fit_gradient=np.where(bad[:, None, None], np.nan, d_fit),
        t_e_gradient=np.where(bad[:, None, None], np.nan, d_t_e),
        gradient_reason=reason,
        fit=np.where(bad[:, None], np.nan, fit),
    )


def solve_with_tangents(
    engine: Engine, input_index: int, D: np.ndarray, A: np.ndarray, P: np.ndarray
) -> dict[str, np.ndarray]:
    """The sweep's results and derivatives at arbitrary points, as the result file's per-point
    variables hold them (`cylsweep.store.layout`, trajectories left out): per-point arrays
    (n, ...), per-model ones (model, n, ...) in `MODELS` order."""
    points = tuple(np.asarray(x, dtype=float).ravel() for x in (D, A, P))
    res = engine.solve_points(input_index, *points, sensitivities=True)
    sens = res.sensitivities
    assert sens is not None
    order = engine.plan.model_order

    def per_model(x: np.ndarray) -> np.ndarray:
        return np.moveaxis(x[:, order], 1, 0)

    return {
        "fit": res.fit,
        "fit_reason": res.fit_reason,
        "t_fit": res.t_fit,
        "solver_pass": res.solver_pass,
        "t_e": per_model(res.t_e),
        "status": per_model(res.status).astype(np.uint8),
        "num_steps": per_model(res.num_steps).astype(np.int64),
        "fit_gradient": sens.fit_gradient,
        "t_e_gradient": per_model(sens.t_e_gradient),
        "gradient_reason": sens.gradient_reason,
    }
