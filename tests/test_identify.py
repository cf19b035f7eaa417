"""`identify`: recovery of known parameters when the truth is the model plus sensor noise."""

from __future__ import annotations

import numpy as np
import pytest

from cylsweep.errors import ExperimentError
from cylsweep.experiment.identify import identify, parse_free, with_values
from experiment_helpers import experiment, synth_config

#: Stated tolerance of the recovery at the shipped noise levels (5 µm, 10 kPa, 16 bits).
TOLERANCE = 0.02
TRUTH_CONFIG = synth_config(nominal=True)


@pytest.fixture(scope="module")
def recovery():
    truth = TRUTH_CONFIG.theta.to_theta()
    data = experiment(TRUTH_CONFIG)  # 2 s chirp, 2001 samples, model + noise
    start = with_values(truth, ("D", "b", "C"), [truth.D * 1.15, truth.b * 0.85, truth.C * 1.1])
    return truth, identify(start, data, ("D", "b", "C"))


def test_identification_recovers_d_b_c(recovery):
    truth, result = recovery
    assert result.converged
    for name in ("D", "b", "C"):
        true = float(getattr(truth, name))
        assert abs(result.estimate[name] - true) <= TOLERANCE * true, name


def test_standard_errors_cover_the_truth(recovery):
    truth, result = recovery
    for name in ("D", "b", "C"):
        true = float(getattr(truth, name))
        se = result.standard_error[name]
        assert 0 < se < 0.01 * true, name  # informative, not vacuous
        assert abs(result.estimate[name] - true) < 3 * se, name


def test_residuals_are_the_sensor_noise(recovery):
    _, result = recovery
    # At the optimum the normalised residual of each channel is its noise over its spread,
    # so the cost fell by orders of magnitude and no channel is left with model error.
    assert result.cost_final < 1e-2 * result.cost_initial
    cfg = TRUTH_CONFIG.synth.noise
    data = experiment(TRUTH_CONFIG)
    for ch in ("s", "p_cap", "p_rod"):
        expected = getattr(cfg, ch) / np.std(getattr(data, ch))
        assert result.residual_std[ch] == pytest.approx(expected, rel=0.25), ch
    corr = np.asarray(result.correlation)
    np.testing.assert_allclose(np.diag(corr), 1.0)
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)


def test_free_parameter_names_are_checked():
    assert parse_free("D, b,C") == ("D", "b", "C")
    with pytest.raises(ExperimentError, match="unknown parameter X"):
        parse_free("D,X")
    with pytest.raises(ExperimentError, match="named twice"):
        parse_free("D,D")
