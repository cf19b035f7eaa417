"""FIT heatmaps over (D*, A*, P*) and the statistics of the FIT over the space.

The cube is shown as small multiples: one D* x A* heatmap per P* value. With more than
`MAX_PANELS` values of P*, the panels show `MAX_PANELS` of them, evenly spaced in index from
the first to the last, with the slice that holds the figure's worst point swapped in for its
nearest neighbour in that list. All panels of all figures of one file share one colour scale,
centred on 90 % so that the seed's threshold is where the colours turn; a contour marks it.
Points where the FIT is undefined are hatched and counted, by reason, in the caption and in
the summary; the statistics are over the points where it is defined.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import ListedColormap, TwoSlopeNorm

from cylsweep.analysis.figures import PLAIN, new_figure, save
from cylsweep.analysis.results import CHANNEL_CHOICES, ResultFile
from cylsweep.analysis.summary import (
    THRESHOLD,
    fit_entry,
    reason_text,
    undefined_text,
)
from cylsweep.model.equations import CHANNELS
from cylsweep.solve.fit import min_over_channels

MAX_PANELS = 8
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
CHANNEL_TITLES = {
    "s": "displacement s",
    "v": "velocity v",
    "p_cap": "cap-side pressure p+",
    "p_rod": "rod-side pressure p-",
    "f": "force f",
    "min": "minimum over the five channels",
}


def _stats(rf: ResultFile, where: np.ndarray, channel: str) -> dict[str, Any]:
    return {"points": int(where.sum()), **fit_entry(rf.fit[where], rf.fit_reason[where], channel)}


def summary(rf: ResultFile) -> dict[str, Any]:
    """Fraction of the space with FIT > 90 %, min, median, max: per input and channel.

    The statistics are over the done points where the FIT is defined (`defined`); the
    others are counted by reason (`undefined`, and for "min" `partly_undefined`: see
    `cylsweep.analysis.summary.fit_entry`).
    """
    exists = rf.exists_whole_period()
    out: dict[str, Any] = {"file": str(rf.path), "inputs": [], "all_inputs": {}}
    for i in range(rf.n_inputs):
        done = rf.done[i]
        where = np.zeros_like(rf.done)
        where[i] = done
        out["inputs"].append(
            {
                "input": i,
                "label": rf.input_label(i),
                "points_done": int(done.sum()),
                "exists_whole_period": float(exists[i][done].mean()) if done.any() else 0.0,
                "channels": {c: _stats(rf, where, c) for c in CHANNEL_CHOICES},
            }
        )
    out["points_done"], out["points_total"] = int(rf.done.sum()), int(rf.done.size)
    out["all_inputs"] = {c: _stats(rf, rf.done, c) for c in CHANNEL_CHOICES}
    out["exists_whole_period"] = float(exists[rf.done].mean())
    return out


def format_summary(s: dict[str, Any]) -> str:
    lines = [f"{s['file']}: FIT of the candidate against the reference model [%]"]
    done, total = s["points_done"], s["points_total"]
    if done < total:
        lines.append(
            f"  {done} of {total} points done: a partial sweep, the shares and statistics are "
            f"over the done points only (`cylsweep run CONFIG --resume -o {s['file']}` finishes it)"
        )
    else:
        lines.append(f"  {done} of {total} points done")
    lines.append(
        "  > 90 %, min, median, max: over the points with a defined FIT; the others counted by "
        "reason (min: the lowest defined channel)"
    )
    header = (
        f"  {'input':22s} {'channel':8s} {'> 90 %':>8s} {'min':>9s} {'median':>9s} "
        f"{'max':>9s} {'defined':>8s}"
    )
    lines.append(header)
    rows = [(e["label"], e["channels"]) for e in s["inputs"]] + [("all", s["all_inputs"])]
    for label, channels in rows:
        for c, e in channels.items():
            if "min" not in e:
                row = f"  {label:22s} {c:8s} {'undefined':>8s} {'':29s} {e['defined']:8d}"
            else:
                row = (
                    f"  {label:22s} {c:8s} {100 * e['fraction_above_90']:7.1f}% {e['min']:9.3f} "
                    f"{e['median']:9.3f} {e['max']:9.3f} {e['defined']:8d}"
                )
            undefined = undefined_text(e)
            lines.append(row + (f"  {undefined}" if undefined else ""))
    lines.append(
        f"  both models exist over the whole test period at "
        f"{100 * s['exists_whole_period']:.1f} % of the points"
    )
    return "\n".join(lines)


def cell_edges(values: np.ndarray, log: bool) -> np.ndarray:
    """Cell boundaries around grid values: midpoints, geometric on a log axis."""
    v = np.log10(values) if log else np.asarray(values, dtype=float)
    if len(v) == 1:
        half = 0.5 if log else max(abs(v[0]) * 0.05, 0.05)
        edges = np.array([v[0] - half, v[0] + half])
    else:
        mid = (v[1:] + v[:-1]) / 2
        edges = np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])
    return 10.0**edges if log else edges


def panel_indices(n: int, must: int | None) -> list[int]:
    """Which P* slices to draw (see the module docstring)."""
    if n <= MAX_PANELS:
        return list(range(n))
    picks = sorted(set(np.rint(np.linspace(0, n - 1, MAX_PANELS)).astype(int).tolist()))
    if must is not None and must not in picks:
        nearest = min(range(len(picks)), key=lambda k: abs(picks[k] - must))
        picks[nearest] = must
    return sorted(set(picks))


def colour_norm(rf: ResultFile) -> TwoSlopeNorm:
    """One scale for every map of the file: 90 % at the centre, floored at 0 %."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        low = float(np.nanmin(rf.values("min")))
    vmin = min(max(np.floor(low / 10) * 10, 0.0), THRESHOLD - 10)
    return TwoSlopeNorm(vmin=vmin, vcenter=THRESHOLD, vmax=100.0)


@dataclass
class PanelGrid:
    """A figure of D* x A* panels, one per chosen P* index, up to four a row: the axes
    scaled, titled and labelled, the unused ones hidden; the callers draw into `panels`."""

    fig: Any
    axes: np.ndarray
    panels: list[tuple[Any, int]]  # (axes, P* index) of each panel drawn
    d_edges: np.ndarray
    a_edges: np.ndarray

    @classmethod
    def of(cls, rf: ResultFile, panels: list[int]) -> PanelGrid:
        cols = min(4, len(panels))
        rows = int(np.ceil(len(panels) / cols))
        fig = new_figure(2.6 * cols + 0.9, 2.3 * rows + 0.9)
        axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False))
        d_log, a_log = rf.is_log("D"), rf.is_log("A")
        drawn = []
        for k, ax in enumerate(axes.flat):
            if k >= len(panels):
                ax.set_visible(False)
                continue
            p = panels[k]
            ax.set_xscale("log" if d_log else "linear")
            ax.set_yscale("log" if a_log else "linear")
            ax.set_title(f"P* = {rf.P[p]:.3g}")
            if k % cols == 0:
                ax.set_ylabel("A*")
            if k // cols == rows - 1 or k + cols >= len(panels):
                ax.set_xlabel("D*")
            drawn.append((ax, p))
        return cls(fig, axes, drawn, cell_edges(rf.D, d_log), cell_edges(rf.A, a_log))


def undefined_points(
    rf: ResultFile, input_index: int, channel: str
) -> tuple[np.ndarray, np.ndarray]:
    """(D, A, P) masks of one input: the done points where the FIT of `channel` is undefined,
    and, for "min" (else none), those where it is defined but some channel's is not."""
    done = rf.done[input_index]
    bad = ~np.isfinite(rf.fit[input_index])
    if channel != "min":
        return done & bad[..., CHANNELS.index(channel)], np.zeros_like(done)
    every = done & bad.all(axis=-1)
    return every, done & bad.any(axis=-1) & ~every


def undefined_caption(entry: dict[str, Any], done: int) -> str:
    """The caption line of a map's undefined points: how many, of the `done` points, and why."""
    parts = []
    if entry["undefined"]:
        n, reasons = sum(entry["undefined"].values()), reason_text(entry["undefined"])
        parts.append(f"hatched: FIT undefined at {n} of {done} done points ({reasons})")
    if entry.get("partly_undefined"):
        n, reasons = sum(entry["partly_undefined"].values()), reason_text(entry["partly_undefined"])
        parts.append(
            f"○ min of the defined channels only, some undefined at {n} points ({reasons})"
        )
    return "; ".join(parts) or f"FIT defined at all {done} done points"


def draw(
    rf: ResultFile,
    input_index: int,
    channel: str,
    norm: TwoSlopeNorm,
    uncertainty: str,
) -> Any:
    """The small-multiples figure of one input and channel.

    The done points where the FIT is undefined are hatched, and counted by reason in the
    caption; for "min", the points where some channel is undefined are ringed.
    """
    done = rf.done[input_index]
    if channel == "min":
        values = np.where(done, min_over_channels(rf.fit[input_index]), np.nan)
    else:
        values = rf.values(channel)[input_index]
    values = np.where(np.isfinite(values), values, np.nan)
    undefined, partly = undefined_points(rf, input_index, channel)
    entry = fit_entry(rf.fit[input_index][done], rf.fit_reason[input_index][done], channel)
    outside = ~rf.exists_whole_period()[input_index] & done
    worst = None
    if np.isfinite(values).any():
        worst = np.unravel_index(int(np.nanargmin(values)), values.shape)
    grid = PanelGrid.of(rf, panel_indices(len(rf.P), None if worst is None else int(worst[2])))
    fig, axes = grid.fig, grid.axes
    cmap = _cmap()
    mesh = None
    for ax, p in grid.panels:
        z = np.ma.masked_invalid(values[:, :, p].T)  # rows A*, columns D*
        mesh = ax.pcolormesh(
            grid.d_edges, grid.a_edges, z, cmap=cmap, norm=norm, shading="flat", rasterized=True
        )
        if undefined[:, :, p].any():
            # pcolor leaves the masked cells out, so only the undefined ones are hatched
            ax.pcolor(
                grid.d_edges,
                grid.a_edges,
                np.ma.masked_array(np.zeros(z.shape), mask=~undefined[:, :, p].T),
                cmap=ListedColormap([UNDEFINED_STYLE["face"]]),
                hatch=UNDEFINED_STYLE["hatch"],
                edgecolor=UNDEFINED_STYLE["edge"],
                linewidth=0,
                gid=f"{UNDEFINED_GID}-P{p}",
                zorder=2,
            )
        if np.isfinite(values[:, :, p]).sum() >= 4 and len(rf.D) > 1 and len(rf.A) > 1:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ax.contour(rf.D, rf.A, z, levels=[THRESHOLD], colors="k", linewidths=0.6)
        marks = ((outside, OUTSIDE_MARK, None), (partly, PARTLY_MARK, f"{PARTLY_GID}-P{p}"))
        for mask, style, gid in marks:
            dd, aa = np.nonzero(mask[:, :, p])
            if dd.size:
                ax.scatter(rf.D[dd], rf.A[aa], zorder=3, rasterized=True, gid=gid, **style)
        if worst is not None and worst[2] == p:
            ax.scatter(
                rf.D[worst[0]],
                rf.A[worst[1]],
                marker="*",
                s=90,
                facecolor="white",
                edgecolor="red",
                linewidths=1.0,
                zorder=4,
            )
    if mesh is not None:
        bar = fig.colorbar(mesh, ax=axes.ravel().tolist(), extend="min", shrink=0.9)
        bar.set_label("FIT [%]")
    worst_text = ""
    if worst is not None:
        worst_text = (
            f"; worst ★ {values[worst]:.2f} % at (D*, A*, P*) = "
            f"({rf.D[worst[0]]:.3g}, {rf.A[worst[1]]:.3g}, {rf.P[worst[2]]:.3g})"
        )
    not_done = "light grey: not done; " if not done.all() else ""
    fig.suptitle(
        f"FIT of {rf.attrs.get('fit_candidate', 'proposed')} vs "
        f"{rf.attrs.get('fit_reference', 'conventional')} model: {CHANNEL_TITLES[channel]}, "
        f"{rf.input_label(input_index)}{worst_text}\n"
        f"× no existence of both models over the whole test period; {not_done}"
        f"black line: 90 %; {uncertainty}\n{undefined_caption(entry, int(done.sum()))}",
        fontsize=8,
        **PLAIN,
    )
    return fig


def _cmap() -> Any:
    import matplotlib

    return matplotlib.colormaps["RdYlBu"].with_extremes(bad="0.8", under="#5e0016")


def figure_stem(out_dir: Path, channel: str, input_index: int) -> Path:
    return out_dir / f"fitmap_{channel}_input{input_index}"


def write_maps(rf: ResultFile, out_dir: Path, uncertainty: str) -> list[Path]:
    """All maps of the file: each input, each channel and the minimum; PNG and SVG."""
    norm = colour_norm(rf)
    written: list[Path] = []
    for i in range(rf.n_inputs):
        for channel in CHANNEL_CHOICES:
            fig = draw(rf, i, channel, norm, uncertainty)
            written += save(fig, figure_stem(out_dir, channel, i))
    return written
