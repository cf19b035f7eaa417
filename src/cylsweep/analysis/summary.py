"""The short summary of a result file: existence, worst FIT per channel, share above 90 %."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.solve.fit import min_over_channels
from cylsweep.solve.status import Status
from cylsweep.store.layout import DONE, FIT, INPUT_SPEC, STATUS, STATUS_UNSET


def _location(f: h5py.File, index: tuple[int, ...]) -> dict[str, Any]:
    i, d, a, p = index
    return {
        "input": int(i),
        "input_spec": json.loads(f[INPUT_SPEC.name][i]),
        "D": float(f["D"][d]),
        "A": float(f["A"][a]),
        "P": float(f["P"][p]),
    }


#: The seed's threshold: "FIT above 90 %".
THRESHOLD = 90.0


def fit_statistics(values: np.ndarray) -> dict[str, Any]:
    """How many values are defined and, over those, the share above 90 %, min, median, max."""
    values = np.asarray(values, dtype=float)
    defined = np.isfinite(values)
    entry: dict[str, Any] = {"defined": int(defined.sum())}
    if defined.any():
        v = values[defined]
        entry |= {
            "fraction_above_90": float(np.mean(v > THRESHOLD)),
            "min": float(v.min()),
            "median": float(np.median(v)),
            "max": float(v.max()),
        }
    return entry


def summarize(path: str | Path) -> dict[str, Any]:
    with h5py.File(path, "r") as f:
        done = f[DONE.name][...].astype(bool)
        status = f[STATUS.name][...]
        fit = f[FIT.name][...]
        out: dict[str, Any] = {
            "file": str(path),
            "points": int(done.size),
            "points_done": int(done.sum()),
            "status": {},
            "fit": {},
        }
        for m, model in enumerate(MODELS):
            counts: dict[str, int] = {}
            for code in np.unique(status[m][done]):
                label = "unset" if code == STATUS_UNSET else Status(int(code)).label
                counts[label] = int(np.sum(status[m][done] == code))
            out["status"][model] = counts
        channels = [*CHANNELS, "min"]
        fit_min = min_over_channels(fit)
        for name in channels:
            values = fit_min if name == "min" else fit[..., CHANNELS.index(name)]
            values = np.where(done, values, np.nan)
            entry = fit_statistics(values)
            if entry["defined"]:
                index = np.unravel_index(int(np.nanargmin(values)), values.shape)
                entry["where"] = _location(f, index)
            out["fit"][name] = entry
        out["failed_tiles"] = json.loads(f.attrs.get("failed_tiles", "[]"))
        out["wall_time_s"] = float(f.attrs.get("wall_time_s", np.nan))
        out["trajectories_per_s"] = float(f.attrs.get("trajectories_per_s", np.nan))
    return out


def format_summary(summary: dict[str, Any]) -> str:
    lines = [
        f"{summary['file']}: {summary['points_done']}/{summary['points']} points "
        f"(input x D* x A* x P*), {summary['wall_time_s']:.1f} s, "
        f"{summary['trajectories_per_s']:.0f} trajectories/s"
    ]
    for model, counts in summary["status"].items():
        parts = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        lines.append(f"  {model:12s} {parts}")
    lines.append("  FIT [%]   min (where: input, D*, A*, P*)              median   > 90 %")
    for name, e in summary["fit"].items():
        if "min" not in e:
            lines.append(f"  {name:8s}  undefined everywhere")
            continue
        w = e["where"]
        lines.append(
            f"  {name:8s} {e['min']:8.3f} (in {w['input']}, {w['D']:.3g}, {w['A']:.3g}, "
            f"{w['P']:.3g})   {e['median']:8.3f}   {100 * e['fraction_above_90']:5.1f} %"
        )
    failed = summary.get("failed_tiles", [])
    if failed:
        first = failed[0]
        lines.append(
            f"  FAILED   {len(failed)} tile(s) after {first['attempts']} attempts each, their "
            f"points not done (tile {first['tile']}: {first['error']}); rerun with --resume"
        )
    return "\n".join(lines)
