"""`cylsweep.sweep`: a sweep from Python, returning its results as an `xarray.Dataset`.

The job is a YAML file, a `JobConfig`, a mapping of its keys, or keyword arguments alone;
keyword arguments replace top-level keys of the job (`output=`, `grid=`, `inputs=`, ...). The
same runner as `cylsweep run` writes the result file, so a sweep from a notebook resumes
from the command line and the other way round. The display of progress is chosen here, at
the face: the notebook line in a Jupyter kernel, else the command's terminal bar.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cylsweep.config.job import JobConfig
from cylsweep.errors import ParameterError, python_terms
from cylsweep.faces.notebook import auto_meter, in_notebook
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.run.arguments import job_of, prepare_devices, size_of
from cylsweep.run.runner import Limits, run
from cylsweep.store.dataset import open_results

if TYPE_CHECKING:
    import xarray as xr


def sweep(
    job: str | Path | JobConfig | Mapping[str, Any] | None = None,
    *,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool | ProgressMeter = True,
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
      terminal), False for none, or your own `cylsweep.progress.ProgressMeter`.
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
        if not isinstance(progress, bool | ProgressMeter):
            raise ParameterError(
                f"progress must be True, False or a cylsweep.progress.ProgressMeter, got "
                f"{progress!r}"
            )
        if resume and overwrite:
            raise ParameterError("resume=True and overwrite=True exclude each other; choose one")
        limits = Limits(
            disk=size_of(max_disk, "max_disk"), memory=size_of(max_memory, "max_memory")
        )
        config = job_of(job, keys)
        # Compile once per machine, as the command does; in a notebook the kernel's own output
        # capture stays untouched (jaxlib 0.10 then shows its false SIGILL line on a cache hit).
        prepare_devices(filter_stderr=not in_notebook())
        if isinstance(progress, ProgressMeter):
            meter = progress
        else:
            meter = auto_meter() if progress else NO_PROGRESS
        written = run(
            config,
            resume=resume,
            overwrite=overwrite,
            progress=meter,
            limits=limits,
            allow_other_version=allow_other_version,
        )
        return open_results(written, trajectories=trajectories)
