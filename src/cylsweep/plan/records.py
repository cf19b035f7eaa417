"""What solving a tile gives: its data, shaped like its block, and how it was solved.

These records sit below both the engine, which fills them, and the result file's writer,
which stores them (`cylsweep.store.layout` names a variable for each field), so that the
file's format does not depend on the solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cylsweep.plan.grid import Tile


@dataclass
class TileData:
    """A tile's results, shaped like its block, per model in `MODELS` order. Each field fills
    the result file's variable of that name (`cylsweep.store.layout`)."""

    fit: np.ndarray  # (bD, bA, bP, channel)
    fit_reason: np.ndarray  # (bD, bA, bP, channel)
    t_fit: np.ndarray  # (bD, bA, bP)
    solver_pass: np.ndarray  # (bD, bA, bP)
    t_e: np.ndarray  # (model, bD, bA, bP)
    status: np.ndarray  # (model, bD, bA, bP)
    num_steps: np.ndarray  # (model, bD, bA, bP)
    trajectories: np.ndarray  # (model, bD, bA, bP, sample, channel), the job's store dtype
    # The derivatives of `sensitivities: true` (None without), along (log10 D*, A*, log10 P*).
    fit_gradient: np.ndarray | None = None  # (bD, bA, bP, channel, 3)
    t_e_gradient: np.ndarray | None = None  # (model, bD, bA, bP, 3)
    gradient_reason: np.ndarray | None = None  # (bD, bA, bP)


@dataclass
class TileStats:
    """How a tile's window was solved; each field is the file's `tile_<field>` variable."""

    lockstep_efficiency: float
    wall_s: float
    max_steps: int
    fallback_points: int


@dataclass
class TileResult:
    """One solved tile: which, its data and its stats."""

    tile: Tile
    data: TileData
    stats: TileStats
