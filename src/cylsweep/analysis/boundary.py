"""A boundary search's file read back (`cylsweep boundary`): the level set's points, its
figure in the FIT map's slices, and its distance to the boundary of a full grid.

The file is a result file of the search's lattice (`cylsweep.run.boundary.lattice_job`)
with only the points solved done; `BoundaryFile` rebuilds the search's samples from it and
locates the level set on their leaf edges (`cylsweep.plan.octree.crossings`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.analysis.worst import SearchSpace
from cylsweep.errors import AnalysisError
from cylsweep.plan import octree
from cylsweep.solve.fit import min_over_channels
from cylsweep.store.layout import FIT_GRADIENT
from cylsweep.store.reader import AXES, ResultFile, load


@dataclass
class BoundaryFile:
    """A boundary search's result file: its search (level, channel, lattice) and record."""

    rf: ResultFile
    search: dict[str, Any]
    record: dict[str, Any] | None

    @classmethod
    def open(cls, path: str | Path) -> BoundaryFile:
        rf = load(path, partial=True)
        search = rf.attribute("boundary_search")
        if search is None:
            raise AnalysisError(
                f"{path}: not a boundary search's file; write one with `cylsweep boundary JOB`"
            )
        return cls(rf, search, rf.attribute("boundary"))

    @property
    def level(self) -> float:
        return float(self.search["level"])

    @property
    def lattice(self) -> octree.Lattice:
        return octree.Lattice.of_search(
            int(self.search["base"]),
            int(self.search["levels"]),
            int(self.search.get("splits", 0)),  # files of searches before the edges' halvings
        )

    @property
    def space(self) -> SearchSpace:
        """The file's box, and the map between its unit cube and (D*, A*, P*)."""
        return SearchSpace.of(self.rf)

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray, tuple[bool, ...]]:
        return self.space.box

    def samples(self, input_index: int) -> octree.Samples:
        """The search's samples of one input, from the file's done points."""
        rf = self.rf
        samples = octree.Samples(self.lattice)
        index = np.argwhere(rf.done[input_index])
        if len(index) == 0:
            return samples
        i = (input_index, *index.T)
        dap = np.column_stack([getattr(rf, a)[index[:, k]] for k, a in enumerate(AXES)])
        value, grad = octree.channel_samples(
            rf.fit[i],
            rf.read(FIT_GRADIENT, (input_index,))[tuple(index.T)],
            self.search["channel"],
            dap,
            self.box,
        )
        samples.put(index, value, grad)
        return samples

    def crossings(self, input_index: int) -> octree.Crossings:
        return octree.crossings(self.samples(input_index), self.level)


def grid_boundary(rf: ResultFile, input_index: int, level: float, channel: str) -> np.ndarray:
    """Unit-cube points where a full grid's FIT crosses `level` (linear along grid lines)."""
    values = (
        rf.values(channel)[input_index]
        if channel != "min"
        else min_over_channels(rf.fit[input_index])
    )
    return octree.grid_crossings(values, level)


def distances(
    adaptive: np.ndarray, grid: np.ndarray, grid_values: np.ndarray, level: float
) -> dict[str, Any]:
    """How far apart two boundaries are, in cells of the grid (`grid_values`, n per axis):

    - from each adaptive point to the grid's level set: |F - level| / |∇F| of the grid's
      trilinear interpolant F at the point (first order);
    - from each grid crossing to the nearest adaptive point (which also counts the parts of
      the grid's boundary the search did not find: farther than 2 cells).
    """
    from scipy.interpolate import RegularGridInterpolator
    from scipy.spatial import cKDTree

    n = np.array(grid_values.shape) - 1
    axes = [np.linspace(0, 1, k + 1) for k in n]
    field = RegularGridInterpolator(axes, grid_values, bounds_error=False, fill_value=np.nan)
    h = 1e-4
    x = np.clip(adaptive, h, 1 - h)
    grad = np.column_stack([(field(x + h * e) - field(x - h * e)) / (2 * h) for e in np.eye(3)])
    cells = grad / n  # per grid cell
    to_grid = np.abs(field(x) - level) / np.linalg.norm(cells, axis=1)
    to_grid = to_grid[np.isfinite(to_grid)]
    tree = cKDTree(adaptive * n)
    to_adaptive, _ = tree.query(grid * n)

    def stats(d: np.ndarray) -> dict[str, float]:
        return {
            "median": float(np.median(d)),
            "p90": float(np.percentile(d, 90)),
            "max": float(np.max(d)),
            "count": len(d),
        }

    return {
        "adaptive_to_grid_cells": stats(to_grid),
        "grid_to_adaptive_cells": stats(to_adaptive),
        "grid_points_farther_than_2_cells": float(np.mean(to_adaptive > 2)),
    }


def draw(bf: BoundaryFile, input_index: int, panels: int = 9) -> Any:
    """The boundary in the FIT map's slices: FIT of the first round's lattice (a full grid)
    at `panels` P* slices, and over each the level set where it crosses that plane (the
    crossings of the plane's leaf edges, as fine as the search went there)."""
    from matplotlib.colors import TwoSlopeNorm

    from cylsweep.analysis.mapdraw import BOUNDS, bar_ticks, cell_edges, cmap, slice_axes
    from cylsweep.plumbing.figures import new_figure

    rf, lat = bf.rf, bf.lattice
    s = lat.stride(0)
    coarse = np.arange(0, lat.n + 1, s)
    fit = rf.fit[input_index][np.ix_(coarse, coarse, coarse)]
    values = (
        min_over_channels(fit)
        if bf.search["channel"] == "min"
        else fit[..., ["s", "v", "p_cap", "p_rod", "f"].index(bf.search["channel"])]
    )
    found = bf.crossings(input_index).points
    slices = np.unique(
        np.linspace(0, len(coarse) - 1, min(panels, len(coarse))).round().astype(int)
    )
    cols = 3
    rows = -(-len(slices) // cols)
    fig = new_figure(3.0 * cols, 2.6 * rows + 0.6)
    used, axs = slice_axes(fig, len(slices), cols, rf.is_log("D"))
    level = bf.level
    low = float(np.nanmin(values)) if np.isfinite(values).any() else level - 10
    # as the FIT maps' scale: the level at the centre, floored at 0 %, up to 100 %
    vmin = min(max(np.floor(low / 10) * 10, 0.0), level - 10)
    norm = TwoSlopeNorm(vmin=vmin, vcenter=level, vmax=max(100.0, level + 1))
    D, A, P = rf.D[coarse], rf.A[coarse], rf.P[coarse]
    d_edges = cell_edges(D, rf.is_log("D"), BOUNDS["D"])
    a_edges = cell_edges(A, rf.is_log("A"), BOUNDS["A"])
    dap = bf.space.from_unit(found)
    mesh = None
    for ax, k in zip(used, slices, strict=True):
        mesh = ax.pcolormesh(d_edges, a_edges, values[:, :, k].T, cmap=cmap(), norm=norm)
        plane = found[:, 2] == coarse[k] / lat.n  # edges along D* and A* in the plane
        ax.plot(dap[plane, 0], dap[plane, 1], "k.", ms=1.5)
        ax.set_title(f"P* = {P[k]:.3g}", fontsize=8)
    if mesh is not None:
        bar = fig.colorbar(mesh, ax=axs, label=f"FIT {bf.search['channel']} [%]", shrink=0.8)
        bar.set_ticks(bar_ticks(norm.vmin, level, norm.vmax))
    record = bf.record or {}
    points = next(
        (r["points"] for r in record.get("inputs", []) if r["input"] == input_index), None
    )
    fig.suptitle(
        f"FIT = {level:g} % ({bf.search['channel']}), {rf.input_label(input_index)}: "
        f"the level set in each slice (dots), from {points} adaptive points; colours: "
        f"the first round's {len(coarse)}^3 lattice",
        fontsize=8,
    )
    return fig
