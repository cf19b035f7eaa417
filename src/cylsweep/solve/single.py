"""One adaptive diffrax solve of one model, with the domain event and the stall rule.

A solve ends in one of these ways (`Status`):

- `completed`: it reached the end of the test period.
- `left_domain:<boundary>`: the state reached the boundary of the model's domain,
  s in (-L/2, L/2) and p_cap, p_rod in [0, P]. A continuous event locates the crossing by
  bisection on the dense output of the step, so t_e is the crossing time.
- `stalled`: the step-size controller asked for a step below the floor `dtmin`
  (`stall_step` times the test period). This is numerical existence ending where the solver
  cannot go on, for example at the end of the stroke, where V -> 0 (physics.md §7).
- `max_steps`: the step budget ran out.
- `solver_failure`: any other non-success of the solver.

The end time is t_e; samples after it are NaN. Nothing here raises on a failed point: under
`vmap` each point carries its own status. Parameters, the input and the tolerances are traced
arguments, so one compiled solve serves every parameter value of one (formulation, solver,
input kind, batch shape).
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from cylsweep.model.equations import CHANNELS, Formulation, State, formulation, outputs
from cylsweep.model.inputs import Signal, as_arrays
from cylsweep.model.params import ParameterError, Theta, ThetaStar, scales

SOLVERS = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
    "kvaerno5": diffrax.Kvaerno5,
}


class Status(IntEnum):
    """How a solve ended. Stored as uint8 in result files."""

    COMPLETED = 0
    LEFT_DOMAIN_S_MIN = 1
    LEFT_DOMAIN_S_MAX = 2
    LEFT_DOMAIN_P_CAP_MIN = 3
    LEFT_DOMAIN_P_CAP_MAX = 4
    LEFT_DOMAIN_P_ROD_MIN = 5
    LEFT_DOMAIN_P_ROD_MAX = 6
    STALLED = 7
    MAX_STEPS = 8
    SOLVER_FAILURE = 9

    @property
    def label(self) -> str:
        if self.is_left_domain:
            return "left_domain:" + self.name.removeprefix("LEFT_DOMAIN_").lower()
        return self.name.lower()

    @property
    def is_left_domain(self) -> bool:
        return self.name.startswith("LEFT_DOMAIN_")


#: Order of the domain margins, matching Status.LEFT_DOMAIN_* (status = 1 + index).
BOUNDARIES = ("s_min", "s_max", "p_cap_min", "p_cap_max", "p_rod_min", "p_rod_max")


def domain_margins(x: State, theta: Theta) -> tuple:
    """Distance of x to each boundary, relative to L or P; all positive inside the domain."""
    return (
        (x.s + theta.L / 2) / theta.L,
        (theta.L / 2 - x.s) / theta.L,
        x.p_cap / theta.P,
        (theta.P - x.p_cap) / theta.P,
        x.p_rod / theta.P,
        (theta.P - x.p_rod) / theta.P,
    )


@dataclass(frozen=True)
class SolverSettings:
    """Numerical settings of a solve.

    `rtol` and `atol` are diffrax's tolerances, with `atol` in units of the characteristic scale
    of each coordinate (L, L/T_s, b, A_cap L): the same meaning for a dimensional θ as for θ*.
    `stall_step` is the step-size floor as a fraction of the test period.

    The defaults keep the error of a single solve below 1e-6 of each channel's peak against a
    DOP853 reference at rtol 1e-12 (tests/test_reference.py), the force's measured against the
    peak of its two pressure terms: f = A_cap p_cap - A_rod p_rod can be a thousand times
    smaller than the pressures, so its error relative to its own peak is the pressures' times
    that ratio (up to 2.5e-6 at one low-damping point of that test on jax 0.10.1). Tsit5 at
    rtol 1e-8 gives up to about 2e-5 on the same comparison, and at 1e-10 up to 5e-6; Dopri8
    at 1e-11 needs about a third of Tsit5's steps for the same accuracy (numbers in
    docs/performance.md).
    """

    method: str = "dopri8"
    rtol: float = 1e-11
    atol: float = 1e-13
    max_steps: int = 1_000_000
    stall_step: float = 1e-12

    def __post_init__(self) -> None:
        if self.method not in SOLVERS:
            raise ParameterError(
                f"unknown solver {self.method!r}; choose one of {', '.join(SOLVERS)}"
            )
        for name in ("rtol", "atol", "stall_step"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"solver {name} must be positive, got {value!r}")
        if int(self.max_steps) != self.max_steps or self.max_steps < 1:
            raise ParameterError(
                f"solver max_steps must be a positive integer, got {self.max_steps!r}"
            )


class RawSolution(eqx.Module):
    """What one solve returns, as arrays (batched under vmap)."""

    outputs: Any  # tuple of 5 arrays over the samples: s, v, p_cap, p_rod, f
    t_e: Any
    status: Any
    num_steps: Any
    num_accepted: Any
    num_rejected: Any
    final: Any  # pressure state at t_e
    last_dt: Any = None  # size of the last accepted step, with `track_last_step`


#: How often the core was traced, per (model, coordinates, solver). Each trace is a compile.
TRACE_COUNTS: collections.Counter = collections.Counter()


def status_of(result: Any, final: State, theta: Theta) -> Any:
    boundary = jnp.argmin(jnp.stack(domain_margins(final, theta)), axis=0)
    status = jnp.full_like(boundary, int(Status.SOLVER_FAILURE))
    status = jnp.where(result == diffrax.RESULTS.successful, int(Status.COMPLETED), status)
    status = jnp.where(result == diffrax.RESULTS.event_occurred, 1 + boundary, status)
    status = jnp.where(result == diffrax.RESULTS.dt_min_reached, int(Status.STALLED), status)
    status = jnp.where(result == diffrax.RESULTS.max_steps_reached, int(Status.MAX_STEPS), status)
    return status.astype(jnp.int32)


class Controls(eqx.Module):
    """Traced numerical controls of a solve: tolerances and the step-size floor."""

    rtol: Any
    atol: Any
    dtmin: Any

    @classmethod
    def from_settings(cls, settings: SolverSettings, t_u: Any) -> Controls:
        return cls(
            rtol=jnp.asarray(settings.rtol),
            atol=jnp.asarray(settings.atol),
            dtmin=jnp.asarray(settings.stall_step) * jnp.asarray(t_u),
        )


class Integration(eqx.Module):
    """The raw result of `integrate`."""

    sample_ts: Any
    saved: Any  # True where a sample time lies in [t0, t_end]
    samples: Any
    t_end: Any
    end: Any
    result: Any
    stats: Any
    last_dt: Any = None  # the last accepted step's size (`track_last_step`)


def _sample_times(ts: Any, t0: Any, t1: Any, controls: Controls) -> tuple[Any, Any]:
    """(seen, order): `ts` as diffrax may see them, increasing and inside [t0, t1]; `seen[i]`
    stands for `ts[order[i]]`.

    The times outside [t0, t1] are parked at t0 + 2 dtmin (or the first sample time inside,
    if that comes sooner) and sorted to the front; their values are discarded
    (`Integration.saved`). Parking them at t0 itself would make a solve that stalls before
    accepting a step expensive for its whole batch: under `vmap` a finished lane keeps running
    diffrax's save loop over every sample it finds due, on every step of the other lanes,
    without ever recording one. A stall leaves the lane's next step time within dtmin of t0,
    short of the parked times. Times after t1 (a chunk that ends early, `pools`) clipped to
    t1 would spin that loop too, at the last step of each lane; parked, they are saved with
    the others at the first step, which the lanes of a batch mostly take together.
    """
    inside = (ts >= t0) & (ts <= t1)
    first_inside = jnp.min(jnp.where(inside, ts, t1))
    parked = jnp.minimum(jnp.minimum(t0 + 2 * controls.dtmin, first_inside), t1)
    key = jnp.where(inside, ts, parked)
    order = jnp.argsort(key, stable=True)  # the identity unless some times lie after t1
    return key[order], order


def _end_of_stopped_solve(sol: Any, t0: Any, t_end: Any, end: Any) -> tuple[Any, Any, Any]:
    """(t_end, end, last_dt) from the record of every accepted step (`sol.ys[2]`).

    A solve stopped by its step limit ends at its last accepted step. diffrax's own end value
    is not that when another lane of the batch had an event: the event's root find then runs
    for every lane, and a lane without an event gets its last step's end, interpolated, even
    if that step was rejected, which can put it past the domain's boundary where no event
    will ever fire again. `last_dt` is the size of the last accepted step.
    """
    step_ts, step_end = sol.ts[2], sol.ys[2]
    accepted = sol.stats["num_accepted_steps"]
    last = jnp.maximum(accepted - 1, 0)
    before = jnp.where(accepted >= 2, step_ts[jnp.maximum(accepted - 2, 0)], t0)
    last_dt = jnp.where(accepted >= 1, step_ts[last] - before, jnp.nan)
    stopped = (sol.result == diffrax.RESULTS.max_steps_reached) & (accepted >= 1)
    t_end = jnp.where(stopped, step_ts[last], t_end)
    end = jax.tree.map(lambda steps, e: jnp.where(stopped, steps[last], e), step_end, end)
    return t_end, end, last_dt


def integrate(
    rhs: Any,
    y0: Any,
    margin: Any,
    sample: Any,
    final: Any,
    *,
    signal: Signal,
    solver: diffrax.AbstractSolver,
    controls: Controls,
    max_steps: int,
    t0: Any,
    t1: Any,
    ts: Any,
    norm: Any = None,
    dt0: Any = None,
    track_last_step: bool = False,
) -> Integration:
    """The one diffrax call behind every solve in cylsweep.

    `rhs(t, y)` is the vector field, `margin(y)` the smallest distance to the domain boundary
    (the solve ends where it crosses zero), `sample(y)` what is saved at `ts`, `final(y)` what
    is saved at the end time. `norm` restricts the error control to part of the state.
    Sample times before t0 are allowed: diffrax sees them parked after t0, and `saved` is
    False there. `dt0` is the first step (None: diffrax's heuristic). `track_last_step`
    records every accepted step (`final` of its state, so use it only with a small
    `max_steps`): a solve stopped by its step limit then ends exactly at its last accepted
    step, and `last_dt`, that step's size, can start its continuation.
    """
    controller_kwargs = {} if norm is None else {"norm": norm}
    controller = diffrax.PIDController(
        rtol=controls.rtol,
        atol=controls.atol,
        dtmin=controls.dtmin,
        force_dtmin=False,
        **controller_kwargs,
    )
    jumps = signal.jump_times()
    if jumps is not None:
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jumps)
    seen_ts, order = _sample_times(ts, t0, t1, controls)
    saveat = diffrax.SaveAt(
        subs=[
            diffrax.SubSaveAt(ts=seen_ts, fn=lambda t, y, args: sample(y)),
            diffrax.SubSaveAt(t1=True, fn=lambda t, y, args: final(y)),
            *(
                [diffrax.SubSaveAt(steps=True, fn=lambda t, y, args: final(y))]
                if track_last_step
                else []
            ),
        ]
    )
    event = diffrax.Event(
        lambda t, y, args, **kwargs: margin(y),  # diffrax passes y by keyword
        # Bisection, not Newton: the margin is a minimum of six functions and has kinks, and
        # Newton left the bracket and failed at some crossings of p_cap = 0. The margin falls
        # through zero, so the direction is known (flip=True); "detect" would raise, not
        # report, when interpolation puts both ends of the step on one side.
        root_finder=optx.Bisection(rtol=1e-12, atol=1e-12, flip=True),
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda t, y, args: rhs(t, y)),
        solver,
        t0=t0,
        t1=t1,
        dt0=dt0,
        y0=y0,
        saveat=saveat,
        stepsize_controller=controller,
        event=event,
        max_steps=max_steps,
        throw=False,
        adjoint=diffrax.ForwardMode(),
    )
    (sample_ts, end_ts), (samples, end) = sol.ts[:2], sol.ys[:2]
    back = jnp.argsort(order)  # to the order of `ts`
    sample_ts, samples = sample_ts[back], jax.tree.map(lambda s: s[back], samples)
    t_end, end = end_ts[0], jax.tree.map(lambda e: e[0], end)
    last_dt = None
    if track_last_step:
        t_end, end, last_dt = _end_of_stopped_solve(sol, t0, t_end, end)
    return Integration(
        sample_ts=sample_ts,
        saved=jnp.isfinite(sample_ts) & (ts >= t0) & (ts <= t1),
        samples=samples,
        t_end=t_end,
        end=end,
        result=sol.result,
        stats=sol.stats,
        last_dt=last_dt,
    )


def solve_core(
    form: Formulation,
    solver: diffrax.AbstractSolver,
    max_steps: int,
    signal: Signal,
    theta: Theta,
    x0: State,
    t0: Any,
    t1: Any,
    ts: Any,
    controls: Controls,
    coordinate_scales: tuple,
    dt0: Any = None,
    track_last_step: bool = False,
) -> RawSolution:
    """Solve one model from the pressure state x0 at t0 to t1, sampling outputs at ts.

    Unjitted and unbatched: `solve_point` jits it, and the sweep vmaps it. The solver works in
    the formulation's coordinates divided by `coordinate_scales`. Samples outside [t0, t_e]
    are NaN (ts may start before t0: those are parked for diffrax and blanked here). `dt0` and
    `track_last_step` are those of `integrate`.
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
    return RawSolution(
        outputs=tuple(jnp.where(run.saved, ch, jnp.nan) for ch in run.samples),
        t_e=run.t_end,
        status=status_of(run.result, final, theta),
        num_steps=run.stats["num_steps"],
        num_accepted=run.stats["num_accepted_steps"],
        num_rejected=run.stats["num_rejected_steps"],
        final=final,
        last_dt=run.last_dt,
    )


solve_point = eqx.filter_jit(solve_core)


def initial_state(kind: str | Sequence[float], theta: Theta) -> State:
    """The initial pressure state x(0).

    - "paper": (0, 0, P/2, A P/2) with A = A_rod/A_cap, as printed in the seed.
    - "balanced": (0, 0, A P/2, P/2), the state with zero driving force.
    - four numbers (s, v, p_cap, p_rod) in the units of θ, strictly inside the domain.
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
    values = tuple(float(x) for x in kind)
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
    """
    settings = settings or SolverSettings()
    form = formulation(model, coordinates)
    if int(samples) != samples or samples < 2:
        raise ParameterError(f"samples must be an integer >= 2, got {samples!r}")
    dimensional = isinstance(theta, Theta)
    params = theta if dimensional else theta.as_theta()
    params = jax.tree.map(lambda a: jnp.asarray(a, dtype=float), params)
    t_u = float(signal.default_duration() if duration is None else duration)
    if not (np.isfinite(t_u) and t_u > 0):
        raise ParameterError(f"duration must be positive, got {duration!r}")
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
