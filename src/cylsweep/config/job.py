"""The sweep job file (`cylsweep run`): grid, inputs, solver, store and executor."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, ClassVar, Literal

from pydantic import Field, field_validator, model_validator

from cylsweep.config.blocks import InputBlock
from cylsweep.config.loading import Block, Integer, Number, PositiveNumber, parse, read_yaml
from cylsweep.errors import ConfigError
from cylsweep.names import EXECUTOR_KINDS, MODELS, SOLVER_NAMES


class AxisSpec(Block):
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
        import numpy as np  # here: reading a job file needs no numpy (docs/performance.md)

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


class GridSpec(Block):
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


class DurationSpec(Block):
    """Test period: `{periods: N}` of a periodic input, or `{time: T}` in T_s."""

    periods: PositiveNumber | None = None
    time: PositiveNumber | None = None

    @model_validator(mode="after")
    def _one(self) -> DurationSpec:
        if (self.periods is None) == (self.time is None):
            raise ValueError("give exactly one of periods or time")
        return self


SolverName = Literal[SOLVER_NAMES]  # type: ignore[valid-type]
ModelName = Literal[MODELS]  # type: ignore[valid-type]

ExecutorKind = Literal[EXECUTOR_KINDS]  # type: ignore[valid-type]


class FallbackSpec(Block):
    """Re-solve points that exceed `after_steps` steps with `method`, an implicit solver."""

    method: SolverName = "kvaerno5"
    after_steps: Integer = Field(default=20_000, ge=1)


class SolverSpec(Block):
    method: SolverName = "tsit5"
    rtol: PositiveNumber = 1e-8
    atol: PositiveNumber = 1e-10
    max_steps: Integer = Field(default=1_000_000, ge=1)
    stall_step: PositiveNumber = 1e-12
    # Steps per lockstep chunk: a longer solve continues from where its chunk stopped, in a
    # batch of lanes with similar remaining cost (cylsweep.engine.pools).
    chunk_steps: Integer = Field(default=500, ge=1)
    # The first chunk of a survivor's second segment spans this many of the first segment's
    # last step, so that the many survivors that end at once share short calls
    # (cylsweep.engine.pools).
    survivor_probe: Integer = Field(default=16, ge=0)
    fallback: FallbackSpec | None = FallbackSpec()
    # How a batch of points is solved (cylsweep.engine.batching): `group`, G points as one
    # system with a shared step inside one hoisted loop (CPU devices, explicit solvers);
    # `map`, one trajectory per hoisted loop; `vmap`, lanes in lockstep with lane refill
    # (accelerators); `auto` picks by the kind of the devices. chunk_steps and
    # survivor_probe are vmap's only.
    batching: Literal["auto", "group", "map", "vmap"] = "auto"
    # Points per group under `group` batching. A point's result depends on its group-mates
    # within the tolerances, so groups follow from the job alone: from each tile's points,
    # regrouped by cost at fixed fractions of the test period (cylsweep.engine.group_pool).
    group_size: Integer = Field(default=8, ge=1, le=256)


class StoreSpec(Block):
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


class SecuritySpec(Block):
    """TLS files for a `tls://` scheduler, passed to `distributed.Security` (docs/cluster.md)."""

    ca_file: str = Field(min_length=1)
    cert: str = Field(min_length=1)
    key: str | None = None
    require_encryption: bool = True


#: A SLURM walltime: [D-]HH:MM:SS.
WALLTIME = re.compile(r"^(\d+-)?\d{1,3}:[0-5]\d:[0-5]\d$")
#: Memory per SLURM job as dask-jobqueue reads it: 4GB, 1500MB, 2GiB.
MEMORY = re.compile(r"^\d+(\.\d+)?\s*[kKMGT]i?B$")


class SlurmSpec(Block):
    """SLURM worker jobs through dask-jobqueue (`kind: slurm`, docs/cluster.md)."""

    jobs: Integer = Field(default=2, ge=1, description="worker jobs kept running")
    cores: Integer = Field(default=1, ge=1, description="cores per job")
    processes: Integer | None = Field(default=None, ge=1, description="default: cores")
    memory: str = "4GB"
    walltime: str = "01:00:00"
    partition: str | None = None
    account: str | None = None
    job_extra: list[str] = Field(default_factory=list)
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


class ExecutorSpec(Block):
    """Where the tiles are solved: this process (`local`), a Dask cluster (`dask`) or Dask
    workers in SLURM jobs (`slurm`, settings in the `slurm` block).

    It is not part of what a result is: the config hash leaves it out, so a file started with
    one executor resumes with another.
    """

    kind: ExecutorKind = "local"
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


class JobConfig(Block):
    """A sweep job; see the README for every key and its default."""

    name: str = Field(min_length=1)
    models: list[ModelName] = Field(default_factory=lambda: list(MODELS))
    grid: GridSpec
    inputs: list[InputBlock] = Field(min_length=1)
    duration: DurationSpec = DurationSpec(periods=5)
    samples: Integer = Field(default=1000, ge=2)
    initial_state: Literal["paper", "balanced"] | tuple[Number, Number, Number, Number] = "paper"
    coordinates: Literal["pressure", "casimir"] = "pressure"
    solver: SolverSpec = SolverSpec()
    reference: ModelName = "conventional"
    store: StoreSpec = StoreSpec()
    # Store ∂FIT/∂(log10 D*, A*, log10 P*) per point, input and channel, and ∂t_e where a
    # model leaves the domain, by forward-mode differentiation of the pair solve
    # (cylsweep.engine.tangents).
    sensitivities: bool = False
    tile_size: Integer = Field(default=256, ge=1)
    batch_size: Integer = Field(default=32, ge=1)
    window_size: Integer = Field(default=2048, ge=1)
    output: str = "results/sweep.h5"
    executor: ExecutorSpec = ExecutorSpec()

    def cross_checks(self) -> None:
        """Checks that span several blocks; raises `_KeyedError` with the key path."""
        if sorted(self.models) != sorted(MODELS):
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
    """Read and validate a sweep job file.

    Beyond each block's own checks (`read_yaml`, `parse`), checks that span blocks are run:
    `models` names both models, `duration.periods` needs sine inputs only, and an explicit
    `initial_state` lies strictly inside the domain at every grid point.

    **Arguments:**

    - `path`: the job's YAML file; see the README for its keys and defaults.

    **Returns:** `(job, data)`: the validated `JobConfig` and the raw mapping it was read
    from.

    **Raises:** `ConfigError`, one line naming the file and the key path, if the file cannot
    be read or parsed, or a value is not valid.
    """
    data = read_yaml(path)
    return job_from_mapping(data, path), data


def job_from_mapping(data: dict[str, Any], source: str | Path) -> JobConfig:
    """A validated job from a mapping of its keys, as `load_job` validates a file's.

    **Arguments:**

    - `data`: the job's keys and values, as a file would hold them.
    - `source`: what to name in an error message (a file, or the call that gave the keys).

    **Raises:** `ConfigError`, one line naming `source` and the key path.
    """
    job = parse(JobConfig, data, source)
    try:
        job.cross_checks()
    except _KeyedError as exc:
        raise ConfigError(f"{source}: {'.'.join(exc.loc)}: {exc}") from None
    return job
