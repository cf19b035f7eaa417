"""The sweep workload: a shipped job, end to end, run twice in one process.

`cylsweep.run.runner.run` does everything a `cylsweep run` does (pilot, batches, stiff fallback,
existence events, FIT, HDF5 writes) into a temporary file. The first run pays the compiles;
the second, in the same process, finds the kernels compiled. Compile time is their
difference. Throughput and step rates are those of the second run.

- Element steps: the sum of the file's `num_steps` over both models and all points. One step
  of the pair solve advances both models, and is counted once per model, as a step of each
  trajectory.
- `lockstep_efficiency`: the mean of the file's `tile_lockstep_efficiency` (useful / paid
  lane-steps of the primary batches of a tile, padding included), weighted by tile size.
- `lockstep_efficiency_step_weighted`: the same tiles weighted by what they paid, as
  sum(useful) / sum(useful / efficiency). A tile's useful steps are rebuilt from the file as
  the sum, over its primary-pass points, of the larger of the two models' step counts (the
  pair's first segment plus the survivor's continuation). Exact for tiles without fallback
  points; in tiles with fallback points the primary-pass steps of the re-solved points are
  not in the file, so those tiles are underweighted (`tiles_with_fallback` says how many).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.analysis.summary import summarize
from cylsweep.bench.measure import peak_rss_mb
from cylsweep.config.job import load_job
from cylsweep.plan.grid import Tile
from cylsweep.plan.resolve import plan_job
from cylsweep.run.runner import run
from cylsweep.store.layout import (
    NUM_STEPS,
    TILE_FALLBACK_POINTS,
    TILE_LOCKSTEP_EFFICIENCY,
)
from cylsweep.store.reader import load


def file_metrics(path: Path, tiles: list[Tile]) -> dict[str, Any]:
    """Steps, lockstep efficiency and fallback counts read from a finished result file."""
    rf = load(path)
    steps = rf.read(NUM_STEPS).astype(np.int64)  # (model, input, D, A, P)
    solver_pass = rf.solver_pass
    tile_eff = rf.read(TILE_LOCKSTEP_EFFICIENCY)
    fallback = rf.read(TILE_FALLBACK_POINTS)
    wall = rf.attribute("wall_time_s")
    engine_wall = float("nan") if wall is None else wall
    # A point's useful primary steps: the larger model's count (first segment + continuation).
    per_point = np.where(solver_pass == 0, steps.max(axis=0), 0)
    order = np.argsort([t.index for t in tiles])
    sizes = np.asarray([tiles[k].size for k in order], dtype=float)
    useful = np.asarray([float(per_point[tiles[k].region].sum()) for k in order])
    weighted = float(np.sum(tile_eff * sizes) / np.sum(sizes))
    ok = (tile_eff > 0) & np.isfinite(tile_eff)
    paid = np.sum(useful[ok] / tile_eff[ok])
    return {
        "element_steps": int(steps.sum()),
        "lockstep_efficiency": weighted,
        "lockstep_efficiency_step_weighted": float(useful[ok].sum() / paid) if paid else 1.0,
        "tile_lockstep_efficiency_min": float(np.min(tile_eff)),
        "tile_lockstep_efficiency_max": float(np.max(tile_eff)),
        "tiles": len(tile_eff),
        "tiles_with_fallback": int(np.sum(fallback > 0)),
        "fallback_points": int(np.sum(fallback)),
        "engine_wall_s": engine_wall,
    }


def measure_sweep(config: Path, log: Callable[[str], None] = lambda m: None) -> dict[str, Any]:
    """Run the job at `config` twice into a temporary file; the `sweep` section of bench.json."""
    job, _ = load_job(config)
    layout = plan_job(job).tiles
    walls = []
    with tempfile.TemporaryDirectory(prefix="cylsweep-bench-") as tmp:
        output = Path(tmp) / "sweep.h5"
        job = job.model_copy(update={"output": str(output)})
        for k, label in enumerate(("first (compiles)", "second (compiled)")):
            log(f"sweep {config.name}: {label} run")
            started = time.perf_counter()
            summary = summarize(run(job, resume=False, overwrite=k > 0))
            walls.append(time.perf_counter() - started)
            log(f"sweep {config.name}: {walls[-1]:.1f} s")
        metrics = file_metrics(output, layout)
    trajectories = 2 * int(summary["points"])
    wall = walls[1]
    return {
        "config": str(config),
        "points": int(summary["points"]),
        "trajectories": trajectories,
        "first_wall_s": walls[0],
        "wall_s": wall,
        "compile_s": max(walls[0] - wall, 0.0),
        "traj_per_s": trajectories / wall,
        "element_steps_per_s": metrics["element_steps"] / wall,
        **metrics,
        "status": summary["status"],
        "peak_rss_mb": peak_rss_mb(),
    }
