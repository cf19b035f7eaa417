"""The one diffrax call behind every solve in cylsweep, with the domain event.

A continuous event locates the crossing of the domain's boundary by bisection on the dense
output of the step, so the end time is the crossing time. Nothing here raises on a failed
point: under `vmap` each lane carries its own result.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from cylsweep.model.arraytypes import (
    ArrayTree,
    BoolArray,
    IntArray,
    IntLike,
    RealArray,
    Scalar,
    Times,
)
from cylsweep.model.inputs import Signal
from cylsweep.solve.settings import Controls


class Integration(eqx.Module):
    """The raw result of `integrate`."""

    sample_ts: RealArray
    saved: BoolArray  # True where a sample time lies in [t0, t_end]
    samples: ArrayTree
    t_end: RealArray
    end: ArrayTree
    result: diffrax.RESULTS
    stats: dict[str, IntLike]
    last_dt: RealArray | None = None  # the last accepted step's size (`track_last_step`)


def _sample_times(
    ts: Times, t0: Scalar, t1: Scalar, controls: Controls
) -> tuple[RealArray, IntArray]:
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


def _end_of_stopped_solve(
    sol: diffrax.Solution, t0: Scalar, t_end: Scalar, end: ArrayTree
) -> tuple[RealArray, ArrayTree, RealArray]:
    """(t_end, end, last_dt) from the record of every accepted step (`sol.ys[2]`).

    A solve stopped by its step limit ends at its last accepted step. diffrax's own end value
    is not that when another lane of the batch had an event: the event's root find then runs
    for every lane, and a lane without an event gets its last step's end, interpolated, even
    if that step was rejected, which can put it past the domain's boundary where no event
    will ever fire again. `last_dt` is the size of the last accepted step.
    """
    assert sol.ts is not None and sol.ys is not None  # `integrate` saves both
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
    rhs: Callable[[Scalar, ArrayTree], ArrayTree],
    y0: ArrayTree,
    margin: Callable[[ArrayTree], Scalar],
    sample: Callable[[ArrayTree], ArrayTree],
    final: Callable[[ArrayTree], ArrayTree],
    *,
    signal: Signal,
    solver: diffrax.AbstractSolver,
    controls: Controls,
    max_steps: int,
    t0: Scalar,
    t1: Scalar,
    ts: Times,
    norm: Callable[[ArrayTree], Scalar] | None = None,
    dt0: Scalar | None = None,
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
    # Keyword arguments of PIDController (`Any`: mypy cannot match a dict to one keyword).
    controller_kwargs: dict[str, Any] = {} if norm is None else {"norm": norm}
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
        # (`norm` is a class variable of Bisection, which mypy takes for a field.)
        root_finder=optx.Bisection(rtol=1e-12, atol=1e-12, flip=True),  # type: ignore[call-arg]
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
