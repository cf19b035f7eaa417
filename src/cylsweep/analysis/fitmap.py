"""FIT heatmaps over (D*, A*, P*) and the statistics of the FIT over the space.

The cube is shown as small multiples: one D* x A* heatmap per P* value. With more than
`MAX_PANELS` values of P*, the panels show `MAX_PANELS` of them, evenly spaced in index from
the first to the last, with the slice that holds the figure's worst point swapped in for its
nearest neighbour in that list; such a figure says which slices it shows, and the summary
which each map shows (`shown_slices`). All panels of all figures of one file share one colour scale,
centred on 90 % so that the seed's threshold is where the colours turn; a contour marks it.
Points where the FIT is undefined are hatched and counted, by reason, in the caption and in
the summary; the statistics are over the points where it is defined.
"""

from __future__ import annotations

import textwrap
import warnings
from collections.abc import Sequence
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure

from cylsweep.analysis import drawpool, mapdraw
from cylsweep.analysis.mapdraw import (  # noqa: F401  (the names of the figure's parts)
    OUTSIDE_MARK,
    PARTLY_GID,
    PARTLY_MARK,
    UNDEFINED_GID,
    UNDEFINED_STYLE,
    GridAxes,
    MapSpec,
    PanelGrid,
    cell_edges,
)
from cylsweep.analysis.summary import (
    THRESHOLD,
    fit_entry,
    reason_text,
    undefined_text,
)
from cylsweep.errors import AnalysisError
from cylsweep.model.equations import CHANNELS
from cylsweep.plumbing.figures import FORMATS
from cylsweep.plumbing.outputs import replacing
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.solve.fit import min_over_channels
from cylsweep.store.reader import CHANNEL_CHOICES, ResultFile

MAX_PANELS = 8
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
    slices = shown_slices(rf)
    if slices:
        out["p_slices"] = {"total": len(rf.P), "shown": slices}
    return out


def _map_values(rf: ResultFile, input_index: int, channel: str) -> np.ndarray:
    """(D, A, P) FIT of one map, NaN where undefined or not done."""
    done = rf.done[input_index]
    if channel == "min":
        values = np.where(done, min_over_channels(rf.fit[input_index]), np.nan)
    else:
        values = rf.values(channel)[input_index]
    return np.where(np.isfinite(values), values, np.nan)


def _worst(values: np.ndarray) -> tuple[int, int, int] | None:
    if not np.isfinite(values).any():
        return None
    return tuple(int(k) for k in np.unravel_index(int(np.nanargmin(values)), values.shape))


def shown_slices(rf: ResultFile) -> dict[str, list[float]]:
    """Per map (by file stem), the P* values of the slices it shows, where a map shows only
    some of them (more than `MAX_PANELS`); empty where every map shows them all."""
    if len(rf.P) <= MAX_PANELS:
        return {}
    out = {}
    for i, c in all_maps(rf):
        worst = _worst(_map_values(rf, i, c))
        panels = panel_indices(len(rf.P), None if worst is None else worst[2])
        out[figure_name(c, i)] = [float(rf.P[p]) for p in panels]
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
    if s.get("p_slices"):
        lines += slices_text(s["p_slices"])
    return "\n".join(lines)


def slices_text(p_slices: dict[str, Any]) -> list[str]:
    """The summary's lines of the P* slices the maps show (see `shown_slices`)."""
    by_set: dict[tuple[float, ...], list[str]] = {}
    for name, values in p_slices["shown"].items():
        by_set.setdefault(tuple(values), []).append(name)
    n = len(next(iter(by_set)))
    lines = [
        f"  {n} of {p_slices['total']} P* slices shown in each map (evenly spaced, with the "
        "worst point's):"
    ]
    for values, names in by_set.items():
        lines.append("    P* = " + ", ".join(f"{v:.3g}" for v in values))
        if len(by_set) > 1:  # which maps show these
            lines.append(
                textwrap.fill(
                    ", ".join(names), 88, initial_indent=" " * 6, subsequent_indent=" " * 6
                )
            )
    return lines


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


def grid_axes(rf: ResultFile) -> GridAxes:
    """The grid of the file, as the drawing needs it."""
    return GridAxes(rf.D, rf.A, rf.P, rf.is_log("D"), rf.is_log("A"))


def panel_grid(rf: ResultFile, panels: list[int], title: str) -> PanelGrid:
    """An empty `PanelGrid` of the file's grid (see `mapdraw.PanelGrid`)."""
    return PanelGrid.of(grid_axes(rf), panels, title)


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


def map_spec(
    rf: ResultFile,
    input_index: int,
    channel: str,
    norm: TwoSlopeNorm,
    uncertainty: str,
) -> MapSpec:
    """What the map of one input and channel draws (see `draw`), as plain arrays."""
    done = rf.done[input_index]
    values = _map_values(rf, input_index, channel)
    undefined, partly = undefined_points(rf, input_index, channel)
    entry = fit_entry(rf.fit[input_index][done], rf.fit_reason[input_index][done], channel)
    outside = ~rf.exists_whole_period()[input_index] & done
    worst = _worst(values)
    worst_text = ""
    if worst is not None:
        worst_text = (
            f"; worst ★ {values[worst]:.2f} % at (D*, A*, P*) = "
            f"({rf.D[worst[0]]:.3g}, {rf.A[worst[1]]:.3g}, {rf.P[worst[2]]:.3g})"
        )
    not_done = "light grey: not done; " if not done.all() else ""
    title = (
        f"FIT of {rf.attrs.get('fit_candidate', 'proposed')} vs "
        f"{rf.attrs.get('fit_reference', 'conventional')} model: {CHANNEL_TITLES[channel]}, "
        f"{rf.input_label(input_index)}{worst_text}\n"
        f"× no existence of both models over the whole test period; {not_done}"
        f"black line: 90 %; {uncertainty}\n{undefined_caption(entry, int(done.sum()))}"
    )
    return MapSpec(
        name=figure_name(channel, input_index),
        grid=grid_axes(rf),
        panels=tuple(panel_indices(len(rf.P), None if worst is None else worst[2])),
        values=values,
        undefined=undefined,
        partly=partly,
        outside=outside,
        worst=worst,
        norm=(float(norm.vmin), float(norm.vcenter), float(norm.vmax)),
        contour_level=THRESHOLD,
        title=title,
    )


def draw(
    rf: ResultFile,
    input_index: int,
    channel: str,
    norm: TwoSlopeNorm,
    uncertainty: str,
) -> Figure:
    """The small-multiples figure of one input and channel.

    The done points where the FIT is undefined are hatched, and counted by reason in the
    caption; for "min", the points where some channel is undefined are ringed.
    """
    return mapdraw.draw(map_spec(rf, input_index, channel, norm, uncertainty))


def figure_name(channel: str, input_index: int) -> str:
    """The file stem of a map: fitmap_<channel>_input<index>."""
    return f"fitmap_{channel}_input{input_index}"


def figure_stem(out_dir: Path, channel: str, input_index: int) -> Path:
    return out_dir / figure_name(channel, input_index)


def all_maps(rf: ResultFile) -> list[tuple[int, str]]:
    """(input, channel) of every map of the file: each input, each channel and the minimum."""
    return [(i, c) for i in range(rf.n_inputs) for c in CHANNEL_CHOICES]


def select_maps(
    rf: ResultFile,
    inputs: Sequence[int | str] | None = None,
    channels: Sequence[str] | None = None,
) -> list[tuple[int, str]]:
    """(input, channel) of the maps asked for: of `inputs` (indices) and `channels` (names
    of `CHANNEL_CHOICES`), every one where None.

    **Raises:** `AnalysisError`, one line naming the valid choices, for an unknown input or
    channel or an empty list.
    """
    valid = list(range(rf.n_inputs))
    choices = ", ".join(map(str, valid))
    chosen_inputs = valid
    if inputs is not None:
        chosen_inputs = []
        for value in inputs:
            text = str(value).strip()
            index = int(text) if text.lstrip("-").isdigit() else None
            if index not in valid:
                raise AnalysisError(
                    f"--input {text!r}: the file has no such input; choose from {choices} "
                    "(comma-separated)"
                )
            chosen_inputs.append(index)
        if not chosen_inputs:
            raise AnalysisError(f"--input: no input given; choose from {choices}")
    chosen_channels = list(CHANNEL_CHOICES)
    if channels is not None:
        chosen_channels = [str(c).strip() for c in channels]
        for c in chosen_channels:
            if c not in CHANNEL_CHOICES:
                raise AnalysisError(
                    f"--channel {c!r} is unknown; choose from {', '.join(CHANNEL_CHOICES)} "
                    "(comma-separated)"
                )
        if not chosen_channels:
            raise AnalysisError(f"--channel: none given; choose from {', '.join(CHANNEL_CHOICES)}")
    wanted = {(i, c) for i in chosen_inputs for c in chosen_channels}
    return [m for m in all_maps(rf) if m in wanted]


def check_formats(formats: Sequence[str]) -> tuple[str, ...]:
    """The figure formats asked for, checked: each of `FORMATS`, at least one.

    **Raises:** `AnalysisError`, one line naming the valid choices.
    """
    chosen = []
    for fmt in formats:
        fmt = str(fmt).strip().lower()
        if fmt not in FORMATS:
            raise AnalysisError(
                f"--format {fmt!r} is unknown; choose from {', '.join(FORMATS)} "
                "(comma-separated, e.g. png,svg)"
            )
        if fmt not in chosen:
            chosen.append(fmt)
    if not chosen:
        raise AnalysisError(f"--format: none given; choose from {', '.join(FORMATS)}")
    return tuple(chosen)


def write_maps(
    rf: ResultFile,
    out_dir: Path,
    uncertainty: str,
    formats: Sequence[str] = ("png",),
    maps: Sequence[tuple[int, str]] | None = None,
    processes: int | None = None,
    progress: ProgressMeter = NO_PROGRESS,
) -> list[Path]:
    """Draw and write the maps (by default all, see `all_maps`) in `formats`.

    The maps are drawn in parallel where there are cores (`drawpool.render_all`; `processes`
    caps the processes, 1 draws them all here); `progress` is told (as a stage, 'fitmap: maps
    drawn k of n') after each map is written. Returns the paths written, map by map in the
    order of `maps`, each map's formats in the order of `formats`.
    """
    norm = colour_norm(rf)
    maps = all_maps(rf) if maps is None else maps
    specs = [map_spec(rf, i, c, norm, uncertainty) for i, c in maps]
    written: dict[str, list[Path]] = {}
    # closing: a failed write stops the workers at once
    with closing(drawpool.render_all(specs, tuple(formats), processes)) as rendered:
        for spec, files in rendered:
            paths = []
            for fmt in formats:
                path = (out_dir / spec.name).with_suffix(f".{fmt}")
                with replacing(path) as tmp:
                    tmp.write_bytes(files[fmt])
                paths.append(path)
            written[spec.name] = paths
            progress.stage(f"fitmap: maps drawn {len(written)} of {len(specs)}")
    return [p for spec in specs for p in written[spec.name]]
