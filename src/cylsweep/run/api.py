"""`cylsweep.sweep`: a sweep from Python, returning its results as an `xarray.Dataset`.

The job is a YAML file, a `JobConfig`, a mapping of its keys, or keyword arguments alone;
keyword arguments replace top-level keys of the job (`output=`, `grid=`, `inputs=`, ...). The
same runner as `cylsweep run` writes the result file, so a sweep from a notebook resumes
from the command line and the other way round.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cylsweep.config.job import JobConfig, job_from_mapping
from cylsweep.config.loading import read_yaml
from cylsweep.engine import compilation_cache
from cylsweep.engine.devices import configure_cpu_devices
from cylsweep.errors import ParameterError, python_terms
from cylsweep.run.progress import Progress, auto_progress, in_notebook
from cylsweep.run.runner import Limits, run
from cylsweep.run.sizing import parse_size
from cylsweep.store.dataset import open_results

if TYPE_CHECKING:
    import xarray as xr


def prepare_devices() -> int:
    """The slots a sweep runs on (one solve at a time each): on a CPU one per usable core,
    whether or not JAX has started, since they share the host device; returns the count."""
    from cylsweep.engine.devices import sweep_devices

    configure_cpu_devices()
    return len(sweep_devices())


def sweep(
    job: str | Path | JobConfig | Mapping[str, Any] | None = None,
    *,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool | Progress = True,
    trajectories: bool = True,
    allow_other_version: bool = False,
    max_disk: int | str | None = None,
    max_memory: int | str | None = None,
    **keys: Any,
) -> xr.Dataset:
    """Run a sweep job and return its results as an `xarray.Dataset`.

    **Arguments:**

    - `job`: a job file (YAML), a `JobConfig`, a mapping of job keys, or None to give the whole
      job as keyword arguments. See `configs/` and the README for the keys.
    - `resume`: continue the job's result file if it exists (as `cylsweep run --resume`).
    - `overwrite`: replace an existing result file once the new one is complete.
    - `progress`: True for a progress display (a line that updates in a notebook, a bar in a
      terminal), False for none, or your own `cylsweep.run.progress.Progress` hooks.
    - `trajectories`: read the sampled outputs into the returned dataset.
    - `allow_other_version`: let `resume` continue a file that another cylsweep version wrote
      (the file then says so).
    - `max_disk`, `max_memory`: the most disk the result file and memory the run may take, in
      bytes or as a size such as "500M" or "20G"; by default what the machine has free.
    - `**keys`: top-level job keys that replace the job's, e.g. `output="my.h5"`.

    **Returns:** the result file as `cylsweep.open` gives it (masked by `done`, inputs and
    time as coordinates); its path is the dataset's `encoding["source"]`.

    **Raises:** `ConfigError` for a bad job, `ParameterError` for a bad argument, `StoreError`
    when the result file exists and neither `resume` nor `overwrite` is given, and the other
    `CylsweepError`s of `cylsweep run`; their messages name these arguments.
    """
    with python_terms():
        for name, flag in (
            ("resume", resume),
            ("overwrite", overwrite),
            ("trajectories", trajectories),
            ("allow_other_version", allow_other_version),
        ):
            if not isinstance(flag, bool):
                raise ParameterError(f"{name} must be True or False, got {flag!r}")
        if not isinstance(progress, bool | Progress):
            raise ParameterError(
                f"progress must be True, False or a cylsweep.run.progress.Progress, got "
                f"{progress!r}"
            )
        if resume and overwrite:
            raise ParameterError("resume=True and overwrite=True exclude each other; choose one")
        limits = Limits(disk=_size(max_disk, "max_disk"), memory=_size(max_memory, "max_memory"))
        config = _job(job, keys)
        # Compile once per machine, as the command does; in a notebook the kernel's own output
        # capture stays untouched (jaxlib 0.10 then shows its false SIGILL line on a cache hit).
        compilation_cache.enable(filter_stderr=not in_notebook())
        prepare_devices()
        hooks = progress if isinstance(progress, Progress) else None
        if hooks is None and progress:
            hooks = auto_progress()
        written = run(
            config,
            resume=resume,
            overwrite=overwrite,
            progress=hooks,
            limits=limits,
            allow_other_version=allow_other_version,
        )
        return open_results(written, trajectories=trajectories)


def _size(value: int | str | None, name: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, str):
        return parse_size(value, name)
    if isinstance(value, int) and not isinstance(value, bool) and value > 0:
        return value
    raise ParameterError(
        f"{name} must be a positive number of bytes or a size such as '500M', got {value!r}"
    )


def _job(job: Any, keys: dict[str, Any]) -> JobConfig:
    if job is None:
        data: dict[str, Any] = {}
        source = "cylsweep.sweep(...)"
    elif isinstance(job, JobConfig):
        data = job.model_dump(mode="json")
        source = "cylsweep.sweep(JobConfig)"
    elif isinstance(job, Mapping):
        data = dict(job)
        source = "cylsweep.sweep({...})"
    elif isinstance(job, str | Path):
        data = read_yaml(job)
        source = str(job)
    else:
        raise ParameterError(
            f"job must be a YAML file's path, a JobConfig, a mapping of job keys or None, got "
            f"{type(job).__name__}"
        )
    return job_from_mapping({**data, **keys}, source)
