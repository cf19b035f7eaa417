"""YAML configuration files: the schema, loading, and one-line error messages.

Every block forbids unknown keys. A validation problem becomes a `ConfigError` whose message
names the key path, for example `theta.A_rod: A_rod must not exceed A_cap`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, ValidationError, model_validator

from cylsweep.inputs import Chirp, Signal, Sine, Step, Tabulated
from cylsweep.params import ParameterError, Theta


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message is one line."""


class _Block(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ThetaBlock(_Block):
    """Dimensional parameters, SI units (physics.md §1)."""

    M: PositiveFloat = Field(description="moving mass [kg]")
    D: PositiveFloat = Field(description="viscous damping [N s/m]")
    L: PositiveFloat = Field(description="stroke [m]")
    A_cap: PositiveFloat = Field(description="cap-side piston area [m^2]")
    A_rod: PositiveFloat = Field(description="rod-side piston area [m^2]")
    b: PositiveFloat = Field(description="bulk modulus [Pa]")
    C: PositiveFloat = Field(description="valve flow gain [m^(5/2)/kg^(1/2)]")
    P: PositiveFloat = Field(description="supply pressure [Pa]")

    @model_validator(mode="after")
    def _rod_not_larger(self) -> ThetaBlock:
        if self.A_rod > self.A_cap:
            raise ValueError("A_rod must not exceed A_cap (the cap side is the larger side)")
        return self

    def to_theta(self) -> Theta:
        return Theta.from_mapping(self.model_dump())


class SineInput(_Block):
    kind: Literal["sine"]
    amplitude: float = Field(description="spool amplitude (m, or U_s when non-dimensional)")
    frequency: PositiveFloat = Field(description="frequency (Hz, or 1/T_s when non-dimensional)")

    def to_signal(self) -> Signal:
        return Sine(self.amplitude, self.frequency)


class ChirpInput(_Block):
    kind: Literal["chirp"]
    amplitude: float
    f0: PositiveFloat
    f1: PositiveFloat
    duration: PositiveFloat

    def to_signal(self) -> Signal:
        return Chirp(self.amplitude, self.f0, self.f1, self.duration)


class StepInput(_Block):
    kind: Literal["step"]
    amplitude: float
    time: float = 0.0
    duration: PositiveFloat

    def to_signal(self) -> Signal:
        return Step(self.amplitude, self.time, self.duration)


class TabulatedInput(_Block):
    kind: Literal["tabulated"]
    times: list[float] = Field(min_length=2)
    values: list[float] = Field(min_length=2)

    @model_validator(mode="after")
    def _same_length(self) -> TabulatedInput:
        if len(self.times) != len(self.values):
            raise ValueError("times and values must have the same length")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError("times must be strictly increasing")
        return self

    def to_signal(self) -> Signal:
        return Tabulated(self.times, self.values)


InputBlock = Annotated[
    SineInput | ChirpInput | StepInput | TabulatedInput, Field(discriminator="kind")
]


class InfoConfig(_Block):
    """A file for `cylsweep info`: dimensional θ and, optionally, a dimensional test input.

    Other top-level blocks (those of a sweep job or an experiment) are allowed and ignored here,
    so one file can serve several commands.
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    theta: ThetaBlock
    input: InputBlock | None = None


def _location(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc if not str(p).startswith("function-")]
    return ".".join(parts) if parts else "(top level)"


def format_validation_error(error: ValidationError) -> str:
    """The first problem of a pydantic error as `key.path: message`, on one line.

    Unknown keys come first: a misspelt key also shows up as a missing one, and the spelling is
    what the user has to fix.
    """
    errors = sorted(error.errors(), key=lambda e: e["type"] != "extra_forbidden")
    first = errors[0]
    loc = tuple(p for p in first["loc"] if p not in ("sine", "chirp", "step", "tabulated"))
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        message = "unknown key (check the spelling; see the README for the allowed keys)"
    elif first["type"] == "missing":
        message = "required key is missing"
    more = len(error.errors()) - 1
    suffix = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
    return f"{_location(loc)}: {message}{suffix}".replace("\n", " ")


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML mapping, turning every failure into a one-line `ConfigError`."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}: malformed YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top level")
    return data


def parse(model: type[BaseModel], data: dict[str, Any], source: str | Path) -> Any:
    """Validate `data` against `model`, as a `ConfigError` naming the key path on failure."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{source}: {format_validation_error(exc)}") from None
    except ParameterError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_info_config(path: str | Path) -> InfoConfig:
    return parse(InfoConfig, read_yaml(path), path)
