"""The grouped pair solve (`cylsweep.solve.group`): G points as one system with a shared step.

A point solved in a group must end as it does alone (one trajectory per loop, `map`), at the
same time within the tolerances, with the same FIT; an exit that happens inside a step must be
found (scipy DOP853 at rtol 1e-12 is the judge); a stalling point must not change its
group-mates; and the groups must follow from the points' units alone.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from cylsweep.config.job import load_job
from cylsweep.engine.engine import Engine
from cylsweep.plan.resolve import plan_job
from cylsweep.solve.status import Status
from scipy_reference import reference_solve

#: Points of the quick job's space, from both ends of each axis and the middle. They cover
#: completed solves, every kind of exit and stalls at both inputs.
D = np.array([1e-4, 0.433, 3.5, 10.0, 1.23, 0.0066, 0.15, 0.019, 3.5, 1e-3, 0.433, 10.0])
A = np.array([0.57, 0.395, 0.57, 0.05, 0.48, 0.65, 0.83, 0.91, 0.05, 1.0, 0.2, 0.65])
P = np.array([0.152, 0.00658, 0.15, 1.0, 0.023, 0.023, 0.0019, 0.0123, 0.001, 0.5, 0.05, 0.3])


def _engine(batching: str, group_size: int = 4) -> Engine:
    job, _ = load_job("configs/quick.yaml")
    solver = job.solver.model_copy(update={"batching": batching, "group_size": group_size})
    return Engine(plan_job(job.model_copy(update={"solver": solver, "batch_size": 8})))


@pytest.fixture(scope="module")
def solved():
    grouped, alone = _engine("group"), _engine("map")
    return {i: (grouped.solve_points(i, D, A, P), alone.solve_points(i, D, A, P)) for i in (0, 1)}


@pytest.mark.parametrize("input_index", [0, 1])
def test_a_point_in_a_group_ends_as_it_does_alone(solved, input_index):
    grouped, alone = solved[input_index]
    np.testing.assert_array_equal(grouped.status, alone.status)
    assert len(set(grouped.status.ravel())) > 1, "the points should end in more than one way"
    # Two exits at input 1 (p_rod reaching P at a shallow angle, so t_e moves 1e3 times
    # more than the state) differ by up to 5e-6, as much as either differs from scipy.
    np.testing.assert_allclose(grouped.t_e, alone.t_e, rtol=1e-5)
    np.testing.assert_allclose(grouped.t_fit, alone.t_fit, rtol=1e-5)
    np.testing.assert_allclose(grouped.fit, alone.fit, atol=0.01, equal_nan=True)
    np.testing.assert_array_equal(np.isnan(grouped.samples), np.isnan(alone.samples))
    np.testing.assert_allclose(grouped.samples, alone.samples, atol=1e-5, equal_nan=True)


@pytest.mark.parametrize("input_index", [0, 1])
def test_a_point_is_charged_its_own_steps_not_its_groups(solved, input_index):
    """`num_steps` of a grouped point estimates what it costs alone (within a third),
    although its group took the steps of its hardest member."""
    grouped, alone = solved[input_index]
    done = (alone.status == int(Status.COMPLETED)).all(axis=1)
    ratio = grouped.num_steps[done] / alone.num_steps[done]
    assert 0.66 < np.median(ratio) < 1.5
    assert ratio.min() > 0.33


#: (input, model, D*, A*, P*, status, f*, scipy's max_step): exits inside a step that the
#: quick job's grid has. The per-point solve (margin checked at step ends only) calls the
#: first completed and the second stalled at the end of the stroke (t* = 2211); scipy at its
#: own steps misses the second (min p_cap -8.4e-6 near t* = 1.81), so it is the judge there
#: with steps of at most 1e-4.
EXITS = [
    (0, "conventional", 0.433, 0.395, 0.00658, Status.LEFT_DOMAIN_P_CAP_MIN, 0.002, np.inf),
    (
        0,
        "proposed",
        0.05336699231206307,
        0.4818181818181818,
        0.02310129700083159,
        Status.LEFT_DOMAIN_P_CAP_MIN,
        0.002,
        1e-4,
    ),
]


@pytest.mark.parametrize(("input_index", "model", "d", "a", "p", "status", "f", "max_step"), EXITS)
def test_an_exit_inside_a_step_is_found(input_index, model, d, a, p, status, f, max_step):
    """At input 0 these models dip below p_cap = 0 within one step (near t* = 1.87 and 1.78)
    and come back; the grouped solve checks the margin inside each step and finds the
    crossing where scipy DOP853 at rtol 1e-12 does."""
    engine = _engine("group")
    res = engine.solve_points(input_index, np.array([d]), np.array([a]), np.array([p]))
    column = [form.model for form in engine.plan.forms].index(model)
    assert res.status[0, column] == int(status)
    x0 = [0.0, 0.0, p / 2, a * p / 2]  # the paper's initial state
    t_u = engine.plan.durations[input_index]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        t_e, _, _, message = reference_solve(
            model, d, a, p, x0, 0.01, f, t_u, np.array([0.0]), max_step=max_step
        )
    assert "termination event" in message
    assert res.t_e[0, column] == pytest.approx(t_e, rel=1e-6)


def test_a_stalling_point_does_not_change_its_group_mates(solved):
    """Point 2 stalls at the end of the stroke at input 0; its group-mates solved with it
    and without it agree to the tolerances, and it stalls where it does alone."""
    grouped, _ = solved[0]
    assert (grouped.status[2] == int(Status.STALLED)).any()
    mates = np.array([0, 1, 3])
    without = _engine("group").solve_points(0, D[mates], A[mates], P[mates])
    np.testing.assert_array_equal(without.status, grouped.status[mates])
    np.testing.assert_allclose(without.t_e, grouped.t_e[mates], rtol=1e-6)
    np.testing.assert_allclose(without.fit, grouped.fit[mates], atol=0.01, equal_nan=True)


def test_groups_follow_the_units_not_the_calls():
    """Results depend on a point's unit only: a unit solved beside others, in calls of
    another size, on one device, is bit-identical to the unit solved alone."""
    units = [np.arange(0, 6), np.arange(6, 12)]
    together = _engine("group", group_size=3).solve_points(1, D, A, P, units=units)
    engine = _engine("group", group_size=3)
    engine.call_size = 3  # one group a call instead of two
    engine.queue.__init__(engine.devices[:1])
    alone = engine.solve_points(1, D[6:], A[6:], P[6:])
    for key in ("status", "t_e", "num_steps", "fit", "t_fit"):
        np.testing.assert_array_equal(getattr(together, key)[6:], getattr(alone, key), key)
    np.testing.assert_array_equal(together.samples[6:], alone.samples)


def test_the_prepared_fallback_kernel_serves_the_first_fallback_call():
    """`Engine.prepare_fallback` (which `run` starts on its own thread) compiles the very
    kernel and call shape that the fallback then uses: a point that exhausts the primary
    budget at input 0 is solved by Kvaerno5 without tracing it again."""
    from cylsweep.engine import kernel_store
    from cylsweep.engine.kernels import pair_kernel
    from cylsweep.solve.single import TRACE_COUNTS

    pair_kernel.cache_clear()  # a kernel built afresh, traced by its first call

    store = kernel_store.directory()
    kernel_store.set_directory(None)  # traces are counted only without the store
    try:
        engine = _engine("group")
        key = ("pair", "conventional", "proposed", "Kvaerno5")
        before = TRACE_COUNTS[key]
        engine.prepare_fallback(0)
        prepared = TRACE_COUNTS[key]
        res = engine.solve_points(
            0, np.array([3.5111917342151275]), np.array([0.05]), np.array([0.001])
        )
    finally:
        kernel_store.set_directory(store)
    assert res.solver_pass[0] == 1  # it did go to the fallback
    assert prepared == before + 1 and TRACE_COUNTS[key] == prepared
