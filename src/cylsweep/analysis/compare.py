"""Two result files of one grid side by side: how far the FIT moved, and which statuses changed.

The files may differ in anything but their grid and inputs (tolerances, solver, version of
cylsweep): `compare` refuses two grids that are not the same, point for point. It compares
the points done in both, and reports per input and channel the largest and median change of
FIT (B - A), the status transitions per model, and the ten points whose minimum FIT moved
most. What differs between the two runs comes first, in the text and on the figure: the keys
of the two stored job configs whose values differ (`config_changes`; the output path aside).
`delta_map` draws the change of one input's FIT over (D*, A*, P*): the points where the FIT is
undefined in A or B hatched as on the FIT maps, those not done in both left blank.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.analysis.fitmap import panel_grid, panel_indices
from cylsweep.analysis.mapdraw import UNDEFINED_GID, hatch_cells
from cylsweep.codes import Status
from cylsweep.errors import AnalysisError
from cylsweep.model.equations import MODELS
from cylsweep.store.reader import AXES, CHANNEL_CHOICES, ResultFile, load


def _same_grid(a: ResultFile, b: ResultFile) -> None:
    for axis in AXES:
        x, y = getattr(a, axis), getattr(b, axis)
        if x.shape != y.shape or not np.allclose(x, y, rtol=1e-12, atol=0):
            raise AnalysisError(
                f"{a.path} and {b.path} have different {axis}* axes ({len(x)} and {len(y)} "
                "values); compare runs of one grid"
            )
    if a.input_specs != b.input_specs:
        raise AnalysisError(f"{a.path} and {b.path} have different test inputs")


#: Config keys left out of `config_changes`: where each run wrote its file (named by A and B).
IGNORED_KEYS = ("output",)


def _flat(value: Any, key: str = "") -> dict[str, Any]:
    """A config as dotted keys ("solver.rtol", "inputs[0].frequency") and plain values."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out |= _flat(v, f"{key}.{k}" if key else str(k))
        return out
    if isinstance(value, list) and any(isinstance(v, dict) for v in value):
        out = {}
        for k, v in enumerate(value):
            out |= _flat(v, f"{key}[{k}]")
        return out
    return {key: value}


def config_changes(a: ResultFile, b: ResultFile) -> list[dict[str, Any]]:
    """The keys of the stored job configs whose values differ (A's and B's; a key only one
    has is None in the other), in the config's order; the output path (`IGNORED_KEYS`)
    aside."""
    x, y = _flat(a.job.model_dump(mode="json")), _flat(b.job.model_dump(mode="json"))
    keys = [*x, *(k for k in y if k not in x)]
    return [
        {"key": k, "a": x.get(k), "b": y.get(k)}
        for k in keys
        if k not in IGNORED_KEYS and x.get(k) != y.get(k)
    ]


def _value(v: Any) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, list):
        return "[" + ", ".join(map(_value, v)) + "]"
    return str(v)


def changes_text(changes: list[dict[str, Any]]) -> str:
    """The config changes in one line: "solver.rtol 1e-08 → 1e-06; ..." (A → B)."""
    if not changes:
        return "the same config (output path aside)"
    return "; ".join(f"{c['key']} {_value(c['a'])} → {_value(c['b'])}" for c in changes)


def _stats(delta: np.ndarray) -> dict[str, Any]:
    finite = delta[np.isfinite(delta)]
    if not finite.size:
        return {"points": 0, "max_abs": None, "median": None, "max_increase": None}
    return {
        "points": int(finite.size),
        "max_abs": float(np.max(np.abs(finite))),
        "median": float(np.median(finite)),
        "max_increase": float(np.max(finite)),
        "max_decrease": float(np.min(finite)),
    }


def compare(first: str | Path | ResultFile, second: str | Path | ResultFile) -> dict[str, Any]:
    """How the second file's results differ from the first's, point for point.

    **Arguments:**

    - `first`, `second`: result files of one grid (A and B; changes are B - A).

    **Returns:** a dict: `config_changes` (the stored config's keys that differ, with A's and
    B's values, see `config_changes`), `points_compared` (done in both), `fit` (per input
    label and
    channel: points, largest |ΔFIT|, median ΔFIT, largest increase and decrease, in FIT
    points), `status_changes` (per model, "from -> to" counts), `largest_changes` (the ten
    points whose minimum FIT moved most).

    **Raises:** `AnalysisError` if the grids or inputs differ, or no point is done in both.
    """
    a = first if isinstance(first, ResultFile) else load(first)
    b = second if isinstance(second, ResultFile) else load(second)
    _same_grid(a, b)
    both = a.done & b.done
    if not both.any():
        raise AnalysisError(f"{a.path} and {b.path} have no point done in both")
    fit: dict[str, dict[str, Any]] = {}
    for i in range(a.n_inputs):
        fit[a.input_label(i)] = {
            c: _stats(np.where(both[i], b.values(c)[i] - a.values(c)[i], np.nan))
            for c in CHANNEL_CHOICES
        }
    changes: dict[str, dict[str, int]] = {}
    for m, model in enumerate(MODELS):
        moved = both & (a.status[m] != b.status[m])
        pairs = Counter(
            f"{Status(int(x)).label} -> {Status(int(y)).label}"
            for x, y in zip(a.status[m][moved], b.status[m][moved], strict=True)
        )
        changes[model] = dict(sorted(pairs.items(), key=lambda kv: -kv[1]))
    delta_min = np.where(both, b.values("min") - a.values("min"), np.nan)
    order = np.argsort(-np.nan_to_num(np.abs(delta_min), nan=-1.0), axis=None)[:10]
    largest = []
    for flat in order:
        i, d, k, p = np.unravel_index(flat, delta_min.shape)
        if not np.isfinite(delta_min[i, d, k, p]):
            break
        largest.append(
            {
                "input": int(i),
                "D": float(a.D[d]),
                "A": float(a.A[k]),
                "P": float(a.P[p]),
                "fit_a": float(a.values("min")[i, d, k, p]),
                "fit_b": float(b.values("min")[i, d, k, p]),
                "delta": float(delta_min[i, d, k, p]),
            }
        )
    return {
        "a": str(a.path),
        "b": str(b.path),
        "config_changes": config_changes(a, b),
        "points": int(a.done.size),
        "points_compared": int(both.sum()),
        "fit": fit,
        "status_changes": changes,
        "largest_changes": largest,
    }


def format_comparison(out: dict[str, Any]) -> str:
    """The comparison as a table for a terminal."""
    changes = out.get("config_changes", [])
    lines = [f"A = {out['a']}", f"B = {out['b']}"]
    if changes:
        lines.append(f"config: {len(changes)} keys differ (A → B)")
        lines += [f"  {c['key']}: {_value(c['a'])} → {_value(c['b'])}" for c in changes]
    else:
        lines.append("config: the same (output path aside)")
    lines += [
        f"{out['points_compared']} of {out['points']} points done in both; ΔFIT = B - A in "
        "FIT points",
        f"  {'input':24s} {'channel':7s} {'max |ΔFIT|':>11s} {'median':>10s} "
        f"{'max +':>10s} {'max -':>10s}",
    ]

    def num(x: Any) -> str:
        return "n/a" if x is None else f"{x:.3g}"

    for label, per_channel in out["fit"].items():
        for channel, s in per_channel.items():
            lines.append(
                f"  {label:24s} {channel:7s} {num(s['max_abs']):>11s} {num(s['median']):>10s} "
                f"{num(s.get('max_increase')):>10s} {num(s.get('max_decrease')):>10s}"
            )
    for model, pairs in out["status_changes"].items():
        text = ", ".join(f"{k}: {v}" for k, v in pairs.items()) or "none"
        lines.append(f"  status changes, {model}: {text}")
    return "\n".join(lines)


def delta_map(
    first: str | Path | ResultFile,
    second: str | Path | ResultFile,
    channel: str = "min",
    *,
    input: int = 0,
) -> Any:
    """The change of one input's FIT (B - A) over (D*, A*, P*), as a matplotlib `Figure`.

    The title says first how the configs differ; the points done in both where the FIT is
    undefined in A or B are hatched (`mapdraw.UNDEFINED_STYLE`, gid `fit-undefined-P<k>`),
    those not done in both are blank."""
    a = first if isinstance(first, ResultFile) else load(first)
    b = second if isinstance(second, ResultFile) else load(second)
    _same_grid(a, b)
    if channel not in CHANNEL_CHOICES:
        raise AnalysisError(f"unknown channel {channel!r}; choose one of {CHANNEL_CHOICES}")
    import matplotlib
    from matplotlib.colors import TwoSlopeNorm

    both = a.done[input] & b.done[input]
    delta = np.where(both, b.values(channel)[input] - a.values(channel)[input], np.nan)
    undefined = both & ~np.isfinite(delta)
    span = float(np.nanmax(np.abs(delta))) if np.isfinite(delta).any() else 0.0
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-max(span, 1e-12), vmax=max(span, 1e-12))
    blank = "; blank: not done in both" if not both.all() else ""
    hatched = (
        f"hatched: FIT undefined in A or B at {int(undefined.sum())} of {int(both.sum())} "
        "points done in both"
        if undefined.any()
        else f"FIT defined in A and B at all {int(both.sum())} points done in both"
    )
    title = (
        f"config, A → B: {changes_text(config_changes(a, b))}\n"  # what differs, first
        f"ΔFIT ({channel}) = B - A, {a.input_label(input)}; largest |ΔFIT| {span:.3g}\n"
        f"A: {a.path.name}, B: {b.path.name}; {hatched}{blank}"
    )
    grid = panel_grid(a, panel_indices(len(a.P), None), title)
    # not done: blank, so that it is not taken for the light grey of ΔFIT ≈ 0
    cmap = matplotlib.colormaps["coolwarm_r"].with_extremes(bad="none")
    mesh = None
    for ax, p in grid.panels:
        z = np.ma.masked_invalid(delta[:, :, p].T)
        mesh = ax.pcolormesh(grid.d_edges, grid.a_edges, z, cmap=cmap, norm=norm, shading="flat")
        if undefined[:, :, p].any():
            hatch_cells(ax, grid.d_edges, grid.a_edges, undefined[:, :, p], f"{UNDEFINED_GID}-P{p}")
    grid.colorbar(mesh, "ΔFIT [FIT points]")
    return grid.fig
