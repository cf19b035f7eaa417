"""What a sweep job will need, from its config alone, and the guard that refuses too much.

`footprint` counts from the job's numbers (axis `num` or `len(values)`, `samples`, tile and
window sizes) without building an axis, a tile or an array, so a job of 10^9 points is refused
in microseconds instead of allocating until `MemoryError`. The file size is an upper bound: the
uncompressed size of every dataset (compression only makes it smaller); the disk must also hold
the room a run keeps beside it (`cylsweep.store.disk.Room`). The memory is what the
driver holds at once: the axes, the `done` mask, the sample times and one window's results on
the host and on the device, plus the fixed cost of JAX and the compiled kernels.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from cylsweep.config.job import JobConfig
from cylsweep.errors import StoreError
from cylsweep.names import CHANNELS
from cylsweep.plan.grid import tile_count
from cylsweep.store.disk import Room, free_bytes, human

#: JAX, XLA and the compiled kernels, with room to spare (docs/performance.md, version 10).
BASE_MEMORY = 1 << 30

#: Bytes a window holds per trajectory sample and channel: float64 on the device, a float64
#: host copy, and the stored dtype while it is written.
WINDOW_COPIES = 3

_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([kKmMgGtT]?)i?[bB]?\s*$")
_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


@dataclass(frozen=True)
class Footprint:
    points: int
    tiles: int
    file_bytes: int
    memory_bytes: int

    def as_dict(self) -> dict[str, int]:
        return {
            "points": self.points,
            "tiles": self.tiles,
            "file_bytes_uncompressed": self.file_bytes,
            "memory_bytes": self.memory_bytes,
        }


def axis_length(axis) -> int:
    return len(axis.values) if axis.values is not None else int(axis.num)


#: Bytes per point of the datasets other than the trajectories: fit (float64) and fit_reason
#: (uint8) per channel, t_fit, solver_pass and done, and per model t_e, status and num_steps.
POINT_BYTES = len(CHANNELS) * (8 + 1) + 8 + 1 + 1 + 2 * (8 + 1 + 8)


def trajectory_bytes(job: JobConfig, points: int) -> int:
    """Stored bytes of the trajectories of `points` points (both models)."""
    if not job.store.trajectories:
        return 0
    itemsize = 4 if job.store.dtype == "float32" else 8
    return 2 * points * job.samples * len(CHANNELS) * itemsize


def footprint(job: JobConfig) -> Footprint:
    shape = (
        len(job.inputs),
        axis_length(job.grid.D),
        axis_length(job.grid.A),
        axis_length(job.grid.P),
    )
    points = shape[0] * shape[1] * shape[2] * shape[3]
    tiles = tile_count(shape, job.tile_size)
    file_bytes = points * POINT_BYTES + trajectory_bytes(job, points) + tiles * 4 * 8
    window = min(points, max(job.window_size, job.tile_size))
    window_bytes = WINDOW_COPIES * 2 * window * job.samples * len(CHANNELS) * 8
    memory = (
        BASE_MEMORY
        + 8 * sum(shape[1:])
        + 2 * points  # the done mask and the pending tiles' mask
        + 8 * shape[0] * job.samples
        + window_bytes
    )
    return Footprint(points=points, tiles=tiles, file_bytes=file_bytes, memory_bytes=memory)


def parse_size(text: str, option: str) -> int:
    """`500M`, `20G`, `1.5T` or a byte count, as bytes."""
    match = _SIZE.match(text)
    if not match:
        raise StoreError(f"{option}: expected a size such as 500M, 20G or 2T, got {text!r}")
    return int(float(match.group(1)) * _UNITS[match.group(2).lower()])


def available_memory() -> int:
    """MemAvailable of /proc/meminfo where there is one, else free physical pages."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def guard(
    job: JobConfig,
    output: Path,
    *,
    max_disk: int | None = None,
    max_memory: int | None = None,
    existing_bytes: int = 0,
) -> Footprint:
    """Refuse, in one line, a job that needs more disk or memory than the limits.

    The limits default to the free space of the output's filesystem (plus `existing_bytes`,
    what a file to be replaced or resumed holds already), which must hold the file and the
    room a run keeps beside it while it writes (`Room.for_file`), and the memory available
    now; `--max-disk` (the file alone) and `--max-memory` set them deliberately.
    """
    need = footprint(job)
    room = Room.for_file(need.file_bytes).total if max_disk is None else 0
    disk_limit = free_bytes(output) + existing_bytes if max_disk is None else max_disk
    memory_limit = available_memory() if max_memory is None else max_memory
    if need.memory_bytes > memory_limit:
        has = "is available" if max_memory is None else "is allowed by --max-memory"
        raise StoreError(
            f"the job needs about {human(need.memory_bytes)} of memory ({need.points:,} points, "
            f"samples {job.samples}, window_size {job.window_size}) and "
            f"{human(memory_limit)} {has}; make the grid, samples or window_size "
            "smaller, or pass --max-memory SIZE to raise the limit"
        )
    if need.file_bytes + room > disk_limit:
        where = output.parent if str(output.parent) else Path(".")
        has = (
            f" and {human(room)} more kept free while it is written; {where} has "
            f"{human(disk_limit)} free"
            if max_disk is None
            else f" and --max-disk allows {human(disk_limit)}"
        )
        raise StoreError(
            f"{output}: the result file may need up to {human(need.file_bytes)} (uncompressed, "
            f"{need.points:,} points){has}; free space, choose another -o, or pass "
            "--max-disk SIZE to raise the limit (compression usually makes the file smaller)"
        )
    return need
