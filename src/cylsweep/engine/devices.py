"""Which devices a sweep runs on, and how many solves run at once on each.

The engine runs its calls on a list of *slots*: one entry per call that may run at the same
time (`cylsweep.engine.kernels.DeviceQueue`, one thread per slot). On a GPU the slots are the
GPUs. On a CPU they are one host device repeated once per usable core: XLA:CPU runs
concurrent calls of one executable on one device in parallel, each on its caller's thread,
so every kernel is compiled once for all cores, where one simulated host device per core
(`jax_num_cpu_devices`) compiled it once per device (docs/performance.md, version 12).
Host devices that already exist (set by XLA_FLAGS or by `jax_num_cpu_devices` before JAX
started) are used as they are, one slot each.
"""

from __future__ import annotations

import os
from typing import Any

import jax

_CPU_SLOTS: list[int | None] = [None]


def backend_started() -> bool:
    from jax._src import xla_bridge

    return bool(getattr(xla_bridge, "_backends", {}))


def usable_cores() -> int:
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def configure_cpu_devices(count: int | None = None) -> int:
    """Run `count` solves at once on the host CPU (default: one per usable core); returns it.

    It may be called at any time, before or after JAX starts: the slots share the host device.
    """
    count = usable_cores() if count is None else max(1, int(count))
    _CPU_SLOTS[0] = count
    return count


def cpu_slots() -> int:
    """How many solves run at once on the host CPU (`configure_cpu_devices`)."""
    return _CPU_SLOTS[0] or usable_cores()


def sweep_devices() -> list[Any]:
    """The slots of a sweep: the accelerators if there are any, else the host devices if
    several exist, else the one host device `cpu_slots()` times."""
    devices = jax.local_devices()
    accelerators = [d for d in devices if d.platform != "cpu"]
    if accelerators:
        return accelerators
    if len(devices) > 1:
        return devices
    return devices * cpu_slots()


def describe(devices: list[Any]) -> str:
    """'2 x cpu (cpu)': how many slots, of which device kinds, on which platform; with
    fewer distinct devices than slots, how many devices they share."""
    kinds = sorted({getattr(d, "device_kind", d.platform) for d in devices})
    distinct = len({(d.platform, d.id) for d in devices})
    shared = (
        f" on {distinct} device{'s' if distinct > 1 else ''}" if distinct < len(devices) else ""
    )
    return f"{len(devices)} x {', '.join(kinds)}{shared} ({devices[0].platform})"
