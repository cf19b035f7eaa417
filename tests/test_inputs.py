"""Spool input signals (inputs.py) and the valve law of eq. (2) (models.valve_flows).

Signals against hand-written numpy formulas; their validation; their non-dimensional images
(u*(t*) = u(t* T_s) / U_s); the valve flows with their signs at random states strictly inside
the domain; and a short `simulate` with a `Step` input from the balanced (zero-force) state.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import cylsweep as cs
from cylsweep.model import equations as models

RNG_SEED = 20261213
EXPERIMENT = cs.EXPERIMENT_THETA
SCALES = cs.scales(EXPERIMENT)
T_S, U_S = float(SCALES.time), float(SCALES.input)


def rng(offset: int = 0) -> np.random.Generator:
    return np.random.default_rng(RNG_SEED + offset)


def call(signal: cs.inputs.Signal, t: np.ndarray) -> np.ndarray:
    return np.asarray(signal(jnp.asarray(t, dtype=float)))


# --- the signals ---------------------------------------------------------------------------


def test_sine_matches_numpy():
    r = rng(1)
    for _ in range(5):
        a, f = r.uniform(-2, 2), 10 ** r.uniform(-3, 2)
        t = r.uniform(0, 5 / f, 200)
        expected = a * np.sin(2 * np.pi * f * t)
        np.testing.assert_allclose(call(cs.Sine(a, f), t), expected, rtol=0, atol=1e-13 * abs(a))
    assert cs.Sine(0.01, 0.15).default_duration() == pytest.approx(5 / 0.15, rel=1e-15)


def chirp_phase(f0, f1, T, t):
    return f0 * t + (f1 - f0) * t**2 / (2 * T)


def test_chirp_matches_numpy():
    r = rng(2)
    for _ in range(5):
        a, f0, f1, T = r.uniform(-2, 2), r.uniform(0.1, 2), r.uniform(0.1, 5), r.uniform(1, 20)
        t = r.uniform(0, T, 200)
        expected = a * np.sin(2 * np.pi * chirp_phase(f0, f1, T, t))
        np.testing.assert_allclose(
            call(cs.Chirp(a, f0, f1, T), t), expected, rtol=0, atol=1e-12 * abs(a)
        )


def instantaneous_frequency(signal, amplitude, t, h=1e-6):
    """|u'(t)| / (2π sqrt(a^2 - u^2)) = |dφ/dt| for u = a sin(2π φ), u' by central difference."""
    u = call(signal, t)
    du = (call(signal, t + h) - call(signal, t - h)) / (2 * h)
    with np.errstate(invalid="ignore", divide="ignore"):  # |u| = a: masked out by the caller
        return np.abs(du) / (2 * np.pi * np.sqrt(amplitude**2 - u**2)), u


def test_chirp_frequency_sweeps_from_f0_to_f1():
    # f0 = 0.5, f1 = 4 over T = 4: the phase at T is (f0 + f1) T / 2 = 9, so u(T) = 0 and
    # the instantaneous frequency is well conditioned at both ends.
    a, f0, f1, T = 0.3, 0.5, 4.0, 4.0
    chirp = cs.Chirp(a, f0, f1, T)
    ends, _ = instantaneous_frequency(chirp, a, np.array([0.0, T]))
    np.testing.assert_allclose(ends, [f0, f1], rtol=1e-6)
    # In between it rises linearly, f0 + (f1 - f0) t / T, wherever |u| is not near a.
    t = np.linspace(0, T, 801)
    freq, u = instantaneous_frequency(chirp, a, t)
    ok = np.abs(u) < 0.9 * a
    assert ok.sum() > 400
    np.testing.assert_allclose(freq[ok], f0 + (f1 - f0) * t[ok] / T, rtol=1e-6)
    assert chirp.default_duration() == pytest.approx(T, rel=1e-15)


def test_step_is_zero_before_and_amplitude_from_its_time_on():
    a, t0, T = -0.02, 3.0, 10.0
    step = cs.Step(a, t0, T)
    t = np.concatenate([rng(3).uniform(-5, 15, 200), [t0, np.nextafter(t0, -np.inf), 0.0, T]])
    u = call(step, t)
    np.testing.assert_array_equal(u[t < t0], 0.0)
    np.testing.assert_array_equal(u[t >= t0], a)
    assert float(step(t0)) == a
    assert float(step(np.nextafter(t0, -np.inf))) == 0.0
    assert step.default_duration() == T
    np.testing.assert_array_equal(np.asarray(step.jump_times()), [t0])


def test_tabulated_interpolates_linearly_and_holds_the_ends():
    r = rng(4)
    times = np.cumsum(r.uniform(0.1, 1.0, 12)) - 0.5
    values = r.uniform(-1, 1, 12)
    signal = cs.Tabulated(times, values)
    t = r.uniform(times[0] - 2, times[-1] + 2, 500)
    np.testing.assert_allclose(call(signal, t), np.interp(t, times, values), rtol=0, atol=1e-14)
    np.testing.assert_allclose(call(signal, times), values, rtol=0, atol=1e-15)
    # Outside the knots the end values hold.
    before = np.array([times[0] - 10, times[0] - 1e-3])
    after = np.array([times[-1] + 1e-3, times[-1] + 10])
    np.testing.assert_array_equal(call(signal, before), values[0])
    np.testing.assert_array_equal(call(signal, after), values[-1])
    # Halfway between two knots: the mean of their values.
    mid = (times[3] + times[4]) / 2
    assert float(signal(mid)) == pytest.approx((values[3] + values[4]) / 2, abs=1e-14)
    assert signal.default_duration() == times[-1]


# --- validation ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: cs.Sine(0.01, 0.0), "sine frequency"),
        (lambda: cs.Sine(0.01, -0.15), "sine frequency"),
        (lambda: cs.Sine(0.01, np.inf), "sine frequency"),
        (lambda: cs.Sine(np.nan, 0.15), "sine amplitude"),
        (lambda: cs.Sine(np.inf, 0.15), "sine amplitude"),
        (lambda: cs.Chirp(0.01, 0.0, 1.0, 10.0), "chirp f0"),
        (lambda: cs.Chirp(0.01, 0.1, -1.0, 10.0), "chirp f1"),
        (lambda: cs.Chirp(0.01, 0.1, 1.0, 0.0), "chirp duration"),
        (lambda: cs.Chirp(np.nan, 0.1, 1.0, 10.0), "chirp amplitude"),
        (lambda: cs.Step(np.inf, 1.0, 10.0), "step amplitude"),
        (lambda: cs.Step(0.01, np.nan, 10.0), "step time"),
        (lambda: cs.Step(0.01, 1.0, -10.0), "step duration"),
        (lambda: cs.Tabulated([0.0, 1.0, 1.0, 2.0], [0, 1, 2, 3]), "times must be strictly"),
        (lambda: cs.Tabulated([0.0, 2.0, 1.0], [0, 1, 2]), "times must be strictly"),
        (lambda: cs.Tabulated([0.0, 1.0, 2.0], [0, 1]), "times and values"),
        (lambda: cs.Tabulated([[0.0, 1.0]], [[0.0, 1.0]]), "times and values"),
        (lambda: cs.Tabulated([0.0], [1.0]), "times and values"),
        (lambda: cs.Tabulated([0.0, np.nan], [0.0, 1.0]), "tabulated times"),
        (lambda: cs.Tabulated([0.0, 1.0], [0.0, np.inf]), "tabulated values"),
    ],
)
def test_bad_signal_parameters_are_refused_by_name(make, message):
    with pytest.raises(cs.ParameterError, match=message):
        make()


def test_tabulated_shape_error_names_the_shapes():
    with pytest.raises(cs.ParameterError, match=r"\(3,\) and \(2,\)"):
        cs.Tabulated([0.0, 1.0, 2.0], [0.0, 1.0])


# --- non-dimensional images ----------------------------------------------------------------


def test_sine_to_star_scales_amplitude_and_frequency():
    a, f = 2e-5, 12.5  # metres, hertz
    star = cs.Sine(a, f).to_star(SCALES)
    assert float(star.amplitude) == pytest.approx(a / U_S, rel=1e-14)
    assert float(star.frequency) == pytest.approx(f * T_S, rel=1e-14)
    t_star = rng(5).uniform(0, 5 / float(star.frequency), 300)
    np.testing.assert_allclose(
        call(star, t_star),
        call(cs.Sine(a, f), t_star * T_S) / U_S,
        rtol=0,
        atol=1e-12 * a / U_S,
    )


@pytest.mark.parametrize(
    "signal",
    [
        cs.Sine(-3e-5, 7.0),
        cs.Chirp(2e-5, 0.5, 20.0, 2.0),
        cs.Step(1e-5, 0.3137, 1.0),
        cs.Tabulated(np.array([0.0, 0.2, 0.5, 0.9]), np.array([0.0, 1e-5, -2e-5, 5e-6])),
    ],
    ids=["sine", "chirp", "step", "tabulated"],
)
def test_non_dimensional_signal_is_the_scaled_dimensional_one(signal):
    star = signal.to_star(SCALES)
    duration = signal.default_duration()
    assert star.default_duration() == pytest.approx(duration / T_S, rel=1e-14)
    t_star = rng(6).uniform(-0.1, 1.1, 400) * duration / T_S
    expected = call(signal, t_star * T_S) / U_S
    size = np.max(np.abs(expected))
    assert size > 0
    np.testing.assert_allclose(call(star, t_star), expected, rtol=0, atol=1e-11 * size)
    # from_star undoes to_star.
    back = star.from_star(SCALES)
    t = t_star * T_S
    np.testing.assert_allclose(call(back, t), call(signal, t), rtol=0, atol=1e-11 * size * U_S)


# --- valve law, eq. (2) --------------------------------------------------------------------


def valve_cases():
    r = rng(7)
    thetas = [("experiment", EXPERIMENT)] + [
        (
            f"star{i}",
            cs.ThetaStar(
                10 ** r.uniform(-4, 1), r.uniform(0.05, 1.0), 10 ** r.uniform(-3, 0)
            ).as_theta(),
        )
        for i in range(3)
    ]
    return thetas


@pytest.mark.parametrize("name, theta", valve_cases(), ids=[c[0] for c in valve_cases()])
def test_valve_flows_follow_eq_2_with_their_signs(name, theta):
    r = rng(8)
    n = 400
    P, C = float(theta.P), float(theta.C)
    u_scale = float(cs.scales(theta).input)
    p_cap = P * r.uniform(1e-9, 1 - 1e-9, n)
    p_rod = P * r.uniform(1e-9, 1 - 1e-9, n)
    u_pos = u_scale * 10 ** r.uniform(-6, 0, n)

    def flows(u):
        q_cap, q_rod = models.valve_flows(p_cap, p_rod, u, theta)
        return np.asarray(q_cap), np.asarray(q_rod)

    # u > 0: the supply feeds the cap side, the rod side drains to the tank.
    q_cap, q_rod = flows(u_pos)
    np.testing.assert_allclose(q_cap, C * np.sqrt(P - p_cap) * u_pos, rtol=1e-13)
    np.testing.assert_allclose(q_rod, C * np.sqrt(p_rod) * u_pos, rtol=1e-13)
    assert np.all(q_cap > 0)
    assert np.all(q_rod > 0)

    # u < 0: the other way round.
    u_neg = -u_pos
    q_cap, q_rod = flows(u_neg)
    np.testing.assert_allclose(q_cap, C * np.sqrt(p_cap) * u_neg, rtol=1e-13)
    np.testing.assert_allclose(q_rod, C * np.sqrt(P - p_rod) * u_neg, rtol=1e-13)
    assert np.all(q_cap < 0)
    assert np.all(q_rod < 0)

    # u = 0 (either zero): no flow at all.
    for zero in (0.0, -0.0):
        q_cap, q_rod = flows(np.full(n, zero))
        np.testing.assert_array_equal(q_cap, 0.0)
        np.testing.assert_array_equal(q_rod, 0.0)


def test_valve_flow_pressure_dependence_at_one_state():
    """A hand-picked state of the non-dimensional model (C = 1): the orifice heads by eye."""
    theta = cs.ThetaStar(0.5, 0.8, 0.5).as_theta()
    # P* = 0.5, p_cap = 0.1, p_rod = 0.41: heads sqrt(0.4), sqrt(0.41) for u > 0 and
    # sqrt(0.1), sqrt(0.09) for u < 0.
    q_cap, q_rod = models.valve_flows(0.1, 0.41, 0.01, theta)
    assert float(q_cap) == pytest.approx(0.01 * np.sqrt(0.4), rel=1e-14)
    assert float(q_rod) == pytest.approx(0.01 * np.sqrt(0.41), rel=1e-14)
    q_cap, q_rod = models.valve_flows(0.1, 0.41, -0.01, theta)
    assert float(q_cap) == pytest.approx(-0.01 * np.sqrt(0.1), rel=1e-14)
    assert float(q_rod) == pytest.approx(-0.01 * np.sqrt(0.09), rel=1e-14)


# --- a step through the solver -------------------------------------------------------------


def test_simulate_with_a_step_input_rests_until_the_step():
    D, A, P = 0.5, 0.8, 0.01
    a, t0, T = 0.01, 5.0, 40.0
    sim = cs.simulate("proposed", cs.ThetaStar(D, A, P), cs.Step(a, t0, T), initial="balanced")
    assert sim.status == cs.Status.COMPLETED
    assert sim.t_e == pytest.approx(T, rel=1e-12)
    assert np.all(np.isfinite(sim.outputs))

    before = sim.t < t0
    assert before.sum() > 10
    # Balanced state (0, 0, A P/2, P/2): zero force and zero input, so nothing moves.
    np.testing.assert_allclose(sim.channel("s")[before], 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.channel("v")[before], 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.channel("f")[before], 0.0, rtol=0, atol=1e-12 * P)
    np.testing.assert_allclose(sim.channel("p_cap")[before], A * P / 2, rtol=1e-12)
    np.testing.assert_allclose(sim.channel("p_rod")[before], P / 2, rtol=1e-12)

    # After the step (u > 0 feeds the cap side) the piston moves out.
    after = sim.t > t0 + 1.0
    assert np.max(np.abs(sim.channel("v")[after])) > 1e-4
    assert sim.channel("s")[-1] > 1e-3
    assert float(sim.final_state.s) > 0
