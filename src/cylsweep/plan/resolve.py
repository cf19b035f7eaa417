"""A sweep job resolved into what the engine needs: grid, tiles, windows, signals, settings.

`plan_job` turns a validated `JobConfig` into a `Plan`. The plan's hash is the job's identity
in a result file (`cylsweep.store.provenance.config_hash`): a file is resumed only by the plan
that made it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from cylsweep.config.job import JobConfig
from cylsweep.model.equations import MODELS, Formulation, formulation
from cylsweep.model.inputs import Signal, as_arrays
from cylsweep.plan.grid import Grid, Tile, Tiles, block_shape, tiles, windows
from cylsweep.solve.settings import SolverSettings

FIT_METHOD = (
    "continuous: FIT_i = 100 (1 - sqrt(E_i / V_i)) with E_i = ∫(ŷ_i - y_i)^2 dt and V_i the "
    "time-integrated squared deviation of the reference from its mean over [0, T_e]; both "
    "integrals are carried as extra states of one solve of both models (cylsweep.solve.pair), "
    "so the FIT does not depend on the sample count"
)


#: Job keys that say where and how a sweep runs, not what it computes.
SCHEDULING_KEYS = ("output", "batch_size", "window_size", "executor")

#: Keys added after files were written, with the default that computes what those files
#: hold: at that default a key is left out of the identity, so that the files keep theirs.
ADDED_KEYS = {"sensitivities": False}


def config_hash(resolved: dict[str, Any]) -> str:
    """The identity of a job in a result file: a hash of what it computes.

    Where a result lives, and how the work is cut into batches, windows or tasks, is not what
    is computed (they change the rounding at marginal points, not the computation), so a file
    resumes under other such settings.

    **Arguments:**

    - `resolved`: the resolved job, `JobConfig.model_dump(mode="json")`.

    **Returns:** the SHA-256, as 64 hex digits, of its canonical JSON (keys sorted), without
    the keys of `SCHEDULING_KEYS`, nor those of `ADDED_KEYS` at their default.
    """
    identity = {
        k: v
        for k, v in resolved.items()
        if k not in SCHEDULING_KEYS and not (k in ADDED_KEYS and v == ADDED_KEYS[k])
    }
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class Plan:
    """A job turned into what the engine needs."""

    job: JobConfig
    resolved: dict[str, Any]
    hash: str
    grid: Grid
    tiles: Tiles
    block: tuple[int, int, int]
    signals: list[Signal]
    durations: list[float]
    times: np.ndarray
    forms: tuple[Formulation, Formulation]  # (reference, candidate)
    settings: SolverSettings
    fallback: SolverSettings | None
    fallback_after: int | None
    chunk_steps: int
    survivor_probe: int
    batching: str  # auto | group | map | vmap, resolved per device kind by the engine
    group_size: int

    @property
    def windows(self) -> list[list[Tile]]:
        """The units of work: consecutive tiles of one input, up to `window_size` points."""
        return list(windows(self.tiles, self.job.window_size))

    def pending_windows(self, todo: Sequence[Tile]) -> list[tuple[int, list[Tile], list[Tile]]]:
        """(index, window, its tiles in `todo`) for each window that holds a tile of `todo`.

        A window is always solved whole, tiles already done included: the same pool gives the
        same batches, so a resumed sweep writes what an uninterrupted one would have, bit for
        bit, whichever executor solves it.
        """
        pending = {t.index for t in todo}
        out = []
        for index, window in enumerate(self.windows):
            mine = [t for t in window if t.index in pending]
            if mine:
                out.append((index, window, mine))
        return out

    @property
    def model_order(self) -> list[int]:
        """Index into (reference, candidate) for each model of `MODELS`."""
        names = [f.model for f in self.forms]
        return [names.index(m) for m in MODELS]


def plan_job(job: JobConfig) -> Plan:
    """Resolve a validated job into what the engine needs.

    The reference model is the job's `reference`, the candidate the other one, both in the
    job's `coordinates`. The fallback solver, if any, shares the primary's tolerances, step
    budget and stall floor; its `after_steps` is capped at `max_steps`.

    **Arguments:**

    - `job`: a validated job (`cylsweep.config.job.load_job`).

    **Returns:** a `Plan`: the grid and its tiles, each input's signal, test period and
    sample times, the (reference, candidate) formulations, the solver settings and the
    job's hash (`config_hash`).
    """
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
        chunk_steps=s.chunk_steps,
        survivor_probe=s.survivor_probe,
        batching=s.batching,
        group_size=s.group_size,
    )


def initial_state_of(job: JobConfig) -> str | tuple[float, ...]:
    return job.initial_state if isinstance(job.initial_state, str) else tuple(job.initial_state)


def resolved_yaml(plan: Plan) -> str:
    return yaml.safe_dump(plan.resolved, sort_keys=False)
