"""Where the tiles of a sweep are solved: in this process, or on a Dask cluster.

An executor takes the plan and the pending tiles and hands each finished `TileResult` to the
runner's `write`, in this process, so the driver stays the only writer of the result file
whatever the executor. Either way the plan's windows (consecutive tiles of one input) are
solved by `sweep.Engine.solve_window`, so both executors give the same bits; the Dask executor
(`cylsweep.dask_executor`) runs them in worker processes.

- `local`: `Engine(plan, devices)` in this process, on all local devices (one host device per
  core on a CPU, the GPUs otherwise). An exception in a tile stops the run; the file resumes.
- `dask`: one task per window on a LocalCluster (`cluster: local:N`) or an existing
  scheduler. A window whose task raises is retried `retries` times and then its tiles are
  recorded as failed; the rest of the sweep completes.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pydantic import ValidationError

from cylsweep.config import ConfigError, ExecutorSpec, JobConfig
from cylsweep.devices import describe, sweep_devices
from cylsweep.grid import Tile
from cylsweep.sweep import Engine, Plan, TileResult


class ExecutorError(ValueError):
    """An executor that cannot start (bad cluster, unreachable scheduler); one line."""


@dataclass(frozen=True)
class TileFailure:
    """A tile given up on after its attempts; its points stay not done."""

    tile: int
    input: int
    attempts: int
    error: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "tile": self.tile,
            "input": self.input,
            "attempts": self.attempts,
            "error": self.error,
        }


Write = Callable[[TileResult], None]


class Executor(Protocol):
    """What the runner needs from an executor."""

    kind: str

    def provenance(self) -> dict[str, str]:
        """`executor`, `cluster` and `devices`, as the result file records them."""
        ...

    def run(self, p: Plan, todo: list[Tile], write: Write) -> list[TileFailure]:
        """Solve `todo`, calling `write` in this thread as each tile finishes."""
        ...

    def close(self) -> None: ...


class LocalExecutor:
    """All local devices, in this process."""

    kind = "local"

    def __init__(self, devices: list[Any] | None = None):
        self.devices = devices or sweep_devices()

    def provenance(self) -> dict[str, str]:
        return {"executor": "local", "cluster": "", "devices": describe(self.devices)}

    def run(self, p: Plan, todo: list[Tile], write: Write) -> list[TileFailure]:
        Engine(p, self.devices).run(todo, write)
        return []

    def close(self) -> None:
        pass


def default_workers() -> int:
    """One worker process per usable core."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def start(spec: ExecutorSpec, **dask_options: Any) -> Executor:
    """The executor `spec` asks for, started (a cluster up, or its scheduler reached)."""
    if spec.kind == "local":
        return LocalExecutor()
    from cylsweep.dask_executor import DaskExecutor

    return DaskExecutor(spec, **dask_options)


#: The command-line flag of each key of `ExecutorSpec` it can set.
FLAGS = {"kind": "--executor", "cluster": "--cluster", "scheduler": "--scheduler"}


def with_command_line(
    job: JobConfig, executor: str | None, cluster: str | None, scheduler: str | None
) -> JobConfig:
    """`job` with the executor flags of `cylsweep run` applied.

    `--cluster` or `--scheduler` alone imply `--executor dask`, and either replaces the other
    one given in the job file; `--executor local` ignores the job file's cluster settings.
    Problems are one-line `ConfigError`s naming the flag.
    """
    changes: dict[str, Any] = {}
    if cluster is not None:
        changes |= {"cluster": cluster, "scheduler": None, "security": None}
    if scheduler is not None:
        changes |= {"scheduler": scheduler, "cluster": None}
    if executor is not None:
        changes["kind"] = executor
    elif changes:
        changes["kind"] = "dask"
    if not changes:
        return job
    if cluster is not None and scheduler is not None:
        raise ConfigError("--cluster and --scheduler exclude each other; choose one")
    if executor == "local":
        if cluster is not None or scheduler is not None:
            flag = "--cluster" if cluster is not None else "--scheduler"
            raise ConfigError(f"{flag} needs --executor dask")
        changes |= {"cluster": None, "scheduler": None, "security": None}
    try:
        spec = ExecutorSpec.model_validate(job.executor.model_dump() | changes)
    except ValidationError as exc:
        first = exc.errors()[0]
        field = str(first["loc"][0]) if first["loc"] else ""
        text = first["msg"].removeprefix("Value error, ")
        raise ConfigError(f"{FLAGS.get(field, 'executor')}: {text}") from None
    return job.model_copy(update={"executor": spec})
