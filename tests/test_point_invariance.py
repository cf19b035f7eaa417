"""Under `map` batching a point's results belong to the point, not to its batch.

Each trajectory is its own loop, a padding lane takes no step, and every segment runs as one
chunk, so a point's status, t_e, FIT, step count and samples must be the same bits whatever
the batch size, the other points solved beside it, or its position among them. (Several
devices: tests/test_multi_device.py; the Dask executor: tests/test_dask_executor.py.)
"""

from __future__ import annotations

import numpy as np
import pytest

from cylsweep.config.job import JobConfig
from cylsweep.engine.engine import Engine
from cylsweep.plan.resolve import plan_job

JOB = {
    "name": "invariance",
    "grid": {"D": {"values": [0.1]}, "A": {"values": [0.8]}, "P": {"values": [0.01]}},
    "inputs": [{"kind": "sine", "amplitude": 0.01, "frequency": 0.15}],
    "samples": 150,
    # A small primary budget sends the slower points to the stiff fallback, so that the
    # fallback pool is part of what must not depend on the batch.
    "solver": {"batching": "map", "fallback": {"method": "kvaerno5", "after_steps": 400}},
}

#: Points of the quick job's space that end in different ways: completed, each model leaving
#: the domain at p_cap = 0, at p_rod = P*, at s = 1/2, stalled, and slow ones for the fallback.
POINTS = np.array(
    [
        (0.0534, 1.0, 0.152),
        (0.00658, 0.309, 0.00658),
        (3.51, 0.05, 0.001),
        (0.0534, 0.568, 1.0),
        (1.23, 0.309, 0.0811),
        (0.3, 0.8, 0.003),
        (0.001, 0.9, 0.05),
        (5.0, 0.2, 0.3),
    ]
)
KEYS = ("status", "t_e", "fit", "fit_reason", "t_fit", "num_steps", "samples")


def _solve(batch_size: int, D, A, P):
    job = JobConfig.model_validate({**JOB, "batch_size": batch_size})
    engine = Engine(plan_job(job))
    assert engine.batching == "map" and not engine.lockstep
    return engine.solve_points(0, D, A, P)


@pytest.fixture(scope="module")
def alone():
    return _solve(3, *POINTS.T)


def test_the_points_cover_what_the_invariance_is_about(alone):
    status = alone.status
    assert (status == 0).any() and (status > 0).any()
    t_e = alone.t_e
    assert (t_e[:, 0] != t_e[:, 1]).any(), "no survivor: every pair ended together"
    assert alone.solver_pass.any() and not alone.solver_pass.all()


def test_same_bits_whatever_the_batch_and_the_neighbours(alone):
    rng = np.random.default_rng(1)
    others = np.column_stack(
        [10 ** rng.uniform(-3, 0.5, 9), rng.uniform(0.1, 1.0, 9), 10 ** rng.uniform(-3, 0, 9)]
    )
    mixed = np.concatenate([others, POINTS])
    order = rng.permutation(len(mixed))
    crowd = _solve(5, *mixed[order].T)
    where = np.argsort(order)[len(others) :]  # the rows of POINTS in the crowd
    for key in KEYS:
        np.testing.assert_array_equal(getattr(crowd, key)[where], getattr(alone, key), err_msg=key)
    np.testing.assert_array_equal(crowd.solver_pass[where], alone.solver_pass)


def test_under_grouping_a_tile_is_the_same_bits_alone_or_in_its_window():
    """The engine solves and writes each tile of a window on its own under `group` batching
    (`Engine.parts`), which is right only if a tile's groups and fallback never see the
    other tiles of its window."""
    job = JobConfig.model_validate({**JOB, "solver": {**JOB["solver"], "batching": "group"}})
    engine = Engine(plan_job(job))
    assert engine.grouped(engine.plan.settings)
    rng = np.random.default_rng(2)
    others = np.column_stack(
        [10 ** rng.uniform(-3, 0.5, 70), rng.uniform(0.1, 1.0, 70), 10 ** rng.uniform(-3, 0, 70)]
    )
    window = np.concatenate([others, POINTS])  # two tiles: 70 points, then POINTS
    tiles = [np.arange(len(others)), np.arange(len(others), len(window))]
    together = engine.solve_points(0, *window.T, units=tiles)
    alone = engine.solve_points(0, *POINTS.T)
    assert alone.solver_pass.any(), "no point of POINTS took the fallback"
    for key in (*KEYS, "solver_pass"):
        np.testing.assert_array_equal(getattr(together, key)[tiles[1]], getattr(alone, key), key)
