"""Synthetic experiments for the tests, built from the shipped configs/synth.yaml."""

from __future__ import annotations

from pathlib import Path

from cylsweep.config.loading import parse, read_yaml
from cylsweep.experiment.config import SynthConfig
from cylsweep.experiment.data import Measurement
from cylsweep.experiment.synth import generate

SYNTH_YAML = Path(__file__).resolve().parent.parent / "configs" / "synth.yaml"


def synth_config(
    *, nominal: bool = False, noise: bool = True, bits: int = 16, duration: float | None = None
) -> SynthConfig:
    """configs/synth.yaml, optionally without friction and leakage (`nominal`: the truth is the
    proposed model), without any noise, with other converter bits or a shorter experiment."""
    data = read_yaml(SYNTH_YAML)
    synth = data["synth"]
    if nominal:
        synth["friction"].update(coulomb=0.0, stribeck=0.0)
        synth["leakage"] = 0.0
        synth["noise"]["u"] = 0.0  # noise on the outputs only: the classic least-squares setting
    if not noise:
        synth["noise"] = dict.fromkeys(synth["noise"], 0.0)
    synth["bits"] = bits
    if duration is not None:
        for spec in synth["experiments"].values():
            spec["input"]["duration"] = duration
    return parse(SynthConfig, data, "test config")


def experiment(config: SynthConfig, name: str = "identification") -> Measurement:
    return generate(config, name)
