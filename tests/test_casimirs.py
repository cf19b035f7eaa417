"""(e) Casimirs (physics.md §5) and the alternative coordinates."""

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

import cylsweep as cs
from cylsweep.model.equations import FORMULATIONS

POINT = cs.ThetaStar(0.3, 0.6, 0.05)


def _casimirs(model, out, A):
    """Casimirs from sampled outputs, written from physics.md §5 (non-dimensional, b = 1)."""
    s, p_cap, p_rod = out[:, 0], out[:, 2], out[:, 3]
    v_cap, v_rod = 0.5 + s, A * (0.5 - s)
    if model == "proposed":
        pt_cap, pt_rod = np.sqrt(1 + 2 * p_cap) - 1, np.sqrt(1 + 2 * p_rod) - 1
        return s + v_cap * pt_cap, A * s - v_rod * pt_rod
    return p_cap + np.log(v_cap), p_rod + np.log(v_rod)


@pytest.mark.parametrize("model", cs.MODELS)
def test_casimirs_are_constant_at_zero_input(model):
    # The printed initial state has a net force, so the piston moves and the test is not idle.
    sim = cs.simulate(model, POINT, cs.Sine(0.0, 0.15), initial="paper", samples=2001)
    assert sim.exists_over_test_period
    assert np.ptp(sim.channel("s")) > 1e-3
    for c in _casimirs(model, sim.outputs, float(POINT.A)):
        assert np.max(np.abs(c - c[0])) <= 1e-10 * max(1.0, abs(c[0])), np.ptp(c)


@pytest.mark.parametrize("model", cs.MODELS)
def test_casimirs_integrate_the_valve_flows(model):
    """With input, dC_cap/dt = Q_cap and dC_rod/dt = Q_rod (proposed), or Q/V (conventional)."""
    signal = cs.Sine(0.01, 0.15)
    sim = cs.simulate(model, POINT, signal, initial="balanced", samples=20001)
    out, t = sim.outputs, sim.t
    s, p_cap, p_rod = out[:, 0], out[:, 2], out[:, 3]
    A, P = float(POINT.A), float(POINT.P)
    u = float(signal.amplitude) * np.sin(2 * np.pi * float(signal.frequency) * t)
    q_cap = np.where(u > 0, np.sqrt(P - p_cap), np.sqrt(p_cap)) * u
    q_rod = np.where(u > 0, np.sqrt(p_rod), np.sqrt(P - p_rod)) * u
    if model == "conventional":
        q_cap, q_rod = q_cap / (0.5 + s), -q_rod / (A * (0.5 - s))
    c_cap, c_rod = _casimirs(model, out, A)
    for c, q in ((c_cap, q_cap), (c_rod, q_rod)):
        moved = c - c[0]
        assert np.max(np.abs(moved)) > 1e-4
        integral = cumulative_simpson(q, x=t, initial=0.0)
        assert np.max(np.abs(moved - integral)) <= 1e-6 * np.max(np.abs(moved))


@pytest.mark.parametrize("model, coordinates", [k for k in FORMULATIONS if k[1] != "pressure"])
@pytest.mark.parametrize("initial", ["paper", "balanced"])
def test_alternative_coordinates_give_the_pressure_form_trajectory(model, coordinates, initial):
    signal = cs.Sine(0.01, 0.15)
    base = cs.simulate(model, POINT, signal, initial=initial)
    alt = cs.simulate(model, POINT, signal, initial=initial, coordinates=coordinates)
    assert alt.status == base.status
    assert alt.t_e == pytest.approx(base.t_e, rel=1e-8)
    ok = np.isfinite(base.outputs[:, 0]) & np.isfinite(alt.outputs[:, 0])
    peak = np.max(np.abs(base.outputs[ok]), axis=0)
    error = np.max(np.abs(alt.outputs[ok] - base.outputs[ok]), axis=0)
    assert np.all(error <= 1e-7 * peak), error / peak


def test_dimensional_casimir_coordinates_match_pressure_form():
    theta = cs.EXPERIMENT_THETA
    signal = cs.Sine(1e-4, 20.0)
    base = cs.simulate("proposed", theta, signal, samples=400)
    for coordinates in ("volume", "casimir"):
        alt = cs.simulate("proposed", theta, signal, samples=400, coordinates=coordinates)
        peak = np.max(np.abs(base.outputs), axis=0)
        assert np.all(np.max(np.abs(alt.outputs - base.outputs), axis=0) <= 1e-7 * peak)
