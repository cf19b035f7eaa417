"""Where the tiles of a sweep are solved: in this process, or on a Dask cluster.

An executor takes the plan and the pending tiles and hands each finished `TileResult` to the
runner's `write`, in this process, so the driver stays the only writer of the result file
whatever the executor. Either way the plan's windows (consecutive tiles of one input) are
solved by `sweep.Engine.solve_window`, so both executors give the same bits; the Dask executor
(`cylsweep.run.executors.dask`) runs them in worker processes.

- `local`: `Engine(plan, devices)` in this process, on all local devices (one host device per
  core on a CPU, the GPUs otherwise). An exception in a tile stops the run; the file resumes.
- `dask`: one task per window on a LocalCluster (`cluster: local:N`) or an existing
  scheduler. A window whose task raises is retried `retries` times and then its tiles are
  recorded as failed; the rest of the sweep completes.
- `slurm`: the `dask` executor on workers in SLURM jobs that it submits through dask-jobqueue
  (`cylsweep.run.executors.slurm`), replacing a job that ends (cancelled, walltime, node lost).
"""

from __future__ import annotations

from typing import Any

from cylsweep.config.job import ExecutorSpec, JobConfig, local_cluster_workers
from cylsweep.config.overrides import FLAGS, with_command_line  # noqa: F401 (offered here too)
from cylsweep.plan.resolve import Plan
from cylsweep.run.executors.base import Executor, default_workers
from cylsweep.run.executors.local import LocalExecutor


def start(spec: ExecutorSpec, **dask_options: Any) -> Executor:
    """The executor `spec` asks for, started (a cluster up, or its scheduler reached)."""
    if spec.kind == "local":
        return LocalExecutor()
    if spec.kind == "slurm":
        from cylsweep.run.executors.slurm import SlurmExecutor

        return SlurmExecutor(spec, **dask_options)
    from cylsweep.run.executors.dask import DaskExecutor

    return DaskExecutor(spec, **dask_options)


def planned_workers(spec: ExecutorSpec) -> int | None:
    """The workers `spec` will solve on, where known before it starts (None: a scheduler's)."""
    if spec.kind == "local":
        return 1
    if spec.kind == "slurm":
        from cylsweep.config.job import SlurmSpec

        slurm = spec.slurm or SlurmSpec()
        return slurm.jobs * (slurm.processes or slurm.cores)
    if spec.scheduler is not None:
        return None
    return local_cluster_workers(spec.cluster) if spec.cluster else default_workers()


#: Windows per worker that the default `window_size` of a cluster run aims at: with one window
#: a worker, the heaviest window bounds the run; three let the scheduler even the load out.
WINDOWS_PER_WORKER = 3


def window_size_for(job: JobConfig, workers: int | None) -> JobConfig:
    """`job` with a `window_size` that gives each of `workers` about `WINDOWS_PER_WORKER`
    windows, unless the job sets `window_size` itself (or there is one worker, or unknown).

    `window_size` is a scheduling key (`store.SCHEDULING_KEYS`): it changes how the points are
    grouped, not what is computed, so a file resumes under another worker count.
    """
    if workers is None or workers < 2 or "window_size" in job.model_fields_set:
        return job
    from cylsweep.run.sizing import footprint

    size = -(-footprint(job).points // (WINDOWS_PER_WORKER * workers))
    size = min(job.window_size, max(size, job.tile_size))
    return job.model_copy(update={"window_size": size})


def executor_workers(executor: Executor, job: JobConfig) -> int | None:
    """The workers a started executor solves on: a Dask cluster's at start, the planned SLURM
    workers (they join over time); None for the local executor, whose windows stay as set."""
    if executor.kind == "local":
        return None
    if executor.kind == "slurm":
        return planned_workers(job.executor)
    return len(getattr(executor, "devices", {})) or None


def work_split(plan: Plan, spec: ExecutorSpec) -> dict[str, Any]:
    """How the windows of `plan` spread over the workers of `spec` (`cylsweep run --dry-run`)."""
    sizes = [sum(t.size for t in w) for w in plan.windows]
    workers = planned_workers(spec)
    out: dict[str, Any] = {
        "executor": spec.kind,
        "windows": len(sizes),
        "points_per_window": f"{min(sizes)}..{max(sizes)}",
        "workers": "those of the scheduler" if workers is None else workers,
    }
    if spec.kind == "local" or workers is None:
        return out
    out["windows_per_worker"] = f"{len(sizes) / workers:.1f}"
    out["window_size"] = plan.job.window_size
    if len(sizes) < 2 * workers:
        out["note"] = (
            f"{len(sizes)} windows for {workers} workers: the largest window bounds the run; "
            "a smaller window_size (or none in the job, to let the cluster size it) spreads it"
        )
    return out
