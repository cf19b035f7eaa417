"""Scales and conversions of params.py against hand-written formulas of physics.md §2."""

import math

import numpy as np
import pytest

import cylsweep as cs
from cylsweep.errors import ParameterError
from cylsweep.model.params import EXPERIMENT_THETA, Theta, ThetaStar, from_star


def test_scales_match_physics_formulas():
    th = EXPERIMENT_THETA
    M, D, L, Ac, Ar, b, C, P = (
        float(getattr(th, k)) for k in ("M", "D", "L", "A_cap", "A_rod", "b", "C", "P")
    )
    T_s = math.sqrt(M * L / (b * Ac))
    sc = cs.scales(th)
    star = cs.to_star(th)
    assert float(sc.time) == pytest.approx(T_s, rel=1e-14)
    assert float(sc.input) == pytest.approx(Ac * L / (C * math.sqrt(b) * T_s), rel=1e-14)
    assert float(sc.velocity) == pytest.approx(L / T_s, rel=1e-14)
    assert float(star.D) == pytest.approx(D * math.sqrt(L / (M * b * Ac)), rel=1e-14)
    assert float(star.D) == pytest.approx(D * T_s / M, rel=1e-14)
    assert float(star.A) == pytest.approx(Ar / Ac, rel=1e-14)
    assert float(star.P) == pytest.approx(P / b, rel=1e-14)


def test_special_representation_has_unit_scales():
    sc = cs.scales(ThetaStar(0.3, 0.7, 0.01).as_theta())
    for value in (
        sc.time,
        sc.length,
        sc.velocity,
        sc.pressure,
        sc.force,
        sc.volume,
        sc.flow,
        sc.input,
    ):
        assert float(value) == pytest.approx(1.0, rel=1e-15)


def test_from_star_inverts_to_star():
    star = ThetaStar(0.0123, 0.42, 0.37)
    th = from_star(star, M=3.0, L=0.2, A_cap=1e-3, b=1e9, C=2e-4)
    back = cs.to_star(th)
    np.testing.assert_allclose([back.D, back.A, back.P], [star.D, star.A, star.P], rtol=1e-14)


def test_state_time_input_and_output_conversions_round_trip():
    sc = cs.scales(EXPERIMENT_THETA)
    state = (0.01, 0.2, 3e6, 2e6)
    back = sc.state_from_star(sc.state_to_star(state))
    np.testing.assert_allclose(back, state, rtol=1e-15)
    assert float(sc.time_from_star(sc.time_to_star(0.7))) == pytest.approx(0.7, rel=1e-15)
    assert float(sc.input_from_star(sc.input_to_star(1e-4))) == pytest.approx(1e-4, rel=1e-15)
    f = 12.5
    assert float(sc.frequency_from_star(sc.frequency_to_star(f))) == pytest.approx(f, rel=1e-15)
    out = np.array([[0.01, 0.2, 3e6, 2e6, 5e2]])
    np.testing.assert_allclose(sc.outputs_from_star(sc.outputs_to_star(out)), out, rtol=1e-15)
    # The force scale is b A_cap: f* = p_cap* - A* p_rod*.
    star = cs.to_star(EXPERIMENT_THETA)
    f_dim = 7e-4 * 3e6 - 5.4e-4 * 2e6
    f_star = 3e6 / 5.3e8 - float(star.A) * 2e6 / 5.3e8
    assert sc.outputs_to_star(np.array([0, 0, 0, 0, f_dim]))[4] == pytest.approx(f_star, rel=1e-13)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"M": -1.0}, "M must be positive"),
        ({"D": 0.0}, "D must be positive"),
        ({"b": float("nan")}, "b must be finite"),
        ({"A_rod": 8e-4}, "A_rod must not exceed A_cap"),
        ({"P": -7e6}, "P must be positive"),
    ],
)
def test_bad_dimensional_parameters_are_refused(change, message):
    values = EXPERIMENT_THETA.as_dict() | change
    with pytest.raises(ParameterError, match=message):
        Theta(**values)


@pytest.mark.parametrize(
    "values, message",
    [
        ((0.1, 1.5, 0.01), r"A\* must lie in \(0, 1\]"),
        ((0.1, 0.0, 0.01), r"A\* must lie in \(0, 1\]"),
        ((-0.1, 0.5, 0.01), r"D\* must be positive"),
        ((0.1, 0.5, 0.0), r"P\* must be positive"),
    ],
)
def test_bad_nondimensional_parameters_are_refused(values, message):
    with pytest.raises(ParameterError, match=message):
        ThetaStar(*values)


def test_theta_from_mapping_names_missing_and_unknown_keys():
    values = EXPERIMENT_THETA.as_dict()
    del values["C"]
    with pytest.raises(ParameterError, match="missing C"):
        Theta.from_mapping(values)
    with pytest.raises(ParameterError, match="unknown keys Q"):
        Theta.from_mapping(EXPERIMENT_THETA.as_dict() | {"Q": 1.0})
