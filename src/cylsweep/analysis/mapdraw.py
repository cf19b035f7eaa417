"""Drawing one FIT map from plain arrays: the part of `fitmap` that may run in a worker.

`fitmap.map_spec` reads a result file into a `MapSpec` (numbers, masks and the title);
`draw` turns it into a figure and `render` into the bytes of its files. Nothing here needs
JAX or the result file, so `drawpool` can draw maps in processes that import only this
module, numpy and matplotlib: keep it so (its imports are checked by a test).

The layout is fixed: each margin is known in inches from the font sizes, so no layout engine
runs when a figure is saved (constrained layout took two thirds of the time of a save, and
ran again for every format). Log axes carry a tick per decade and no minor ticks between
decades (hundreds of them per figure cost more than they showed). Maps of one layout are
drawn one after the other into one figure (`MapCanvas`, `render_many`), so that its axes
and their ticks are made once.

What a map shows is said on it: the colour bar has a tick at its centre (90 %), the axes end
at the bounds that D* and A* cannot cross (`BOUNDS`: the cells at a bound are cut there),
and a figure that shows only some of the P* slices says which (`slice_note`).
"""

from __future__ import annotations

import textwrap
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import ListedColormap, TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.ticker import LogLocator, NullFormatter, NullLocator

from cylsweep.plumbing.figures import PLAIN, figure_bytes, new_figure

#: The version of the maps' look: part of the key under which drawn maps are reused, so
#: raise it with any change to what a map shows.
LOOK = 3

#: How a done point without a FIT is drawn: hatched, over a grey darker than the one of the
#: points not done.
UNDEFINED_STYLE = {"face": "0.55", "hatch": "////", "edge": "0.15"}
#: The `gid`s (and SVG ids), less the suffix `-P<P* index>`, of each panel's hatched cells and
#: ringed points, so that they can be found and counted in a figure.
UNDEFINED_GID = "fit-undefined"
PARTLY_GID = "fit-partly-undefined"
#: The marks of the points where the two models do not both exist over the whole test
#: period, and (for "min") of those where some channel's FIT is undefined.
OUTSIDE_MARK = {"marker": "x", "s": 7, "c": "0.15", "linewidths": 0.5}
PARTLY_MARK = {"marker": "o", "s": 30, "facecolors": "none", "edgecolors": "k", "linewidths": 0.8}
WORST_MARK = {
    "marker": "*",
    "s": 90,
    "facecolor": "white",
    "edgecolor": "red",
    "linewidths": 1.0,
}

#: The bounds that each drawn axis cannot cross (A* = A_rod/A_cap lies in (0, 1], D* > 0): the
#: cells' edges, half a cell beyond the first and last grid values, are clipped to them.
BOUNDS = {"D": (0.0, np.inf), "A": (0.0, 1.0)}
#: The round steps between the colour bar's ticks (times a power of ten): the least that
#: makes at most `BAR_TICKS` ticks on a side of the centre.
STEPS = (1.0, 2.0, 2.5, 3.0, 5.0)
BAR_TICKS = 3

#: The fixed layout, in inches: panels, the gaps between them, and the margins that hold the
#: tick labels and axis labels (10 pt), the panel titles (12 pt), the colour bar and its
#: labels, and each line of the figure title (8 pt).
PANEL_SIZE = (2.15, 1.95)
GAP = (0.22, 0.42)  # between columns; between rows (a panel title)
GAP_TICKS = 0.45  # more between rows when a panel above an empty slot shows its D* ticks
MARGIN = {"left": 0.62, "bottom": 0.52, "right": 1.05, "top": 0.38}
LABEL_OFFSET = (0.36, 0.45)  # of the D* label below its panel, of the A* label left of it
TITLE_LINE = 0.135
TITLE_SIZE = 8
#: Points between a panel and its title: room for a star at the top bound (A* = 1).
TITLE_PAD = 9.0
BAR = {"gap": 0.25, "width": 0.17, "shrink": 0.9}
#: Most characters a title line holds per inch of figure width at 8 pt (DejaVu Sans).
TITLE_CHARS_PER_INCH = 17


@dataclass(frozen=True)
class GridAxes:
    """The grid values of D*, A* and P*, and whether D* and A* are drawn on a log scale."""

    D: np.ndarray
    A: np.ndarray
    P: np.ndarray
    d_log: bool
    a_log: bool


@dataclass(frozen=True)
class MapSpec:
    """Everything one map draws, as plain arrays laid out (D, A, P).

    `values` is NaN where the FIT is undefined or the point not done; `undefined`, `partly`
    and `outside` are the hatched, ringed and crossed points; `worst` the (D, A, P) index
    of the star; `norm` the colour scale's (vmin, vcenter, vmax); `name` the file stem.
    """

    name: str
    grid: GridAxes
    panels: tuple[int, ...]
    values: np.ndarray
    undefined: np.ndarray
    partly: np.ndarray
    outside: np.ndarray
    worst: tuple[int, int, int] | None
    norm: tuple[float, float, float]
    contour_level: float
    title: str


def cell_edges(
    values: np.ndarray, log: bool, bounds: tuple[float, float] = (-np.inf, np.inf)
) -> np.ndarray:
    """Cell boundaries around grid values: midpoints, geometric on a log axis; the outer
    edges clipped to `bounds` (those of the variable, see `BOUNDS`)."""
    v = np.log10(values) if log else np.asarray(values, dtype=float)
    if len(v) == 1:
        half = 0.5 if log else max(abs(v[0]) * 0.05, 0.05)
        edges = np.array([v[0] - half, v[0] + half])
    else:
        mid = (v[1:] + v[:-1]) / 2
        edges = np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])
    edges = 10.0**edges if log else edges
    return np.clip(edges, *bounds)


def slice_note(grid: GridAxes, panels: list[int] | tuple[int, ...]) -> str:
    """The line that says which P* slices a figure shows, where it shows only some ("8 of 12
    P* slices shown: P* = ..."); "" where it shows them all."""
    if len(panels) >= len(grid.P):
        return ""
    shown = ", ".join(f"{grid.P[p]:.3g}" for p in panels)
    return f"{len(panels)} of {len(grid.P)} P* slices shown: P* = {shown}"


def heading(title: str, grid: GridAxes, panels: list[int] | tuple[int, ...]) -> str:
    """The figure title: `title`, and the slice note (`slice_note`) where there is one."""
    note = slice_note(grid, panels)
    return f"{title}\n{note}" if note else title


def bar_ticks(vmin: float, vcenter: float, vmax: float) -> list[float]:
    """Ticks of a two-slope colour bar: its centre, and on each side at most `BAR_TICKS` round
    steps from it; an end of the bar is ticked too unless a tick is within a third of a step."""

    def side(end: float) -> list[float]:
        span = abs(end - vcenter)
        if not span > 0:
            return []
        power = 10.0 ** np.floor(np.log10(span / BAR_TICKS))
        step = next(
            s * f for f in (power, 10 * power) for s in STEPS if span / (s * f) <= BAR_TICKS
        )
        n = int(np.floor(span / step + 1e-9))
        out = [vcenter + np.sign(end - vcenter) * k * step for k in range(1, n + 1)]
        if span - n * step > step / 3:
            out.append(end)
        return out

    return sorted({round(float(t), 12) for t in [vcenter, *side(vmin), *side(vmax)]})


def hatch_cells(
    ax: Any, d_edges: np.ndarray, a_edges: np.ndarray, mask: np.ndarray, gid: str
) -> Any:
    """The cells of a (D, A) `mask` hatched (`UNDEFINED_STYLE`); the artist, `gid` its id."""
    # pcolor leaves the masked cells out, so only the undefined ones are hatched
    hatched = np.ma.masked_array(np.zeros(mask.T.shape), mask=~mask.T)
    return ax.pcolor(
        d_edges,
        a_edges,
        hatched,
        cmap=ListedColormap([UNDEFINED_STYLE["face"]]),
        hatch=UNDEFINED_STYLE["hatch"],
        edgecolor=UNDEFINED_STYLE["edge"],
        linewidth=0,
        gid=gid,
        zorder=2,
    )


def wrap_title(title: str, width_in: float) -> str:
    """`title` with each line wrapped to the width of the figure."""
    chars = max(40, int(width_in * TITLE_CHARS_PER_INCH))
    return "\n".join(textwrap.fill(line, chars) for line in title.split("\n"))


def _log_ticks(axis: Any) -> None:
    # Labels at every decade up to about 4 decades, else at every other one (as the
    # default did in the constrained layout); the default minor locator puts 8 ticks in
    # every decade of every panel: one at each decade the labels skip is all they showed.
    axis.set_major_locator(LogLocator(base=10.0, numticks=5))
    axis.set_minor_locator(LogLocator(base=10.0, subs=(1.0,), numticks=30))
    axis.set_minor_formatter(NullFormatter())  # the log scale's would label each decade


@dataclass
class PanelGrid:
    """A figure of D* x A* panels, one per chosen P* index, up to four a row, in the fixed
    layout: the axes scaled, titled and labelled, the unused slots left empty, a colour bar's
    axes at the right, the title on top (with the slice note, `heading`). The axes end at the
    cells' outer edges, clipped to the variables' `BOUNDS`. The callers draw into `panels`."""

    fig: Any
    axes: np.ndarray
    panels: list[tuple[Any, int]]  # (axes, P* index) of each panel drawn
    d_edges: np.ndarray
    a_edges: np.ndarray
    cax: Any
    grid: GridAxes
    heading: Any  # the figure title's Text

    @classmethod
    def of(cls, grid: GridAxes, panels: list[int] | tuple[int, ...], title: str) -> PanelGrid:
        n = len(panels)
        cols = min(4, n)
        rows = int(np.ceil(n / cols))
        partial = n % cols != 0 and rows > 1
        pw, ph = PANEL_SIZE
        gap_x, gap_y = GAP[0], GAP[1] + (GAP_TICKS if partial else 0.0)
        width = MARGIN["left"] + cols * pw + (cols - 1) * gap_x + MARGIN["right"]
        title = wrap_title(heading(title, grid, panels), width)
        top = MARGIN["top"] + TITLE_LINE * (title.count("\n") + 1)
        height = top + rows * ph + (rows - 1) * gap_y + MARGIN["bottom"]
        fig = new_figure(width, height, layout=None)
        fig.subplots_adjust(
            left=MARGIN["left"] / width,
            right=(width - MARGIN["right"]) / width,
            bottom=MARGIN["bottom"] / height,
            top=(height - top) / height,
            wspace=gap_x / pw,
            hspace=gap_y / ph,
        )
        axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False))
        drawn = []
        for k, ax in enumerate(axes.flat):
            if k >= n:
                ax.set_visible(False)
                continue
            p = panels[k]
            ax.set_xscale("log" if grid.d_log else "linear")
            ax.set_yscale("log" if grid.a_log else "linear")
            # a fixed y: matplotlib otherwise measures every tick label to place the title
            ax.set_title(f"P* = {grid.P[p]:.3g}", y=1.0, pad=TITLE_PAD)
            # fixed label places: matplotlib otherwise measures the tick labels of every
            # panel that shares the axis to place each label
            if k % cols == 0:
                ax.set_ylabel("A*")
                ax.yaxis.set_label_coords(-LABEL_OFFSET[1] / pw, 0.5)
            if k // cols == rows - 1 or k + cols >= n:
                ax.set_xlabel("D*")
                ax.xaxis.set_label_coords(0.5, -LABEL_OFFSET[0] / ph)
                ax.xaxis.set_tick_params(which="both", labelbottom=True)
            drawn.append((ax, p))
        for axis in (axes.flat[0].xaxis, axes.flat[0].yaxis):
            if axis.get_scale() == "log":
                _log_ticks(axis)  # the axes are shared: one locator serves every panel
        bar_h = rows * ph + (rows - 1) * gap_y
        x0 = width - MARGIN["right"] + BAR["gap"]
        y0 = MARGIN["bottom"] + bar_h * (1 - BAR["shrink"]) / 2
        cax = fig.add_axes(
            (x0 / width, y0 / height, BAR["width"] / width, bar_h * BAR["shrink"] / height)
        )
        text = fig.suptitle(title, fontsize=TITLE_SIZE, y=1 - 0.06 / height, va="top", **PLAIN)
        d_edges = cell_edges(grid.D, grid.d_log, BOUNDS["D"])
        a_edges = cell_edges(grid.A, grid.a_log, BOUNDS["A"])
        for ax, _ in drawn:  # the cells' edges, whatever is drawn (and removed) later
            ax.set_xlim(d_edges[[0, -1]])
            ax.set_ylim(a_edges[[0, -1]])
            ax.set_autoscale_on(False)
        return cls(fig, axes, drawn, d_edges, a_edges, cax, grid, text)

    def retitle(self, panels: list[int] | tuple[int, ...], title: str) -> None:
        """Show other P* slices (as many) and another figure title."""
        for (ax, _), p in zip(self.panels, panels, strict=True):
            ax.set_title(f"P* = {self.grid.P[p]:.3g}", y=1.0, pad=TITLE_PAD)
        self.panels = [(ax, p) for (ax, _), p in zip(self.panels, panels, strict=True)]
        self.heading.set_text(
            wrap_title(heading(title, self.grid, panels), self.fig.get_figwidth())
        )

    def colorbar(self, mesh: Any, label: str, extend: str = "neither", ticks: Any = None) -> Any:
        """The colour bar of `mesh` in the bar's axes (at `ticks` if given); none (the axes
        removed) without one."""
        if mesh is None:
            self.cax.remove()
            return None
        bar = self.fig.colorbar(mesh, cax=self.cax, extend=extend, ticks=ticks)
        bar.set_label(label)
        bar.ax.yaxis.set_minor_locator(NullLocator())
        return bar


def slice_axes(fig: Any, count: int, cols: int, log_d: bool) -> tuple[list[Any], Any]:
    """(the first `count` axes, all axes) of a grid of D* x A* panels, one per P* slice, in
    `cols` columns: shared axes, D* below and A* on the left, the unused panels hidden (the
    simple panels of the derivative and boundary figures; the FIT maps place their own)."""
    rows = -(-count // cols)
    axs = fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)
    for ax in axs.ravel()[count:]:
        ax.set_visible(False)
    for ax in axs[-1]:
        ax.set_xlabel("D*")
    for ax in axs[:, 0]:
        ax.set_ylabel("A*")
    used = list(axs.ravel()[:count])
    if log_d:
        for ax in used:
            ax.set_xscale("log")
    return used, axs


def cmap() -> Any:
    """The FIT colour map: red below 90 %, blue above; light grey where not done."""
    import matplotlib

    return matplotlib.colormaps["RdYlBu"].with_extremes(bad="0.8", under="#5e0016")


def _same_grid(a: GridAxes, b: GridAxes) -> bool:
    return (a.d_log, a.a_log) == (b.d_log, b.a_log) and all(
        np.array_equal(x, y) for x, y in ((a.D, b.D), (a.A, b.A), (a.P, b.P))
    )


class MapCanvas:
    """The figure of a map, drawn again for each next map of the same layout.

    The panels, their ticks and the colour bar are made once; each map removes the
    previous one's meshes, marks and contours and draws its own (making the axes and their
    ticks took half the time of a map). `fits` says whether a map has this layout.
    """

    def __init__(self, spec: MapSpec):
        self.spec = spec
        self.grid = PanelGrid.of(spec.grid, spec.panels, spec.title)
        self.lines = self.grid.heading.get_text().count("\n")
        vmin, vcenter, vmax = spec.norm
        self.norm = TwoSlopeNorm(vmin=vmin, vcenter=vcenter, vmax=vmax)
        self.cmap = cmap()
        self.grid.colorbar(
            ScalarMappable(self.norm, self.cmap),
            "FIT [%]",
            extend="min",
            ticks=bar_ticks(vmin, vcenter, vmax),  # 90 % (the centre) among them
        )
        self._artists: list[Any] = []

    @property
    def fig(self) -> Figure:
        return self.grid.fig

    def fits(self, spec: MapSpec) -> bool:
        """Whether `spec` draws into this figure: same grid, panel count, scale and number of
        title lines."""
        title = wrap_title(heading(spec.title, spec.grid, spec.panels), self.fig.get_figwidth())
        return (
            len(spec.panels) == len(self.spec.panels)
            and spec.norm == self.spec.norm
            and _same_grid(spec.grid, self.spec.grid)
            and title.count("\n") == self.lines
        )

    def draw(self, spec: MapSpec) -> Figure:
        """The figure showing `spec` (a map that `fits`); the previous map is gone from it."""
        for artist in self._artists:
            artist.remove()
        self._artists = []
        self.grid.retitle(spec.panels, spec.title)
        g, add = spec.grid, self._artists.append
        for ax, p in self.grid.panels:
            z = np.ma.masked_invalid(spec.values[:, :, p].T)  # rows A*, columns D*
            edges = (self.grid.d_edges, self.grid.a_edges)
            add(
                ax.pcolormesh(
                    *edges, z, cmap=self.cmap, norm=self.norm, shading="flat", rasterized=True
                )
            )
            undefined = spec.undefined[:, :, p]
            if undefined.any():
                add(hatch_cells(ax, *edges, undefined, f"{UNDEFINED_GID}-P{p}"))
            if np.isfinite(spec.values[:, :, p]).sum() >= 4 and len(g.D) > 1 and len(g.A) > 1:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    level = [spec.contour_level]
                    add(ax.contour(g.D, g.A, z, levels=level, colors="k", linewidths=0.6))
            marks = (
                (spec.outside, OUTSIDE_MARK, None),
                (spec.partly, PARTLY_MARK, f"{PARTLY_GID}-P{p}"),
            )
            for mask, style, gid in marks:
                dd, aa = np.nonzero(mask[:, :, p])
                if dd.size:
                    # unclipped: a mark at a bound (A* = 1) is drawn whole, over the frame
                    add(
                        ax.scatter(
                            g.D[dd],
                            g.A[aa],
                            zorder=3,
                            rasterized=True,
                            gid=gid,
                            clip_on=False,
                            **style,
                        )
                    )
            if spec.worst is not None and spec.worst[2] == p:
                d, a = g.D[spec.worst[0]], g.A[spec.worst[1]]
                add(ax.scatter(d, a, zorder=4, clip_on=False, **WORST_MARK))
        self.spec = spec
        return self.fig


def draw(spec: MapSpec) -> Figure:
    """The small-multiples figure of one map (see `fitmap.draw`)."""
    return MapCanvas(spec).draw(spec)


def render_many(
    specs: Iterable[MapSpec], formats: tuple[str, ...]
) -> Iterator[tuple[MapSpec, dict[str, bytes]]]:
    """Each spec with the bytes of its files by format ("png", "svg"), drawn in turn into
    one figure while the layout fits (`MapCanvas`)."""
    import matplotlib.pyplot as plt

    canvas = None
    try:
        for spec in specs:
            if canvas is None or not canvas.fits(spec):
                if canvas is not None:
                    plt.close(canvas.fig)
                canvas = MapCanvas(spec)
            fig = canvas.draw(spec)
            yield spec, {fmt: figure_bytes(fig, fmt) for fmt in formats}
    finally:
        if canvas is not None:
            plt.close(canvas.fig)


def render(spec: MapSpec, formats: tuple[str, ...]) -> dict[str, bytes]:
    """The bytes of each of the map's files, by format."""
    return next(render_many([spec], formats))[1]
