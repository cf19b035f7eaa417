"""The pair solve differentiated in forward mode: ∂(FIT integrals, t_e)/∂(log10 D*, A*, log10 P*).

`pair_tangents` runs the pair solve of one point from t = 0, as the sweep does (a first
segment of both models to T_e, then the model that is left alone to its own t_e), inside
`jax.jacfwd`: three tangents, one per coordinate of u = (log10 D*, A*, log10 P*), ride along
the same steps (diffrax's `ForwardMode`; its step-size controller stops gradients, so the
tangents are those of the discrete solution on its own step sequence). The event's time is
differentiated through its root find, so ∂T_e/∂u and the integrals' tangents include the
move of the window's end. The FIT's own derivative is formed on the host from these
(`cylsweep.solve.fit.fit_tangent`), so the FIT's formula stays in one place.

The coordinates are those the grids of the seed are spaced in, whatever a job's own spacing.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.codes import GradientReason
from cylsweep.model.arraytypes import IntArray, RealArray, Scalar, Times, Value
from cylsweep.model.domain import BOUNDARIES, domain_margins
from cylsweep.model.equations import Formulation, State, outputs
from cylsweep.model.inputs import Signal
from cylsweep.model.params import Theta, ThetaStar
from cylsweep.solve.pair import pair_core
from cylsweep.solve.settings import Controls
from cylsweep.solve.single import initial_state
from cylsweep.solve.status import FIRST_LEFT_DOMAIN, Ending, Status, status_of

#: A second boundary this near (relative margin) at an exit, or two ends this near (as a
#: fraction of the test period), makes the exit's kind change within the solver's accuracy.
TIE = 1e-6


def second_margin(x: State, theta: Theta) -> Value:
    """The second-smallest of the domain margins at `x`: how near a second boundary is where
    a model leaves by the nearest one (the tie test of `gradient_reasons`)."""
    return jnp.sort(jnp.stack(domain_margins(x, theta), -1), axis=-1)[..., 1]


def gradient_reasons(
    status: np.ndarray,
    sweep_status: np.ndarray,
    t_e: np.ndarray,
    t_u: float,
    second_margin: np.ndarray,
    solver_pass: np.ndarray,
    finite: np.ndarray,
) -> np.ndarray:
    """(n,) `GradientReason` codes, the first that applies in the enum's order but OK.

    `status`, `t_e` and `second_margin` (n, 2) are the differentiated solve's, `sweep_status`
    (n, 2) the sweep's, `solver_pass` (n,) which pass solved the point, `finite` (n,) whether
    every derivative of a defined value is finite.
    """
    status = np.asarray(status)
    left = (status >= FIRST_LEFT_DOMAIN) & (status < FIRST_LEFT_DOMAIN + len(BOUNDARIES))
    stalled = (status == int(Status.STALLED)).any(axis=1)
    unsolved = np.isin(status, [int(Status.MAX_STEPS), int(Status.SOLVER_FAILURE)]).any(axis=1)
    both = left.all(axis=1)
    tie = (
        (left & (second_margin < TIE)).any(axis=1)
        | (both & (np.abs(t_e[:, 0] - t_e[:, 1]) < TIE * t_u))
        | (left & (t_e > (1 - TIE) * t_u)).any(axis=1)
    )
    reason = np.full(len(status), int(GradientReason.OK), dtype=np.uint8)
    for code, applies in reversed(
        [
            (GradientReason.STALLED, stalled),
            (GradientReason.EXIT_KIND_TIE, tie),
            (GradientReason.NOT_SOLVED, unsolved),
            (GradientReason.STIFF_FALLBACK, np.asarray(solver_pass) != 0),
            (GradientReason.DIFFERS_FROM_SWEEP, (status != sweep_status).any(axis=1)),
            (GradientReason.NOT_FINITE, ~np.asarray(finite, dtype=bool)),
        ]
    ):
        reason = np.where(applies, int(code), reason).astype(np.uint8)
    return reason


class TangentSolution(eqx.Module):
    """One point's values and their derivatives along `PARAMETERS` (last axis, 3)."""

    s1: RealArray  # (5,)
    s2: RealArray  # (5,)
    err: RealArray  # (5,)
    shift: RealArray  # (5,)
    t_fit: RealArray  # ()
    t_e: RealArray  # (2,) (reference, candidate)
    status: IntArray  # (2,)
    d_s1: RealArray  # (5, 3)
    d_s2: RealArray  # (5, 3)
    d_err: RealArray  # (5, 3)
    d_t_fit: RealArray  # (3,)
    d_t_e: RealArray  # (2, 3)
    second_margin: RealArray  # (2,) each model's second-smallest domain margin at its t_e


#: Whether each coordinate of `PARAMETERS` is a log10.
PARAMETER_LOG = (True, False, True)


def gradient_along(grad: np.ndarray, dap: np.ndarray, log: tuple[bool, ...]) -> np.ndarray:
    """Gradients (n, 3) along `PARAMETERS` as gradients along (D*, A*, P*) coordinates that
    are each linear or log10 as `log` says (a grid's spacing, a search's coordinates), at the
    points `dap` (n, 3) of (D*, A*, P*)."""
    out = np.array(grad, dtype=float)
    for k, (param_log, axis_log) in enumerate(zip(PARAMETER_LOG, log, strict=True)):
        if param_log and not axis_log:  # d/dx = d/dlog10 x / (x ln 10)
            out[:, k] = out[:, k] / (dap[:, k] * np.log(10.0))
        elif axis_log and not param_log:  # d/dlog10 x = x ln 10 d/dx
            out[:, k] = out[:, k] * dap[:, k] * np.log(10.0)
    return out


def theta_star_of(u: RealArray) -> ThetaStar:
    """θ* at u = (log10 D*, A*, log10 P*)."""
    return ThetaStar(10.0 ** u[0], u[1], 10.0 ** u[2])


def pair_tangents(
    forms: tuple[Formulation, Formulation],
    solver: diffrax.AbstractSolver,
    max_steps: int,
    signal: Signal,
    u: RealArray,  # (3,)
    initial: str | tuple[float, ...],
    t_u: Scalar,
    dt0: Scalar,
    controls: Controls,
) -> TangentSolution:
    """Values and forward-mode derivatives of one point's pair solve over [0, t_u].

    `initial` is the job's initial state (`solve.single.initial_state`), a function of θ*
    and so differentiated too. A lane with t_u = 0 does no work (a batch's padding).
    """
    no_samples: Times = jnp.zeros(1)

    def solve(u: RealArray):
        theta = theta_star_of(u).as_theta()
        x = jnp.stack([jnp.asarray(c, dtype=float) for c in initial_state(initial, theta)])
        x0 = jnp.stack([x, x])
        shift = jnp.stack(outputs(State(*x), theta))
        first = pair_core(
            forms, solver, max_steps, signal, theta, x0, jnp.ones(2), 1.0, shift,
            0.0, dt0, t_u, no_samples, controls, track_last_step=False,
        )  # fmt: skip
        ended = first.ending != int(Ending.COMPLETED)
        # The model that ended the first segment (`engine.pools.first_to_end`).
        ender = jnp.argmin(first.margin)
        alone = jnp.where(ended, 1.0 - jax.nn.one_hot(ender, 2), jnp.zeros(2))
        second = pair_core(
            forms, solver, max_steps, signal, theta, first.final, alone, 0.0, shift,
            first.t_end, dt0, t_u, no_samples, controls, track_last_step=False,
        )  # fmt: skip
        first_status = status_of(first.ending, first.boundary)  # (2,)
        second_status = status_of(second.ending, second.boundary)
        is_ender = jax.nn.one_hot(ender, 2) > 0
        went_on = ended & ~is_ender  # (2,) the model continued alone in the second segment
        t_e = jnp.where(went_on, second.t_end, first.t_end)
        status = jnp.where(went_on, second_status, first_status)
        at_end = jnp.where(went_on[:, None], second.final, first.final)  # (2, 4)
        near = jnp.stack([second_margin(State(*at_end[k]), theta) for k in range(2)])
        values = (first.s1, first.s2, first.err, first.t_end, t_e)
        return values, (values, shift, status, near)

    jac, (values, shift, status, near) = jax.jacfwd(solve, has_aux=True)(u)
    s1, s2, err, t_fit, t_e = values
    d_s1, d_s2, d_err, d_t_fit, d_t_e = jac
    return TangentSolution(
        s1=s1, s2=s2, err=err, shift=shift, t_fit=t_fit, t_e=t_e, status=status,
        d_s1=d_s1, d_s2=d_s2, d_err=d_err, d_t_fit=d_t_fit, d_t_e=d_t_e,
        second_margin=near,
    )  # fmt: skip
