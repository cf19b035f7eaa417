"""The dry run's time estimate (`cylsweep.run.estimate`): a spread sample, scaled by points.

The solve is a stand-in that advances a stand-in clock by a known cost per unit, so each
expected figure follows from the costs by hand, not from the code under test."""

from __future__ import annotations

import math

import pytest

from cylsweep.job.grid import Tile
from cylsweep.run import estimate


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _units(n_units: int, size: int, input_index: int = 0) -> list[list[Tile]]:
    return [
        [Tile(k, input_index, slice(k, k + 1), slice(0, size), slice(0, 1))] for k in range(n_units)
    ]


@pytest.mark.parametrize("n_units", [1, 2, 3, 7, 40, 128, 1000])
def test_the_sample_is_spread_over_the_whole_input(n_units):
    positions = estimate.sample_positions(n_units)
    k = len(positions)
    assert k == min(n_units, max(3, min(12, math.ceil(0.05 * n_units))))
    assert positions == sorted(set(positions)) and positions[0] >= 0 and positions[-1] < n_units
    # one in each of k equal strata: the first in the first, the last in the last
    for j, p in enumerate(positions):
        assert j * n_units / k <= p < (j + 1) * n_units / k


def test_a_cost_that_grows_along_the_input_is_estimated_from_the_spread_sample(monkeypatch):
    """Units cost 1, 2, ..., 128 s (stiffer toward large D*, as in the paper's grid): a
    sample from the middle alone would give 64.5 x 128 only by luck; the spread one is exact
    for a linear cost. The kernels' loading is counted once per input, apart, the fallback's
    only where the sample needed it."""
    clock = Clock()
    monkeypatch.setattr(estimate.time, "perf_counter", clock)
    units = [_units(128, 4, 0), _units(10, 4, 1)]
    cost = {0: lambda k: k + 1.0, 1: lambda k: 0.5}
    solved = []

    def solve(unit):
        tile = unit[0]
        solved.append((tile.input, tile.index))
        clock.now += cost[tile.input](tile.index)
        return int(tile.input == 0 and tile.index > 100)  # the stiff end needs the fallback

    def warm_up(i):
        clock.now += 7.0

    def warm_up_fallback(i):
        clock.now += 2.0

    got = estimate.estimate(units, solve, warm_up, warm_up_fallback)
    assert got.compile_s == 7.0 + 2.0 + 7.0  # input 1 never reached for the fallback
    positions = estimate.sample_positions(128)
    assert [k for i, k in solved if i == 0] == positions
    assert got.sampled_units == len(positions) + 3 and got.units == 138
    sampled = sum(k + 1.0 for k in positions) / len(positions)
    assert got.run_s == pytest.approx(sampled * 128 + 0.5 * 10)
    assert got.run_s == pytest.approx(sum(range(1, 129)) + 5.0, rel=0.01)
    assert got.sampled_points == 4 * got.sampled_units
    assert 0 < got.run_error_s < 0.3 * got.run_s


def test_units_of_unequal_size_are_scaled_by_points():
    total, error = estimate.scale_up([1.0, 3.0], [10, 30], total_points=400)
    assert total == pytest.approx(40.0)  # 0.1 s per point
    assert error == pytest.approx(0.0)  # every unit at the same rate
    total, error = estimate.scale_up([1.0, 6.0], [10, 30], total_points=400)
    assert total == pytest.approx(70.0) and error > 0
