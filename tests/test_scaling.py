"""(b) Proposition 7: a dimensional solution, scaled, is the non-dimensional solution at θ*."""

import numpy as np
import pytest

import cylsweep as cs
from cylsweep.model.params import EXPERIMENT_THETA, from_star


@pytest.mark.parametrize("model", cs.MODELS)
@pytest.mark.parametrize("initial", ["paper", "balanced"])
def test_dimensional_solve_equals_scaled_nondimensional_solve(model, initial):
    theta = EXPERIMENT_THETA
    sc = cs.scales(theta)
    # 0.1 mm of spool travel at 20 Hz, over five periods.
    signal = cs.Sine(1e-4, 20.0)
    dim = cs.simulate(model, theta, signal, samples=800, initial=initial)
    star = cs.simulate(model, cs.to_star(theta), signal.to_star(sc), samples=800, initial=initial)
    assert dim.status == star.status
    assert float(sc.time_to_star(dim.t_e)) == pytest.approx(star.t_e, rel=1e-9)
    np.testing.assert_allclose(sc.time_to_star(dim.t), star.t, rtol=1e-12)

    scaled = sc.outputs_to_star(dim.outputs)
    ok = np.isfinite(star.outputs[:, 0])
    error = np.max(np.abs(scaled[ok] - star.outputs[ok]), axis=0)
    peak = np.max(np.abs(star.outputs[ok]), axis=0)
    assert np.all(error <= 1e-7 * peak), dict(zip(cs.CHANNELS, error / peak, strict=True))


def test_two_dimensional_systems_with_one_theta_star_have_one_scaled_solution():
    """Any θ with the same θ* gives the same non-dimensional trajectory (the scaling law)."""
    star = cs.ThetaStar(0.2, 0.6, 0.02)
    a = from_star(star, M=14.0, L=0.075, A_cap=7e-4, b=5.3e8, C=1.6e-4)
    b = from_star(star, M=250.0, L=0.5, A_cap=3e-3, b=1.4e9, C=9e-4)
    outs = []
    for theta in (a, b):
        sc = cs.scales(theta)
        sim = cs.simulate("proposed", theta, cs.Sine(0.01, 0.15).from_star(sc), samples=500)
        outs.append(sc.outputs_to_star(sim.outputs))
    peak = np.max(np.abs(outs[0]), axis=0)
    assert np.all(np.max(np.abs(outs[0] - outs[1]), axis=0) <= 1e-7 * peak)
