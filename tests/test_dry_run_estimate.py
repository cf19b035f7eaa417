"""The dry run's time estimate (`cylsweep.run.estimate`): a product grid over an input's tiles
with the box's corners, the cost per point interpolated between.

The solve is a stand-in that advances a stand-in clock by a known cost per unit, so each
expected figure follows from the costs by hand, not from the code under test."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from cylsweep.plan.grid import Tile
from cylsweep.run import estimate


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _grid(shape: tuple[int, ...], size: int, input_index: int = 0) -> estimate.UnitGrid:
    units = {}
    for k, coord in enumerate(itertools.product(*(range(n) for n in shape))):
        units[coord] = [
            Tile(k, input_index, slice(coord[0], coord[0] + 1), slice(0, size), slice(0, 1))
        ]
    return estimate.UnitGrid(shape, units)


@pytest.mark.parametrize("shape", [(1, 1, 1), (3, 1, 1), (12, 1, 1), (32, 4, 1), (40, 40, 40)])
def test_the_sample_holds_the_corners_of_the_box_and_stays_within_its_budget(shape):
    axis_nodes = estimate.sample_nodes(shape)
    for n, at in zip(shape, axis_nodes, strict=True):
        assert at == sorted(set(at)) and all(0 <= x < n for x in at)
        if n > 1:
            assert at[0] == 0 and at[-1] == n - 1  # both ends
    count = math.prod(len(at) for at in axis_nodes)
    corners = math.prod(min(2, n) for n in shape)
    budget = max(estimate.MIN_UNITS, min(estimate.MAX_UNITS, math.ceil(0.1 * math.prod(shape))))
    assert count <= max(budget, corners)
    assert count >= min(math.prod(shape), estimate.MIN_UNITS)


def test_a_linear_cost_is_estimated_exactly_and_loading_is_counted_apart(monkeypatch):
    """Tiles cost 1 + d + 2a seconds over a 32 x 4 grid (more toward large D* and A*): the
    interpolant of a multilinear cost is the cost, so the estimate is the sum by hand. The
    kernels' loading is counted once per input, the fallback's only where the sample needed it."""
    clock = Clock()
    monkeypatch.setattr(estimate.time, "perf_counter", clock)
    first, second = _grid((32, 4, 1), 4, 0), _grid((5, 1, 1), 4, 1)
    coords = {id(u[0]): c for g in (first, second) for c, u in g.units.items()}

    def solve(unit):
        d, a, _ = coords[id(unit[0])]
        clock.now += 1.0 + d + 2 * a if unit[0].input == 0 else 0.5
        return int(unit[0].input == 0 and d == 31)  # the stiff corner needs the fallback

    def warm_up(i):
        clock.now += 7.0

    def warm_up_fallback(i):
        clock.now += 2.0

    got = estimate.estimate([first, second], solve, warm_up, warm_up_fallback)
    by_hand = sum(1.0 + d + 2 * a for d in range(32) for a in range(4)) + 0.5 * 5
    assert got.run_s == pytest.approx(by_hand)
    assert got.compile_s == 7.0 + 2.0 + 7.0  # input 1 never reached for the fallback
    assert got.fallback_used
    assert got.units == 32 * 4 + 5 and got.sampled_points == 4 * got.sampled_units


def test_a_costly_corner_is_seen_where_an_even_spread_missed_it(monkeypatch):
    """The paper's grid: 6 of 128 tiles (smallest A*, largest D*) at 5 s, the rest at 0.3 s.
    The old estimate (the middle of equal strata, averaged) never sampled that corner; this
    one does, and lands within 2x of the true total."""
    clock = Clock()
    monkeypatch.setattr(estimate.time, "perf_counter", clock)
    grid = _grid((32, 4, 1), 256)
    costs = np.full((32, 4), 0.3)
    costs[26:, 0] = 5.0
    coords = {id(u[0]): c for c, u in grid.units.items()}

    def solve(unit):
        d, a, _ = coords[id(unit[0])]
        clock.now += costs[d, a]
        return 0

    got = estimate.estimate([grid], solve, lambda i: None, lambda i: None)
    assert 0.5 < got.run_s / costs.sum() < 2.0
    assert got.run_error_s > 0  # the interpolated and the averaged estimates differ here
    assert not got.fallback_used


def test_the_interpolation_weighs_each_unit_by_its_points():
    points = np.array([[10.0], [30.0], [20.0]])
    rates = np.array([[0.1], [0.3]])  # at the ends of the first axis: 0.1 and 0.3 s per point
    total = estimate.interpolated_total((3, 1), [[0, 2], [0]], rates, points)
    assert total == pytest.approx(0.1 * 10 + 0.2 * 30 + 0.3 * 20)
