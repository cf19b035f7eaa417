"""`run --dry-run`'s time estimate: a spread sample of the job's own work, timed on this machine.

The cost of a point varies by orders of magnitude across (D*, A*, P*) (a stiff corner of the
paper's grid takes 200x a mild tile's time, most of it in the fallback solver), so no single
tile stands for a job. The estimate solves, for each input, `k` of the units a run solves
(tiles, or whole windows where lanes step together, `Engine.parts`) spread evenly over the
input's tiles, which run D*-major, and scales their wall time by points. The kernels are loaded
first, and timed apart, so that they do not count as solving. The spread of the sampled
units' rates gives a standard error.

Accuracy, measured against the run itself, is in docs/performance.md ("The dry run's
estimate").
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cylsweep.job.grid import Tile

#: What share of an input's units the estimate solves, and between which counts.
SAMPLE_SHARE = 0.05
MIN_UNITS = 3
MAX_UNITS = 12


@dataclass(frozen=True)
class Estimate:
    """The dry run's time estimate: seconds of solving, its standard error, the seconds spent
    loading (or compiling) kernels, and how much of the job was sampled."""

    run_s: float
    run_error_s: float
    compile_s: float
    sampled_points: int
    sampled_units: int
    units: int


def sample_positions(n_units: int, share: float = SAMPLE_SHARE) -> list[int]:
    """Evenly spread positions of `k` of `n_units` units, the middle of each of `k` equal
    strata: k = share of n_units, at least `MIN_UNITS` and at most `MAX_UNITS` (all of them if
    there are fewer)."""
    k = min(n_units, max(MIN_UNITS, min(MAX_UNITS, math.ceil(share * n_units))))
    return sorted({int((j + 0.5) * n_units / k) for j in range(k)})


def scale_up(
    walls: Sequence[float], points: Sequence[int], total_points: int
) -> tuple[float, float]:
    """(total seconds, its standard error) for `total_points` points, from sampled units that
    took `walls` seconds for `points` points each: the ratio estimator of a stratified sample,
    with the error of a simple random one (an upper bound for an even spread over a smooth cost)."""
    w, n = np.asarray(walls, dtype=float), np.asarray(points, dtype=float)
    rate = w.sum() / n.sum()
    total = rate * total_points
    k = len(w)
    if k < 2:
        return total, total
    n_units = total_points / n.mean()
    residual = w - rate * n
    spread = math.sqrt(max(0.0, 1 - k / n_units) * float((residual**2).sum()) / (k - 1) / k)
    return total, n_units * spread


def estimate(
    units_of_input: Sequence[Sequence[Sequence[Tile]]],
    solve: Callable[[Sequence[Tile]], int],
    warm_up: Callable[[int], object],
    warm_up_fallback: Callable[[int], object],
) -> Estimate:
    """Time a sample of each input's units and scale it to the whole job.

    **Arguments:**

    - `units_of_input`: for each input, the units a run solves in order (a unit: the tiles
      solved in one call of `solve`).
    - `solve`: solves one unit; returns how many of its points went to the fallback solver.
    - `warm_up`: loads the kernels an input needs, given its index, so that the first
      sampled unit is timed warm.
    - `warm_up_fallback`: loads the fallback solver's kernel. Its time counts as loading only
      where the sample used the fallback: a run that needs none never loads it.
    """
    run_s = variance = compile_s = 0.0
    sampled_points = sampled_units = units = 0
    for i, input_units in enumerate(units_of_input):
        t0 = time.perf_counter()
        warm_up(i)
        compile_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        warm_up_fallback(i)
        fallback_load_s = time.perf_counter() - t0
        walls, points, fallback = [], [], 0
        for position in sample_positions(len(input_units)):
            unit = input_units[position]
            t0 = time.perf_counter()
            fallback += solve(unit)
            walls.append(time.perf_counter() - t0)
            points.append(sum(t.size for t in unit))
        if fallback:
            compile_s += fallback_load_s
        total, error = scale_up(walls, points, sum(t.size for u in input_units for t in u))
        run_s += total
        variance += error**2
        sampled_points += sum(points)
        sampled_units += len(walls)
        units += len(input_units)
    return Estimate(run_s, math.sqrt(variance), compile_s, sampled_points, sampled_units, units)
