"""`validate`: both models against data, FIT through the maps' own function, existence interval."""

from __future__ import annotations

import numpy as np
import pytest

import cylsweep.solve.fit
from cylsweep.errors import ExperimentError
from cylsweep.experiment.data import Measurement
from cylsweep.experiment.validate import measured_outputs, validate
from cylsweep.experiment.velocity import differentiate
from cylsweep.model.equations import CHANNELS
from cylsweep.solve.fit import fit_from_integrals, fit_ratio
from experiment_helpers import experiment, synth_config

CONFIG = synth_config(duration=1.0)
THETA = CONFIG.theta.to_theta()


@pytest.fixture(scope="module")
def richer_data() -> Measurement:
    return experiment(CONFIG)


def test_fit_against_data_is_the_maps_fit_function(richer_data, monkeypatch):
    calls = []
    original = cylsweep.solve.fit.fit_ratio

    def spy(reference, candidate, mask=None):
        calls.append((np.asarray(reference), np.asarray(candidate), np.asarray(mask)))
        return original(reference, candidate, mask)

    monkeypatch.setattr(cylsweep.solve.fit, "fit_ratio", spy)
    result = validate(THETA, richer_data)
    assert len(calls) == 2  # one per model, nothing else computes a FIT
    for (reference, candidate, mask), (model, run) in zip(calls, result.runs.items(), strict=True):
        np.testing.assert_array_equal(reference, result.measured)  # the data are the reference
        np.testing.assert_array_equal(candidate, run.outputs)
        # The sweep's continuous-time FIT on the rectangle rule of the same samples agrees.
        dt = richer_data.dt
        w = mask[:, None]
        y, yhat = reference, candidate
        c = y[0]
        s1 = np.sum(w * (y - c), axis=0) * dt
        s2 = np.sum(w * (y - c) ** 2, axis=0) * dt
        err = np.sum(w * (yhat - y) ** 2, axis=0) * dt
        maps, _ = fit_from_integrals(s1, s2, err, c, mask.sum() * dt)
        ours = [result.fit[model][ch] for ch in CHANNELS]
        np.testing.assert_allclose(ours, np.asarray(maps), rtol=1e-10)


def test_the_model_that_made_the_data_fits_it(richer_data):
    # Noise-free data of the proposed model itself (32-bit converter): FIT near 100 for the
    # measured channels, and the friction-free truth is what the nominal model claims.
    clean = experiment(synth_config(nominal=True, noise=False, bits=32, duration=1.0))
    result = validate(THETA, clean)
    fit = result.fit["proposed"]
    assert min(fit["s"], fit["p_cap"], fit["p_rod"]) > 99.9
    # v is the filtered derivative of s: the filter's gain (0.91 at the chirp's 12 Hz) caps its
    # FIT. The cap is the FIT of the model's own velocity against its filtered displacement.
    run = result.runs["proposed"].outputs
    own = differentiate(clean.time, run[:, CHANNELS.index("s")])
    cap, _ = fit_ratio(run[:, [CHANNELS.index("v")]], own[:, None])
    assert fit["v"] == pytest.approx(float(cap[0]), abs=0.5)
    # The richer truth is further from the nominal model than noise alone would make it.
    noisy = validate(THETA, richer_data).fit["proposed"]
    assert noisy["s"] < fit["s"] - 1.0
    assert result.t_end == pytest.approx(clean.time[-1])
    assert result.mask.all()


def test_existence_interval_is_honoured(richer_data):
    # A shorter stroke: the model reaches s = L/2 before the data end, so FIT stops at T_e.
    theta = THETA.__class__.from_mapping(THETA.as_dict() | {"L": 0.012})
    assert richer_data.s.max() > 0.006
    result = validate(theta, richer_data)
    # The end of the stroke ends existence by the event or, as V -> 0, by the stall rule.
    labels = {r.status.label for r in result.runs.values()}
    assert labels <= {"left_domain_s_max", "stalled"}
    assert result.t_end < richer_data.time[-1]
    assert result.t_end == min(r.t_e for r in result.runs.values())
    assert result.mask.sum() == np.sum(richer_data.time <= result.t_end)
    summary = result.summary()
    assert summary["samples_in_fit"] == result.mask.sum()
    # FIT over the window only: it equals the FIT of the data cut at T_e.
    cut = int(result.mask.sum())

    fit, _ = fit_ratio(result.measured[:cut], result.runs["proposed"].outputs[:cut])
    np.testing.assert_allclose(
        [result.fit["proposed"][c] for c in CHANNELS], np.asarray(fit), rtol=1e-12
    )


def test_measured_force_and_velocity_channels(richer_data):
    out = measured_outputs(richer_data, THETA)
    f = float(THETA.A_cap) * richer_data.p_cap - float(THETA.A_rod) * richer_data.p_rod
    np.testing.assert_allclose(out[:, CHANNELS.index("f")], f)
    np.testing.assert_array_equal(out[:, CHANNELS.index("s")], richer_data.s)


def test_initial_state_outside_the_domain_is_refused(richer_data):
    theta = THETA.__class__.from_mapping(THETA.as_dict() | {"P": 3.0e6})  # p_rod(0) > P
    with pytest.raises(ExperimentError, match="initial state"):
        validate(theta, richer_data)
