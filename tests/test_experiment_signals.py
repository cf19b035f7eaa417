"""The pieces of a synthetic experiment: velocity filter, quantisation, multi-sine, the truth.

The richer truth is checked against an independent dimensional right-hand side written here
from its docstring equations and solved by scipy's DOP853, and against the proposed model when
its extra terms are zero.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cylsweep.experiment.drive import simulate_on_times
from cylsweep.experiment.synth import quantisation_step, quantise
from cylsweep.experiment.truth import Friction, truth_form
from cylsweep.experiment.velocity import HALF_WIDTH, differentiate, gain
from cylsweep.model.equations import CHANNELS, formulation
from cylsweep.model.inputs import MultiSine, Sine, schroeder_phases
from cylsweep.model.params import EXPERIMENT_THETA, scales
from cylsweep.solve.single import initial_state

# --- velocity filter --------------------------------------------------------------------------


@pytest.mark.parametrize("frequency", [0.5, 5.0, 20.0])
def test_velocity_filter_against_the_analytic_derivative(frequency):
    dt = 1e-3
    t = np.arange(2000) * dt
    w = 2 * np.pi * frequency
    v = differentiate(t, np.sin(w * t))
    inner = slice(HALF_WIDTH, -HALF_WIDTH)
    exact = w * np.cos(w * t)
    # Interior: exactly the analytic derivative times the documented gain.
    np.testing.assert_allclose(v[inner], gain(frequency, dt) * exact[inner], atol=1e-9 * w)
    # And close to the derivative itself where the gain is near one.
    assert np.max(np.abs(v[inner] - exact[inner])) <= (1 - gain(frequency, dt)) * w + 1e-9 * w


def test_velocity_filter_is_exact_for_quadratics_and_has_its_zero_at_50_hz():
    t = np.arange(300) * 1e-3
    s = 2.0 + 3.0 * t - 4.0 * t**2
    np.testing.assert_allclose(differentiate(t, s)[1:-1], 3.0 - 8.0 * t[1:-1], rtol=1e-9)
    assert gain(50.0, 1e-3) == pytest.approx(0.0, abs=1e-12)
    assert gain(5.0, 1e-3) == pytest.approx(np.sin(0.1 * np.pi) / (0.1 * np.pi))
    assert 2 * HALF_WIDTH == 20  # the seed's 20-order moving average


# --- quantisation -----------------------------------------------------------------------------


def test_quantisation_step_is_range_over_65535():
    assert quantisation_step(0.0, 1e7) == 1e7 / 65535
    x = np.linspace(-0.1, 0.1, 10001)
    q = quantise(x, -0.05, 0.05)
    step = 0.1 / 65535
    codes = (q + 0.05) / step
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-6)
    assert len(np.unique(np.round(codes))) <= 65536
    inside = np.abs(x) <= 0.05
    assert np.max(np.abs(q[inside] - x[inside])) <= step / 2 * (1 + 1e-9)
    assert q.min() == -0.05 and q.max() == pytest.approx(0.05)  # both ends are codes, clipped


def test_tabulated_input_interpolates_linearly_between_samples():
    from cylsweep.model.inputs import Tabulated

    t = np.arange(5) * 1e-3
    u = np.array([0.0, 2e-5, -1e-5, 3e-5, 3e-5])
    sig = Tabulated(t, u)
    mid = (t[:-1] + t[1:]) / 2
    np.testing.assert_allclose(np.asarray(sig(mid)), (u[:-1] + u[1:]) / 2, rtol=1e-14)
    quarter = np.asarray(sig(t + 0.25e-3)[:-1])
    np.testing.assert_allclose(quarter, 0.75 * u[:-1] + 0.25 * u[1:], rtol=0, atol=1e-18)
    assert sig.jump_times() is None  # see cylsweep.experiment.drive for why


# --- multi-sine -------------------------------------------------------------------------------


def test_multisine_value_and_scaling():
    f = [1.0, 2.0, 3.0]
    ph = schroeder_phases(3)
    sig = MultiSine([1e-4] * 3, f, ph, 2.0)
    t = np.linspace(0, 2, 11)
    expected = sum(1e-4 * np.sin(2 * np.pi * fk * t + p) for fk, p in zip(f, ph, strict=True))
    np.testing.assert_allclose(np.asarray(sig(t)), expected, atol=1e-18)
    sc = scales(EXPERIMENT_THETA)
    star = sig.to_star(sc)
    np.testing.assert_allclose(
        np.asarray(star(t / float(sc.time))), expected / float(sc.input), rtol=1e-12, atol=1e-15
    )
    np.testing.assert_allclose(np.asarray(star.from_star(sc).frequencies), f, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(star.phases), ph)


# --- the richer truth -------------------------------------------------------------------------

TH = EXPERIMENT_THETA
SIGNAL = Sine(1e-4, 3.0)
T = np.arange(0, 0.5, 1e-3)
X0 = initial_state("balanced", TH)


def _truth_reference(friction: dict, leakage: float):
    """The truth's equations in numpy (SI), from the `truth` module docstring and physics §1."""
    M, D, L, Ac, Ar, b, C, P = (float(getattr(TH, k)) for k in TH.as_dict())

    def f(t, x):
        s, v, pc, pr = x
        u = 1e-4 * np.sin(2 * np.pi * 3.0 * t)
        if u > 0:
            qc, qr = C * np.sqrt(max(P - pc, 0)) * u, C * np.sqrt(max(pr, 0)) * u
        else:
            qc, qr = C * np.sqrt(max(pc, 0)) * u, C * np.sqrt(max(P - pr, 0)) * u
        leak = leakage * (pc - pr)
        qc, qr = qc - leak, qr - leak
        fr = (
            friction["coulomb"]
            + (friction["stribeck"] - friction["coulomb"])
            * np.exp(-((v / friction["stribeck_velocity"]) ** 2))
        ) * np.tanh(v / friction["smoothing_velocity"])
        bc, br = b * np.sqrt(1 + 2 * pc / b), b * np.sqrt(1 + 2 * pr / b)
        vc, vr = Ac * (L / 2 + s), Ar * (L / 2 - s)
        dv = (-D * v + Ac * pc - Ar * pr - fr) / M
        dpc = bc / vc * (-Ac * (bc / b) * v + qc)
        dpr = br / vr * (Ar * (br / b) * v - qr)
        return [v, dv, dpc, dpr]

    sol = solve_ivp(
        f, (0, T[-1]), [float(x) for x in X0], "DOP853", t_eval=T, rtol=1e-12, atol=1e-14
    )
    s, v, pc, pr = sol.y
    return np.column_stack([s, v, pc, pr, float(TH.A_cap) * pc - float(TH.A_rod) * pr])


def _solve(form):
    raw = simulate_on_times(form, TH, SIGNAL, X0, T)
    assert int(raw.status) == 0
    return np.stack([np.asarray(c) for c in raw.outputs], axis=-1)


def test_truth_matches_an_independent_scipy_solve():
    friction = {"coulomb": 100.0, "stribeck": 150.0, "stribeck_velocity": 5e-3}
    friction["smoothing_velocity"] = 5e-4
    ours = _solve(truth_form(Friction(**friction), 2e-13))
    ref = _truth_reference(friction, 2e-13)
    peak = np.max(np.abs(ref), axis=0)
    assert np.max(np.abs(ours - ref) / peak) < 1e-5
    # Friction and leakage matter at this level: the nominal model is far off in comparison.
    nominal = _solve(formulation("proposed"))
    assert np.max(np.abs(nominal - ref)[:, CHANNELS.index("s")]) > 100 * np.max(
        np.abs(ours - ref)[:, CHANNELS.index("s")]
    )


def test_truth_without_friction_and_leakage_is_the_proposed_model():
    ours = _solve(truth_form(Friction(0.0, 0.0, 1e-3, 1e-4), 0.0))
    nominal = _solve(formulation("proposed"))
    np.testing.assert_allclose(ours, nominal, rtol=0, atol=1e-12 * np.max(np.abs(nominal)))


def test_friction_opposes_motion_and_leakage_flows_down_the_pressure():
    from cylsweep.experiment.truth import leakage_flow

    fr = Friction(100.0, 150.0, 5e-3, 5e-4)
    v = np.array([-0.1, -1e-3, 0.0, 1e-3, 0.1])
    force = np.asarray(fr.force(v))
    assert np.all(np.sign(force) == np.sign(v))
    assert force[-1] == pytest.approx(100.0, rel=1e-6)  # Coulomb level far above v_s
    assert float(leakage_flow(3e6, 1e6, 1e-13)) == pytest.approx(2e-7)
