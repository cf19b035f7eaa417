"""What every executor is: the protocol the runner uses, and what it reports back.

An executor takes the plan and the pending tiles and hands each finished `TileResult` to the
runner's `write`, in the runner's thread, so the driver stays the only writer of the result
file whatever the executor.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from cylsweep.plan.grid import Tile
from cylsweep.plan.records import TileResult
from cylsweep.plan.resolve import Plan
from cylsweep.progress import NO_PROGRESS, ProgressMeter


@dataclass(frozen=True)
class TileFailure:
    """A tile given up on after its attempts; its points stay not done."""

    tile: int
    input: int
    attempts: int
    error: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "tile": self.tile,
            "input": self.input,
            "attempts": self.attempts,
            "error": self.error,
        }


Write = Callable[[TileResult], None]


class Executor(Protocol):
    """What the runner needs from an executor."""

    kind: str

    def provenance(self) -> dict[str, str]:
        """`executor`, `cluster` and `devices`, as the result file records them."""
        ...

    def run(
        self, plan: Plan, todo: list[Tile], write: Write, progress: ProgressMeter = NO_PROGRESS
    ) -> list[TileFailure]:
        """Solve `todo`, calling `write` in this thread as each tile finishes, and telling
        `progress` what the executor can tell: points as they finish inside a window
        (`solved`) and kernels as they are prepared (`stage`), where that happens in this
        process. The runner tells it of the tiles written."""
        ...

    def solve_points(
        self,
        plan: Plan,
        input_index: int,
        points: tuple[np.ndarray, np.ndarray, np.ndarray],
        progress: ProgressMeter = NO_PROGRESS,
    ) -> dict[str, np.ndarray]:
        """The per-point variables and derivatives at arbitrary points (D, A, P) of one input
        of `plan`, as `cylsweep.engine.tangents.solve_with_tangents` gives them: what an
        adaptive search (`cylsweep.run.boundary`) asks for, round by round."""
        ...

    def close(self) -> None: ...


def default_workers() -> int:
    """One worker process per usable core."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1
