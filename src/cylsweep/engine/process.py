"""`prepare()`: the one set-up of a process that solves, before its first compilation.

Two things must be settled before JAX compiles anything, and in the same way for every face
(a command, `cylsweep.sweep`, a Dask worker): how many solves run at once on the host CPU
(`cylsweep.engine.devices.configure_cpu_devices`), and the persistent compilation cache with
the kernel store (`cylsweep.engine.compilation_cache.enable`). `bench` prepares without the
cache, since it measures compilation.
"""

from __future__ import annotations

from pathlib import Path

from cylsweep.engine import compilation_cache
from cylsweep.engine.devices import configure_cpu_devices

_DONE: dict[str, Path | None] = {}


def prepare(
    *, cpu_slots: int | None = None, cache: bool = True, filter_stderr: bool = True
) -> Path | None:
    """Set up this process to solve: the CPU slots, then (once per process) the compilation
    cache and the kernel store.

    **Arguments:**

    - `cpu_slots`: solves at once on the host CPU (default: one per usable core). It may be
      set again later: the slots share the host device.
    - `cache`: turn the persistent compilation cache and the kernel store on (unless the
      environment turns them off: `CYLSWEEP_COMPILATION_CACHE=off`).
    - `filter_stderr`: let the cache hide XLA's false SIGILL warning on stderr (off in a
      notebook, whose stderr is not the process's).

    **Returns:** the cache's directory, or None where it is off or unusable.
    """
    configure_cpu_devices(cpu_slots)
    if not cache:
        return None
    if "cache" not in _DONE:
        _DONE["cache"] = compilation_cache.enable(filter_stderr=filter_stderr)
    return _DONE["cache"]
