"""Existence interval and status codes (physics.md §1, §7): every ending is data, not an error."""

import warnings

import numpy as np
import pytest

import cylsweep as cs
from cylsweep.solve.status import Status
from scipy_reference import reference_solve


def test_stroke_end_point_stalls_where_scipy_stops():
    """Printed state at (3.5, 0.57, 0.15), f* = 0.002: the piston runs into s = 1/2."""
    theta, signal = cs.ThetaStar(3.5, 0.57, 0.15), cs.Sine(0.01, 0.002)
    sim = cs.simulate("conventional", theta, signal)
    assert sim.status == Status.STALLED
    assert sim.final_state.s == pytest.approx(0.5, abs=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        t_e, _, _, message = reference_solve(
            "conventional", 3.5, 0.57, 0.15, [0, 0, 0.075, 0.57 * 0.075], 0.01, 0.002, 2500.0, sim.t
        )
    assert "step size" in message
    assert sim.t_e == pytest.approx(t_e, rel=1e-7)
    assert sim.num_steps < 5000  # the floor ends the solve instead of burning the budget


def test_left_domain_reports_the_boundary_and_nans_after_t_e():
    sim = cs.simulate("proposed", cs.ThetaStar(10.0, 0.05, 1.0), cs.Sine(0.01, 0.15))
    assert sim.status == Status.LEFT_DOMAIN_P_ROD_MAX
    assert sim.status.label == "left_domain_p_rod_max"
    assert sim.final_state.p_rod == pytest.approx(1.0, rel=1e-9)
    after = sim.t > sim.t_e
    assert after.any() and (~after).any()
    assert np.all(np.isnan(sim.outputs[after]))
    assert np.all(np.isfinite(sim.outputs[~after]))


def test_cap_pressure_falling_to_zero_is_left_domain_not_stalled():
    # Small P*: the sine drains the cap side to zero well before the end of the test period.
    sim = cs.simulate("proposed", cs.ThetaStar(0.5, 0.8, 1e-4), cs.Sine(0.01, 0.15))
    assert sim.status == Status.LEFT_DOMAIN_P_CAP_MIN
    assert abs(sim.final_state.p_cap) <= 1e-10
    assert sim.t_e < sim.t_u


def test_step_budget_is_a_status():
    settings = cs.SolverSettings(max_steps=20)
    sim = cs.simulate(
        "proposed", cs.ThetaStar(0.5, 0.8, 0.01), cs.Sine(0.01, 0.15), settings=settings
    )
    assert sim.status == Status.MAX_STEPS
    assert sim.num_steps == 20
    assert 0 < sim.t_e < sim.t_u
    assert np.all(np.isnan(sim.outputs[sim.t > sim.t_e]))


@pytest.mark.parametrize("method", ["tsit5", "dopri5", "kvaerno5"])
def test_every_solver_agrees_with_the_default(method):
    theta, signal = cs.ThetaStar(0.5, 0.8, 0.01), cs.Sine(0.01, 0.15)
    base = cs.simulate("proposed", theta, signal, samples=300)
    other = cs.simulate(
        "proposed",
        theta,
        signal,
        samples=300,
        settings=cs.SolverSettings(method=method, rtol=1e-10, atol=1e-12),
    )
    assert other.status == Status.COMPLETED
    peak = np.max(np.abs(base.outputs), axis=0)
    assert np.all(np.max(np.abs(other.outputs - base.outputs), axis=0) <= 1e-5 * peak)


def test_status_labels_are_unique_and_cover_every_boundary():
    labels = [s.label for s in Status]
    assert len(set(labels)) == len(labels)
    assert sum(s.is_left_domain for s in Status) == 6
