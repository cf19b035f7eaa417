"""Run a sweep job: plan the tiles, solve them on the local devices, write the result file.

One pass per tile:

1. the primary solver (the job's `solver.method`) runs the whole tile as one vmapped batch,
   with the step budget `solver.fallback.after_steps` when a stiff fallback is configured;
2. points that ran out of that budget are stiff (physics.md §7: pressures near zero make the
   valve's square root stiff) and are solved again from the start by the fallback solver, in
   small padded batches, with the full budget `solver.max_steps`;
3. the tile is written and flushed, then marked done.

Tiles are dispatched round-robin to the local devices (one host device per core on a CPU, see
`devices.py`), with one tile in flight per device; the driver is the only writer.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from cylsweep.config import JobConfig
from cylsweep.grid import Grid, Tile, batches, block_shape, padded, tiles
from cylsweep.inputs import Signal, as_arrays
from cylsweep.models import MODELS, Formulation, formulation
from cylsweep.solve import SOLVERS, Controls, SolverSettings, Status
from cylsweep.store import Layout, ResultStore, StoreError, check_writable, config_hash
from cylsweep.tile import TileOutput, solve_tile

FIT_METHOD = (
    "continuous: FIT_i = 100 (1 - sqrt(E_i / V_i)) with E_i = ∫(ŷ_i - y_i)^2 dt and V_i the "
    "time-integrated squared deviation of the reference from its mean over [0, T_e]; both "
    "integrals are carried as extra states of one solve of both models (cylsweep.pair), so the "
    "FIT does not depend on the sample count"
)


@dataclass(frozen=True)
class Plan:
    """A job turned into what the engine needs."""

    job: JobConfig
    resolved: dict[str, Any]
    hash: str
    grid: Grid
    tiles: list[Tile]
    block: tuple[int, int, int]
    signals: list[Signal]
    durations: list[float]
    times: np.ndarray
    forms: tuple[Formulation, Formulation]  # (reference, candidate)
    settings: SolverSettings
    fallback: SolverSettings | None
    fallback_after: int | None

    @property
    def batch_size(self) -> int:
        return int(np.prod(self.block))

    @property
    def model_order(self) -> list[int]:
        """Index into (reference, candidate) for each model of `MODELS`."""
        names = [f.model for f in self.forms]
        return [names.index(m) for m in MODELS]

    def layout(self) -> Layout:
        job = self.job
        return Layout(
            grid=self.grid,
            tiles=self.tiles,
            block=self.block,
            samples=job.samples,
            times=self.times,
            input_specs=[spec.model_dump() for spec in job.inputs],
            axis_spacing={k: getattr(job.grid, k).kind for k in ("D", "A", "P")},
            trajectories=job.store.trajectories,
            dtype=job.store.dtype,
            compression=None if job.store.compression == "none" else job.store.compression,
        )


def plan(job: JobConfig) -> Plan:
    """Resolve a validated job into grid, tiles, signals and solver settings."""
    grid = Grid(
        D=np.asarray(job.grid.D.points()),
        A=np.asarray(job.grid.A.points()),
        P=np.asarray(job.grid.P.points()),
        n_inputs=len(job.inputs),
    )
    durations = job.durations()
    times = np.stack([np.linspace(0.0, t_u, job.samples) for t_u in durations])
    candidate = "proposed" if job.reference == "conventional" else "conventional"
    forms = (
        formulation(job.reference, job.coordinates),
        formulation(candidate, job.coordinates),
    )
    s = job.solver
    settings = SolverSettings(
        method=s.method, rtol=s.rtol, atol=s.atol, max_steps=s.max_steps, stall_step=s.stall_step
    )
    fallback = None
    if s.fallback is not None:
        fallback = SolverSettings(
            method=s.fallback.method,
            rtol=s.rtol,
            atol=s.atol,
            max_steps=s.max_steps,
            stall_step=s.stall_step,
        )
    resolved = job.model_dump(mode="json")
    block = block_shape(grid, job.tile_size)
    return Plan(
        job=job,
        resolved=resolved,
        hash=config_hash(resolved),
        grid=grid,
        tiles=tiles(grid, job.tile_size),
        block=block,
        signals=[as_arrays(spec.to_signal()) for spec in job.inputs],
        durations=durations,
        times=times,
        forms=forms,
        settings=settings,
        fallback=fallback,
        fallback_after=None if s.fallback is None else min(s.fallback.after_steps, s.max_steps),
    )


def _initial(job: JobConfig) -> str | tuple[float, ...]:
    return job.initial_state if isinstance(job.initial_state, str) else tuple(job.initial_state)


def _dispatch(
    p: Plan,
    settings: SolverSettings,
    max_steps: int,
    input_index: int,
    D: np.ndarray,
    A: np.ndarray,
    P: np.ndarray,
    device: Any,
) -> TileOutput:
    """Start one vmapped kernel on `device`; returns without waiting (JAX dispatch is async)."""
    t_u = p.durations[input_index]
    args = (
        p.signals[input_index],
        jnp.asarray(D),
        jnp.asarray(A),
        jnp.asarray(P),
        jnp.asarray(t_u),
        jnp.asarray(p.times[input_index]),
        Controls.from_settings(settings, t_u),
    )
    args = jax.device_put(args, device)
    return solve_tile(p.forms, SOLVERS[settings.method](), max_steps, _initial(p.job), *args)


def _to_numpy(out: TileOutput) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in vars(out).items()}


@dataclass
class TileResult:
    tile: Tile
    data: dict[str, np.ndarray]
    stats: dict[str, Any]


@dataclass
class RunStats:
    """Counters of one `run` call."""

    tiles_total: int = 0
    tiles_done_before: int = 0
    tiles_run: int = 0
    points_run: int = 0
    fallback_points: int = 0
    wall_s: float = 0.0
    steps: list[float] = field(default_factory=list)

    @property
    def trajectories_per_s(self) -> float:
        return 2 * self.points_run / self.wall_s if self.wall_s > 0 else float("nan")


class Engine:
    """Solves the tiles of a plan on the local devices."""

    FALLBACK_BATCH = 8

    def __init__(self, p: Plan, devices: list[Any] | None = None):
        self.plan = p
        self.devices = devices or jax.local_devices()

    def _primary_budget(self) -> int:
        p = self.plan
        return p.fallback_after if p.fallback_after is not None else p.settings.max_steps

    def start(self, tile: Tile, device: Any) -> tuple[Tile, TileOutput, float, Any]:
        p = self.plan
        D, A, P = (padded(x, p.batch_size) for x in tile.points(p.grid))
        out = _dispatch(p, p.settings, self._primary_budget(), tile.input, D, A, P, device)
        return tile, out, time.perf_counter(), device

    def finish(self, tile: Tile, out: TileOutput, started: float, device: Any) -> TileResult:
        p = self.plan
        n = tile.size
        data = {k: v[:n] for k, v in _to_numpy(out).items()}
        cost = data["num_steps"].max(axis=1).astype(float)
        efficiency = float(cost.mean() / cost.max()) if cost.max() > 0 else 1.0
        solver_pass = np.zeros(n, dtype=np.uint8)
        stiff = (
            np.flatnonzero((data["status"] == int(Status.MAX_STEPS)).any(axis=1))
            if p.fallback is not None
            else np.array([], dtype=int)
        )
        if len(stiff):
            D, A, P = tile.points(p.grid)
            for group in batches(stiff, self.FALLBACK_BATCH):
                redo = _dispatch(
                    p,
                    p.fallback,
                    p.fallback.max_steps,
                    tile.input,
                    padded(D[group], self.FALLBACK_BATCH),
                    padded(A[group], self.FALLBACK_BATCH),
                    padded(P[group], self.FALLBACK_BATCH),
                    device,
                )
                again = _to_numpy(redo)
                for k in data:
                    data[k][group] = again[k][: len(group)]
            solver_pass[stiff] = 1
        result = self._shape(tile, data, solver_pass)
        stats = {
            "lockstep_efficiency": efficiency,
            "wall_s": time.perf_counter() - started,
            "max_steps": int(data["num_steps"].max()),
            "fallback_points": len(stiff),
        }
        return TileResult(tile=tile, data=result, stats=stats)

    def _shape(self, tile: Tile, data: dict[str, np.ndarray], solver_pass: np.ndarray) -> dict:
        """Reshape flat (B, ...) arrays to the tile block, models in `MODELS` order."""
        p = self.plan
        shape = tile.shape
        order = p.model_order
        dtype = np.dtype(p.job.store.dtype)

        def per_model(x):  # (B, 2, ...) -> (2, bD, bA, bP, ...)
            x = np.moveaxis(x, 1, 0)[order]
            return x.reshape((2, *shape, *x.shape[2:]))

        return {
            "fit": data["fit"].reshape((*shape, -1)),
            "fit_reason": data["fit_reason"].reshape((*shape, -1)),
            "t_fit": data["t_fit"].reshape(shape),
            "solver_pass": solver_pass.reshape(shape),
            "t_e": per_model(data["t_e"]),
            "status": per_model(data["status"]).astype(np.uint8),
            "num_steps": per_model(data["num_steps"]).astype(np.int64),
            "trajectories": per_model(data["samples"]).astype(dtype),
        }

    def run(
        self,
        todo: list[Tile],
        write: Callable[[TileResult], None],
    ) -> None:
        """Solve `todo`, one tile in flight per device, calling `write` as each finishes."""
        pending: deque = deque()
        for k, tile in enumerate(todo):
            if len(pending) == len(self.devices):
                write(self.finish(*pending.popleft()))
            pending.append(self.start(tile, self.devices[k % len(self.devices)]))
        while pending:
            write(self.finish(*pending.popleft()))


def resolved_yaml(p: Plan) -> str:
    return yaml.safe_dump(p.resolved, sort_keys=False)


def open_store(p: Plan, output: Path, *, resume: bool, overwrite: bool, attrs: dict) -> ResultStore:
    """Open or create the result file, refusing what would lose or mix results."""
    check_writable(output)
    if output.exists():
        if resume:
            return ResultStore.open_for_resume(output, p.hash)
        if not overwrite:
            raise StoreError(
                f"{output} exists; use --resume to continue it or --overwrite to replace it"
            )
        output.unlink()
    return ResultStore.create(output, p.layout(), attrs)


def pending_tiles(p: Plan, store: ResultStore) -> list[Tile]:
    done = store.done_mask()
    return [t for t in p.tiles if not done[t.region].all()]
