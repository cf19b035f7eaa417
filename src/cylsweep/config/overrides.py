"""A sweep job with the options of `cylsweep run` that override its file: `-o`, `--tile-size`,
`--executor`, `--cluster` and `--scheduler`.

Here, beside the job's schema, and not with the runner and the executors that use the job:
those import JAX, and a bad option must answer at once (docs/performance.md).
`cylsweep.run.runner` and `cylsweep.run.executors.choice` offer these names too.
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from cylsweep.config.job import ExecutorSpec, JobConfig
from cylsweep.errors import ConfigError, StoreError

#: The command-line flag of each key of `ExecutorSpec` it can set.
FLAGS = {
    "kind": "--executor",
    "cluster": "--cluster",
    "scheduler": "--scheduler",
    "slurm": "executor.slurm",
}


def apply_overrides(job: JobConfig, output: str | None, tile_size: int | None) -> JobConfig:
    """`job` with the `-o` and `--tile-size` options of `cylsweep run` applied.

    **Arguments:**

    - `job`: a validated job (`cylsweep.config.job.load_job`).
    - `output`: the result file's path, replacing `job.output`; None keeps the job's.
    - `tile_size`: points per tile, replacing `job.tile_size`; None keeps the job's.

    **Returns:** a copy of `job` with those keys changed, or `job` itself if neither is given.

    **Raises:** `StoreError` if `tile_size` is below 1.
    """
    changes: dict[str, Any] = {}
    if output is not None:
        changes["output"] = output
    if tile_size is not None:
        if tile_size < 1:
            raise StoreError(f"--tile-size must be >= 1, got {tile_size}")
        changes["tile_size"] = tile_size
    return job.model_copy(update=changes) if changes else job


def with_command_line(
    job: JobConfig, executor: str | None, cluster: str | None, scheduler: str | None
) -> JobConfig:
    """`job` with the executor flags of `cylsweep run` applied.

    `--cluster` or `--scheduler` alone imply `--executor dask`, and either replaces the other
    one given in the job file; `--executor local` ignores the job file's cluster settings, and
    `--executor slurm` its cluster or scheduler (it uses the job file's `slurm` block, or the
    defaults). Problems are one-line `ConfigError`s naming the flag.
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
    if executor in ("local", "slurm"):
        if cluster is not None or scheduler is not None:
            flag = "--cluster" if cluster is not None else "--scheduler"
            raise ConfigError(f"{flag} needs --executor dask")
        changes |= {"cluster": None, "scheduler": None}
        if executor == "local":
            changes["security"] = None
    if changes["kind"] != "slurm":
        changes["slurm"] = None
    try:
        spec = ExecutorSpec.model_validate(job.executor.model_dump() | changes)
    except ValidationError as exc:
        first = exc.errors()[0]
        field = str(first["loc"][0]) if first["loc"] else ""
        text = first["msg"].removeprefix("Value error, ")
        raise ConfigError(f"{FLAGS.get(field, 'executor')}: {text}") from None
    return job.model_copy(update={"executor": spec})
