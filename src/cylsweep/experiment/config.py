"""The file of `cylsweep synth`: a synthetic experiment from a richer truth than the model; and
`--free` of `cylsweep identify`. Both are checked without JAX (docs/performance.md)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Literal

from pydantic import ConfigDict, Field, model_validator

from cylsweep.config.blocks import ChirpInput, MultiSineInput, ThetaBlock
from cylsweep.config.loading import Block, Integer, Number, PositiveNumber, parse, read_yaml
from cylsweep.errors import ExperimentError
from cylsweep.names import THETA_FIELDS


class FrictionBlock(Block):
    """Coulomb + Stribeck friction of the synthetic truth (`cylsweep.experiment.truth`)."""

    coulomb: Number = Field(ge=0, description="Coulomb force F_c [N]")
    stribeck: Number = Field(ge=0, description="static (breakaway) force F_s [N]")
    stribeck_velocity: PositiveNumber = Field(description="Stribeck velocity v_s [m/s]")
    smoothing_velocity: PositiveNumber = Field(description="tanh smoothing velocity v_eps [m/s]")


class ChannelValues(Block):
    """One number per recorded channel."""

    u: Number = Field(ge=0)
    s: Number = Field(ge=0)
    p_cap: Number = Field(ge=0)
    p_rod: Number = Field(ge=0)
    p_supply: Number = Field(ge=0)


class SensorRanges(Block):
    """Full-scale range [low, high] of each sensor, SI units; the converter spans it."""

    u: tuple[Number, Number]
    s: tuple[Number, Number]
    p_cap: tuple[Number, Number]
    p_rod: tuple[Number, Number]
    p_supply: tuple[Number, Number]

    @model_validator(mode="after")
    def _ordered(self) -> SensorRanges:
        for name in ("u", "s", "p_cap", "p_rod", "p_supply"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{name}: a range needs finite [low, high] with low < high")
        return self


SynthInputBlock = Annotated[ChirpInput | MultiSineInput, Field(discriminator="kind")]


class SynthExperiment(Block):
    """One synthetic experiment: its input, seed and initial state."""

    input: SynthInputBlock
    seed: Integer = Field(ge=0)
    initial_state: Literal["paper", "balanced"] | tuple[Number, Number, Number, Number] = "balanced"


class SynthBlock(Block):
    """The richer truth, the sensors and the experiments of `cylsweep synth`."""

    sample_interval: PositiveNumber = 1e-3
    bits: Integer = Field(default=16, ge=2, le=32)
    friction: FrictionBlock
    leakage: Number = Field(ge=0, description="laminar leakage coefficient C_L [m^3/(s Pa)]")
    noise: ChannelValues = Field(description="standard deviation of the sensor noise, SI")
    ranges: SensorRanges
    experiments: dict[str, SynthExperiment] = Field(min_length=1)


class SynthConfig(Block):
    """A file for `cylsweep synth`: θ of the nominal part and a `synth:` block. Other top-level
    blocks are ignored, so `info` and `validate` accept the same file."""

    model_config = ConfigDict(extra="allow", frozen=True)

    theta: ThetaBlock
    synth: SynthBlock


def load_synth_config(path: str | Path) -> SynthConfig:
    return parse(SynthConfig, read_yaml(path), path)


def parse_free(text: str | Sequence[str]) -> tuple[str, ...]:
    """'D,b,C' -> ('D', 'b', 'C'), each a field of θ, no repeats."""
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    unknown = [n for n in names if n not in THETA_FIELDS]
    if unknown or not names:
        raise ExperimentError(
            f"--free: unknown parameter {', '.join(unknown) or '(none given)'}; choose from "
            f"{', '.join(THETA_FIELDS)}"
        )
    if len(set(names)) != len(names):
        raise ExperimentError(f"--free: a parameter is named twice in {','.join(names)}")
    return tuple(names)
