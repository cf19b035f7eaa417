"""Lane refill (cylsweep.engine.pools): chunked solves equal uninterrupted ones to the tolerance,
the host bookkeeping of chunks and segments, the sample times diffrax sees, and the device queue
that runs the calls."""

from types import SimpleNamespace

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cylsweep.config.job import load_job
from cylsweep.engine.engine import Engine
from cylsweep.engine.kernels import DeviceQueue
from cylsweep.engine.pools import PairPool, PilotPool, run_rounds
from cylsweep.model.equations import N_CHANNELS
from cylsweep.plan.resolve import plan_job
from cylsweep.solve.integrate import _end_of_stopped_solve, _sample_times
from cylsweep.solve.settings import Controls, SolverSettings
from cylsweep.solve.status import Ending, Status
from sweep_helpers import BASE, write_job

S = 6  # samples of the fabricated chunks


def _chunk(n, *, t_end, ending, steps, samples=None, margin=None):
    """A fabricated chunk of n lanes, as `Engine` hands it to `PairPool.absorb`."""
    return {
        "t_end": np.asarray(t_end, dtype=float),
        "ending": np.asarray(ending),
        "margin": np.ones((n, 2)) if margin is None else np.asarray(margin, dtype=float),
        "boundary": np.zeros((n, 2), dtype=int),
        "final": np.full((n, 2, 4), 0.5),
        "num_steps": np.asarray(steps),
        "last_dt": np.full(n, 0.01),
        "s1": np.ones((n, N_CHANNELS)),
        "s2": np.ones((n, N_CHANNELS)),
        "err": np.ones((n, N_CHANNELS)),
        "samples": np.full((n, 2, S, N_CHANNELS), np.nan) if samples is None else samples,
    }


def _pool(n, budget=100):
    ts = np.linspace(0.0, 5.0, S)
    zeros = np.zeros((n, N_CHANNELS))
    return PairPool(np.zeros((n, 2, 4)), zeros, ts, t1=5.0, budget=budget, dt0=1e-6)


def test_a_chunk_stopped_by_its_step_limit_continues_from_where_it_stopped():
    pool = _pool(1)
    first = np.full((1, 2, S, N_CHANNELS), np.nan)
    first[:, :, :3] = 1.0  # samples at t = 0, 1, 2
    pool.absorb(
        np.array([0]), _chunk(1, t_end=[2.5], ending=[Ending.MAX_STEPS], steps=[40], samples=first)
    )
    assert list(pool.pending()) == [0] and pool.t0[0] == 2.5
    lanes = pool.lanes(np.array([0]))
    assert lanes.fit_weight[0] == 1.0 and lanes.t0[0] == 2.5
    assert np.all(lanes.x0 == 0.5) and np.all(lanes.alive == 1)
    assert (
        lanes.dt0[0] == 0.01 and lanes.t1[0] == 5.0
    )  # the last accepted step; no probe by default
    rest = np.full((1, 2, S, N_CHANNELS), np.nan)
    rest[:, :, 3:] = 2.0  # samples at t = 3, 4, 5
    pool.absorb(
        np.array([0]), _chunk(1, t_end=[5.0], ending=[Ending.COMPLETED], steps=[30], samples=rest)
    )
    assert len(pool.pending()) == 0
    res = pool.result()
    assert res["status"].tolist() == [[int(Status.COMPLETED)] * 2]
    assert res["num_steps"].tolist() == [[70, 70]]
    np.testing.assert_array_equal(res["s2"], 2.0)  # integrals add over chunks
    np.testing.assert_array_equal(res["samples"][0, :, :, 0], [[1, 1, 1, 2, 2, 2]] * 2)


def test_the_step_budget_counts_the_steps_of_all_chunks():
    pool = _pool(1, budget=100)
    for _ in range(2):
        pool.absorb(np.array([0]), _chunk(1, t_end=[1.0], ending=[Ending.MAX_STEPS], steps=[50]))
    assert len(pool.pending()) == 0
    assert pool.result()["status"].tolist() == [[int(Status.MAX_STEPS)] * 2]


def test_the_survivor_of_an_event_continues_alone_without_the_integrals():
    pool = _pool(1)
    margin = [[-1e-9, 0.3]]  # the reference crossed its boundary
    pool.absorb(
        np.array([0]), _chunk(1, t_end=[2.0], ending=[Ending.EVENT], steps=[10], margin=margin)
    )
    lanes = pool.lanes(pool.pending())
    assert lanes.alive.tolist() == [[0.0, 1.0]] and lanes.fit_weight[0] == 0.0
    assert lanes.t0[0] == 2.0
    pool.absorb(np.array([0]), _chunk(1, t_end=[5.0], ending=[Ending.COMPLETED], steps=[7]))
    res = pool.result()
    assert res["status"][0, 0] == 1 and res["status"][0, 1] == int(Status.COMPLETED)
    assert res["t_e"].tolist() == [[2.0, 5.0]] and res["t_fit"][0] == 2.0
    assert res["num_steps"].tolist() == [[10, 17]]
    np.testing.assert_array_equal(res["s1"], 1.0)  # the second segment adds nothing


def test_a_chunk_without_a_finite_end_is_a_failure_and_is_not_continued():
    pool = _pool(2)
    chunk = _chunk(2, t_end=[np.nan, 1.0], ending=[Ending.EVENT, Ending.MAX_STEPS], steps=[5, 5])
    pool.absorb(np.array([0, 1]), chunk)
    assert pool.pending().tolist() == [1]
    assert pool.result()["status"][0].tolist() == [int(Status.SOLVER_FAILURE)] * 2


def test_run_rounds_batches_by_remaining_cost_and_ends_every_task():
    pool = PilotPool(np.zeros((5, 4)), t1=1.0, cap=1000, dt0=1e-6)
    need = np.array([30, 250, 90, 400, 10])  # steps each point needs in all
    seen = []

    def one(group):
        seen.append(group.tolist())
        steps = np.minimum(need[group] - pool.steps[group], 100)
        done = pool.steps[group] + steps >= need[group]
        status = np.where(done, int(Status.COMPLETED), int(Status.MAX_STEPS))
        t_end = (pool.steps[group] + steps) / need[group]  # progress, t1 = 1
        return {
            "num_steps": steps,
            "status": status,
            "t_e": t_end,
            "final": np.zeros((len(group), 4)),
            "last_dt": np.full(len(group), 0.01),
        }

    def advance(groups):
        return [one(group) for group in groups]

    rounds = run_rounds(pool, advance, 2, guess=need.astype(float))
    assert rounds == 4 and len(pool.pending()) == 0
    assert pool.steps.tolist() == need.tolist()
    assert seen[:3] == [[4], [0, 2], [1, 3]]  # the partial batch holds the cheapest point


def test_a_survivors_first_chunk_is_a_short_probe_ranked_with_the_cheapest():
    pool = _pool(2)
    pool.survivor_probe = 8
    margin = [[-1e-9, 0.3], [0.2, 0.3]]  # point 0's reference crossed its boundary at t = 2
    chunk = _chunk(
        2, t_end=[2.0, 2.0], ending=[Ending.EVENT, Ending.MAX_STEPS], steps=[40, 40], margin=margin
    )
    pool.absorb(np.array([0, 1]), chunk)
    # 8 of the last step (0.01, `_chunk`); the continued first segment runs on to t1.
    np.testing.assert_allclose(pool.lanes(np.array([0, 1])).t1, [2.08, 5.0])
    # Point 1 goes on at 20 steps per unit time: 60 to go. The survivor costs its probe.
    np.testing.assert_allclose(pool.remaining(np.array([0, 1]), np.zeros(2)), [8.0, 60.0])
    # A probe that reaches its end without an event completes short of t1: it continues.
    pool.absorb(np.array([0]), _chunk(1, t_end=[2.08], ending=[Ending.COMPLETED], steps=[8]))
    assert pool.pending().tolist() == [0, 1] and pool.t0[0] == 2.08
    assert pool.lanes(np.array([0])).t1.tolist() == [5.0]  # the probe was the first chunk only
    # Ranked now by its own segment's rate (8 steps over 0.08), not by the first segment's.
    np.testing.assert_allclose(pool.remaining(np.array([0]), np.zeros(1)), [292.0])
    pool.absorb(np.array([0]), _chunk(1, t_end=[5.0], ending=[Ending.COMPLETED], steps=[30]))
    res = pool.result()
    assert res["status"][0].tolist() == [1, int(Status.COMPLETED)]
    assert res["t_e"][0].tolist() == [2.0, 5.0] and res["num_steps"][0].tolist() == [40, 78]


def test_parked_sample_times_stay_out_of_reach_of_a_stall_at_the_start():
    controls = Controls.from_settings(SolverSettings(stall_step=1e-6), 10.0)  # dtmin 1e-5
    ts = jnp.linspace(0.0, 10.0, 11)
    out, order = _sample_times(ts, jnp.asarray(4.5), jnp.asarray(10.0), controls)
    out = np.asarray(out)
    np.testing.assert_array_equal(np.asarray(order), np.arange(11))
    assert np.all(np.diff(out) >= 0) and out.min() >= 4.5 and out.max() <= 10.0
    np.testing.assert_array_equal(out[5:], np.asarray(ts)[5:])  # the wanted times are unchanged
    assert np.all(out[:5] > 4.5 + float(controls.dtmin))
    # A sample just after t0 comes first: the parked ones wait for it, not past it.
    close, _ = _sample_times(ts, jnp.asarray(5.0 - 1e-7), jnp.asarray(10.0), controls)
    close = np.asarray(close)
    assert np.all(close[:5] == 5.0) and np.all(np.diff(close) >= 0)


def test_sample_times_after_an_early_end_are_parked_with_those_before_the_start():
    controls = Controls.from_settings(SolverSettings(stall_step=1e-6), 10.0)
    ts = jnp.linspace(0.0, 10.0, 11)
    seen, order = _sample_times(ts, jnp.asarray(2.5), jnp.asarray(6.0), controls)
    seen, order = np.asarray(seen), np.asarray(order)
    assert np.all(np.diff(seen) >= 0) and seen.min() >= 2.5 and seen.max() <= 6.0
    assert sorted(order.tolist()) == list(range(11))
    inside = [3, 4, 5, 6]  # 3.0 ... 6.0
    np.testing.assert_array_equal(order[-4:], inside)
    np.testing.assert_array_equal(seen[-4:], np.asarray(ts)[inside])
    assert np.all(seen[:-4] < 3.0)  # the rest is due at the first step, not the last


@pytest.fixture(scope="module")
def chunked_and_whole(tmp_path_factory):
    """One job solved with short chunks (many restarts), with chunks longer than any solve,
    and, as the reference for both, uninterrupted at 1000 times tighter tolerances."""
    directory = tmp_path_factory.mktemp("pools")
    grid = {
        "D": {"logspace": [-3, 0], "num": 3},
        "A": {"linspace": [0.1, 1.0], "num": 3},
        "P": {"logspace": [-3, 0], "num": 2},
    }
    runs = {
        "short": {"chunk_steps": 60},
        "whole": {"chunk_steps": 1_000_000},
        "tight": {"chunk_steps": 1_000_000, "rtol": 1e-11, "atol": 1e-13},
    }
    out = {}
    for name, solver in runs.items():
        path = write_job(
            directory,
            name,
            grid=grid,
            inputs=[{"kind": "sine", "amplitude": 0.01, "frequency": 0.05}],
            initial_state="paper",
            solver={**BASE["solver"], **solver},
            store={"dtype": "float64"},
            batch_size=4,
        )
        job, _ = load_job(path)
        plan = plan_job(job)
        out[name] = Engine(plan).solve_window(plan.tiles)
    return out


def _error_per_channel(results, reference):
    """Max over points and samples of |x - x_ref| / (peak of |x_ref| over the samples)."""
    worst = np.zeros(N_CHANNELS)
    for r, ref in zip(results, reference, strict=True):
        x, x_ref = r.data.trajectories, ref.data.trajectories
        peak = np.nanmax(np.abs(x_ref), axis=-2, keepdims=True)
        worst = np.fmax(worst, np.nanmax(np.abs(x - x_ref) / peak, axis=(0, 1, 2, 3, 4)))
    return worst


def test_chunked_solves_agree_with_uninterrupted_ones_to_the_tolerance(chunked_and_whole):
    """A restart of the step-size control at each chunk changes the step sequence, so the two
    are different solves of one problem at rtol 1e-8: they agree to its accuracy, and the
    restarts do not make the solve less accurate than the uninterrupted one."""
    short, whole = chunked_and_whole["short"], chunked_and_whole["whole"]
    tight = chunked_and_whole["tight"]
    assert max(int(r.data.num_steps.max()) for r in short) > 10 * 60  # many restarts
    boundary_or_stall = {int(Status.STALLED), *range(1, 7)}
    for a, b in zip(whole, short, strict=True):
        np.testing.assert_allclose(b.data.t_e, a.data.t_e, rtol=1e-6)
        np.testing.assert_allclose(b.data.fit, a.data.fit, rtol=0, atol=1e-3)
        flipped = a.data.status != b.data.status
        assert all(
            int(x) in boundary_or_stall and int(y) in boundary_or_stall
            for x, y in zip(a.data.status[flipped], b.data.status[flipped], strict=True)
        )
    error_whole = _error_per_channel(whole, tight)
    error_short = _error_per_channel(short, tight)
    assert np.all(error_whole < 1e-3)  # the reference is meaningful: both are that close to it
    assert np.all(error_short <= 2 * error_whole + 1e-7)


def test_chunks_cost_a_few_steps_per_restart(chunked_and_whole):
    """A restart begins with the last accepted step, so it costs (or saves) a few steps."""
    short, whole = chunked_and_whole["short"], chunked_and_whole["whole"]
    steps_short = sum(int(r.data.num_steps.sum()) for r in short)
    steps_whole = sum(int(r.data.num_steps.sum()) for r in whole)
    restarts = steps_whole / 60
    assert abs(steps_short - steps_whole) <= 2 * restarts


def _solution(result, accepted, t1_value):
    """What `diffeqsolve` returns to `integrate`, reduced to what `_end_of_stopped_solve` reads:
    4 step records (the last of them the end value diffrax appends), and the t1 value."""
    step_ts = jnp.array([1.0, 2.0, 3.0, t1_value])
    step_end = (jnp.array([10.0, 20.0, 30.0, 99.0]),)
    return SimpleNamespace(
        ts=(None, None, step_ts),
        ys=(None, None, step_end),
        stats={"num_accepted_steps": jnp.asarray(accepted)},
        result=result,
    )


def test_a_solve_stopped_by_its_step_limit_ends_at_its_last_accepted_step():
    """diffrax's end value of such a lane can be its last (rejected) step interpolated to its
    end, past a boundary (when another lane of the batch had an event)."""
    sol = _solution(diffrax.RESULTS.max_steps_reached, 3, 3.4)
    t_end, end, last_dt = _end_of_stopped_solve(sol, 0.0, jnp.asarray(3.4), (jnp.asarray(99.0),))
    assert float(t_end) == 3.0 and float(end[0]) == 30.0 and float(last_dt) == 1.0


def test_an_event_keeps_the_end_diffrax_located():
    sol = _solution(diffrax.RESULTS.event_occurred, 3, 2.5)
    t_end, end, _ = _end_of_stopped_solve(sol, 0.0, jnp.asarray(2.5), (jnp.asarray(25.0),))
    assert float(t_end) == 2.5 and float(end[0]) == 25.0


def test_the_device_queue_runs_every_call_once_in_order_on_any_free_device():
    devices = jax.local_devices()
    queue = DeviceQueue((devices[0], devices[0]))  # two threads sharing one device

    def kernel(scale, x, offset):
        return x * scale + offset

    calls = [(np.full(3, float(k)),) for k in range(7)]
    out = queue.map(kernel, (2.0,), calls, (1.0,))
    assert [o.tolist() for o in out] == [[2.0 * k + 1.0] * 3 for k in range(7)]
    assert all(isinstance(o, np.ndarray) for o in out)
