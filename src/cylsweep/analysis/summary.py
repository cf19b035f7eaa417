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
    """Statistics of FIT values over the points where they are defined.

    **Arguments:**

    - `values`: FIT values in %, any shape; NaN (or inf) marks a point without a FIT.

    **Returns:** a dict with `defined`, the count of finite values, and, if that is not 0,
    `fraction_above_90` (the share of them strictly above `THRESHOLD`, in [0, 1]), `min`,
    `median` and `max`.
    """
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
    """The short summary of a result file, as `cylsweep run` prints it at the end.

    Read straight from the file, finished or not: only the points marked done count. Unlike
    `cylsweep.analysis.results.load`, nothing is checked, and a file with no point done
    gives no status counts and undefined FITs.

    **Arguments:**

    - `path`: the HDF5 result file.

    **Returns:** a JSON-ready dict: `file`, `points`, `points_done`; `status`, per model the
    count of done points per end status; `fit`, per channel and for `min` (the lowest over
    channels) the `fit_statistics` of the done points and, where any FIT is defined,
    `where` the lowest one is (input index and spec, D*, A*, P*); `failed_tiles`;
    `wall_time_s` and `trajectories_per_s` from the file's attributes (NaN if absent).
    """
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
    """The summary of `summarize` as text for a terminal.

    **Arguments:**

    - `summary`: what `summarize` returned.

    **Returns:** lines without a final newline: points done, wall time and throughput;
    status counts per model; per channel the lowest FIT and where, the median and the share
    above 90 %; and, if tiles failed, how to retry them.
    """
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
