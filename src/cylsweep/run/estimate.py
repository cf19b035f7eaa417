"""`run --dry-run`'s time estimate: a sample of the job's own work, timed on this machine.

The cost of a tile varies by two orders of magnitude across (D*, A*, P*), and not smoothly in
the order the tiles run: in the paper's grid, 6 of an input's 128 tiles (small A*, large D*,
where points go to the stiff fallback solver) take a third of its time. So the sample is a
product grid over the input's tiles that includes both ends of every axis (the corners of
the parameter box, where the physics is extreme), and the cost per point of the tiles between
is interpolated multilinearly from it, not averaged: a plain average of an evenly spread
sample missed that corner and estimated half the paper job's time. The units are what a run
solves in one call: tiles, or whole windows (along one axis, in run order) where lanes step
together (`Engine.parts`). Kernels are loaded first and timed apart.

Accuracy, measured against the runs themselves, is in docs/performance.md ("The dry run's
estimate").
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cylsweep.plan.grid import Tile

#: What share of an input's units the estimate solves, and between which counts (a product
#: grid with both ends of each axis may need more than the lower count).
SAMPLE_SHARE = 0.1
MIN_UNITS = 4
MAX_UNITS = 16


@dataclass(frozen=True)
class UnitGrid:
    """The units of one input, laid out on a grid: `units[c]` is the unit at grid coordinate
    `c` (a tuple of `shape`'s length), each a sequence of tiles solved in one call."""

    shape: tuple[int, ...]
    units: dict[tuple[int, ...], Sequence[Tile]]


@dataclass(frozen=True)
class Estimate:
    """The dry run's time estimate: seconds of solving, how far two estimates from the same
    sample differ (interpolated vs averaged), the seconds spent loading (or compiling)
    kernels, and how much of the job was sampled."""

    run_s: float
    run_error_s: float
    compile_s: float
    sampled_points: int
    sampled_units: int
    units: int
    fallback_used: bool = False


def axis_counts(shape: Sequence[int], budget: int) -> list[int]:
    """How many nodes each axis of `shape` gets: both ends of every axis longer than one,
    then one more at a time to the axis whose nodes lie farthest apart, while the product
    stays within `budget`."""
    counts = [min(2, n) for n in shape]
    while True:
        grown = None
        for axis in sorted(
            range(len(shape)), key=lambda a: -(shape[a] - 1) / max(counts[a] - 1, 1)
        ):
            if counts[axis] < shape[axis]:
                trial = counts.copy()
                trial[axis] += 1
                if math.prod(trial) <= budget:
                    grown = trial
                    break
        if grown is None:
            return counts
        counts = grown


def nodes(n: int, k: int) -> list[int]:
    """`k` positions spread over `range(n)`, both ends included (the middle if `k` is 1)."""
    if k <= 1:
        return [n // 2]
    return sorted({round(j * (n - 1) / (k - 1)) for j in range(k)})


def sample_nodes(shape: Sequence[int], share: float = SAMPLE_SHARE) -> list[list[int]]:
    """The nodes of each axis of the sample: about `share` of the units (between `MIN_UNITS`
    and `MAX_UNITS`), both ends of every axis."""
    total = math.prod(shape)
    budget = max(MIN_UNITS, min(MAX_UNITS, math.ceil(share * total)))
    return [nodes(n, k) for n, k in zip(shape, axis_counts(shape, budget), strict=True)]


def interpolated_total(
    shape: Sequence[int], axis_nodes: Sequence[Sequence[int]], rates: np.ndarray, points: np.ndarray
) -> float:
    """Σ rate × points over the whole grid, the rate (seconds per point) interpolated
    multilinearly from its values `rates` at the product of `axis_nodes`."""
    values = np.asarray(rates, dtype=float)
    for axis, (n, at) in enumerate(zip(shape, axis_nodes, strict=True)):
        if len(at) == 1:
            values = np.repeat(values, n, axis=axis)
        else:
            values = np.apply_along_axis(
                lambda v, at=at, n=n: np.interp(np.arange(n), at, v), axis, values
            )
    return float((values * points).sum())


def estimate(
    inputs: Sequence[UnitGrid],
    solve: Callable[[Sequence[Tile]], int],
    warm_up: Callable[[int], object],
    warm_up_fallback: Callable[[int], object],
) -> Estimate:
    """Time a sample of each input's units and scale it to the whole job.

    **Arguments:**

    - `inputs`: for each input, its units on their grid.
    - `solve`: solves one unit; returns how many of its points went to the fallback solver.
    - `warm_up`: loads the kernels an input needs, given its index, so that the first
      sampled unit is timed warm.
    - `warm_up_fallback`: loads the fallback solver's kernel. Its time counts as loading only
      where the sample used the fallback: a run that needs none never loads it.
    """
    run_s = error = compile_s = 0.0
    sampled_points = sampled_units = units = 0
    fallback_used = False
    for i, grid in enumerate(inputs):
        t0 = time.perf_counter()
        warm_up(i)
        compile_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        warm_up_fallback(i)
        fallback_load_s = time.perf_counter() - t0
        points = np.zeros(grid.shape)
        for coord, unit in grid.units.items():
            points[coord] = sum(t.size for t in unit)
        axis_nodes = sample_nodes(grid.shape)
        rates = np.zeros([len(at) for at in axis_nodes])
        walls, sizes, fallback = [], [], 0
        for where in itertools.product(*(range(len(at)) for at in axis_nodes)):
            coord = tuple(at[j] for at, j in zip(axis_nodes, where, strict=True))
            t0 = time.perf_counter()
            fallback += solve(grid.units[coord])
            walls.append(time.perf_counter() - t0)
            sizes.append(points[coord])
            rates[where] = walls[-1] / points[coord]
        if fallback:
            compile_s += fallback_load_s
            fallback_used = True
        total = interpolated_total(grid.shape, axis_nodes, rates, points)
        averaged = sum(walls) / sum(sizes) * points.sum()
        run_s += total
        error = math.hypot(error, total - averaged)
        sampled_points += int(sum(sizes))
        sampled_units += len(walls)
        units += len(grid.units)
    return Estimate(run_s, error, compile_s, sampled_points, sampled_units, units, fallback_used)
