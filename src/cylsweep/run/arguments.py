"""A sweep's arguments in a caller's terms, behind `cylsweep.sweep` (`cylsweep.faces.api`):
the job from what a caller gives, sizes such as '20G', and the devices a sweep runs on."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cylsweep.config.job import JobConfig, job_from_mapping
from cylsweep.config.loading import read_yaml
from cylsweep.errors import ParameterError
from cylsweep.run.sizing import parse_size


def prepare_devices(*, filter_stderr: bool = True) -> int:
    """Prepare the process (`cylsweep.engine.process.prepare`: the CPU slots, one per usable
    core, whether or not JAX has started, since they share the host device; the compilation
    cache) and return how many slots a sweep runs on (one solve at a time each)."""
    from cylsweep.engine.devices import sweep_devices
    from cylsweep.engine.process import prepare

    prepare(filter_stderr=filter_stderr)
    return len(sweep_devices())


def size_of(value: int | str | None, name: str) -> int | None:
    """`max_disk=` or `max_memory=` in bytes: a positive int, a size such as '20G', or None."""
    if value is None:
        return None
    if isinstance(value, str):
        return parse_size(value, name)
    if isinstance(value, int) and not isinstance(value, bool) and value > 0:
        return value
    raise ParameterError(
        f"{name} must be a positive number of bytes or a size such as '500M', got {value!r}"
    )


def job_of(job: Any, keys: dict[str, Any]) -> JobConfig:
    """The job of `cylsweep.sweep(job, **keys)`: the keys replace the job's own."""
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
