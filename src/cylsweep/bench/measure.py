"""How the steady kernel is timed: passes over all points at one batch size and device split.

One measurement, for batch size B on a `DeviceSplit` of k devices:

1. the first call (batch 0) compiles the kernel for B/k lanes on each device, and runs;
2. `repeats` timed passes solve all points, in ceil(n / B) calls of B lanes. Where B does not
   divide into the points (B > n in particular), the lane indices run cyclically over the
   points, so every call is full and the throughput counts the trajectories actually solved;
3. the wall time of a pass is the median over the repeats; the compile time is the first
   call minus the median of the same call (batch 0, same inputs) in the timed passes.

Lockstep efficiency: under vmap every lane of a device's slice steps until the slowest lane
of that slice is done, so a slice of m lanes pays m * max(steps) lane-steps for sum(steps)
useful ones. The reported efficiency is sum(useful) / sum(paid) over all slices of a pass,
that is the slice efficiencies averaged with their paid cost as weights. Steps are accepted
plus rejected steps. Under group batching (CPU devices, `cylsweep.engine.batching`) a group's
lanes share its steps: a point's useful steps are its own effort (what it would take alone),
and every lane pays the group's steps. Under map batching there is no lockstep and the
efficiency is 1.
"""

from __future__ import annotations

import math
import resource
import statistics
import sys
import time
from typing import Any

import numpy as np

from cylsweep.bench.workloads import (
    STEADY,
    STEADY_GROUP_SIZE,
    KernelOutput,
    Steady,
    steady_kernel,
    steady_tail,
)
from cylsweep.engine import batching
from cylsweep.engine.kernels import DeviceSplit, lane_steps
from cylsweep.solve.status import Status


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far, in MiB (getrusage, RUSAGE_SELF).

    The process peak, not the footprint of one workload: it never goes down, so a value
    read after a later workload includes everything before it.
    """
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10  # bytes / kB


def status_counts(status: np.ndarray) -> dict[str, int]:
    """How many points ended in each `Status`, by label."""
    codes, counts = np.unique(np.asarray(status), return_counts=True)
    return {Status(int(c)).label: int(k) for c, k in zip(codes, counts, strict=True)}


def measure_steady(
    split: DeviceSplit,
    points: tuple[np.ndarray, np.ndarray, np.ndarray],
    batch: int,
    repeats: int,
    work: Steady = STEADY,
    keep: int = 0,
    coordinates: str = "pressure",
    group_size: int = STEADY_GROUP_SIZE,
) -> tuple[dict[str, Any], KernelOutput]:
    """Time the steady kernel at one batch size on one device split (see the module text).

    **Returns:** the JSON-able measurement, and the kernel's output for the first `keep`
    points (from the first call) for the accuracy check.
    """
    D, A, P = (np.asarray(x, dtype=float) for x in points)
    n = len(D)
    devices = len(split.devices)
    if batch % devices:
        raise ValueError(f"batch {batch} does not split over {devices} devices")
    calls = math.ceil(n / batch)
    lanes = np.arange(calls * batch) % n
    mode = batching.resolve("auto", split.devices)
    kernel = steady_kernel(work.model, work.method, work.max_steps, coordinates, mode, group_size)
    shared = (work.signal(),)
    tail = steady_tail(work)

    def call(k: int) -> KernelOutput:
        sel = lanes[k * batch : (k + 1) * batch]
        return split(kernel, shared, (D[sel], A[sel], P[sel]), tail)

    started = time.perf_counter()
    first = call(0)
    first_s = time.perf_counter() - started
    kept = KernelOutput(*(np.asarray(x)[: min(keep, batch)] for x in _fields(first)))

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    pass_s: list[float] = []
    first_again_s: list[float] = []
    parts: list[KernelOutput] = []
    for _ in range(repeats):
        parts = []
        started = time.perf_counter()
        for k in range(calls):
            t_call = time.perf_counter()
            parts.append(call(k))
            if k == 0:
                first_again_s.append(time.perf_counter() - t_call)
        pass_s.append(time.perf_counter() - started)
    # Step counts and statuses do not change between repeats: take the last pass's.
    per_call = [np.asarray(o.num_accepted) + np.asarray(o.num_rejected) for o in parts]
    steps = np.concatenate(per_call)
    status = np.concatenate([np.asarray(o.status) for o in parts])
    useful = paid = 0.0
    for chunk, out in zip(per_call, parts, strict=True):
        u, p = lane_steps(chunk, devices)
        useful += u
        if mode == "group":  # every lane pays its group's steps
            paid += float(np.asarray(out.paid).sum())
        else:  # under vmap a slice's slowest lane; under map each pays its own
            paid += p if mode == "vmap" else u
    wall = statistics.median(pass_s)
    trajectories = calls * batch
    entry = {
        "coordinates": coordinates,
        "batching": mode,
        "group_size": group_size if mode == "group" else None,
        "batch": batch,
        "devices": devices,
        "calls_per_pass": calls,
        "trajectories": trajectories,
        "wall_s": wall,
        "wall_s_repeats": pass_s,
        "traj_per_s": trajectories / wall,
        "element_steps": int(steps.sum()),
        "element_steps_per_s": float(steps.sum()) / wall,
        "steps_mean": float(steps.mean()),
        "steps_max": int(steps.max()),
        "lockstep_efficiency": useful / paid if paid else 1.0,
        "first_call_s": first_s,
        "compile_s": max(first_s - statistics.median(first_again_s), 0.0),
        "status": status_counts(status[:n]),
    }
    return entry, kept


def _fields(out: KernelOutput) -> tuple:
    return (out.outputs, out.status, out.num_accepted, out.num_rejected, out.paid)


def median_rate(count: int, seconds: list[float]) -> float:
    """count / median(seconds): a throughput that one slow repeat on a shared machine spares."""
    return count / statistics.median(seconds)
