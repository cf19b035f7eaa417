"""The local executor: all local devices, in this process.

An exception in a tile stops the run; the file resumes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cylsweep.engine.devices import describe, sweep_devices
from cylsweep.engine.engine import Engine
from cylsweep.engine.tangents import solve_with_tangents
from cylsweep.plan.grid import Tile
from cylsweep.plan.resolve import Plan
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.run.executors.base import TileFailure, Write


class LocalExecutor:
    """All local devices, in this process."""

    kind = "local"

    def __init__(self, devices: list[Any] | None = None):
        self.devices = devices or sweep_devices()
        self._engines: dict[str, Engine] = {}

    def provenance(self) -> dict[str, str]:
        return {"executor": "local", "cluster": "", "devices": describe(self.devices)}

    def run(
        self, plan: Plan, todo: list[Tile], write: Write, progress: ProgressMeter = NO_PROGRESS
    ) -> list[TileFailure]:
        Engine(plan, self.devices, progress=progress).run(todo, write)
        return []

    def solve_points(
        self,
        plan: Plan,
        input_index: int,
        points: tuple[np.ndarray, np.ndarray, np.ndarray],
        progress: ProgressMeter = NO_PROGRESS,
    ) -> dict[str, np.ndarray]:
        """The per-point variables and derivatives at arbitrary points (D, A, P) of one input
        (`cylsweep.engine.tangents.solve_with_tangents`)."""
        engine = self._engines.get(plan.hash)
        if engine is None:
            engine = self._engines[plan.hash] = Engine(plan, self.devices, progress=progress)
        return solve_with_tangents(engine, input_index, *points)

    def close(self) -> None:
        pass
