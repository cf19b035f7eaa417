"""The result file's table of contents: every variable, its dimensions, type, fill and meaning.

The writer creates the file from this table (`cylsweep.store.writer`), and the readers (the
analysis, the summary, the benchmark) name variables through it, so a name, a dimension or a
fill value is written down once. The file follows netCDF-4 conventions through HDF5 dimension
scales, so that `xarray.open_dataset(path, engine="h5netcdf")` shows named dimensions:

    model (2), input, D, A, P, channel (5), sample, tile, and parameter (3) in a file of a job
    with `sensitivities: true`

A variable's `source` says where its values come from: `tile` variables are the fields of an
engine's `TileData` (one block of the grid at a time), `tile_stats` those of its `TileStats`
(one value per tile, under the name `tile_<field>`), `layout` ones are written at creation,
and `done` marks the points written completely.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import h5py
import numpy as np

from cylsweep.codes import PARAMETERS, FitReason, GradientReason, Status, flag_attributes
from cylsweep.names import CHANNELS, MODELS
from cylsweep.plan.grid import Grid, Tile

if TYPE_CHECKING:
    from cylsweep.plan.resolve import Plan

FORMAT_VERSION = "1"
STRING = h5py.string_dtype(encoding="utf-8")

#: The fill of `status` where no solve has written yet.
STATUS_UNSET = 255

#: The dtype of each dimension's coordinate variable (a dimension scale of its name).
COORDINATES: dict[str, Any] = {
    "model": STRING,
    "input": np.int32,
    "D": np.float64,
    "A": np.float64,
    "P": np.float64,
    "channel": STRING,
    "sample": np.int32,
    "tile": np.int32,
    "parameter": STRING,
}

#: The dimensions only a job with `sensitivities: true` has.
SENSITIVITY_DIMENSIONS = ("parameter",)

POINT = ("input", "D", "A", "P")
PER_MODEL = ("model", *POINT)

AXIS_LONG_NAMES = {
    "D": "D* = D sqrt(L/(M b A_cap))",
    "A": "A* = A_rod/A_cap",
    "P": "P* = P/b",
}
CHANNEL_UNITS = {"s": "L", "v": "L/T_s", "p_cap": "b", "p_rod": "b", "f": "b A_cap"}
CHANNEL_NAMES = {
    "s": "piston displacement",
    "v": "piston velocity",
    "p_cap": "cap-side pressure",
    "p_rod": "rod-side pressure",
    "f": "driving force",
}

Source = Literal["layout", "tile", "tile_stats", "done"]


@dataclass(frozen=True)
class Variable:
    """One dataset of the result file."""

    name: str
    dims: tuple[str, ...]
    dtype: Any
    fill: Any
    long_name: str
    source: Source
    units: str | None = None
    attrs: dict[str, Any] = field(default_factory=dict)

    def cf_attributes(self, dtype: Any) -> dict[str, Any]:
        """The variable's attributes: long_name, units, `_FillValue` (numeric variables but
        `done`, whose 0 is a value; in the variable's dtype, so CF readers mask unwritten
        values) and its own."""
        out: dict[str, Any] = {"long_name": self.long_name}
        if self.units is not None:
            out["units"] = self.units
        if self.source != "done" and np.dtype(dtype).kind in "fiu":
            out["_FillValue"] = np.array(self.fill, dtype=dtype)
        return out | self.attrs

    @property
    def chunked(self) -> bool:
        """Written tile by tile: chunked like a tile, compressed and checksummed."""
        return self.source in ("tile", "done")

    @property
    def per_model(self) -> bool:
        return self.dims[0] == "model"

    def region(self, tile: Tile) -> tuple:
        """The index of `tile`'s block in this variable."""
        return (slice(None), *tile.region) if self.per_model else tile.region


TIME = Variable(
    "time", ("input", "sample"), np.float64, np.nan, "time t* (in units of T_s)", "layout", "1"
)
INPUT_SPEC = Variable("input_spec", ("input",), STRING, "", "test input (JSON)", "layout")
T_U = Variable(
    "T_u", ("input",), np.float64, np.nan, "test period T_u* (in units of T_s)", "layout", "1"
)
UNITS = Variable(
    "channel_units", ("channel",), STRING, "", "the scale each channel is in units of", "layout"
)
FIT = Variable(
    "fit",
    (*POINT, "channel"),
    np.float64,
    np.nan,
    "FIT of the candidate model against the reference model",
    "tile",
    "percent",
)
FIT_REASON = Variable(
    "fit_reason",
    (*POINT, "channel"),
    np.uint8,
    255,
    "why the FIT is what it is",
    "tile",
    attrs=flag_attributes(FitReason),
)
T_FIT = Variable(
    "t_fit",
    POINT,
    np.float64,
    np.nan,
    "T_e: end of the FIT window (earliest t_e of the two models, in units of T_s)",
    "tile",
    "1",
)
T_E = Variable(
    "t_e",
    PER_MODEL,
    np.float64,
    np.nan,
    "end of numerical existence t_e (in units of T_s)",
    "tile",
    "1",
)
STATUS = Variable(
    "status",
    PER_MODEL,
    np.uint8,
    STATUS_UNSET,
    "how the solve ended",
    "tile",
    attrs=flag_attributes(Status),
)
NUM_STEPS = Variable(
    "num_steps", PER_MODEL, np.int64, -1, "solver steps (accepted and rejected)", "tile"
)
SOLVER_PASS = Variable(
    "solver_pass",
    POINT,
    np.uint8,
    255,
    "which solver produced the point",
    "tile",
    attrs={
        "flag_values": np.array([0, 1], dtype=np.uint8),
        "flag_meanings": "primary stiff_fallback",
    },
)
TRAJECTORIES = Variable(
    "trajectories",
    (*PER_MODEL, "sample", "channel"),
    None,  # the job's `store.dtype`
    np.nan,
    "sampled outputs, NaN after t_e (each channel in units of its scale, channel_units)",
    "tile",
    "1",
    attrs={"coordinates": "time"},
)
FIT_GRADIENT = Variable(
    "fit_gradient",
    (*POINT, "channel", "parameter"),
    np.float64,
    np.nan,
    "derivative of the FIT along each parameter (forward-mode, through the pair solve)",
    "tile",
    "percent",
    attrs={"comment": "NaN where gradient_reason is not ok or the FIT is undefined"},
)
T_E_GRADIENT = Variable(
    "t_e_gradient",
    (*PER_MODEL, "parameter"),
    np.float64,
    np.nan,
    "derivative of t_e along each parameter (in units of T_s), where the model left the domain",
    "tile",
    "1",
    attrs={"comment": "NaN where the model did not leave the domain or gradient_reason is not ok"},
)
GRADIENT_REASON = Variable(
    "gradient_reason",
    POINT,
    np.uint8,
    255,
    "why the derivatives are what they are",
    "tile",
    attrs=flag_attributes(GradientReason),
)
#: The variables of `sensitivities: true`, and the dimension they add.
SENSITIVITY_VARIABLES = (FIT_GRADIENT, T_E_GRADIENT, GRADIENT_REASON)
DONE = Variable("done", POINT, np.uint8, 0, "point written completely (set after its data)", "done")
TILE_LOCKSTEP_EFFICIENCY = Variable(
    "tile_lockstep_efficiency",
    ("tile",),
    np.float64,
    np.nan,
    "useful / paid lane-steps of the primary batches of the tile's window",
    "tile_stats",
)
TILE_WALL_S = Variable(
    "tile_wall_s",
    ("tile",),
    np.float64,
    np.nan,
    "solve time of the tile's window, shared out by point count",
    "tile_stats",
)
TILE_MAX_STEPS = Variable(
    "tile_max_steps", ("tile",), np.int64, -1, "largest step count in the tile", "tile_stats"
)
TILE_FALLBACK_POINTS = Variable(
    "tile_fallback_points",
    ("tile",),
    np.int64,
    -1,
    "points re-solved by the stiff fallback",
    "tile_stats",
)

#: Every variable but the coordinates, in the order they are created.
VARIABLES: tuple[Variable, ...] = (
    TIME,
    INPUT_SPEC,
    T_U,
    UNITS,
    FIT,
    FIT_REASON,
    T_FIT,
    T_E,
    STATUS,
    NUM_STEPS,
    SOLVER_PASS,
    TRAJECTORIES,
    *SENSITIVITY_VARIABLES,
    DONE,
    TILE_LOCKSTEP_EFFICIENCY,
    TILE_WALL_S,
    TILE_MAX_STEPS,
    TILE_FALLBACK_POINTS,
)

#: What a tile writes: its block of each `tile` variable, then its `tile_stats` entries.
TILE_VARIABLES = tuple(v for v in VARIABLES if v.source == "tile")
TILE_STATS_VARIABLES = tuple(v for v in VARIABLES if v.source == "tile_stats")


def stats_field(variable: Variable) -> str:
    """The `TileStats` field a `tile_stats` variable holds."""
    return variable.name.removeprefix("tile_")


@dataclass(frozen=True)
class Layout:
    """Everything needed to create the file."""

    grid: Grid
    tiles: Sequence[Tile]
    block: tuple[int, int, int]
    samples: int
    times: np.ndarray  # (input, sample), T_s units
    input_specs: list[dict[str, Any]]
    axis_spacing: dict[str, str]
    trajectories: bool
    dtype: str
    compression: str | None
    sensitivities: bool = False

    @classmethod
    def of(cls, plan: Plan) -> Layout:
        job = plan.job
        return cls(
            grid=plan.grid,
            tiles=plan.tiles,
            block=plan.block,
            samples=job.samples,
            times=plan.times,
            input_specs=[spec.model_dump() for spec in job.inputs],
            axis_spacing={k: getattr(job.grid, k).kind for k in ("D", "A", "P")},
            trajectories=job.store.trajectories,
            dtype=job.store.dtype,
            compression=None if job.store.compression == "none" else job.store.compression,
            sensitivities=job.sensitivities,
        )

    def variables(self) -> tuple[Variable, ...]:
        """The variables of this file: `trajectories` only if the job keeps them, the
        derivatives only if it asks for them."""
        return tuple(
            v
            for v in VARIABLES
            if (v is not TRAJECTORIES or self.trajectories)
            and (v not in SENSITIVITY_VARIABLES or self.sensitivities)
        )

    def coordinates(self) -> tuple[str, ...]:
        """The dimensions of this file, each a coordinate variable."""
        return tuple(
            d for d in COORDINATES if self.sensitivities or d not in SENSITIVITY_DIMENSIONS
        )

    def sizes(self) -> dict[str, int]:
        """The length of each dimension."""
        grid = self.grid
        return {
            "model": len(MODELS),
            "input": grid.n_inputs,
            "D": len(grid.D),
            "A": len(grid.A),
            "P": len(grid.P),
            "channel": len(CHANNELS),
            "sample": self.samples,
            "tile": len(self.tiles),
            "parameter": len(PARAMETERS),
        }

    def datasets(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Every dataset of this file, coordinates first: its shape and dtype."""
        sizes = self.sizes()
        out = {name: ((sizes[name],), np.dtype(COORDINATES[name])) for name in self.coordinates()}
        for v in self.variables():
            dtype = self.dtype if v is TRAJECTORIES else v.dtype
            out[v.name] = (tuple(sizes[d] for d in v.dims), np.dtype(dtype))
        return out
