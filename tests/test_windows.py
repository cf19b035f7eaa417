"""Windows (tiles of one input solved as one pool) and cost-ordered batches."""

import itertools

import numpy as np
import pytest

from cylsweep.config.job import load_job
from cylsweep.engine.batching import cost_batches, padded
from cylsweep.engine.engine import Engine
from cylsweep.plan.grid import Grid, tiles, windows
from cylsweep.plan.resolve import plan_job
from cylsweep.solve.status import Status
from sweep_helpers import write_job


@pytest.mark.parametrize(("n", "size"), [(1, 4), (4, 4), (5, 4), (11, 4), (144, 64), (0, 8)])
def test_cost_batches_cover_the_order_with_the_partial_batch_first(n, size):
    order = np.arange(100, 100 + n)
    groups = cost_batches(order, size)
    np.testing.assert_array_equal(np.concatenate(groups) if groups else [], order)
    assert all(len(g) == size for g in groups[1:])
    assert 0 < len(groups[0]) <= size if n else groups == []
    assert len(groups) == -(-n // size)


@pytest.mark.parametrize(
    ("n", "per_device", "devices"), [(27, 2, 3), (9, 4, 2), (64, 4, 2), (5, 8, 2)]
)
def test_front_padded_calls_cut_into_the_one_device_batches(n, per_device, devices):
    """Why several devices give the bits of one: each device slice of an N-device call is a
    batch of the one-device run (same lanes, same padding), or padding only."""
    order = np.arange(n)

    def lanes(size):
        return [padded(g, size, front=True) for g in cost_batches(order, size)]

    one = [tuple(b) for b in lanes(per_device)]
    slices = [tuple(s) for call in lanes(per_device * devices) for s in np.split(call, devices)]
    assert slices[len(slices) - len(one) :] == one
    assert all(s == (0,) * per_device for s in slices[: len(slices) - len(one)])


def test_windows_keep_order_and_input_and_respect_the_size():
    grid = Grid(D=np.arange(3.0), A=np.arange(4.0), P=np.arange(5.0), n_inputs=2)
    all_tiles = tiles(grid, 20)  # 3 tiles of 20 points per input
    for limit in (1, 20, 39, 40, 60, 1000):
        groups = list(windows(all_tiles, limit))
        assert [t for w in groups for t in w] == list(all_tiles)
        for w in groups:
            assert len({t.input for t in w}) == 1
            assert len(w) == 1 or sum(t.size for t in w) <= limit
        # greedy: a window closes only when the next tile would not fit or changes input
        for w, nxt in itertools.pairwise(groups):
            same = nxt[0].input == w[0].input
            assert not same or sum(t.size for t in w) + nxt[0].size > limit


def test_a_window_gives_the_results_of_its_tiles_solved_alone(tmp_path):
    """Pooling tiles changes the batches, not the solutions.

    A solve longer than a chunk restarts its step-size control at each chunk boundary, so the
    rounding of the vectorised code, which differs between batch layouts, can change a step
    decision after a restart: the two results are then two solves of the same problem at the
    same tolerance, and agree to its accuracy (FIT to 1e-4 points, t_e to 1e-7), not to
    rounding. An end label may flip only between a boundary and a stall at the same t_e.
    """
    path = write_job(
        tmp_path,
        grid={
            "D": {"logspace": [-3, 0], "num": 3},
            "A": {"linspace": [0.1, 1.0], "num": 3},
            "P": {"logspace": [-3, 0], "num": 3},
        },
        inputs=[{"kind": "sine", "amplitude": 0.01, "frequency": 0.05}],
        initial_state="paper",
        batch_size=4,
    )
    job, _ = load_job(path)
    plan = plan_job(job)
    engine = Engine(plan)
    alone = [engine.solve(t) for t in plan.tiles]
    pooled = engine.solve_window(plan.tiles)
    assert len(plan.tiles) == 9 and [r.tile for r in pooled] == list(plan.tiles)
    for a, b in zip(alone, pooled, strict=True):
        np.testing.assert_allclose(b.data.fit, a.data.fit, rtol=0, atol=1e-4)
        np.testing.assert_allclose(b.data.t_e, a.data.t_e, rtol=1e-7)
        flipped = a.data.status != b.data.status
        boundary_or_stall = {int(Status.STALLED), *range(1, 7)}
        assert all(
            int(x) in boundary_or_stall and int(y) in boundary_or_stall
            for x, y in zip(a.data.status[flipped], b.data.status[flipped], strict=True)
        )
        assert a.stats.fallback_points == b.stats.fallback_points
        assert abs(a.stats.max_steps - b.stats.max_steps) <= 0.01 * a.stats.max_steps


def _job(**changes):
    from cylsweep.config.job import JobConfig
    from cylsweep.config.loading import parse
    from sweep_helpers import BASE

    return parse(JobConfig, {**BASE, "output": "x.h5", **changes}, "job")


@pytest.mark.parametrize("workers", [2, 3, 8])
def test_a_cluster_run_gets_about_three_windows_per_worker(workers):
    from cylsweep.run.executors.choice import WINDOWS_PER_WORKER, window_size_for

    grid = {
        "D": {"logspace": [-2, 0], "num": 12},
        "A": {"linspace": [0.1, 1.0], "num": 12},
        "P": {"logspace": [-3, -1], "num": 12},
    }
    job = _job(grid=grid, tile_size=16)
    assert len(plan_job(job).windows) == 1  # 1728 points fit the default window of 2048
    sized = window_size_for(job, workers)
    windows = plan_job(sized).windows
    assert len(windows) >= WINDOWS_PER_WORKER * workers
    assert len(windows) <= WINDOWS_PER_WORKER * workers + 2  # whole tiles round it up
    assert [t for w in windows for t in w] == list(plan_job(job).tiles)


def test_a_window_size_the_job_sets_and_one_worker_keep_their_windows():
    from cylsweep.run.executors.choice import window_size_for

    job = _job(window_size=5)
    assert window_size_for(job, 8) is job
    plain = _job()
    assert window_size_for(plain, 1) is plain and window_size_for(plain, None) is plain
