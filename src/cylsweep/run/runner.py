"""`cylsweep run`: from a job file to a finished (or resumed) result file, with progress."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.config.job import JobConfig
from cylsweep.config.overrides import apply_overrides  # noqa: F401 (offered here too)
from cylsweep.engine import kernel_store
from cylsweep.engine.devices import describe, sweep_devices
from cylsweep.engine.engine import Engine
from cylsweep.plan.grid import Tile
from cylsweep.plan.records import TileResult
from cylsweep.plan.resolve import FIT_METHOD, Plan, plan_job
from cylsweep.plan.resolve import resolved_yaml as _resolved_yaml
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.run import estimate, sizing
from cylsweep.run.executors.base import Executor, TileFailure
from cylsweep.run.executors.choice import executor_workers, start, window_size_for
from cylsweep.run.tile_writer import TileWriter
from cylsweep.store import provenance
from cylsweep.store.choose import check_writable, open_store
from cylsweep.store.disk import Room
from cylsweep.store.layout import Layout
from cylsweep.store.writer import ResultStore

_log = logging.getLogger("cylsweep.run")


def provenance_attrs(plan: Plan, where: dict[str, str]) -> dict[str, Any]:
    return {
        "title": f"cylsweep sweep {plan.job.name}",
        "config_yaml": _resolved_yaml(plan),
        "config_hash": plan.hash,
        "versions": json.dumps(provenance.versions(), sort_keys=True),
        "git_commit": provenance.git_commit(),
        "code_id": provenance.code_id(),
        "cpu": provenance.cpu(),
        "devices": where["devices"],
        "executor": where["executor"],
        "cluster": where["cluster"],
        "created": provenance.now(),
        "fit_method": FIT_METHOD,
        "fit_reference": plan.forms[0].model,
        "fit_candidate": plan.forms[1].model,
        "tile_block": json.dumps(list(plan.block)),
        "Conventions": "CF-1.8",
    }


def dry_run(plan: Plan) -> dict[str, Any]:
    """What a sweep would need, and how long it would take here, without writing anything.

    The time is measured, not modelled: a product grid of each input's tiles that includes the
    corners of the box (about 10 %, 4 to 16 per input) is solved on the sweep's devices, and
    the cost per point interpolated over the rest (`cylsweep.run.estimate`); loading the
    kernels is timed apart, and added. Its accuracy against the runs themselves is in
    docs/performance.md. Sizes come from
    `cylsweep.run.sizing.footprint`.

    **Arguments:**

    - `plan`: the resolved job (`cylsweep.plan.resolve.plan_job`).

    **Returns:** a JSON-ready dict: `grid` (the D, A, P axis lengths), `points`,
    `trajectories` (two per point), `tiles`, `tile_block`, `devices`,
    `file_bytes_uncompressed` (an upper bound on the file size), `memory_bytes`,
    `estimated_run_s` (loading the kernels and solving) and `estimated_run_error_s` (how far
    two estimates from the same sample differ), `estimated_compile_s` (the loading part: where
    this dry run had to compile the kernels, their load from the store, timed after), all in
    seconds, `kernels` (how they were prepared), `sampled_points` and a `note`.
    """
    devices = sweep_devices()
    engine = Engine(plan, devices)
    inputs = [_unit_grid(plan, engine, i) for i in range(plan.grid.n_inputs)]
    store = kernel_store.directory()
    stored_before = set(store.glob("*.jaxexport")) if store is not None else set()
    timed = estimate.estimate(
        inputs,
        lambda unit: sum(r.stats.fallback_points for r in engine.solve_window(unit)),
        lambda i: _warm_up(engine, i),
        engine.prepare_fallback,
    )
    # Kernels this dry run compiled are stored: the run loads them, it does not compile them,
    # so what the run pays is timed again, from the store, as a new process would load them.
    compiled_now = store is not None and bool(set(store.glob("*.jaxexport")) - stored_before)
    load_s = timed.compile_s
    if compiled_now:
        kernel_store.forget_prepared()
        t0 = time.perf_counter()
        for i in range(plan.grid.n_inputs):
            _warm_up(engine, i)
        if timed.fallback_used:
            engine.prepare_fallback(0)
        load_s = time.perf_counter() - t0
    loading = (
        f"compiled now in {timed.compile_s:.1f} s and stored; the run loads them"
        if compiled_now
        else "loaded from the kernel store"
        if store is not None
        else "compiled, as every run without a kernel store does"
    )
    need = sizing.footprint(plan.job)
    return {
        "grid": list(plan.grid.shape),
        "points": need.points,
        "trajectories": 2 * need.points,
        "tiles": need.tiles,
        "tile_block": list(plan.block),
        "devices": describe(devices),
        "file_bytes_uncompressed": need.file_bytes,
        "memory_bytes": need.memory_bytes,
        "estimated_run_s": timed.run_s + load_s,
        "estimated_run_error_s": timed.run_error_s,
        "estimated_compile_s": load_s,
        "kernels": loading,
        "sampled_points": timed.sampled_points,
        "note": (
            f"solving time measured on {timed.sampled_units} of {timed.units} "
            f"{'windows' if engine.lockstep else 'tiles'} (the box's corners and between), "
            "interpolated over the rest"
        ),
    }


def _unit_grid(plan: Plan, engine: Engine, input_index: int) -> estimate.UnitGrid:
    """The units a run solves for one input, on their grid: the tiles on the grid of their
    blocks (D, A, P), or, where a window is solved whole (`Engine.parts`), the windows in
    run order."""
    if engine.lockstep:
        windows = [w for w in plan.windows if w[0].input == input_index]
        return estimate.UnitGrid((len(windows),), {(j,): w for j, w in enumerate(windows)})
    counts = plan.tiles.counts
    tiles = plan.tiles.of_input(input_index)
    units = {
        tuple(int(c) for c in np.unravel_index(k, counts)): [tile] for k, tile in enumerate(tiles)
    }
    return estimate.UnitGrid(counts, units)


def _warm_up(engine: Engine, input_index: int) -> None:
    """Load the kernels of one input's primary pass: one point in the middle of the grid."""
    grid = engine.plan.grid
    middle = [
        np.asarray(axis[len(axis) // 2 : len(axis) // 2 + 1]) for axis in (grid.D, grid.A, grid.P)
    ]
    engine.solve_points(input_index, *middle)


def run(
    job: JobConfig,
    *,
    resume: bool,
    overwrite: bool,
    progress: ProgressMeter = NO_PROGRESS,
    executor: Executor | None = None,
    limits: Limits | None = None,
    allow_other_version: bool = False,
) -> Path:
    """Run or resume a sweep job, writing its result file.

    The size guard (`guard_size`) runs before anything starts; the executor is started
    before the file is opened, so a bad cluster leaves no file. Tiles that fail on every
    attempt (Dask executor) are listed in the file's `failed_tiles` attribute; their points
    stay not done, so `--resume` retries them. With `overwrite`, an existing file is
    replaced only once the new one is complete (`cylsweep.store.choose`).

    **Arguments:**

    - `job`: a validated job (`cylsweep.config.job.load_job`, then `apply_overrides`); its
      `output` is the result file's path.
    - `resume`: continue the file at `job.output` (or its interrupted `--overwrite`
      replacement, `NAME.partial`), solving only the tiles not done; a missing file is
      created.
    - `overwrite`: replace an existing file once the new run completes.
    - `progress`: the meter told the run's progress (`cylsweep.progress.ProgressMeter`:
      start, stage, solved, written, stop); by default none.
    - `executor`: a started executor to run on, left open; by default the one
      `job.executor` asks for, started here and closed at the end.
    - `limits`: `--max-disk` and `--max-memory`; by default what the machine has free.
    - `allow_other_version`: let `resume` continue a file that other code wrote
      (`--allow-other-version`); the file's `mixed_versions` attribute then says so, and
      every entry of `run_history` names the code that ran.

    **Returns:** the path of the file written: `job.output`, or, when an overwrite did not
    complete, the `NAME.partial` file that holds the new results.

    **Raises:** `StoreError` if the output cannot be created, the job needs more disk or
    memory than the limits, the file exists and neither `resume` nor `overwrite` is set, or
    a file to resume was made by another job (or is in use by another run);
    `ExecutorError` if the executor cannot start.
    """
    output = Path(job.output)
    need = guard_size(job, output, resume=resume, limits=limits)
    owned = executor is None
    executor = executor or start(job.executor)  # before the file: a bad cluster leaves none
    try:
        plan = plan_job(window_size_for(job, executor_workers(executor, job)))
        where = executor.provenance()
        store, replacement = open_store(
            output,
            config_hash=plan.hash,
            layout=Layout.of(plan),
            resume=resume,
            overwrite=overwrite,
            attrs=provenance_attrs(plan, where),
            code=None if allow_other_version else provenance.code_id(),
            room=Room.for_file(need.file_bytes),
        )
        written = store.path
        try:
            _run_tiles(plan, store, executor, where, resume=resume, progress=progress)
            if replacement is not None and store.done_mask().all():
                replacement.commit(store)
                written = output
        finally:
            store.close()
            if replacement is not None:
                replacement.release()
    finally:
        if owned:
            executor.close()
    return written


def pending_tiles(plan: Plan, store: ResultStore) -> list[Tile]:
    """The tiles of `plan` with a point not done in `store`."""
    done = store.done_mask()
    return [t for t in plan.tiles if not done[t.region].all()]


@dataclass(frozen=True)
class Limits:
    """`--max-disk` and `--max-memory` in bytes; None: what the machine has free now."""

    disk: int | None = None
    memory: int | None = None


def guard_size(
    job: JobConfig, output: Path, *, resume: bool, limits: Limits | None
) -> sizing.Footprint:
    """Refuse, before any work, an output that cannot be created or a job that is too big.

    The sizes are counted from the job's numbers alone (`cylsweep.run.sizing`), so even a
    huge grid is refused at once; the file size is the uncompressed upper bound.

    **Arguments:**

    - `job`: a validated job.
    - `output`: the result file's path; its directory must exist and be writable.
    - `resume`: whether the run continues `output`; if so, the bytes the file holds already
      count as free disk space.
    - `limits`: `--max-disk` and `--max-memory` in bytes; None (or a None field): the free
      space of the output's filesystem and the memory available now.

    **Returns:** the job's `sizing.Footprint`.

    **Raises:** `StoreError` if `output` cannot be created (missing or read-only directory,
    a directory in its place, a name too long for it or a file beside it), or the job needs
    more memory or disk than the limits.
    """
    check_writable(output)  # first: the free space is read from the output's directory
    limits = limits or Limits()
    existing = output.stat().st_size if resume and output.is_file() else 0
    return sizing.guard(
        job, output, max_disk=limits.disk, max_memory=limits.memory, existing_bytes=existing
    )


def _run_tiles(
    plan: Plan,
    store: ResultStore,
    executor: Executor,
    where: dict[str, str],
    *,
    resume: bool,
    progress: ProgressMeter,
) -> list[TileFailure]:
    todo = pending_tiles(plan, store)
    done_points = plan.grid.n_points - sum(t.size for t in todo)
    progress.start(plan.grid.n_points, done_points, len(plan.tiles), len(plan.tiles) - len(todo))
    t0 = time.perf_counter()

    def write(result: TileResult) -> None:
        store.write_tile(result.tile, result.data, result.stats)
        progress.written(result.tile.size)

    writer = TileWriter(write)  # the solve goes on while a tile is compressed and written

    if _log.isEnabledFor(logging.INFO):  # counting the windows walks them all
        _log.info(
            "%s: %d of %d tiles to solve in %d windows on %s",
            store.path,
            len(todo),
            len(plan.tiles),
            len(plan.pending_windows(todo)),
            where["devices"],
        )
    try:
        failures = executor.run(plan, todo, writer.submit, progress)
    finally:
        writer.finish()  # every tile handed over is written, also on an error or Ctrl-C
    wall = time.perf_counter() - t0
    progress.stop()
    history = store.run_history()
    history.append(
        {
            "finished": provenance.now(),
            "tiles": len(todo),
            "points": sum(t.size for t in todo),
            "wall_s": wall,
            "devices": where["devices"],
            "executor": where["executor"],
            "cluster": where["cluster"],
            "failed_tiles": len(failures),
            "resumed": bool(resume and done_points > 0),
            "code_id": provenance.code_id(),
            "git_commit": provenance.git_commit(),
        }
    )
    if store.file.attrs.get("code_id") != provenance.code_id():
        store.set_attrs({"mixed_versions": 1})  # a resume that --allow-other-version let in
    total_wall = sum(h["wall_s"] for h in history)
    # what the finished runs solved, over their time: a run that was interrupted recorded
    # neither its points nor its time (`cylsweep.analysis.summary`)
    timed = sum(h["points"] for h in history)
    store.set_attrs(
        {
            "run_history": json.dumps(history),
            "wall_time_s": total_wall,
            "trajectories_per_s": 2 * timed / total_wall if total_wall else 0.0,
            "complete": int(store.done_mask().all()),
            "failed_tiles": json.dumps([f.as_dict() for f in failures]),
        }
    )
    return failures
