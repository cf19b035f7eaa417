"""Where FIT = level over a job's box, found by adaptive sampling: `cylsweep boundary`.

The search (`cylsweep.plan.octree`) solves a dyadic lattice over the job's box round by
round, only inside the cells that the level set may cross, each point with the FIT's
derivatives (`cylsweep.engine.tangents`), which both guide the refinement and locate the
level set between points (cubic Hermite interpolation along the lattice's edges).

Its file is a result file like a sweep's, of the job's box on the lattice's finest grid
(`lattice_job`: `sensitivities: true`, no trajectories), in which only the points solved
are `done`: the one reader opens it (`cylsweep.store.reader.load(partial=True)`,
`cylsweep.open`). Every round's points are written as they are solved, so an interrupted
search resumes: the search is replayed from the start, and a point the file holds is read
back instead of solved. The points are solved by the job's executor (in this process, or as
tasks on its Dask cluster).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.config.job import JobConfig, job_from_mapping
from cylsweep.errors import ParameterError
from cylsweep.model.equations import CHANNELS
from cylsweep.plan import octree
from cylsweep.plan.resolve import Plan, plan_job
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.run.executors.base import Executor
from cylsweep.run.executors.choice import start
from cylsweep.run.runner import provenance_attrs
from cylsweep.store import provenance
from cylsweep.store.choose import open_store
from cylsweep.store.disk import Room
from cylsweep.store.layout import Layout
from cylsweep.store.writer import ResultStore

AXES = ("D", "A", "P")


@dataclass(frozen=True)
class BoundarySpec:
    """What to look for, and on which lattice."""

    level: float = 90.0
    channel: str = "min"
    base: int = 3  # 2^base + 1 points per axis in the first round
    levels: int = 2  # refinements of crossed cells after it, at most
    # Halvings of each crossed edge, after the last refinement, while its crossing is not
    # located within `tolerance` (where the FIT jumps, or an end has no gradient): the
    # finest grid has 2^(base + levels + splits) + 1 points per axis.
    splits: int = 2
    # A crossed cell is refined, and a crossed edge split, unless its crossings' Hermite and
    # linear locations agree within this much of the box (0: always).
    tolerance: float = 1e-3

    def __post_init__(self) -> None:
        if self.channel not in (*CHANNELS, "min"):
            raise ParameterError(
                f"channel {self.channel!r} is unknown; choose one of {', '.join(CHANNELS)}, min"
            )
        if not (np.isfinite(self.tolerance) and self.tolerance >= 0):
            raise ParameterError(f"tolerance must be >= 0, got {self.tolerance!r}")
        if not np.isfinite(self.level):
            raise ParameterError(f"level must be a finite FIT in %, got {self.level!r}")
        if not (1 <= self.base <= 6 and min(self.levels, self.splits) >= 0) or (
            self.levels + self.splits > 5
        ):
            raise ParameterError(
                f"base {self.base}, levels {self.levels} and splits {self.splits}: use "
                "1 <= base <= 6, levels >= 0, splits >= 0 and levels + splits <= 5"
            )

    @property
    def lattice(self) -> octree.Lattice:
        """The finest lattice: its cells' refinements, then its edges' halvings."""
        return octree.Lattice.of_search(self.base, self.levels, self.splits)


def lattice_job(job: JobConfig, spec: BoundarySpec, output: Path) -> JobConfig:
    """The job whose grid is the lattice's finest over the same box (a `values` axis is
    spanned linearly between its ends), with derivatives and without trajectories."""
    n = spec.lattice.n + 1
    grid: dict[str, Any] = {}
    for axis in AXES:
        a = getattr(job.grid, axis)
        if a.kind == "logspace":
            grid[axis] = {"logspace": list(a.logspace), "num": n}
        else:
            points = a.points()
            grid[axis] = {"linspace": [min(points), max(points)], "num": n}
    data = job.model_dump(mode="json")
    data |= {
        "name": f"{job.name}-boundary",
        "grid": grid,
        "sensitivities": True,
        "samples": 2,
        "store": {**data["store"], "trajectories": False},
        "tile_size": 512,
        "output": str(output),
    }
    return job_from_mapping(data, "the boundary search's lattice job")


def _box(plan: Plan) -> tuple[np.ndarray, np.ndarray, tuple[bool, ...]]:
    """(lower, upper, log) of the box in each axis's coordinate."""
    log = tuple(getattr(plan.job.grid, a).kind == "logspace" for a in AXES)
    values = [getattr(plan.grid, a) for a in AXES]
    coords = [np.log10(v) if lg else v for v, lg in zip(values, log, strict=True)]
    return np.array([c[0] for c in coords]), np.array([c[-1] for c in coords]), log


class _Known:
    """What the file already holds of one input (a resumed search reads it back)."""

    def __init__(self, store: ResultStore, input_index: int):
        f = store.file
        self.done = f["done"][input_index].astype(bool)
        # a fresh search holds nothing: the (large, empty) arrays are not read
        self.arrays = (
            {name: f[name][input_index] for name in ("fit", "fit_gradient")}
            if self.done.any()
            else {}
        )

    def take(self, index: np.ndarray) -> dict[str, np.ndarray]:
        i = tuple(index.T)
        return {name: a[i] for name, a in self.arrays.items()}


def _round_points(
    plan: Plan,
    executor: Executor,
    store: ResultStore,
    known: _Known,
    input_index: int,
    index: np.ndarray,
    dap: np.ndarray,
    progress: ProgressMeter,
) -> tuple[dict[str, np.ndarray], int]:
    """FIT and gradient at lattice indices (k, 3), the points `dap` (k, 3) of (D*, A*, P*):
    read where the file has them, solved and written otherwise. Returns them and the number
    solved."""
    fresh = ~known.done[tuple(index.T)]
    out = {
        "fit": np.full((len(index), len(CHANNELS)), np.nan),
        "fit_gradient": np.full((len(index), len(CHANNELS), 3), np.nan),
    }
    if (~fresh).any():
        for name, values in known.take(index[~fresh]).items():
            out[name][~fresh] = values
    if fresh.any():
        points = tuple(dap[fresh].T)
        data = executor.solve_points(plan, input_index, points, progress)
        store.write_points(input_index, index[fresh], data)
        for name in out:
            out[name][fresh] = data[name]
    return out, int(fresh.sum())


def search_input(
    plan: Plan,
    spec: BoundarySpec,
    executor: Executor,
    store: ResultStore,
    input_index: int,
    progress: ProgressMeter = NO_PROGRESS,
) -> dict[str, Any]:
    """The adaptive search of one input; returns its record (rounds, points, estimate)."""
    lattice = spec.lattice
    samples = octree.Samples(lattice)
    known = _Known(store, input_index)
    cells = octree.first_cells(lattice)
    todo = octree.first_points(lattice)
    box = _box(plan)
    rounds = []
    last = lattice.levels  # spec.levels rounds of cells, then spec.splits of edges
    for level in range(last + 1):
        todo = todo[~samples.solved[tuple(todo.T)]]
        dap = np.column_stack([getattr(plan.grid, a)[todo[:, k]] for k, a in enumerate(AXES)])
        data, solved = _round_points(plan, executor, store, known, input_index, todo, dap, progress)
        value, grad = octree.channel_samples(
            data["fit"], data["fit_gradient"], spec.channel, dap, box
        )
        samples.put(todo, value, grad)
        found = octree.crossings(samples, spec.level)
        estimate = float(np.nanmedian(found.spread)) if np.isfinite(found.spread).any() else None
        rounds.append(
            {
                "level": level,
                "kind": "cells" if level <= spec.levels else "edges",
                "points": len(todo),
                "solved": solved,
                "total": samples.count,
                "crossings": len(found.points),
                "estimated_error": estimate,
            }
        )
        progress.stage(
            f"boundary: input {input_index}, round {level + 1} of {last + 1}: "
            f"{samples.count} points, {len(found.points)} crossings, estimated error "
            + ("n/a" if estimate is None else f"{estimate:.2g} of the box")
        )
        if level == last:
            break
        if level < spec.levels:
            side = lattice.stride(level)
            # the first round's large cells can hide a pocket that no edge meets
            reach = "corners" if level == 0 else "edges"
            flagged = octree.crossed(samples, cells, side, spec.level, reach=reach)
            if spec.tolerance > 0:
                flagged &= ~octree.resolved(samples, cells, side, spec.level, spec.tolerance)
            todo, cells = octree.refine(cells[flagged], side)
        else:
            todo = octree.split_points(found, spec.tolerance)
            if len(todo) == 0:
                break
    return {"input": input_index, "points": samples.count, "rounds": rounds}


def find_boundary(
    job: JobConfig,
    spec: BoundarySpec,
    output: Path,
    *,
    inputs: list[int] | None = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: ProgressMeter = NO_PROGRESS,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Run (or resume) the boundary search of `job` into `output`; returns its record, which
    the file's `boundary` attribute also holds.

    **Raises:** `ParameterError` for an input out of range; `StoreError` as `cylsweep run`
    for an output that exists (without `resume` or `overwrite`), belongs to another search,
    or cannot be written.
    """
    lattice = lattice_job(job, spec, output)
    n_inputs = len(job.inputs)
    inputs = list(range(n_inputs)) if inputs is None else inputs
    for i in inputs:
        if not 0 <= i < n_inputs:
            raise ParameterError(f"input {i} is out of range; the job has inputs 0..{n_inputs - 1}")
    plan = plan_job(lattice)
    owned = executor is None
    executor = executor or start(lattice.executor)
    try:
        where = executor.provenance()
        attrs = provenance_attrs(plan, where) | {
            "title": f"cylsweep boundary {job.name}",
            "boundary_search": json.dumps(asdict(spec), sort_keys=True),
        }
        store, replacement = open_store(
            output,
            config_hash=plan.hash,
            layout=Layout.of(plan),
            resume=resume,
            overwrite=overwrite,
            attrs=attrs,
            room=Room.for_file(0),
        )
        t0 = time.perf_counter()
        try:
            per_input = [search_input(plan, spec, executor, store, i, progress) for i in inputs]
            record = {
                **asdict(spec),
                "inputs": per_input,
                "wall_s": time.perf_counter() - t0,
                "output": str(output),
            }
            history = store.run_history()
            history.append(
                {
                    "finished": provenance.now(),
                    "points": sum(r["solved"] for p in per_input for r in p["rounds"]),
                    "wall_s": record["wall_s"],
                    "executor": where["executor"],
                    "resumed": bool(resume and len(history) > 0),
                    "code_id": provenance.code_id(),
                }
            )
            store.set_attrs({"boundary": json.dumps(record), "run_history": json.dumps(history)})
            if replacement is not None:
                replacement.commit(store)
        finally:
            store.close()
            if replacement is not None:
                replacement.release()
    finally:
        if owned:
            executor.close()
    return record
