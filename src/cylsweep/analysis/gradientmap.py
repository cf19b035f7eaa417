"""Maps of the FIT's derivatives (a file of `sensitivities: true`): how fast the FIT changes
at each grid point, and which parameter changes it most (`cylsweep fitmap --gradients`).

- |∇FIT| in % per grid cell: the gradient along each axis's own coordinate (log10 for a
  logspace axis) times the grid's spacing there, so that a value of 5 means the FIT moves
  about 5 % from one grid point to the next; drawn on a log scale.
- the dominant parameter: the coordinate along which the FIT would change most across the
  whole box, to first order (|∂FIT/∂u_k| times the box's extent in u_k).

Points whose derivatives are not given (`gradient_reason` not ok, undefined FIT, not done)
are grey; the P* slices drawn are the FIT maps' (`fitmap.panel_indices`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.analysis.fitmap import panel_indices
from cylsweep.analysis.worst import SearchSpace
from cylsweep.errors import AnalysisError
from cylsweep.store.layout import FIT_GRADIENT
from cylsweep.store.reader import ResultFile

#: The derivatives' coordinates as the figures name them.
PARAMETER_LABELS = ("log10 D*", "A*", "log10 P*")
DOMINANT_COLOURS = ("#1b9e77", "#d95f02", "#7570b3")


def gradients(rf: ResultFile, input_index: int, channel: str) -> np.ndarray:
    """(D, A, P, 3) ∂FIT/∂u along each axis's own coordinate (log10 where logspace), NaN
    where not given; "min" is the gradient of the channel with the lowest FIT."""
    from cylsweep.solve.fit import channel_and_gradient
    from cylsweep.solve.tangent import gradient_along

    if not rf.has(FIT_GRADIENT):
        raise AnalysisError(
            f"{rf.path} holds no derivatives; run its job with `sensitivities: true`"
        )
    grad = rf.read(FIT_GRADIENT, (input_index,))  # (D, A, P, channel, 3)
    _, g = channel_and_gradient(rf.fit[input_index], grad, channel)
    g = np.where(rf.done[input_index][..., None], g, np.nan)
    mesh = np.stack(np.meshgrid(rf.D, rf.A, rf.P, indexing="ij"), -1)
    log = SearchSpace.of(rf).log
    return gradient_along(g.reshape(-1, 3), mesh.reshape(-1, 3), log).reshape(g.shape)


def per_cell(rf: ResultFile, g: np.ndarray) -> np.ndarray:
    """|∇FIT| in % per grid cell (D, A, P)."""
    return np.linalg.norm(g * SearchSpace.of(rf).spacing, axis=-1)


def dominant(rf: ResultFile, g: np.ndarray) -> np.ndarray:
    """(D, A, P) index of the coordinate that moves the FIT most across the box; -1 where
    the gradient is not given."""
    space = SearchSpace.of(rf)
    extent = space.upper - space.lower
    moved = np.abs(g) * extent
    known = np.isfinite(moved).all(-1)
    return np.where(known, np.argmax(np.where(np.isfinite(moved), moved, -1), axis=-1), -1)


def draw(rf: ResultFile, input_index: int, channel: str, what: str) -> Any:
    """The figure of `what` ("gradient" or "dominant") for one input and channel."""
    from matplotlib.colors import ListedColormap, LogNorm

    from cylsweep.analysis.mapdraw import BOUNDS, cell_edges, slice_axes
    from cylsweep.plumbing.figures import new_figure

    g = gradients(rf, input_index, channel)
    panels = panel_indices(len(rf.P), None)
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig = new_figure(2.6 * cols + 1.0, 2.3 * rows + 0.7)
    used, axs = slice_axes(fig, len(panels), cols, rf.is_log("D"))
    if what == "gradient":
        values = per_cell(rf, g)
        finite = values[np.isfinite(values) & (values > 0)]
        lo, hi = (finite.min(), finite.max()) if len(finite) else (1e-3, 1.0)
        style: dict[str, Any] = {
            "cmap": "viridis",
            "norm": LogNorm(vmin=lo, vmax=max(hi, lo * 10)),
        }
        label = f"|∇FIT {channel}| [% per grid cell]"
    else:
        values = dominant(rf, g).astype(float)
        values[values < 0] = np.nan
        style = {"cmap": ListedColormap(DOMINANT_COLOURS), "vmin": -0.5, "vmax": 2.5}
        label = "parameter that moves the FIT most"

    d_edges = cell_edges(rf.D, rf.is_log("D"), BOUNDS["D"])
    a_edges = cell_edges(rf.A, rf.is_log("A"), BOUNDS["A"])  # A* ends at 1
    mesh = None
    for ax, k in zip(used, panels, strict=True):
        ax.set_facecolor("0.8")  # not given
        mesh = ax.pcolormesh(d_edges, a_edges, values[:, :, k].T, shading="flat", **style)
        ax.set_title(f"P* = {rf.P[k]:.3g}", fontsize=8)
    bar = fig.colorbar(mesh, ax=axs, label=label, shrink=0.8)
    if what == "dominant":
        bar.set_ticks([0, 1, 2], labels=list(PARAMETER_LABELS))
    shown = f"{len(panels)} of {len(rf.P)} P* slices" if len(panels) < len(rf.P) else "all P*"
    fig.suptitle(
        f"{'|∇FIT|' if what == 'gradient' else 'dominant parameter'} ({channel}), "
        f"{rf.input_label(input_index)}; {shown}; grey: derivative not given",
        fontsize=8,
    )
    return fig


def figure_stem(out_dir: Path, what: str, channel: str, input_index: int) -> Path:
    return out_dir / f"{what}_{channel}_input{input_index}"


def write(
    rf: ResultFile,
    out_dir: Path,
    maps: list[tuple[int, str]],
    formats: tuple[str, ...],
) -> list[Path]:
    """Both figures of every (input, channel) of `maps`; the paths written."""
    from cylsweep.plumbing.figures import save

    written: list[Path] = []
    for i, channel in maps:
        for what in ("gradient", "dominant"):
            fig = draw(rf, i, channel, what)
            written += save(fig, figure_stem(out_dir, what, channel, i), formats)
    return written
