"""The local executor: all local devices, in this process.

An exception in a tile stops the run; the file resumes.
"""

from __future__ import annotations

from typing import Any

from cylsweep.engine.devices import describe, sweep_devices
from cylsweep.engine.engine import Engine
from cylsweep.plan.grid import Tile
from cylsweep.plan.resolve import Plan
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.run.executors.base import TileFailure, Write


class LocalExecutor:
    """All local devices, in this process."""

    kind = "local"

    def __init__(self, devices: list[Any] | None = None):
        self.devices = devices or sweep_devices()

    def provenance(self) -> dict[str, str]:
        return {"executor": "local", "cluster": "", "devices": describe(self.devices)}

    def run(
        self, plan: Plan, todo: list[Tile], write: Write, progress: ProgressMeter = NO_PROGRESS
    ) -> list[TileFailure]:
        Engine(plan, self.devices, progress=progress).run(todo, write)
        return []

    def close(self) -> None:
        pass
