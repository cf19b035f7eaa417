"""YAML configuration files: the schema, loading, and one-line error messages.

Every block forbids unknown keys, a file may not give a key twice, and a number is a finite int
or float, never a string or a boolean. A validation problem becomes a `ConfigError` whose
message names the file and the key path, for example `job.yaml: grid.A.linspace: A* must lie
in (0, 1]`.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
import yaml
from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)

from cylsweep.errors import ConfigError, ParameterError
from cylsweep.model.inputs import Chirp, MultiSine, Signal, Sine, Step, Tabulated, schroeder_phases
from cylsweep.model.params import Theta

# A number in a file is an int or a float, never a string or a boolean (`"3"`, `true`), and
# finite: an inf or nan would pass the bounds below and make every point a solver failure.
Number = Annotated[float, Strict(), AllowInfNan(False)]
PositiveNumber = Annotated[Number, Field(gt=0)]
Integer = Annotated[int, Strict()]


class _Block(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ThetaBlock(_Block):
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
        return Theta.from_mapping(self.model_dump())


class SineInput(_Block):
    kind: Literal["sine"]
    amplitude: Number = Field(description="spool amplitude (m, or U_s when non-dimensional)")
    frequency: PositiveNumber = Field(description="frequency (Hz, or 1/T_s when non-dimensional)")

    def to_signal(self) -> Signal:
        return Sine(self.amplitude, self.frequency)


class ChirpInput(_Block):
    kind: Literal["chirp"]
    amplitude: Number
    f0: PositiveNumber
    f1: PositiveNumber
    duration: PositiveNumber

    def to_signal(self) -> Signal:
        return Chirp(self.amplitude, self.f0, self.f1, self.duration)


class StepInput(_Block):
    kind: Literal["step"]
    amplitude: Number
    time: Number = 0.0
    duration: PositiveNumber

    def to_signal(self) -> Signal:
        return Step(self.amplitude, self.time, self.duration)


class TabulatedInput(_Block):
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


# pydantic puts the branch of a union in the key path: a kind of input, or a type such as
# `literal['paper', 'balanced']` or `tuple[float, float, float, float]`.
_INPUT_KINDS = ("sine", "chirp", "step", "tabulated", "multisine")
_UNION_BRANCH = re.compile(r"\w+\[.*\]")


def _is_branch(part: Any) -> bool:
    return isinstance(part, str) and (part in _INPUT_KINDS or bool(_UNION_BRANCH.fullmatch(part)))


def _location(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc if not _is_branch(p) and not str(p).startswith("function-")]
    return ".".join(parts) if parts else "(top level)"


def _other_branch(error: dict[str, Any]) -> bool:
    """Whether the error is that of a union branch the value was not meant for: the names for
    anything but a string, the list form for a string (`initial_state: resting`)."""
    loc = error["loc"]
    if not any(isinstance(p, str) and _UNION_BRANCH.fullmatch(p) for p in loc):
        return False
    if error["type"] == "literal_error":
        return not isinstance(error["input"], str)
    return _is_branch(loc[-1]) and isinstance(error["input"], str)


_PLAIN_NUMBER = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")


def _got(value: Any) -> str:
    if isinstance(value, str) and _PLAIN_NUMBER.fullmatch(value.strip()):
        return f", got the string {value!r} (remove the quotes)"
    return f", got {value!r}"


def format_validation_error(error: ValidationError) -> str:
    """The first problem of a pydantic error as `key.path: message`, on one line.

    Unknown keys come first: a misspelt key also shows up as a missing one, and the spelling is
    what the user has to fix.
    """
    errors = sorted(
        error.errors(), key=lambda e: (e["type"] != "extra_forbidden", _other_branch(e))
    )
    first = errors[0]
    message = first["msg"].removeprefix("Value error, ").replace("a valid tuple", "a list")
    if first["type"] == "extra_forbidden":
        message = "unknown key (check the spelling; see the README for the allowed keys)"
    elif first["type"] == "missing":
        message = "required key is missing"
    elif first["type"] in ("float_type", "int_type", "finite_number") and isinstance(
        first["input"], str | bool | int | float
    ):
        message += _got(first["input"])
    more = sum(not _other_branch(e) for e in errors[1:])
    suffix = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
    return f"{_location(first['loc'])}: {message}{suffix}".replace("\n", " ")


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key: Any, line: int, first_line: int):
        super().__init__(f"duplicate key {key!r}")
        self.key, self.line, self.first_line = key, line, first_line


class _Loader(yaml.SafeLoader):
    """Safe loading that refuses a key given twice in one mapping (plain YAML keeps the last),
    and reads `1e-8` as a number, as YAML 1.2 does (PyYAML's YAML 1.1 wants `1.0e-8`)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        lines: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # `<<: *defaults` may be overridden by the keys beside it
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                first = lines.get(key)
            except TypeError:
                continue  # an unhashable key: the base constructor says so
            if first is not None:
                raise _DuplicateKey(key, line, first)
            lines[key] = line
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML mapping, turning every failure into a one-line `ConfigError`."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start} "
            f"(line {line}); save the file as UTF-8"
        ) from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except _DuplicateKey as exc:
        raise ConfigError(
            f"{path}: line {exc.line}: key {exc.key!r} is given twice in one mapping (first at "
            f"line {exc.first_line}); keep one"
        ) from None
    except yaml.reader.ReaderError as exc:
        line = text[: exc.position].count("\n") + 1
        raise ConfigError(
            f"{path}: line {line}: character U+{exc.character:04X} is not allowed ({exc.reason})"
        ) from None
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


# --- synthetic experiments (`cylsweep synth`) ------------------------------------------------


class MultiSineInput(_Block):
    """Equal-amplitude sines with Schroeder phases, dimensional (m, Hz, s)."""

    kind: Literal["multisine"]
    amplitude: Number = Field(description="amplitude of each component [m]")
    frequencies: list[PositiveNumber] = Field(min_length=1, description="component frequencies")
    duration: PositiveNumber

    def to_signal(self) -> Signal:
        n = len(self.frequencies)
        return MultiSine([self.amplitude] * n, self.frequencies, schroeder_phases(n), self.duration)


class FrictionBlock(_Block):
    """Coulomb + Stribeck friction of the synthetic truth (`cylsweep.experiment.truth`)."""

    coulomb: Number = Field(ge=0, description="Coulomb force F_c [N]")
    stribeck: Number = Field(ge=0, description="static (breakaway) force F_s [N]")
    stribeck_velocity: PositiveNumber = Field(description="Stribeck velocity v_s [m/s]")
    smoothing_velocity: PositiveNumber = Field(description="tanh smoothing velocity v_eps [m/s]")


class ChannelValues(_Block):
    """One number per recorded channel."""

    u: Number = Field(ge=0)
    s: Number = Field(ge=0)
    p_cap: Number = Field(ge=0)
    p_rod: Number = Field(ge=0)
    p_supply: Number = Field(ge=0)


class SensorRanges(_Block):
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


class SynthExperiment(_Block):
    """One synthetic experiment: its input, seed and initial state."""

    input: SynthInputBlock
    seed: Integer = Field(ge=0)
    initial_state: Literal["paper", "balanced"] | tuple[Number, Number, Number, Number] = "balanced"


class SynthBlock(_Block):
    """The richer truth, the sensors and the experiments of `cylsweep synth`."""

    sample_interval: PositiveNumber = 1e-3
    bits: Integer = Field(default=16, ge=2, le=32)
    friction: FrictionBlock
    leakage: Number = Field(ge=0, description="laminar leakage coefficient C_L [m^3/(s Pa)]")
    noise: ChannelValues = Field(description="standard deviation of the sensor noise, SI")
    ranges: SensorRanges
    experiments: dict[str, SynthExperiment] = Field(min_length=1)


class SynthConfig(_Block):
    """A file for `cylsweep synth`: θ of the nominal part and a `synth:` block. Other top-level
    blocks are ignored, so `info` and `validate` accept the same file."""

    model_config = ConfigDict(extra="allow", frozen=True)

    theta: ThetaBlock
    synth: SynthBlock


def load_synth_config(path: str | Path) -> SynthConfig:
    return parse(SynthConfig, read_yaml(path), path)


# --- sweep jobs ------------------------------------------------------------------------------


class AxisSpec(_Block):
    """One grid axis: `{linspace: [lo, hi], num: N}`, `{logspace: [lo_exp, hi_exp], num: N}`
    (base 10), or `{values: [...]}`."""

    linspace: tuple[Number, Number] | None = None
    logspace: tuple[Number, Number] | None = None
    values: list[Number] | None = None
    num: Integer | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> AxisSpec:
        given = [k for k in ("linspace", "logspace", "values") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of linspace, logspace or values")
        if self.values is not None:
            if self.num is not None:
                raise ValueError("num is not used with values; remove it")
            if len(self.values) < 1:
                raise ValueError("the axis is empty; give at least one value")
        elif self.num is None or self.num < 1:
            raise ValueError("num must be an integer >= 1")
        if self.values is None and self.num > 1:
            low, high = self.linspace or self.logspace
            if low >= high:
                raise ValueError(f"{self.kind} must increase: give [low, high] with low < high")
        return self

    # Unsorted values would be stored, and drawn, out of order; sorting them here would move
    # the indices the user counts on, so they are refused instead.
    @field_validator("values")
    @classmethod
    def _increasing(cls, values: list[float] | None) -> list[float] | None:
        for a, b in zip(values or [], (values or [])[1:], strict=False):
            if b <= a:
                raise ValueError(
                    f"values must increase, without repeats ({b:g} after {a:g}); sort them"
                )
        return values

    @property
    def kind(self) -> str:
        return next(k for k in ("linspace", "logspace", "values") if getattr(self, k) is not None)

    def points(self) -> list[float]:
        if self.values is not None:
            return [float(v) for v in self.values]
        if self.linspace is not None:
            return [float(v) for v in np.linspace(*self.linspace, self.num)]
        return [float(v) for v in np.logspace(*self.logspace, self.num)]


class _BoundedAxis(AxisSpec):
    """An axis whose values must satisfy `_valid`; the error names the offending key."""

    _message: ClassVar[str] = ""

    @classmethod
    def _valid(cls, value: float) -> bool:
        raise NotImplementedError

    @field_validator("linspace", "values")
    @classmethod
    def _check_values(cls, values: Any) -> Any:
        if values is not None and not all(cls._valid(float(v)) for v in values):
            raise ValueError(cls._message)
        return values

    @field_validator("logspace")
    @classmethod
    def _check_exponents(cls, exponents: Any) -> Any:
        if exponents is not None and not all(cls._valid(10.0 ** float(e)) for e in exponents):
            raise ValueError(f"{cls._message} (the bounds are exponents of 10)")
        return exponents


class _PositiveAxis(_BoundedAxis):
    @classmethod
    def _valid(cls, value: float) -> bool:
        return math.isfinite(value) and value > 0


class DAxis(_PositiveAxis):
    _message: ClassVar[str] = "D* must be positive"


class AAxis(_BoundedAxis):
    _message: ClassVar[str] = "A* must lie in (0, 1]"

    @classmethod
    def _valid(cls, value: float) -> bool:
        return 0 < value <= 1


class PAxis(_PositiveAxis):
    _message: ClassVar[str] = "P* must be positive"


class GridSpec(_Block):
    """The (D*, A*, P*) grid; every point is solved for every input."""

    D: DAxis
    A: AAxis
    P: PAxis

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.D.points()), len(self.A.points()), len(self.P.points()))


class _KeyedError(ValueError):
    """A problem found across blocks, with the key path it belongs to."""

    def __init__(self, loc: tuple[str, ...], message: str):
        super().__init__(message)
        self.loc = loc


class DurationSpec(_Block):
    """Test period: `{periods: N}` of a periodic input, or `{time: T}` in T_s."""

    periods: PositiveNumber | None = None
    time: PositiveNumber | None = None

    @model_validator(mode="after")
    def _one(self) -> DurationSpec:
        if (self.periods is None) == (self.time is None):
            raise ValueError("give exactly one of periods or time")
        return self


SolverName = Literal["tsit5", "dopri5", "dopri8", "kvaerno5"]


class FallbackSpec(_Block):
    """Re-solve points that exceed `after_steps` steps with `method`, an implicit solver."""

    method: SolverName = "kvaerno5"
    after_steps: Integer = Field(default=20_000, ge=1)


class SolverSpec(_Block):
    method: SolverName = "tsit5"
    rtol: PositiveNumber = 1e-8
    atol: PositiveNumber = 1e-10
    max_steps: Integer = Field(default=1_000_000, ge=1)
    stall_step: PositiveNumber = 1e-12
    # Steps per lockstep chunk: a longer solve continues from where its chunk stopped, in a
    # batch of lanes with similar remaining cost (cylsweep.engine.pools).
    chunk_steps: Integer = Field(default=500, ge=1)
    # The first chunk of a survivor's second segment spans this many of the first segment's
    # last step, so that the many survivors that end at once share short calls (cylsweep.engine.pools).
    survivor_probe: Integer = Field(default=16, ge=0)
    fallback: FallbackSpec | None = FallbackSpec()
    # How a batch of points is solved (cylsweep.engine.batching): `map`, one trajectory per hoisted
    # loop (CPU devices); `vmap`, lanes in lockstep with lane refill (accelerators); `auto`
    # picks by the kind of the devices. chunk_steps and survivor_probe are vmap's only.
    batching: Literal["auto", "map", "vmap"] = "auto"


class StoreSpec(_Block):
    trajectories: bool = True
    dtype: Literal["float32", "float64"] = "float32"
    compression: Literal["gzip", "lzf", "none"] = "gzip"


#: `cluster: local:N`, a LocalCluster of N worker processes on this machine.
LOCAL_CLUSTER_PREFIX = "local:"


def local_cluster_workers(text: str) -> int:
    """N of `local:N`; a `ValueError` with a one-line message otherwise."""
    count = text.removeprefix(LOCAL_CLUSTER_PREFIX)
    if not text.startswith(LOCAL_CLUSTER_PREFIX) or not count.isdigit():
        raise ValueError(f"expected local:N (N worker processes on this machine), got {text!r}")
    if int(count) < 1:
        raise ValueError(f"local:N needs N >= 1 worker processes, got {text!r}")
    return int(count)


class SecuritySpec(_Block):
    """TLS files for a `tls://` scheduler, passed to `distributed.Security` (docs/cluster.md)."""

    ca_file: str = Field(min_length=1)
    cert: str = Field(min_length=1)
    key: str | None = None
    require_encryption: bool = True


#: A SLURM walltime: [D-]HH:MM:SS.
WALLTIME = re.compile(r"^(\d+-)?\d{1,3}:[0-5]\d:[0-5]\d$")
#: Memory per SLURM job as dask-jobqueue reads it: 4GB, 1500MB, 2GiB.
MEMORY = re.compile(r"^\d+(\.\d+)?\s*[kKMGT]i?B$")


class SlurmSpec(_Block):
    """SLURM worker jobs through dask-jobqueue (`kind: slurm`, docs/cluster.md)."""

    jobs: Integer = Field(default=2, ge=1, description="worker jobs kept running")
    cores: Integer = Field(default=1, ge=1, description="cores per job")
    processes: Integer | None = Field(default=None, ge=1, description="default: cores")
    memory: str = "4GB"
    walltime: str = "01:00:00"
    partition: str | None = None
    account: str | None = None
    job_extra: list[str] = []
    python: str | None = None
    log_directory: str | None = None
    interface: str | None = None
    queue_timeout: PositiveNumber = 3600.0

    @field_validator("memory")
    @classmethod
    def _memory_form(cls, value: str) -> str:
        if not MEMORY.match(value):
            raise ValueError(f"memory per job like 4GB or 1500MB, got {value!r}")
        return value

    @field_validator("walltime")
    @classmethod
    def _walltime_form(cls, value: str) -> str:
        if not WALLTIME.match(value):
            raise ValueError(f"walltime as HH:MM:SS or D-HH:MM:SS, got {value!r}")
        return value

    @field_validator("job_extra")
    @classmethod
    def _directives(cls, value: list[str]) -> list[str]:
        for item in value:
            if not item.startswith("-") or "\n" in item:
                raise ValueError(f"an sbatch option like --exclusive or --qos=high, got {item!r}")
        return value

    @model_validator(mode="after")
    def _processes_fit(self) -> SlurmSpec:
        if self.processes is not None and self.processes > self.cores:
            raise ValueError(f"processes ({self.processes}) exceed cores ({self.cores}) per job")
        return self


class ExecutorSpec(_Block):
    """Where the tiles are solved: this process (`local`), a Dask cluster (`dask`) or Dask
    workers in SLURM jobs (`slurm`, settings in the `slurm` block).

    It is not part of what a result is: the config hash leaves it out, so a file started with
    one executor resumes with another.
    """

    kind: Literal["local", "dask", "slurm"] = "local"
    cluster: str | None = None
    scheduler: str | None = None
    retries: Integer = Field(default=2, ge=0)
    connect_timeout: PositiveNumber = 30.0
    security: SecuritySpec | None = None
    slurm: SlurmSpec | None = None

    @field_validator("cluster")
    @classmethod
    def _cluster_form(cls, value: str | None) -> str | None:
        if value is not None:
            local_cluster_workers(value)
        return value

    @field_validator("scheduler")
    @classmethod
    def _scheduler_form(cls, value: str | None) -> str | None:
        if value is not None and not value.strip():
            raise ValueError("give the scheduler's address, e.g. tcp://host:8786")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> ExecutorSpec:
        if self.cluster is not None and self.scheduler is not None:
            raise ValueError("give either cluster or scheduler, not both")
        if self.kind == "local":
            for key in ("cluster", "scheduler", "security"):
                if getattr(self, key) is not None:
                    raise ValueError(f"{key} needs kind: dask")
        if self.kind == "slurm":
            for key in ("cluster", "scheduler"):
                if getattr(self, key) is not None:
                    raise ValueError(f"{key} needs kind: dask (kind: slurm starts its own)")
        elif self.slurm is not None:
            raise ValueError("slurm needs kind: slurm")
        if self.security is not None and self.scheduler is None and self.kind != "slurm":
            raise ValueError("security is used with a scheduler address or kind: slurm only")
        if (self.scheduler or "").startswith("tls://") and self.security is None:
            raise ValueError("a tls:// scheduler needs security: {ca_file, cert, key}")
        return self


class JobConfig(_Block):
    """A sweep job; see the README for every key and its default."""

    name: str = Field(min_length=1)
    models: list[Literal["conventional", "proposed"]] = ["conventional", "proposed"]
    grid: GridSpec
    inputs: list[InputBlock] = Field(min_length=1)
    duration: DurationSpec = DurationSpec(periods=5)
    samples: Integer = Field(default=1000, ge=2)
    initial_state: Literal["paper", "balanced"] | tuple[Number, Number, Number, Number] = "paper"
    coordinates: Literal["pressure", "casimir"] = "pressure"
    solver: SolverSpec = SolverSpec()
    reference: Literal["conventional", "proposed"] = "conventional"
    store: StoreSpec = StoreSpec()
    tile_size: Integer = Field(default=256, ge=1)
    batch_size: Integer = Field(default=32, ge=1)
    window_size: Integer = Field(default=2048, ge=1)
    output: str = "results/sweep.h5"
    executor: ExecutorSpec = ExecutorSpec()

    def cross_checks(self) -> None:
        """Checks that span several blocks; raises `_KeyedError` with the key path."""
        if sorted(self.models) != ["conventional", "proposed"]:
            raise _KeyedError(("models",), "a sweep compares both models: [conventional, proposed]")
        for i, spec in enumerate(self.inputs):
            if self.duration.periods is not None and spec.kind != "sine":
                raise _KeyedError(
                    ("duration", "periods"),
                    f"inputs.{i} ({spec.kind}) has no period; use duration: {{time: T}}",
                )
        if not isinstance(self.initial_state, str):
            s, _, p_cap, p_rod = self.initial_state
            p_min = min(self.grid.P.points())
            if not (-0.5 < s < 0.5 and 0 < p_cap < p_min and 0 < p_rod < p_min):
                raise _KeyedError(
                    ("initial_state",),
                    "an explicit state must lie strictly inside the domain at every grid point:"
                    f" -1/2 < s < 1/2 and 0 < p < min P* = {p_min:g}",
                )

    def durations(self) -> list[float]:
        """T_u of each input, in T_s."""
        if self.duration.time is not None:
            return [float(self.duration.time)] * len(self.inputs)
        return [float(self.duration.periods) / spec.frequency for spec in self.inputs]


def load_job(path: str | Path) -> tuple[JobConfig, dict[str, Any]]:
    """A validated job and the raw mapping it came from."""
    data = read_yaml(path)
    job = parse(JobConfig, data, path)
    try:
        job.cross_checks()
    except _KeyedError as exc:
        raise ConfigError(f"{path}: {'.'.join(exc.loc)}: {exc}") from None
    return job, data
