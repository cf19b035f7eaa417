"""Solve a plan's tiles on the local devices; each solved tile goes to the caller (the runner
writes it: `cylsweep.run.tile_writer`), as a `cylsweep.plan.records.TileResult`.

One pass per window (consecutive tiles of one input, up to `window_size` points, solved as one
pool of points), batched as the devices say (`cylsweep.engine.batching`: on CPU devices
`group`, G points per loop regrouped by cost at chunk boundaries (`cylsweep.engine.group_pool`),
or `map`, one trajectory per loop; step 1's ranking buys nothing there and is skipped; `vmap`
on accelerators):

1. under `vmap`, a pilot (a capped, loose-tolerance solve of the reference model) ranks the
   tile's points by cost, and flags as stiff those that run out of its cap;
2. the primary solver (the job's `solver.method`) solves the other points in batches of
   similar cost, with the step budget `solver.fallback.after_steps` when a fallback is set;
3. stiff points, and points that ran out of that budget, are solved from the start by the
   fallback solver (an implicit one: pressures near zero make the valve's square root stiff,
   physics.md §7), in small padded batches, with the full budget `solver.max_steps`;
4. each tile of the window is handed to the caller's `write` (the runner writes and flushes
   it, then marks it done). Except under `vmap`, a window's tiles are solved and handed over
   one by one, since no bit of one depends on another.

The calls of a round run on the free slots (on a CPU, one per core, sharing one host device,
so each kernel is compiled once: `cylsweep.engine.devices`), through the kernels of
`cylsweep.engine.kernels`; the driver is the only writer.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import jax
import numpy as np

from cylsweep.engine import batching
from cylsweep.engine.batching import padded
from cylsweep.engine.devices import sweep_devices
from cylsweep.engine.group_pool import CHUNK_ENDS, GroupPool
from cylsweep.engine.kernels import (
    DeviceQueue,
    group_kernel,
    group_tangent_kernel,
    lane_steps,
    pair_kernel,
    pilot_kernel,
)
from cylsweep.engine.pools import PairPool, PilotPool, lane_arrays, run_rounds
from cylsweep.engine.tangents import (
    Sensitivities,
    grouped_sensitivities,
    initial_tangents,
    solve_tangents,
)
from cylsweep.model.equations import N_CHANNELS, State, outputs
from cylsweep.model.params import ThetaStar
from cylsweep.plan.grid import Tile
from cylsweep.plan.records import TileData, TileResult, TileStats
from cylsweep.plan.resolve import Plan, initial_state_of
from cylsweep.progress import NO_PROGRESS, ProgressMeter, reporting
from cylsweep.solve.fit import fit_from_integrals
from cylsweep.solve.settings import EXPLICIT, Controls, SolverSettings
from cylsweep.solve.single import initial_state
from cylsweep.solve.status import Status

_log = logging.getLogger("cylsweep.engine")

#: The first step of every sweep solve, as a fraction of the test period. The controller grows
#: it tenfold per step at most, so it costs a few steps; later chunks start with the last
#: accepted step of the chunk before.
FIRST_STEP = 1e-6

#: The pilot: a loose-tolerance, capped solve of the reference model that ranks points by cost.
PILOT = SolverSettings(method="tsit5", rtol=1e-5, atol=1e-7, max_steps=8000)


@dataclass
class PointResults:
    """What `Engine.solve_points` returns: flat per-point arrays, per-model ones (n, 2, ...)
    in (reference, candidate) order; `by_model` reorders them to `MODELS`."""

    fit: np.ndarray  # (n, channel)
    fit_reason: np.ndarray  # (n, channel)
    t_fit: np.ndarray  # (n,)
    status: np.ndarray  # (n, 2)
    t_e: np.ndarray  # (n, 2)
    num_steps: np.ndarray  # (n, 2)
    samples: np.ndarray  # (n, 2, sample, channel)
    solver_pass: np.ndarray  # (n,) 0 primary, 1 stiff fallback
    lockstep_efficiency: float = 1.0
    #: The derivatives, where `solve_points` was asked for them.
    sensitivities: Sensitivities | None = None

    @classmethod
    def empty(cls, n: int, samples: int) -> PointResults:
        return cls(
            fit=np.full((n, N_CHANNELS), np.nan),
            fit_reason=np.zeros((n, N_CHANNELS), dtype=np.uint8),
            t_fit=np.full(n, np.nan),
            status=np.zeros((n, 2), dtype=np.uint8),
            t_e=np.full((n, 2), np.nan),
            num_steps=np.zeros((n, 2), dtype=np.int64),
            samples=np.full((n, 2, samples, N_CHANNELS), np.nan),
            solver_pass=np.zeros(n, dtype=np.uint8),
        )

    def by_model(self, key: str, order: list[int]) -> np.ndarray:
        """A per-model array (n, 2, ...) with its model axis in `MODELS` order."""
        return getattr(self, key)[:, order]

    def rows(self, rows: slice) -> PointResults:
        return PointResults(
            **{
                f.name: getattr(self, f.name)[rows]
                for f in fields(self)
                if f.name not in ("lockstep_efficiency", "sensitivities")
            },
            lockstep_efficiency=self.lockstep_efficiency,
            sensitivities=None if self.sensitivities is None else self.sensitivities.rows(rows),
        )


class _Lockstep:
    """Useful vs paid point-steps of the calls of a window (efficiency = useful / paid)."""

    def __init__(self) -> None:
        self.useful = 0.0
        self.paid = 0.0

    def add(self, steps: np.ndarray, real: np.ndarray, *, together: bool = True) -> None:
        """Count one call; `together`: its lanes step in lockstep (`vmap`), else each lane
        pays its own steps only (`map`)."""
        useful, paid = lane_steps(steps, 1, real)
        if not together:
            paid = float(np.asarray(steps, dtype=float).sum())
        self.useful += useful
        self.paid += paid

    @property
    def efficiency(self) -> float:
        return self.useful / self.paid if self.paid > 0 else 1.0


class Engine:
    """Solves the tiles of a plan on the local devices.

    Under `vmap` batching the points of a window are ranked by a pilot solve and solved in
    batches of similar cost, and points the pilot finds stiff (they ran out of its step cap)
    go straight to the fallback solver; under `map` there is no pilot. Either way, points
    that exhaust the primary solver's budget are solved again by the fallback. Without a
    fallback in the plan, every point is left to the primary solver.

    **Arguments:**

    - `plan`: the resolved job (`cylsweep.plan.resolve.plan_job`); its `batch_size` is the
      number of lanes per call, its `batching` ("auto", "group", "map" or "vmap") is
      resolved for `devices` (`cylsweep.engine.batching.resolve`: "auto" is `group` on CPUs
      only, else `vmap`).
    - `devices`: the slots the calls run on, one call at a time each (a device may appear
      more than once); by default `cylsweep.engine.devices.sweep_devices()`.
    - `progress`: told (`solved`) how many points each batch of the primary pass finished,
      as it finishes (progress within a window), and (`stage`, through the kernel store) each
      kernel it compiles or loads; by default nothing is told.
    """

    FALLBACK_PER_DEVICE = 4
    #: From how many points to do a run prepares the fallback's kernel while the primary
    #: pass solves (`prepare_fallback`): a smaller run may need no fallback at all, and would
    #: then wait for a compile it does not use.
    PREPARE_FALLBACK_POINTS = 1000

    def __init__(
        self,
        plan: Plan,
        devices: list[Any] | None = None,
        progress: ProgressMeter = NO_PROGRESS,
    ):
        self.plan = plan
        #: Told the points each batch of the primary pass finished, and the kernels prepared.
        self.progress = progress
        self.devices = tuple(devices or sweep_devices())
        self.queue = DeviceQueue(self.devices, progress)
        self.batching = batching.resolve(plan.batching, self.devices)
        #: How the per-point kernels (the fallback's, and all of them if not grouped) batch.
        self.point_batching = "map" if self.batching == "group" else self.batching
        self.call_size = plan.job.batch_size
        # Few points go to the fallback: small calls share them out over the devices.
        self.fallback_size = self.FALLBACK_PER_DEVICE

    @property
    def lockstep(self) -> bool:
        """Whether a batch's lanes step together (`vmap`): only then do chunks, probes and the
        pilot's ranking pay (`cylsweep.engine.pools`). Under `map` every segment is one chunk."""
        return self.batching == "vmap"

    def _chunk(self, budget: int) -> int:
        return min(self.plan.chunk_steps, budget) if self.lockstep else budget

    def _primary_budget(self) -> int:
        plan = self.plan
        return plan.fallback_after if plan.fallback_after is not None else plan.settings.max_steps

    def pilot(self, input_index: int, D, A, P, x0) -> tuple[np.ndarray, np.ndarray]:
        """(steps, status) of the pilot at each point: a loose-tolerance solve of the reference
        model, in chunks (`pools.PilotPool`), capped at `PILOT.max_steps` steps in all."""
        plan = self.plan
        kernel = pilot_kernel(plan.forms[0], self._chunk(PILOT.max_steps), self.point_batching)
        t_u = plan.durations[input_index]
        controls = Controls.from_settings(replace(PILOT, stall_step=plan.settings.stall_step), t_u)
        pool = PilotPool(x0[:, 0], t_u, PILOT.max_steps, FIRST_STEP * t_u)
        advance = self._chunk_calls(
            kernel, input_index, (controls,), self.call_size, (D, A, P), pool, lockstep=None
        )
        run_rounds(pool, advance, self.call_size, np.zeros(len(D)))
        return pool.steps, pool.status

    def _chunk_calls(
        self,
        kernel: Any,
        input_index: int,
        tail: tuple,
        size: int,
        points: tuple,
        pool: PilotPool | PairPool,
        lockstep: _Lockstep | None,
    ) -> Callable[[list[np.ndarray]], Iterable[dict[str, np.ndarray]]]:
        """`advance(groups)` for `run_rounds`: one chunk of `kernel` for the pool's points in
        each group, in calls of `size` lanes padded in front, run on the free devices; the
        real lanes' outputs of each call."""
        D, A, P = points
        shared = (self.plan.signals[input_index],)

        def advance(groups: list[np.ndarray]) -> Iterator[dict[str, np.ndarray]]:
            calls, masks = [], []
            for group in groups:
                idx = padded(group, size, front=True)
                real = np.arange(size) >= size - len(group)
                masks.append(real)
                # Under `map` a padding lane costs a whole solve unless it has nothing to do;
                # under `vmap` it runs beside the others anyway, and is left as it was.
                idle = None if self.lockstep else ~real
                calls.append((ThetaStar(D[idx], A[idx], P[idx]), pool.lanes(idx, idle=idle)))
            results = self.queue.imap(kernel, shared, calls, tail)  # every call submitted now

            def real_lanes(raw: Any, real: np.ndarray) -> dict[str, np.ndarray]:
                chunk = lane_arrays(raw)
                if lockstep is not None:
                    lockstep.add(chunk["num_steps"], real, together=self.lockstep)
                return {k: v[real] for k, v in chunk.items()}

            return (real_lanes(raw, real) for raw, real in zip(results, masks, strict=True))

        return advance

    def _solve_pool(
        self,
        input_index: int,
        rows: np.ndarray,
        settings: SolverSettings,
        size: int,
        points: tuple,
        x0: np.ndarray,
        guess: np.ndarray,
        out: PointResults,
        lockstep: _Lockstep | None,
    ) -> int:
        """Solve the points `rows` with `settings` in rounds of chunks (`cylsweep.engine.pools`),
        in calls of `size` lanes padded in front, ranked first by the pilot's step counts
        `guess`; returns the number of rounds."""
        plan = self.plan
        if not len(rows):
            return 0
        D, A, P = (axis[rows] for axis in points)
        t_u = plan.durations[input_index]
        ts = plan.times[input_index]
        budget = self._primary_budget() if settings is plan.settings else settings.max_steps
        kernel = pair_kernel(plan.forms, settings.method, self._chunk(budget), self.point_batching)
        theta = _theta_of(D, A, P)
        shift = _reference_outputs(x0[rows], theta)
        pool = PairPool(
            x0[rows],
            shift,
            ts,
            t_u,
            budget,
            FIRST_STEP * t_u,
            survivor_probe=plan.survivor_probe if self.lockstep else 0,
        )
        tail = (np.asarray(ts, dtype=float), Controls.from_settings(settings, t_u))
        advance = self._chunk_calls(kernel, input_index, tail, size, (D, A, P), pool, lockstep)
        report = self.progress.solved if lockstep is not None else None  # the primary pass only
        rounds = run_rounds(pool, advance, size, guess[rows], finished=report)
        res = pool.result()
        fit, reason = fit_from_integrals(res["s1"], res["s2"], res["err"], shift, res["t_fit"])
        out.fit[rows] = np.asarray(fit)
        out.fit_reason[rows] = np.asarray(reason)
        for key in ("t_fit", "status", "t_e", "num_steps", "samples"):
            getattr(out, key)[rows] = res[key]
        return rounds

    def _initial_states(self, points: tuple) -> np.ndarray:
        """(n, 2, 4): the job's initial pressure state of both models at each point."""
        theta = _theta_of(*points)
        n = len(points[0])
        x_init = np.stack(
            [
                np.asarray(c, dtype=float) * np.ones(n)
                for c in initial_state(initial_state_of(self.plan.job), theta)
            ],
            -1,
        )
        return np.repeat(x_init[:, None, :], 2, axis=1)

    def prepare_fallback(self, input_index: int) -> None:
        """Load or trace, and compile, the fallback's kernel with one call whose lanes are all
        idle, so that a window's first fallback call finds it ready.

        `run` does this on a thread of its own while the primary pass solves: the fallback's
        implicit kernel is the slowest to prepare (docs/performance.md, version 12). A
        failure here is left for the real call to report.
        """
        plan = self.plan
        settings = plan.fallback
        if settings is None:
            return
        size = self.fallback_size
        points = tuple(
            np.full(size, float(axis[0])) for axis in (plan.grid.D, plan.grid.A, plan.grid.P)
        )
        x0 = self._initial_states(points)
        t_u = plan.durations[input_index]
        ts = plan.times[input_index]
        shift = _reference_outputs(x0, _theta_of(*points))
        pool = PairPool(x0, shift, ts, t_u, settings.max_steps, FIRST_STEP * t_u)
        kernel = pair_kernel(
            plan.forms, settings.method, self._chunk(settings.max_steps), self.point_batching
        )
        lanes = pool.lanes(np.arange(size), idle=np.ones(size, dtype=bool))
        args = jax.device_put(
            (
                (plan.signals[input_index],),
                (ThetaStar(*points), lanes),
                (np.asarray(ts, dtype=float), Controls.from_settings(settings, t_u)),
            ),
            self.devices[0],
        )
        with reporting(self.progress):  # the kernel store tells it that the kernel is prepared
            jax.block_until_ready(kernel(*args[0], *args[1], *args[2]))

    def grouped(self, settings: SolverSettings) -> bool:
        """Whether `settings` are solved as groups of points (`cylsweep.solve.group`)."""
        return self.batching == "group" and settings.method in EXPLICIT

    def _solve_groups(
        self,
        input_index: int,
        points: tuple,
        x0: np.ndarray,
        units: list[np.ndarray],
        out: PointResults,
        lockstep: _Lockstep,
        tangents: bool = False,
    ) -> dict[str, np.ndarray] | None:
        """Solve every point with the primary solver as groups (`engine.group_pool`): chunk
        by chunk, the groups of each chunk in calls of `batch_size // group_size` groups.
        With `tangents`, the differentiated chunks (`solve.group_tangent`): returns their
        values and derivatives for `engine.tangents.grouped_sensitivities`."""
        plan = self.plan
        size = plan.group_size
        per_call = max(1, self.call_size // size)
        t_u = plan.durations[input_index]
        ts = plan.times[input_index]
        D, A, P = points
        theta = _theta_of(D, A, P)
        shift = _reference_outputs(x0, theta)
        d_x0 = d_shift = None
        if tangents:
            d_x0, d_shift = initial_tangents(initial_state_of(plan.job), D, A, P)
            kernel = group_tangent_kernel(plan.forms, plan.settings.method)
        else:
            kernel = group_kernel(plan.forms, plan.settings.method)
        pool = GroupPool(x0, units, len(ts), FIRST_STEP * t_u, d_x0=d_x0)
        controls = Controls.from_settings(plan.settings, t_u)
        budget = float(self._primary_budget())
        shared = (plan.signals[input_index],)
        t0 = 0.0
        for fraction in CHUNK_ENDS:
            t_stop = t_u if fraction == 1.0 else fraction * t_u
            tail = (np.asarray(ts, dtype=float), t0, t_stop, t_u, budget, controls)
            reached = slice(
                int(np.searchsorted(ts, t0, side="left")),
                int(np.searchsorted(ts, t_stop, side="right")),
            )
            groups = pool.groups(size)
            calls, members = [], []
            for first in range(0, len(groups), per_call):
                mine = groups[first : first + per_call]
                mine = mine + [mine[-1][:0]] * (per_call - len(mine))  # idle groups
                lanes = [pool.lanes(g, size) for g in mine]
                idx = np.stack([lane[0] for lane in lanes])
                state = jax.tree.map(lambda *xs: np.stack(xs), *[lane[1] for lane in lanes])
                point = ThetaStar(D[idx], A[idx], P[idx])
                if tangents:
                    d_state = pool.lane_tangents(idx)
                    calls.append((point, state, d_state, shift[idx], d_shift[idx]))
                else:
                    calls.append((point, state, shift[idx]))
                members.append(mine)
            finished = 0
            for raw, mine in zip(
                self.queue.imap(kernel, shared, calls, tail), members, strict=True
            ):
                chunk = lane_arrays(raw)
                for k, g in enumerate(mine):
                    if len(g):
                        lane = {key: v[k] for key, v in chunk.items()}
                        finished += pool.absorb(g, lane, t_stop - t0, reached)
                if finished:
                    self.progress.solved(finished)
                    finished = 0
            t0 = t_stop
        res = pool.result()
        lockstep.useful += float(np.ceil(pool.state["effort"]).sum())
        lockstep.paid += float(pool.lane_steps)
        fit, reason = fit_from_integrals(res["s1"], res["s2"], res["err"], shift, res["t_fit"])
        out.fit[:] = np.asarray(fit)
        out.fit_reason[:] = np.asarray(reason)
        for key in ("t_fit", "status", "t_e", "num_steps", "samples"):
            getattr(out, key)[:] = res[key]
        if not tangents:
            return None
        return {**res, "shift": shift, "x_end": pool.state["x"], **pool.d_result()}

    def solve_points(
        self,
        input_index: int,
        D: np.ndarray,
        A: np.ndarray,
        P: np.ndarray,
        units: list[np.ndarray] | None = None,
        *,
        sensitivities: bool = False,
    ) -> PointResults:
        """Solve both models at arbitrary points (D*, A*, P*) for one input of the plan.

        The points need not lie on the plan's grid; they start from the job's
        `initial_state`, and are solved as one pool (pilot, primary, fallback, as in the
        class docstring).

        **Arguments:**

        - `input_index`: which of the plan's inputs (signals) drives the spool, from 0.
        - `D`, `A`, `P`: the non-dimensional parameters, arrays of one size (any shape,
          flattened in C order).
        - `units`: under `group` batching, index arrays that partition the points; a group
          never crosses a unit, so a point's result depends on its unit only (default: one
          unit of all points). `solve_window` passes one unit per tile.
        - `sensitivities`: also the derivatives along (log10 D*, A*, log10 P*)
          (`engine.tangents`), in the result's `sensitivities`: under `group` batching from
          the same solve, differentiated; otherwise by a pass of their own after it.

        **Returns:** a `PointResults`: per-point arrays are flat (n, ...), per-model arrays
        (n, 2, ...) in (reference, candidate) order; `by_model` reorders them to `MODELS`.
        A point that leaves the domain or runs out of steps is a normal result with its
        status; nothing is raised for it.
        """
        plan = self.plan
        D, A, P = (np.asarray(x, dtype=float).ravel() for x in (D, A, P))
        points = (D, A, P)
        n = len(D)
        x0 = self._initial_states(points)
        out = PointResults.empty(n, plan.job.samples)
        # Without lockstep, ranking buys nothing, and a stiff point costs only its primary
        # budget before its fallback: the pilot would cost more than it saves (measured,
        # docs/performance.md).
        cost = np.zeros(n)
        stiff = np.zeros(n, dtype=bool)
        if self.lockstep:
            cost, pilot_status = self.pilot(input_index, *points, x0)
            if plan.fallback is not None:
                stiff = pilot_status == int(Status.MAX_STEPS)
        lockstep = _Lockstep()
        primary = np.flatnonzero(~stiff)
        differentiated = None
        if self.grouped(plan.settings):
            units = [np.arange(n)] if units is None else units
            differentiated = self._solve_groups(
                input_index, points, x0, units, out, lockstep, tangents=sensitivities
            )
        else:
            self._solve_pool(
                input_index,
                primary,
                plan.settings,
                self.call_size,
                points,
                x0,
                cost,
                out,
                lockstep,
            )
        if plan.fallback is not None:
            exhausted = (out.status == int(Status.MAX_STEPS)).any(axis=1) & ~stiff
            redo = np.flatnonzero(stiff | exhausted)
            self._solve_pool(
                input_index, redo, plan.fallback, self.fallback_size, points, x0, cost, out, None
            )
            out.solver_pass[redo] = 1
        out.lockstep_efficiency = lockstep.efficiency
        if differentiated is not None:
            t_u = float(plan.durations[input_index])
            out.sensitivities = grouped_sensitivities(differentiated, out, t_u, _theta_of(*points))
        elif sensitivities:
            out.sensitivities = solve_tangents(self, input_index, points, out)
        return out

    def solve(self, tile: Tile) -> TileResult:
        """Solve one tile on its own (a window of one)."""
        return self.solve_window([tile])[0]

    def solve_window(self, window: Sequence[Tile]) -> list[TileResult]:
        """Solve tiles of one input as one pool of points.

        Solving a window as one pool gives the same batches whichever tiles of it are still
        to do, so a resumed sweep writes what an uninterrupted one would have.

        **Arguments:**

        - `window`: tiles of the plan's grid, all of the same input (`Plan.windows`).

        **Returns:** one `TileResult` per tile, in the order of `window`: its data shaped
        like the tile's block, models in `MODELS` order, and its stats (the window's wall
        time shared out by point count).

        **Raises:** `ValueError` if the tiles are of more than one input.
        """
        if len({t.input for t in window}) != 1:
            raise ValueError("a window holds tiles of one input")
        started = time.perf_counter()
        grid = self.plan.grid
        D, A, P = (
            np.concatenate(axis) for axis in zip(*(t.points(grid) for t in window), strict=True)
        )
        sizes = np.cumsum([0] + [t.size for t in window])
        units = [np.arange(a, b) for a, b in itertools.pairwise(sizes)]
        res = self.solve_points(
            window[0].input, D, A, P, units=units, sensitivities=self.plan.job.sensitivities
        )
        wall = time.perf_counter() - started
        total = sum(t.size for t in window)
        out, start = [], 0
        for tile in window:
            rows = slice(start, start + tile.size)
            start += tile.size
            mine = res.rows(rows)
            stats = TileStats(
                lockstep_efficiency=res.lockstep_efficiency,
                wall_s=wall * tile.size / total,
                max_steps=int(mine.num_steps.max()),
                fallback_points=int(mine.solver_pass.sum()),
            )
            data = self._shape(tile, mine, mine.sensitivities)
            out.append(TileResult(tile, data, stats))
        return out

    def _shape(self, tile: Tile, res: PointResults, sens: Sensitivities | None) -> TileData:
        """Reshape flat (n, ...) arrays to the tile block, models in `MODELS` order."""
        plan = self.plan
        shape = tile.shape
        order = plan.model_order
        dtype = np.dtype(plan.job.store.dtype)

        def per_model(x):  # (n, 2, ...) -> (2, bD, bA, bP, ...)
            x = np.moveaxis(x, 1, 0)[order]
            return x.reshape((2, *shape, *x.shape[2:]))

        return TileData(
            fit=res.fit.reshape((*shape, -1)),
            fit_reason=res.fit_reason.reshape((*shape, -1)),
            t_fit=res.t_fit.reshape(shape),
            solver_pass=res.solver_pass.reshape(shape),
            t_e=per_model(res.t_e),
            status=per_model(res.status).astype(np.uint8),
            num_steps=per_model(res.num_steps).astype(np.int64),
            trajectories=per_model(res.samples).astype(dtype),
            **(
                {}
                if sens is None
                else {
                    "fit_gradient": sens.fit_gradient.reshape((*shape, N_CHANNELS, -1)),
                    "t_e_gradient": per_model(sens.t_e_gradient),
                    "gradient_reason": sens.gradient_reason.reshape(shape),
                }
            ),
        )

    def run(self, todo: list[Tile], write: Callable[[TileResult], None]) -> None:
        """Solve the windows that hold a tile of `todo`, and hand each tile of `todo` to `write`.

        Each window is solved whole (`Plan.pending_windows`), tiles already done included,
        but only the tiles of `todo` are written.

        **Arguments:**

        - `todo`: the tiles still to do, e.g. `cylsweep.run.runner.pending_tiles`.
        - `write`: called with each `TileResult` of `todo`, window by window, as it is solved.

        **Returns:** nothing.
        """
        windows = self.plan.pending_windows(todo)
        preparing = None
        points = sum(t.size for t in todo)
        if windows and self.plan.fallback is not None and points >= self.PREPARE_FALLBACK_POINTS:
            preparing = threading.Thread(
                target=self._prepare_quietly, args=(windows[0][1][0].input,), daemon=True
            )
            preparing.start()
        try:
            for _, window, pending in windows:
                wanted = {t.index for t in pending}
                for part in self.parts(window, pending):
                    for result in self.solve_window(part):
                        if result.tile.index in wanted:
                            write(result)
        finally:
            if preparing is not None:  # a process must not exit while XLA compiles
                preparing.join()

    def parts(self, window: Sequence[Tile], pending: Sequence[Tile]) -> list[Sequence[Tile]]:
        """What to solve of a window, in order. Where lanes do not step together (`group` and
        `map` batching), each pending tile alone, so that it is written as soon as it is solved
        and an interrupt keeps every finished tile: no bit of a tile depends on the others
        there (a group never spans two tiles, `GroupPool.groups`; under `map` each point is
        its own loop; tests/test_batching.py). Under `vmap`, the whole window, done tiles
        included, so that the batches are those of a run that was never interrupted.
        """
        if self.lockstep:
            return [window]
        return [[tile] for tile in pending]

    def _prepare_quietly(self, input_index: int) -> None:
        try:
            self.prepare_fallback(input_index)
        except Exception:  # the real call reports it
            _log.debug("preparing the fallback kernel failed", exc_info=True)


def _reference_outputs(x0: np.ndarray, theta: Any) -> np.ndarray:
    """(n, 5): the reference model's outputs in the states `x0` (n, 2, 4), the shift c of
    the FIT integrals."""
    return np.stack([np.asarray(c) for c in outputs(State(*x0[:, 0].T), theta)], -1)


def _theta_of(D: np.ndarray, A: np.ndarray, P: np.ndarray) -> Any:
    return ThetaStar(
        np.asarray(D, dtype=float), np.asarray(A, dtype=float), np.asarray(P, dtype=float)
    ).as_theta()
