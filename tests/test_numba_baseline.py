"""The numba baseline of `cylsweep bench`: its solutions, statuses, stall rule and report rows.

The baseline is only worth timing if it solves the same problem as cylsweep, so it is checked
against an independent reference (scipy DOP853 at rtol 1e-12, tests/scipy_reference.py) on the
steady workload, and against `cylsweep.simulate` on points of the quick grid that complete,
leave the domain at different boundaries, and stall.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("numba")

import cylsweep
from conftest import ROOT
from cylsweep.bench import numba_baseline as nb
from cylsweep.bench import report
from cylsweep.bench.workloads import STEADY, draw_points
from cylsweep.model.inputs import Sine
from cylsweep.model.params import ThetaStar
from cylsweep.solve.settings import SolverSettings
from cylsweep.solve.status import Status
from scipy_reference import reference_solve
from test_bench import _synthetic

QUICK = ROOT / "configs" / "quick.yaml"
#: cylsweep's settings for the comparison: the quick job's solver and tolerances.
SETTINGS = SolverSettings(method="tsit5", rtol=1e-8, atol=1e-10)

#: Quick-grid trajectories as (model, input, iD, iA, iP) and the status both solvers reach.
#: Input 0 is f* = 0.002, input 1 is f* = 0.15; the initial state is the printed one.
CASES = [
    (("proposed", 1, 0, 6, 5), Status.COMPLETED),
    (("conventional", 1, 11, 7, 2), Status.COMPLETED),
    (("proposed", 0, 9, 8, 10), Status.LEFT_DOMAIN_S_MAX),
    (("conventional", 1, 5, 3, 9), Status.LEFT_DOMAIN_P_CAP_MIN),
    (("proposed", 1, 1, 4, 11), Status.LEFT_DOMAIN_P_ROD_MAX),
    (("conventional", 0, 9, 6, 8), Status.STALLED),
]


@pytest.fixture(scope="module")
def quick_problem() -> nb.GridProblem:
    return nb.grid_problem(QUICK)


def _flat(problem: nb.GridProblem, case: tuple) -> int:
    model, *rest = case
    return int(np.ravel_multi_index((problem.models.index(model), *rest), problem.shape))


def _subset(problem: nb.GridProblem, rows: list[int], **overrides) -> nb.NumbaSolution:
    """Solve the trajectories `rows` of `problem` (with `solve` keywords overridden)."""
    keywords = {
        "rtol": problem.rtol,
        "atol": problem.atol,
        "stall_step": problem.stall_step,
        "max_steps": problem.max_steps,
        **overrides,
    }
    return nb.solve(
        problem.proposed[rows],
        problem.D[rows],
        problem.A[rows],
        problem.P[rows],
        problem.amplitude[rows],
        problem.frequency[rows],
        problem.x0[rows],
        problem.times,
        problem.time_index[rows],
        **keywords,
    )


def test_steady_solutions_agree_with_dop853_within_what_the_tolerances_allow():
    points = draw_points(3)
    out = nb.steady_solve(points)
    assert (out.status == Status.COMPLETED).all()
    assert (out.t_e == STEADY.duration).all()
    outputs = out.outputs(points[1])
    ts = STEADY.times()
    for k, (d, a, p) in enumerate(zip(*points, strict=True)):
        x0 = [0.0, 0.0, a * p / 2, p / 2]  # the balanced state, physics.md §3
        args = (STEADY.model, d, a, p, x0, STEADY.amplitude, STEADY.frequency, STEADY.duration)
        _, ref, _, _ = reference_solve(*args, ts)
        # Each kept step may add atol + rtol |y| of local error; over N steps the global error
        # is at most about N times that, for the states, and (1 + A*) times it for the force.
        peak = np.abs(ref[:, :4]).max()
        bound = int(out.num_accepted[k]) * (STEADY.atol + STEADY.rtol * peak)
        error = np.abs(outputs[k] - ref).max(axis=0)
        assert (error[:4] <= bound).all(), (k, error, bound)
        assert error[4] <= (1 + a) * bound, (k, error, bound)
        # Not vacuous: the bound is far below the signals, and the solver is not exact.
        assert bound < 1e-3 * peak and error.max() > 1e-13


def test_tighter_tolerances_converge_to_the_reference():
    """A wrong tableau or continuous extension would stall the error near the loose one."""
    points = draw_points(1)
    d, a, p = (float(x[0]) for x in points)
    _, ref, _, _ = reference_solve(
        STEADY.model,
        d,
        a,
        p,
        [0.0, 0.0, a * p / 2, p / 2],
        STEADY.amplitude,
        STEADY.frequency,
        STEADY.duration,
        STEADY.times(),
    )
    errors = []
    for rtol in (1e-7, 1e-9, 1e-11):
        out = nb.steady_solve(points, rtol=rtol, atol=rtol / 100)
        errors.append(np.abs(out.outputs(points[1])[0] - ref).max())
    assert errors[0] > 30 * errors[1] > 900 * errors[2], errors
    assert errors[2] < 1e-10, errors


def test_quick_grid_statuses_and_ends_agree_with_cylsweep(quick_problem):
    rows = [_flat(quick_problem, case) for case, _ in CASES]
    out = _subset(quick_problem, rows)
    for j, (k, ((model, i, *_), expected)) in enumerate(zip(rows, CASES, strict=True)):
        f = float(quick_problem.frequency[k])
        assert f == (0.002, 0.15)[i]
        theta = ThetaStar(quick_problem.D[k], quick_problem.A[k], quick_problem.P[k])
        sim = cylsweep.simulate(
            model,
            theta,
            Sine(float(quick_problem.amplitude[k]), f),
            duration=5 / f,
            samples=quick_problem.times.shape[1],
            initial="paper",
            settings=SETTINGS,
        )
        label = (model, i, expected.label)
        assert sim.status == expected, label  # the case list itself still holds
        assert Status(int(out.status[j])) == expected, (label, out.t_e[j], sim.t_e)
        # Both solvers meet rtol 1e-8 per step; the ends agree to 100 times that (measured:
        # within 3e-8 relative, the stalls within 2e-9).
        assert out.t_e[j] == pytest.approx(sim.t_e, rel=100 * SETTINGS.rtol), label
        # Samples: the same times, NaN after t_e on both sides, close before it.
        states = out.states[j]
        force = states[:, 2] - quick_problem.A[k] * states[:, 3]
        mine = np.column_stack([states, force])
        np.testing.assert_array_equal(np.isnan(mine), np.isnan(sim.outputs))
        peak = np.nanmax(np.abs(sim.outputs[:, :4]))
        assert np.nanmax(np.abs(mine - sim.outputs)) < 1e-4 * peak, label


def test_a_step_below_the_floor_stalls_and_without_the_floor_the_solve_creeps(quick_problem):
    """The stall rule is what ends the stalled case, and it applies to any step below it."""
    (case, _) = CASES[-1]
    row = _flat(quick_problem, case)
    stalled = _subset(quick_problem, [row])
    assert Status(int(stalled.status[0])) == Status.STALLED
    t_u = quick_problem.times[case[1], -1]
    floor = quick_problem.stall_step * t_u
    assert 0 < stalled.t_e[0] < t_u
    # Without the floor the step keeps shrinking at the same place until the budget is gone.
    budget = 20_000
    creeping = _subset(quick_problem, [row], stall_step=0.0, max_steps=budget)
    assert Status(int(creeping.status[0])) == Status.MAX_STEPS
    assert creeping.num_steps[0] == budget
    assert creeping.t_e[0] == pytest.approx(stalled.t_e[0], rel=1e-6)
    assert creeping.last_dt[0] < floor
    # A floor above the steps the tolerances need stalls at once, before any step is kept.
    point = draw_points(1)
    dear = nb.solve(
        True,
        *point,
        STEADY.amplitude,
        STEADY.frequency,
        STEADY.initial_state(*(float(x[0]) for x in point)),
        STEADY.times(),
        rtol=STEADY.rtol,
        atol=STEADY.atol,
        stall_step=1e-2,
    )
    assert Status(int(dear.status[0])) == Status.STALLED
    assert dear.t_e[0] == 0.0 and dear.num_accepted[0] == 0
    assert np.isfinite(dear.states[0, 0]).all() and np.isnan(dear.states[0, 1:]).all()


def test_grid_problem_follows_the_job(quick_problem):
    p = quick_problem
    assert p.shape == (2, 2, 12, 12, 12) and p.trajectories == 6912
    assert p.times.shape == (2, 1000)
    np.testing.assert_allclose(p.times[:, -1], [5 / 0.002, 5 / 0.15])
    assert (p.rtol, p.atol, p.stall_step, p.max_steps) == (1e-8, 1e-10, 1e-12, 1_000_000)
    # The printed initial state (0, 0, P*/2, A* P*/2), the same for both models and inputs.
    np.testing.assert_array_equal(p.x0[:, 2], p.P / 2)
    np.testing.assert_array_equal(p.x0[:, 3], p.A * p.P / 2)
    assert not p.x0[:, :2].any()
    assert p.proposed.sum() == p.trajectories // 2 and p.proposed[-1] and not p.proposed[0]


def test_report_shows_the_numba_rows_and_says_when_numba_is_missing(tmp_path):
    result = _synthetic()
    result["steady"]["baselines"]["numba"] = {
        "traj_per_s": 300.0,
        "threads": 2,
        "steps_mean": 320.0,
        "first_call_s": 1.5,
    }
    result["steady"]["cylsweep_vs_numba"] = 3.0
    result["accuracy"]["baselines"]["numba"] = dict.fromkeys(
        ("s", "v", "p_cap", "p_rod", "f"), 2e-7
    )
    result["sweep"]["numba"] = {
        "config": "configs/smoke.yaml",
        "trajectories": 108,
        "threads": 2,
        "first_call_s": 0.5,
        "wall_s": 0.25,
        "steps_mean": 300.0,
        "steps_max": 900,
        "element_steps_per_s": 1.3e5,
    }
    result["sweep"]["quick_cylsweep_vs_numba_wall"] = 4.0
    report.write(result, tmp_path)
    data = json.loads((tmp_path / "bench.json").read_text())
    assert data["steady"]["cylsweep_vs_numba"] == 3.0
    assert data["sweep"]["quick_cylsweep_vs_numba_wall"] == 4.0
    md = (tmp_path / "bench.md").read_text()
    assert "| numba DP5, prange over trajectories | 300 | 3 | 2e-07 |" in md
    assert "### numba baseline on the sweep job" in md
    assert "| cylsweep sweep wall s / numba wall s | 4 |" in md
    assert report.NUMBA_MISSING not in md

    missing = _synthetic()  # as written where numba is not installed
    missing["steady"]["baselines"]["numba"] = None
    missing["steady"]["cylsweep_vs_numba"] = None
    missing["sweep"]["numba"] = None
    report.write(missing, tmp_path / "missing")
    md = (tmp_path / "missing" / "bench.md").read_text()
    assert md.count(report.NUMBA_MISSING) == 2
    assert "numba DP5" not in md
    assert 'pip install -e ".[bench]"' in nb.missing_message()


def test_grid_baseline_times_every_trajectory_of_the_job():
    entry = nb.grid_baseline(ROOT / "configs" / "smoke.yaml", repeats=1)
    assert entry["config"] == "smoke.yaml" and entry["trajectories"] == 2 * 2 * 27
    assert entry["shape"] == {"models": 2, "inputs": 2, "points": 27}
    assert len(entry["wall_s_repeats"]) == 1 and entry["wall_s"] > 0
    for model in ("conventional", "proposed"):
        assert sum(entry["status"][model].values()) == 2 * 27
    assert entry["element_steps"] == pytest.approx(entry["steps_mean"] * 108)


def test_missing_numba_is_reported_not_raised(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a)
    )
    assert not nb.available()
    monkeypatch.undo()
    assert nb.available()
