"""The FIT ratio (physics.md §4) against values computed by hand.

`fit_ratio` is the sampled form, `fit_from_integrals` the continuous one. For the continuous
form the integrals are worked out on paper for piecewise-constant and linear signals.
Nothing here compares with values produced by the code under test.
"""

import math
import warnings

import jax
import numpy as np
import pytest

from cylsweep.solve.fit import FitReason, fit_from_integrals, fit_ratio

jax.config.update("jax_enable_x64", True)


def col(*values):
    """One channel: shape (samples, 1)."""
    return np.asarray(values, dtype=float)[:, None]


def sampled(reference, candidate, mask=None):
    fit, reason = fit_ratio(reference, candidate, mask)
    return np.asarray(fit), np.asarray(reason)


def continuous(s1, s2, err, offset, duration):
    fit, reason = fit_from_integrals(
        np.atleast_1d(np.asarray(s1, dtype=float)),
        np.atleast_1d(np.asarray(s2, dtype=float)),
        np.atleast_1d(np.asarray(err, dtype=float)),
        np.atleast_1d(np.asarray(offset, dtype=float)),
        np.asarray(duration, dtype=float),
    )
    return np.asarray(fit), np.asarray(reason)


# --- sampled ---------------------------------------------------------------------------------


def test_perfect_match_is_100():
    y = col(0.3, -1.2, 2.5, 0.0, 7.0)
    fit, reason = sampled(y, y.copy())
    assert fit[0] == pytest.approx(100.0, abs=1e-12)
    assert reason[0] == FitReason.OK


def test_hand_computed_example():
    # reference mean 1.5, ||y - mean||^2 = 2.25 + 0.25 + 0.25 + 2.25 = 5, ||ŷ - y||^2 = 1
    fit, reason = sampled(col(0, 1, 2, 3), col(0, 1, 2, 4))
    assert fit[0] == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(5.0)), rel=1e-13)
    assert reason[0] == FitReason.OK


def test_integer_samples_give_the_same_fit():
    fit, _ = sampled(np.array([[0], [1], [2], [3]]), np.array([[0], [1], [2], [4]]))
    assert fit[0] == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(5.0)), rel=1e-13)


def test_the_mean_of_the_reference_is_removed_but_not_that_of_the_error():
    # Adding a constant to both signals changes nothing; a constant bias of the candidate is
    # an error: reference [1, 3] (mean 2, spread^2 = 2), candidate reference + 1 -> err^2 = 2.
    base, _ = sampled(col(0, 1, 2, 3), col(0, 1, 2, 4))
    shifted, _ = sampled(col(10, 11, 12, 13), col(10, 11, 12, 14))
    assert shifted[0] == pytest.approx(base[0], rel=1e-12)
    biased, _ = sampled(col(1, 3), col(2, 4))
    assert biased[0] == pytest.approx(0.0, abs=1e-12)


def test_negative_fit_for_the_negated_zero_mean_reference():
    y = col(1, -1, 1, -1, 2, -2)  # mean 0: ||-y - y|| = 2 ||y - 0||
    fit, reason = sampled(y, -y)
    assert fit[0] == pytest.approx(-100.0, abs=1e-12)
    assert reason[0] == FitReason.OK


def test_candidate_equal_to_the_reference_mean_gives_zero():
    fit, _ = sampled(col(0, 1, 2, 3), col(1.5, 1.5, 1.5, 1.5))
    assert fit[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("level", [0.0, 3.0, -250.0])
def test_constant_reference_is_undefined(level):
    fit, reason = sampled(col(level, level, level, level), col(0, 1, 2, 3))
    assert np.isnan(fit[0])
    assert reason[0] == FitReason.CONSTANT_REFERENCE


def test_rounding_noise_on_a_constant_counts_as_constant_but_a_real_spread_does_not():
    noise = 1000.0 + 1e-13 * np.array([0.0, 1.0, 0.0, 1.0])  # spread / magnitude ~ 1e-16
    fit, reason = sampled(noise[:, None], noise[:, None] + 1.0)
    assert np.isnan(fit[0]) and reason[0] == FitReason.CONSTANT_REFERENCE
    # a spread of 1e-6 of the magnitude is real: FIT = 100 (1 - 0.5e-6 / 0.5e-6 ...) by hand
    y = 1000.0 + 1e-3 * np.array([0.0, 1.0, 0.0, 1.0])  # mean 1000.0005, spread^2 = 1e-6
    fit, reason = sampled(y[:, None], (y + 1e-3)[:, None])  # err^2 = 4e-6
    assert reason[0] == FitReason.OK
    assert fit[0] == pytest.approx(100.0 * (1.0 - 2.0), rel=1e-6)


@pytest.mark.parametrize("n", [0, 1])
def test_fewer_than_two_samples_is_an_empty_window(n):
    y = np.arange(n, dtype=float)[:, None]
    fit, reason = sampled(y, y)
    assert np.isnan(fit[0])
    assert reason[0] == FitReason.EMPTY_WINDOW


def test_a_mask_with_one_sample_is_an_empty_window():
    fit, reason = sampled(col(0, 1, 2, 3), col(0, 1, 2, 4), np.array([False, True, False, False]))
    assert np.isnan(fit[0]) and reason[0] == FitReason.EMPTY_WINDOW
    fit, reason = sampled(col(0, 1, 2, 3), col(0, 1, 2, 4), np.zeros(4, dtype=bool))
    assert np.isnan(fit[0]) and reason[0] == FitReason.EMPTY_WINDOW


def test_mask_restricts_the_window_to_zero_to_t_e():
    expected = 100.0 * (1.0 - 1.0 / math.sqrt(5.0))
    reference = col(0, 1, 2, 3, 1e6, -42.0, np.nan)
    mask = np.array([True, True, True, True, False, False, False])
    for after in ([-1e9, np.inf, np.nan], [3.0, 3.0, 3.0], [np.nan, np.nan, np.nan]):
        candidate = col(0, 1, 2, 4, *after)
        fit, reason = sampled(reference, candidate, mask)
        assert fit[0] == pytest.approx(expected, rel=1e-13), after
        assert reason[0] == FitReason.OK


def test_default_mask_drops_the_samples_where_a_signal_is_not_finite():
    expected = 100.0 * (1.0 - 1.0 / math.sqrt(5.0))
    # two channels; after t_e the candidate is NaN (it left its domain) in every channel
    reference = np.array([[0, 5], [1, 6], [2, 5], [3, 6], [9, 9], [8, 8]], dtype=float)
    candidate = np.array([[0, 5], [1, 6], [2, 5], [4, 6], [np.nan] * 2, [np.nan] * 2])
    fit, reason = sampled(reference, candidate)
    assert fit[0] == pytest.approx(expected, rel=1e-13)
    assert fit[1] == pytest.approx(100.0, abs=1e-12)
    assert list(reason) == [FitReason.OK, FitReason.OK]


def test_channels_and_batch_dimensions_are_independent():
    # batch of 2 points x 4 samples x 2 channels, each cell a case computed above
    ref = np.zeros((2, 4, 2))
    cand = np.zeros((2, 4, 2))
    ref[0, :, 0], cand[0, :, 0] = [0, 1, 2, 3], [0, 1, 2, 4]  # 100 (1 - 1/sqrt 5)
    ref[0, :, 1], cand[0, :, 1] = [2, 2, 2, 2], [0, 1, 2, 3]  # constant reference
    ref[1, :, 0], cand[1, :, 0] = [1, -1, 1, -1], [-1, 1, -1, 1]  # -100
    ref[1, :, 1], cand[1, :, 1] = [4, 0, 4, 0], [4, 0, 4, 0]  # 100
    fit, reason = sampled(ref, cand)
    assert fit.shape == reason.shape == (2, 2)
    assert fit[0, 0] == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(5.0)), rel=1e-13)
    assert np.isnan(fit[0, 1]) and reason[0, 1] == FitReason.CONSTANT_REFERENCE
    assert fit[1, 0] == pytest.approx(-100.0, abs=1e-12)
    assert fit[1, 1] == pytest.approx(100.0, abs=1e-12)
    assert reason[0, 0] == reason[1, 0] == reason[1, 1] == FitReason.OK
    # a per-point mask: point 1 keeps only its first two samples
    mask = np.array([[True] * 4, [True, True, False, False]])
    cand[1, 2:, 0] = 1e3  # outside point 1's window
    fit_m, _ = sampled(ref, cand, mask)
    assert fit_m[1, 0] == pytest.approx(-100.0, abs=1e-12)
    assert fit_m[0, 0] == pytest.approx(fit[0, 0], rel=1e-13)


def test_sampled_linear_ramp_matches_its_closed_form():
    """y = t at the midpoints of N cells of [0, T], ŷ = y + δ: by hand
    ||y - mean||^2 = (T/N)^2 N (N^2 - 1) / 12 and ||ŷ - y||^2 = N δ^2, so
    FIT = 100 (1 - δ sqrt(12) / (T sqrt(1 - 1/N^2)))."""
    T, delta = 2.0, 0.1
    for n in (3, 10, 1000):
        t = (np.arange(n) + 0.5) * T / n
        fit, reason = sampled(t[:, None], (t + delta)[:, None])
        expected = 100.0 * (1.0 - delta * math.sqrt(12.0) / (T * math.sqrt(1.0 - 1.0 / n**2)))
        assert fit[0] == pytest.approx(expected, rel=1e-12), n
        assert reason[0] == FitReason.OK


# --- continuous ------------------------------------------------------------------------------


def ramp_integrals(T, delta, c):
    """y(t) = t, ŷ = t + δ on [0, T], shift c: ∫(t - c) dt, ∫(t - c)^2 dt, ∫δ^2 dt."""
    s1 = T**2 / 2 - c * T
    s2 = ((T - c) ** 3 - (0 - c) ** 3) / 3
    return s1, s2, delta**2 * T


@pytest.mark.parametrize("c", [0.0, 5.0, -3.0])
def test_continuous_linear_ramp(c):
    """∫(y - mean)^2 = T^3/12, so FIT = 100 (1 - δ sqrt(12) / T), whatever the shift c."""
    T, delta = 2.0, 0.1
    fit, reason = continuous(*ramp_integrals(T, delta, c), c, T)
    assert fit[0] == pytest.approx(100.0 * (1.0 - delta * math.sqrt(12.0) / T), rel=1e-12)
    assert reason[0] == FitReason.OK


def test_sampled_fit_tends_to_the_continuous_fit():
    T, delta = 2.0, 0.1
    cont, _ = continuous(*ramp_integrals(T, delta, 0.0), 0.0, T)
    gaps = []
    for n in (10, 100, 1000):
        t = (np.arange(n) + 0.5) * T / n
        fit, _ = sampled(t[:, None], (t + delta)[:, None])
        gaps.append(abs(fit[0] - cont[0]))
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[2] < 1e-5


def test_continuous_piecewise_constant():
    """y = 1 on [0, 1), 3 on [1, 2]; ŷ = 1, then 2. mean 2, ∫(y - 2)^2 = 2, ∫(ŷ - y)^2 = 1:
    FIT = 100 (1 - 1/sqrt 2). With c = y(0) = 1: S1 = 0 + 2, S2 = 0 + 4."""
    fit, reason = continuous(2.0, 4.0, 1.0, 1.0, 2.0)
    assert fit[0] == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(2.0)), rel=1e-13)
    assert reason[0] == FitReason.OK
    # the same signal sampled at the cell midpoints (any even count) gives the same FIT
    y = np.repeat([1.0, 3.0], 50)
    yhat = np.repeat([1.0, 2.0], 50)
    fit_s, _ = sampled(y[:, None], yhat[:, None])
    assert fit_s[0] == pytest.approx(fit[0], rel=1e-13)


def test_continuous_perfect_match_and_negated_reference():
    # y = +1 on [0, 1), -1 on [1, 2] (mean 0), c = y(0) = 1: S1 = 0 - 2, S2 = 0 + 4.
    fit, _ = continuous(-2.0, 4.0, 0.0, 1.0, 2.0)
    assert fit[0] == pytest.approx(100.0, abs=1e-12)
    fit, reason = continuous(-2.0, 4.0, 8.0, 1.0, 2.0)  # ŷ = -y: ∫(2y)^2 = 8
    assert fit[0] == pytest.approx(-100.0, abs=1e-12)
    assert reason[0] == FitReason.OK


@pytest.mark.parametrize("level", [0.0, 3.0])
def test_continuous_constant_reference_is_undefined(level):
    # y = c = level: S1 = S2 = 0 for any ŷ
    fit, reason = continuous(0.0, 0.0, 4.0, level, 2.0)
    assert np.isnan(fit[0]) and reason[0] == FitReason.CONSTANT_REFERENCE


def test_continuous_zero_duration_is_an_empty_window():
    fit, reason = continuous(0.0, 0.0, 0.0, 1.0, 0.0)
    assert np.isnan(fit[0]) and reason[0] == FitReason.EMPTY_WINDOW


def test_continuous_channels_and_batches():
    # batch of 2 points x 3 channels: ramp, piecewise constant, constant; point 1 has T_e = 0
    T, delta = 2.0, 0.1
    ramp = ramp_integrals(T, delta, 0.0)
    s1 = np.array([[ramp[0], 2.0, 0.0], [ramp[0], 2.0, 0.0]])
    s2 = np.array([[ramp[1], 4.0, 0.0], [ramp[1], 4.0, 0.0]])
    err = np.array([[ramp[2], 1.0, 1.0], [ramp[2], 1.0, 1.0]])
    offset = np.array([[0.0, 1.0, 7.0], [0.0, 1.0, 7.0]])
    fit, reason = fit_from_integrals(s1, s2, err, offset, np.array([T, 0.0]))
    fit, reason = np.asarray(fit), np.asarray(reason)
    assert fit.shape == reason.shape == (2, 3)
    assert fit[0, 0] == pytest.approx(100.0 * (1.0 - delta * math.sqrt(12.0) / T), rel=1e-12)
    assert fit[0, 1] == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(2.0)), rel=1e-13)
    assert list(reason[0]) == [FitReason.OK, FitReason.OK, FitReason.CONSTANT_REFERENCE]
    assert np.all(np.isnan(fit[1])) and np.all(reason[1] == FitReason.EMPTY_WINDOW)


def test_a_reference_of_no_spread_is_constant_even_where_its_magnitude_rounds_below_zero():
    """y = 0 throughout, integrated about a shift c = y(0) != 0: the spread is exactly 0 and
    ∫ y² dt, computed as s2 + 2 c s1 + c² T, rounds to -1.1e-16. It is undefined (constant
    reference), never a FIT of -inf flagged ok (seen at P* = 1e-9)."""
    c, T = 0.018924566420966925, 1227.8928095392992
    s1, s2 = np.array([[-c * T]]), np.array([[c * c * T]])
    assert (s2 + 2 * c * s1 + c * c * T)[0, 0] < 0  # the rounding this test is about
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and no RuntimeWarning on the way
        fit, reason = fit_from_integrals(s1, s2, np.array([[1e-3]]), np.array([[c]]), np.array([T]))
    assert np.isnan(fit[0, 0]) and reason[0, 0] == FitReason.CONSTANT_REFERENCE


def test_a_ratio_that_overflows_is_unresolved_not_infinite():
    T = 1.0
    s1, s2 = np.array([[0.0]]), np.array([[1e-320]])  # a spread of 1e-320, not constant at c = 0
    fit, reason = fit_from_integrals(s1, s2, np.array([[1.0]]), np.array([[0.0]]), np.array([T]))
    assert np.isnan(fit[0, 0]) and reason[0, 0] == FitReason.UNRESOLVED_INTEGRAL
