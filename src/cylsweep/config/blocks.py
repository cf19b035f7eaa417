"""Blocks shared by the configuration files: dimensional θ and the test inputs.

Reading and checking a block imports no JAX: the model's objects (`Theta`, the signals), which
are JAX arrays, are imported by the methods that build them (`to_theta`, `to_signal`), so that
an error in a file answers at once (docs/performance.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal, get_args

from pydantic import Field, model_validator

from cylsweep.config.loading import UNION_TAGS, Block, Number, PositiveNumber

if TYPE_CHECKING:
    from cylsweep.model.inputs import Signal
    from cylsweep.model.params import Theta


class ThetaBlock(Block):
    """Dimensional parameters, SI units (physics.md §1)."""

    M: PositiveNumber = Field(description="moving mass [kg]")
    D: PositiveNumber = Field(description="viscous damping [N s/m]")
    L: PositiveNumber = Field(description="stroke [m]")
    A_cap: PositiveNumber = Field(description="cap-side piston area [m^2]")
    A_rod: PositiveNumber = Field(description="rod-side piston area [m^2]")
    b: PositiveNumber = Field(description="bulk modulus [Pa]")
    C: PositiveNumber = Field(description="valve flow gain [m^(5/2)/kg^(1/2)]")
    P: PositiveNumber = Field(description="supply pressure [Pa]")

    @model_validator(mode="after")
    def _rod_not_larger(self) -> ThetaBlock:
        if self.A_rod > self.A_cap:
            raise ValueError("A_rod must not exceed A_cap (the cap side is the larger side)")
        return self

    def to_theta(self) -> Theta:
        from cylsweep.model.params import Theta

        return Theta.from_mapping(self.model_dump())


class SineInput(Block):
    kind: Literal["sine"]
    amplitude: Number = Field(description="spool amplitude (m, or U_s when non-dimensional)")
    frequency: PositiveNumber = Field(description="frequency (Hz, or 1/T_s when non-dimensional)")

    def to_signal(self) -> Signal:
        from cylsweep.model.inputs import Sine

        return Sine(self.amplitude, self.frequency)


class ChirpInput(Block):
    kind: Literal["chirp"]
    amplitude: Number
    f0: PositiveNumber
    f1: PositiveNumber
    duration: PositiveNumber

    def to_signal(self) -> Signal:
        from cylsweep.model.inputs import Chirp

        return Chirp(self.amplitude, self.f0, self.f1, self.duration)


class StepInput(Block):
    kind: Literal["step"]
    amplitude: Number
    time: Number = 0.0
    duration: PositiveNumber

    def to_signal(self) -> Signal:
        from cylsweep.model.inputs import Step

        return Step(self.amplitude, self.time, self.duration)


class TabulatedInput(Block):
    kind: Literal["tabulated"]
    times: list[Number] = Field(min_length=2)
    values: list[Number] = Field(min_length=2)

    @model_validator(mode="after")
    def _same_length(self) -> TabulatedInput:
        if len(self.times) != len(self.values):
            raise ValueError("times and values must have the same length")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError("times must be strictly increasing")
        return self

    def to_signal(self) -> Signal:
        from cylsweep.model.inputs import Tabulated

        return Tabulated(self.times, self.values)


InputBlock = Annotated[
    SineInput | ChirpInput | StepInput | TabulatedInput, Field(discriminator="kind")
]


def kind_of(block: type[Block]) -> str:
    """The `kind` tag of an input block."""
    (kind,) = get_args(block.model_fields["kind"].annotation)
    return kind


#: Every input kind a file may name.
INPUT_KINDS = tuple(kind_of(b) for b in (SineInput, ChirpInput, StepInput, TabulatedInput))


class MultiSineInput(Block):
    """Equal-amplitude sines with Schroeder phases, dimensional (m, Hz, s)."""

    kind: Literal["multisine"]
    amplitude: Number = Field(description="amplitude of each component [m]")
    frequencies: list[PositiveNumber] = Field(min_length=1, description="component frequencies")
    duration: PositiveNumber

    def to_signal(self) -> Signal:
        from cylsweep.model.inputs import MultiSine, schroeder_phases

        n = len(self.frequencies)
        return MultiSine([self.amplitude] * n, self.frequencies, schroeder_phases(n), self.duration)


UNION_TAGS.update((*INPUT_KINDS, kind_of(MultiSineInput)))
