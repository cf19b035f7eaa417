"""Realistic synthetic experiments from a richer truth than the fitted model.

The truth is `truth.TruthForm` (the proposed model with Coulomb/Stribeck friction and laminar
leakage), driven by a chirp or a multi-sine and solved at the sample times. Each recorded
channel then gets Gaussian sensor noise and the quantisation of a 16-bit converter spanning
the sensor's stated range: 2^16 codes, code k reading low + k (high - low) / 65535, so both
ends of the range are codes and the step is range / (2^bits - 1). The spool input is recorded
the same way, and the supply pressure is the constant P of θ seen through its own sensor.

Everything is seeded by the experiment's `seed`; the same config gives the same file.
"""

from __future__ import annotations

import numpy as np

from cylsweep.errors import ExperimentError, ParameterError
from cylsweep.experiment.config import SynthConfig
from cylsweep.experiment.data import Measurement
from cylsweep.experiment.drive import simulate_on_times
from cylsweep.experiment.truth import Friction, truth_form
from cylsweep.model.equations import CHANNELS
from cylsweep.solve.single import initial_state
from cylsweep.solve.status import Status

RECORDED = ("u", "s", "p_cap", "p_rod", "p_supply")


def quantisation_step(low: float, high: float, bits: int = 16) -> float:
    """(high - low) / (2^bits - 1): the distance between neighbouring codes."""
    return (high - low) / (2**bits - 1)


def quantise(x: np.ndarray, low: float, high: float, bits: int = 16) -> np.ndarray:
    """The reading of an ideal `bits`-bit converter over [low, high]: nearest code, clipped."""
    step = quantisation_step(low, high, bits)
    codes = np.clip(np.round((np.asarray(x) - low) / step), 0, 2**bits - 1)
    return low + codes * step


def sample_times(duration: float, interval: float) -> np.ndarray:
    n = round(duration / interval) + 1
    return np.arange(n) * interval


def generate(config: SynthConfig, experiment: str) -> Measurement:
    """The measurement of one experiment of `config` (name from `config.synth.experiments`)."""
    synth = config.synth
    if experiment not in synth.experiments:
        raise ExperimentError(
            f"no experiment {experiment!r} in synth.experiments; choose one of "
            f"{', '.join(synth.experiments)}"
        )
    spec = synth.experiments[experiment]
    theta = config.theta.to_theta()
    signal = spec.input.to_signal()
    t = sample_times(signal.default_duration(), synth.sample_interval)
    try:
        x0 = initial_state(spec.initial_state, theta)
    except ParameterError as exc:
        raise ExperimentError(f"synth.experiments.{experiment}.initial_state: {exc}") from None
    f = synth.friction
    form = truth_form(
        Friction(f.coulomb, f.stribeck, f.stribeck_velocity, f.smoothing_velocity), synth.leakage
    )
    raw = simulate_on_times(form, theta, signal, x0, t)
    status = Status(int(raw.status))
    if status != Status.COMPLETED:
        raise ExperimentError(
            f"the synthetic truth of {experiment!r} ended at t = {float(raw.t_e):.4g} s "
            f"({status.label}); lower the input amplitude or shorten the experiment"
        )
    truth = {
        "u": np.asarray(signal(t)),
        "s": np.asarray(raw.outputs[CHANNELS.index("s")]),
        "p_cap": np.asarray(raw.outputs[CHANNELS.index("p_cap")]),
        "p_rod": np.asarray(raw.outputs[CHANNELS.index("p_rod")]),
        "p_supply": np.full(len(t), float(theta.P)),
    }
    rng = np.random.default_rng(spec.seed)
    recorded = {}
    for name in RECORDED:
        low, high = getattr(synth.ranges, name)
        if truth[name].min() < low or truth[name].max() > high:
            raise ExperimentError(
                f"synth.ranges.{name}: the true {name} spans [{truth[name].min():.4g}, "
                f"{truth[name].max():.4g}], outside the sensor range [{low:g}, {high:g}]"
            )
        noisy = truth[name] + getattr(synth.noise, name) * rng.standard_normal(len(t))
        recorded[name] = quantise(noisy, low, high, synth.bits)
    return Measurement(time=t, **recorded, source=experiment)
