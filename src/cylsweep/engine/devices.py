"""Which devices a sweep runs on.

On a CPU, XLA runs a small vmapped loop on one core. Exposing one host device per core, before
JAX starts its backend, lets the engine keep one tile in flight per core. On a GPU the GPUs are
the devices.
"""

from __future__ import annotations

import os
from typing import Any

import jax


def backend_started() -> bool:
    from jax._src import xla_bridge

    return bool(getattr(xla_bridge, "_backends", {}))


def configure_cpu_devices(count: int | None = None) -> int:
    """Ask for `count` host devices (default: one per usable core). Returns the count asked.

    Has no effect once JAX's backend has started; call it before any array is created.
    """
    if count is None:
        count = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    count = max(1, int(count or 1))
    if not backend_started():
        jax.config.update("jax_num_cpu_devices", count)
    return count


def sweep_devices() -> list[Any]:
    """The accelerators if there are any, else the host devices."""
    devices = jax.local_devices()
    accelerators = [d for d in devices if d.platform != "cpu"]
    return accelerators or devices


def describe(devices: list[Any]) -> str:
    kinds = sorted({getattr(d, "device_kind", d.platform) for d in devices})
    return f"{len(devices)} x {', '.join(kinds)} ({devices[0].platform})"
