"""One adaptive solve of one model: the compiled core and `simulate`, its public form.

A solve ends as `cylsweep.solve.status` says: at the end of the test period, at the domain's
boundary (t_e is the crossing time), at the step floor, or at its step budget. Samples after
t_e are NaN. Parameters, the input and the tolerances are traced arguments, so one compiled
solve serves every parameter value of one (formulation, solver, input kind, batch shape).
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.errors import ParameterError
from cylsweep.model.arraytypes import Coordinates, IntLike, Scalar, Times, Value
from cylsweep.model.domain import BOUNDARIES, domain_margins
from cylsweep.model.equations import (
    CHANNELS,
    FORMULATIONS,
    MODELS,
    Formulation,
    State,
    formulation,
    outputs,
)
from cylsweep.model.inputs import Signal, as_arrays
from cylsweep.model.params import Theta, ThetaStar, scales
from cylsweep.solve.integrate import integrate
from cylsweep.solve.settings import SOLVERS, Controls, SolverSettings
from cylsweep.solve.status import Status, ending_of, status_of


class Solution(eqx.Module):
    """What one solve returns, as arrays (batched under vmap)."""

    outputs: tuple[Value, ...]  # 5 arrays over the samples: s, v, p_cap, p_rod, f
    t_e: Value
    status: IntLike
    num_steps: IntLike
    num_accepted: IntLike
    num_rejected: IntLike
    final: State  # pressure state at t_e
    last_dt: Value | None = None  # size of the last accepted step, with `track_last_step`


#: How often the core was traced, per (model, coordinates, solver). Each trace is a compile.
TRACE_COUNTS: collections.Counter = collections.Counter()


def solve_core(
    form: Formulation,
    solver: diffrax.AbstractSolver,
    max_steps: int,
    signal: Signal,
    theta: Theta,
    x0: State,
    t0: Scalar,
    t1: Scalar,
    ts: Times,
    controls: Controls,
    coordinate_scales: Coordinates,
    dt0: Scalar | None = None,
    track_last_step: bool = False,
) -> Solution:
    """Solve one model from the pressure state x0 at t0 to t1, sampling outputs at ts.

    Unjitted and unbatched: `solve_point` jits it, and the sweep vmaps it. The solve stops
    early where the state crosses the domain's boundary (t_e is the crossing time), at the
    step floor or at the step budget. `TRACE_COUNTS` counts how often it is traced (each
    trace under `solve_point` or a sweep kernel is a compile).

    **Arguments:**

    - `form`: the model in its state coordinates (`cylsweep.model.equations.formulation`).
    - `solver`: the diffrax solver, e.g. `SOLVERS[settings.method]()`.
    - `max_steps`: the step budget, a static int.
    - `signal`: the spool input, as arrays (`cylsweep.model.inputs.as_arrays`), in the
      units of `theta`.
    - `theta`: the parameters, dimensional `Theta` (arrays are fine; traced).
    - `x0`: the pressure state (s, v, p_cap, p_rod) at `t0`, in the units of `theta`.
    - `t0`, `t1`: the start and end times.
    - `ts`: the sample times; those outside [t0, t_e] give NaN (times before t0 are
      parked for diffrax and blanked here).
    - `controls`: tolerances and step floor (`Controls.from_settings`).
    - `coordinate_scales`: the characteristic size of each of the formulation's
      coordinates (`form.coordinate_scales`); the solver works in coordinates divided by
      them, so the tolerances weigh each alike.
    - `dt0`: the first step; None: diffrax's heuristic.
    - `track_last_step`: record every accepted step, so that a solve stopped by its step
      budget ends exactly at its last accepted step and `last_dt` can start its
      continuation (only with a small `max_steps`; see `integrate`).

    **Returns:** a `Solution`: the five output channels at `ts`, t_e, the `Status` code,
    step counts, the pressure state at t_e and, with `track_last_step`, the last step.
    """
    TRACE_COUNTS[(form.model, type(form).__name__, type(solver).__name__)] += 1

    def unscale(z):
        return tuple(zi * ci for zi, ci in zip(z, coordinate_scales, strict=True))

    def rescale(y):
        return tuple(yi / ci for yi, ci in zip(y, coordinate_scales, strict=True))

    def decode(z):
        return form.decode(unscale(z), theta)

    run = integrate(
        lambda t, z: rescale(form.rates(unscale(z), signal(t), theta)),
        rescale(form.encode(x0, theta)),
        lambda z: jnp.min(jnp.stack(domain_margins(decode(z), theta))),
        lambda z: outputs(decode(z), theta),
        lambda z: tuple(decode(z)),
        signal=signal,
        solver=solver,
        controls=controls,
        max_steps=max_steps,
        t0=t0,
        t1=t1,
        ts=ts,
        norm=None,
        dt0=dt0,
        track_last_step=track_last_step,
    )
    final = State(*run.end)
    return Solution(
        outputs=tuple(jnp.where(run.saved, ch, jnp.nan) for ch in run.samples),
        t_e=run.t_end,
        status=status_of(
            ending_of(run.result), jnp.argmin(jnp.stack(domain_margins(final, theta)), axis=0)
        ),
        num_steps=run.stats["num_steps"],
        num_accepted=run.stats["num_accepted_steps"],
        num_rejected=run.stats["num_rejected_steps"],
        final=final,
        last_dt=run.last_dt,
    )


solve_point = eqx.filter_jit(solve_core)


def initial_state(kind: str | Sequence[float], theta: Theta) -> State:
    """The initial pressure state x(0).

    **Arguments:**

    - `kind`: one of
        - "paper": (0, 0, P/2, A P/2) with A = A_rod/A_cap, as printed in the seed;
        - "balanced": (0, 0, A P/2, P/2), the state with zero driving force;
        - four numbers (s, v, p_cap, p_rod) in the units of `theta`, strictly inside the
          domain.
    - `theta`: the parameters (dimensional `Theta`, or the `as_theta()` of a `ThetaStar`);
      arrays are fine for the named states.

    **Returns:** the `State` (s, v, p_cap, p_rod), in the units of `theta`.

    **Raises:** `ParameterError` if `kind` is an unknown name, not four finite numbers, or
    a state on or outside the domain's boundary.
    """
    ratio = theta.A_rod / theta.A_cap
    if isinstance(kind, str):
        if kind == "paper":
            return State(0.0 * theta.P, 0.0 * theta.P, theta.P / 2, ratio * theta.P / 2)
        if kind == "balanced":
            return State(0.0 * theta.P, 0.0 * theta.P, ratio * theta.P / 2, theta.P / 2)
        raise ParameterError(
            f"unknown initial state {kind!r}; use 'paper', 'balanced' or [s, v, p_cap, p_rod]"
        )
    try:
        values = tuple(float(x) for x in kind)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 4 or not all(np.isfinite(values)):
        raise ParameterError(f"an explicit initial state needs 4 finite numbers, got {kind!r}")
    state = State(*values)
    margins = np.asarray([float(m) for m in domain_margins(state, theta)])
    if np.any(margins <= 0):
        names = ", ".join(b for b, m in zip(BOUNDARIES, margins, strict=True) if m <= 0)
        raise ParameterError(
            f"initial state {list(values)} is not strictly inside the domain (at or past {names})"
        )
    return state


@dataclass(frozen=True)
class Simulation:
    """Result of `simulate`: sampled outputs, end of existence, status and cost.

    `outputs` has shape (samples, 5) with channels `CHANNELS` = (s, v, p_cap, p_rod, f), in the
    units of the θ that was simulated; rows after `t_e` are NaN.
    """

    model: str
    coordinates: str
    t: np.ndarray
    outputs: np.ndarray
    t_e: float
    t_u: float
    status: Status
    num_steps: int
    num_accepted: int
    num_rejected: int
    final_state: State

    def channel(self, name: str) -> np.ndarray:
        return self.outputs[:, CHANNELS.index(name)]

    @property
    def exists_over_test_period(self) -> bool:
        return self.status == Status.COMPLETED


def simulate(
    model: str,
    theta: Theta | ThetaStar,
    signal: Signal,
    *,
    duration: float | None = None,
    samples: int = 1000,
    initial: str | Sequence[float] = "paper",
    settings: SolverSettings | None = None,
    coordinates: str = "pressure",
) -> Simulation:
    """Simulate one model at one parameter point.

    **Arguments:**

    - `model`: "conventional" (eq. 1) or "proposed" (eq. 8).
    - `theta`: dimensional `Theta` (SI units, time in seconds, u in metres) or non-dimensional
      `ThetaStar` (time in T_s, u in U_s).
    - `signal`: the spool input, in the units of `theta`.
    - `duration`: the test period T_u; by default the signal's own (5 periods for a sine).
    - `samples`: number of output samples, evenly spaced over [0, T_u] including both ends.
    - `initial`: "paper", "balanced" or an explicit (s, v, p_cap, p_rod); see `initial_state`.
    - `settings`: solver, tolerances, step budget and stall floor; see `SolverSettings`.
    - `coordinates`: "pressure", or "casimir" (both models) or "volume" (proposed).

    **Returns:** a `Simulation`. A point that leaves the domain is a normal result with its
    status and t_e; nothing is raised for it.

    **Raises:** `ParameterError`, one line naming the argument and what it accepts, for an
    unknown model or coordinates, a θ, signal or settings of the wrong kind, or a bad
    `samples`, `duration` or `initial`.
    """
    _check_arguments(model, theta, signal, samples, settings, coordinates)
    settings = settings or SolverSettings()
    form = formulation(model, coordinates)
    params = theta if isinstance(theta, Theta) else theta.as_theta()
    params = jax.tree.map(lambda a: jnp.asarray(a, dtype=float), params)
    try:
        t_u = float(signal.default_duration() if duration is None else duration)
    except (TypeError, ValueError):
        t_u = float("nan")
    if not (np.isfinite(t_u) and t_u > 0):
        raise ParameterError(f"duration must be a positive number, got {duration!r}")
    sc = scales(params)
    x0 = State(*(jnp.asarray(x, dtype=float) for x in initial_state(initial, params)))
    ts = jnp.linspace(0.0, t_u, int(samples))
    raw = solve_point(
        form,
        SOLVERS[settings.method](),
        int(settings.max_steps),
        as_arrays(signal),
        params,
        x0,
        jnp.asarray(0.0),
        jnp.asarray(t_u),
        ts,
        Controls.from_settings(settings, t_u),
        form.coordinate_scales(sc.length, sc.velocity, sc.pressure, sc.volume),
    )
    return Simulation(
        model=model,
        coordinates=coordinates,
        t=np.asarray(ts),
        outputs=np.stack([np.asarray(c) for c in raw.outputs], axis=-1),
        t_e=float(raw.t_e),
        t_u=t_u,
        status=Status(int(raw.status)),
        num_steps=int(raw.num_steps),
        num_accepted=int(raw.num_accepted),
        num_rejected=int(raw.num_rejected),
        final_state=State(*(float(c) for c in raw.final)),
    )


def _check_arguments(
    # `Any`: whatever a caller passed; this is where its kind is checked.
    model: Any,
    theta: Any,
    signal: Any,
    samples: Any,
    settings: Any,
    coordinates: Any,
) -> None:
    """`simulate`'s arguments of the wrong kind or out of range, each as one `ParameterError`
    that names the argument and its valid choices."""
    if model not in MODELS:
        raise ParameterError(f"model={model!r} is unknown; choose one of {', '.join(MODELS)}")
    known = sorted(c for m, c in FORMULATIONS if m == model)
    if coordinates not in known:
        raise ParameterError(
            f"coordinates={coordinates!r} is unknown for the {model} model; choose one of "
            f"{', '.join(known)}"
        )
    if not isinstance(theta, Theta | ThetaStar):
        raise ParameterError(
            f"theta must be a cylsweep.Theta (dimensional) or cylsweep.ThetaStar, got "
            f"{type(theta).__name__}"
        )
    if not isinstance(signal, Signal):
        raise ParameterError(
            f"signal must be a cylsweep input (Sine, Step, Chirp, Tabulated, ...), got "
            f"{type(signal).__name__}"
        )
    if settings is not None and not isinstance(settings, SolverSettings):
        raise ParameterError(
            f"settings must be a cylsweep.SolverSettings or None, got {type(settings).__name__}"
        )
    try:
        whole = int(samples) == samples and samples >= 2
    except (TypeError, ValueError, OverflowError):
        whole = False
    if isinstance(samples, bool) or not whole:
        raise ParameterError(f"samples must be an integer >= 2, got {samples!r}")
