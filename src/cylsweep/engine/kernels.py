"""The compiled batch kernels of a sweep, and their split across the local devices.

Each kernel is a point function batched by `cylsweep.engine.batching` (`map`: one trajectory per
hoisted loop, for CPU devices; `vmap`: lanes, for accelerators), built once per (formulations,
solver, step budget, batching) and compiled once per (input kind, batch shape, device);
parameters, states, times and tolerances are traced arguments. A sweep runs its calls
through `DeviceQueue`, which gives each call whole to the next free device; `DeviceSplit`
(the benchmark's steady workload) cuts one batch into a slice per device. Either way each
device has its own thread, so the devices step independently, and their first compiles
overlap.

`jax.shard_map` would compile once for all devices, but equinox's closure conversion, which
the root-finder of diffrax's event uses, rejects the arguments it sees inside shard_map
(diffrax issue 765, equinox pull request 1261).

- `pair_kernel`: one chunk of a segment of the pair solve (see `cylsweep.solve.pair`).
- `pilot_kernel`: a chunk of the pilot, a cheap, capped solve of the reference model that
  predicts each point's cost.
- `group_tangent_kernel`: a chunk of the grouped pair solve with its derivatives along
  (log10 D*, A*, log10 P*) (`cylsweep.solve.group_tangent`), for `sensitivities: true`.
- `tangent_kernel`: the pair solve of a point from t = 0 with its derivatives along
  (log10 D*, A*, log10 P*) (`cylsweep.solve.tangent`), for `sensitivities: true`.
"""

from __future__ import annotations

import queue
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache, partial
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.engine.batching import Batching, batch_kernel
from cylsweep.engine.kernel_store import StoredKernel
from cylsweep.model.equations import Formulation, State
from cylsweep.model.params import ThetaStar
from cylsweep.progress import NO_PROGRESS, ProgressMeter, reporting
from cylsweep.solve.group import GroupChunk, GroupState, group_core
from cylsweep.solve.group_tangent import GroupTangentChunk, group_tangent_core
from cylsweep.solve.pair import PairSolution, pair_core
from cylsweep.solve.pair_newton import pair_solver
from cylsweep.solve.settings import SOLVERS
from cylsweep.solve.single import Solution, solve_core
from cylsweep.solve.tangent import TangentSolution, pair_tangents


class PairLanes(eqx.Module):
    """The batched arguments of a `pair_kernel` call: one row per lane, from `PairPool.lanes`."""

    x0: Any  # (N, 2, 4) pressure states of (reference, candidate) at t0
    alive: Any  # (N, 2) 1 for a model that moves, 0 for one that is frozen
    fit_weight: Any  # (N,) 1 to accumulate the FIT integrals, 0 not to
    shift: Any  # (N, 5) the reference's outputs at t = 0, the c of the integrals
    t0: Any  # (N,) where the chunk starts
    dt0: Any  # (N,) its first step
    t1: Any  # (N,) where it ends at the latest


class PilotLanes(eqx.Module):
    """The batched arguments of a `pilot_kernel` call, from `PilotPool.lanes`."""

    x0: Any  # (N, 4) pressure states of the reference model at t0
    t0: Any  # (N,)
    dt0: Any  # (N,)
    t1: Any  # (N,)


#: `in_axes` of both kernels: (signal, point, lanes, ...) with the point and lanes batched.
_BATCHED = (None, 0, 0)


@lru_cache(maxsize=32)
def pair_kernel(
    forms: tuple[Formulation, Formulation],
    method: str,
    max_steps: int,
    batching: Batching = "vmap",
) -> Any:
    """`kernel(signal, point, lanes, ts, controls)`, a `PairSolution` of one chunk of at most
    `max_steps` steps per lane.

    `point` is a `ThetaStar` of (N,) arrays and `lanes` a `PairLanes`; `signal`, `ts` and
    `controls` are shared by every lane. Under `vmap` every accepted step is recorded, so that
    a lane stopped by its step limit ends at its last accepted step whatever its batch did
    (`cylsweep.solve.integrate`); under `map` a point is solved on its own, diffrax's end is
    already that, and `last_dt` is NaN (a continuation starts with the pool's first step).
    """
    solver = pair_solver(method)
    track = batching == "vmap"

    def one(signal: Any, point: ThetaStar, lane: PairLanes, ts: Any, controls: Any) -> Any:
        return pair_core(
            forms,
            solver,
            max_steps,
            signal,
            point.as_theta(),
            lane.x0,
            lane.alive,
            lane.fit_weight,
            lane.shift,
            lane.t0,
            lane.dt0,
            lane.t1,
            ts,
            controls,
            track_last_step=track,
        )

    key = (forms, method, max_steps, batching)
    batched = batch_kernel(one, (*_BATCHED, None, None), batching)
    return StoredKernel("pair", key, batched, PairSolution)


@lru_cache(maxsize=32)
def group_kernel(forms: tuple[Formulation, Formulation], method: str) -> Any:
    """`kernel(signal, point, state, shift, ts, t0, t_stop, t1, budget, controls)`, a
    `GroupChunk` of each group: one chunk of the grouped pair solve (`cylsweep.solve.group`).

    The batched arguments (`point`, a `ThetaStar`; `state`, a `GroupState`; `shift`) have a
    leading axis of groups and a second of G points; each group is one hoisted loop
    (`jax.lax.map` over the groups). The rest is shared by every group.
    """
    solver = SOLVERS[method]()

    def one(
        signal: Any,
        point: ThetaStar,
        state: GroupState,
        shift: Any,
        ts: Any,
        t0: Any,
        t_stop: Any,
        t1: Any,
        budget: Any,
        controls: Any,
    ) -> Any:
        return group_core(
            forms,
            solver,
            signal,
            point.as_theta(),
            state,
            shift,
            ts,
            t0,
            t_stop,
            t1,
            budget,
            controls,
        )

    batched = batch_kernel(one, (None, 0, 0, 0, None, None, None, None, None, None), "group")
    return StoredKernel("group", (forms, method), batched, GroupChunk)


@lru_cache(maxsize=32)
def group_tangent_kernel(forms: tuple[Formulation, Formulation], method: str) -> Any:
    """`kernel(signal, point, state, d_state, shift, d_shift, ts, t0, t_stop, t1, budget,
    controls)`, a `GroupTangentChunk` of each group: `group_kernel`'s chunk with the
    tangents of the state (`d_state`, a tuple in `group_tangent.DIFFERENTIABLE`'s order) and
    of the shift carried through it. Batched as `group_kernel`."""
    # The stages' loop as a plain while loop: its default, checkpointed one is a custom_vjp,
    # which forward mode cannot enter (diffrax's ForwardMode makes the same choice).
    solver = SOLVERS[method](scan_kind="lax")
    one = partial(group_tangent_core, forms, solver)
    in_axes = (None, 0, 0, 0, 0, 0, None, None, None, None, None, None)
    batched = batch_kernel(one, in_axes, "group")
    return StoredKernel("group_tangent", (forms, method), batched, GroupTangentChunk)


@lru_cache(maxsize=32)
def pilot_kernel(form: Formulation, max_steps: int, batching: Batching = "vmap") -> Any:
    """`kernel(signal, point, lanes, controls) -> Solution`: a chunk of at most `max_steps`
    steps of the reference model, for a `ThetaStar` `point` and `PilotLanes` `lanes`."""
    solver = SOLVERS["tsit5"]()
    unit = (1.0, 1.0, 1.0, 1.0)

    def one(signal: Any, point: ThetaStar, lane: PilotLanes, controls: Any) -> Any:
        return solve_core(
            form,
            solver,
            max_steps,
            signal,
            point.as_theta(),
            State(*lane.x0),
            lane.t0,
            lane.t1,
            jnp.stack([lane.t0, lane.t1]),
            controls,
            unit,
            dt0=lane.dt0,
            track_last_step=True,
        )

    batched = batch_kernel(one, (*_BATCHED, None), batching)
    return StoredKernel("pilot", (form, max_steps, batching), batched, Solution)


@lru_cache(maxsize=32)
def tangent_kernel(
    forms: tuple[Formulation, Formulation],
    method: str,
    max_steps: int,
    initial: str | tuple[float, ...],
    batching: Batching = "map",
) -> Any:
    """`kernel(signal, u, t_u, dt0, controls) -> TangentSolution`: each lane's whole pair
    solve and its derivatives, for u (N, 3) = (log10 D*, A*, log10 P*) and (N,) test periods
    (0 for a padding lane) and first steps; `signal` and `controls` are shared."""
    solver = pair_solver(method)

    def one(signal: Any, u: Any, t_u: Any, dt0: Any, controls: Any) -> Any:
        return pair_tangents(forms, solver, max_steps, signal, u, initial, t_u, dt0, controls)

    batched = batch_kernel(one, (None, 0, 0, 0, None), batching)
    key = (forms, method, max_steps, initial, batching)
    return StoredKernel("tangent", key, batched, TangentSolution)


def lane_steps(
    steps: np.ndarray, slices: int, real: int | np.ndarray | None = None
) -> tuple[float, float]:
    """(useful, paid) lane-steps of one `DeviceSplit` call of a batch cut into `slices` slices.

    Each slice steps until its slowest lane is done, so it pays max × lanes; padding lanes do
    no useful work. `real` is the number of leading real lanes, or a mask of the real lanes
    (default: all). Lockstep efficiency is useful / paid.
    """
    steps = np.asarray(steps, dtype=float)
    if real is None:
        real = len(steps)
    mask = np.arange(len(steps)) < real if np.ndim(real) == 0 else np.asarray(real, dtype=bool)
    paid = sum(float(chunk.max(initial=0.0)) * len(chunk) for chunk in np.split(steps, slices))
    return float(steps[mask].sum()), paid


class DeviceSplit:
    """Runs a kernel on equal slices of a batch, one slice per device, one thread per slice."""

    def __init__(self, devices: tuple[Any, ...]):
        self.devices = devices
        self.pool = ThreadPoolExecutor(max_workers=len(devices))

    def __call__(self, kernel: Any, shared: tuple, batched: tuple, tail: tuple) -> Any:
        """kernel(*shared, *batched, *tail) with `batched` arrays cut along their first axis.

        Returns the outputs as host numpy arrays, concatenated in batch order.
        """
        n = len(self.devices)
        size = len(batched[0])
        if size % n:
            raise ValueError(f"batch of {size} does not split over {n} devices")
        step = size // n

        def run(k: int) -> Any:
            device = self.devices[k]
            part = tuple(np.asarray(b)[k * step : (k + 1) * step] for b in batched)
            args = jax.device_put((shared, part, tail), device)
            out = kernel(*args[0], *args[1], *args[2])
            return jax.tree.map(np.asarray, out)

        parts = list(self.pool.map(run, range(n)))
        return jax.tree.map(lambda *xs: np.concatenate(xs, axis=0), *parts)


class DeviceQueue:
    """Runs calls of a kernel on whichever local device is free, one thread per device.

    A sweep's round of chunks is a list of independent calls of one shape; each goes whole to
    one device, so a device that finishes a short call takes the next at once, and no call is
    padded beyond its own size. Results do not depend on the device or the number of devices:
    every device runs the same compiled kernel on the same lanes.

    Each call runs with `progress` as the current meter of its thread
    (`cylsweep.progress.reporting`), so that the kernel store tells it of a kernel it prepares.
    """

    def __init__(self, devices: tuple[Any, ...], progress: ProgressMeter = NO_PROGRESS):
        self.progress = progress
        self.pool = ThreadPoolExecutor(max_workers=len(devices))
        self.free: queue.SimpleQueue = queue.SimpleQueue()
        for device in devices:
            self.free.put(device)

    def map(self, kernel: Any, shared: tuple, calls: list[tuple], tail: tuple) -> list[Any]:
        """[kernel(*shared, *batched, *tail) for batched in calls] as host numpy arrays."""
        return list(self.imap(kernel, shared, calls, tail))

    def imap(self, kernel: Any, shared: tuple, calls: list[tuple], tail: tuple) -> Any:
        """`map`, yielding each call's result in order as soon as it and those before it are
        done; every call is submitted at once."""

        def run(batched: tuple) -> Any:
            device = self.free.get()
            try:
                args = jax.device_put((shared, batched, tail), device)
                with reporting(self.progress):
                    out = kernel(*args[0], *args[1], *args[2])
                return jax.tree.map(np.asarray, out)
            finally:
                self.free.put(device)

        return self.pool.map(run, calls)
