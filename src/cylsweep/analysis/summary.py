"""The short summary of a result file: existence, worst FIT per channel, share above 90 %.

Every statistic of the FIT is over the points where it is defined; the points where it is not
are counted beside it, by the reason the file stores (`fit_reason`), never dropped silently.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.codes import FitReason, Status
from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.solve.fit import min_over_channels
from cylsweep.store.layout import STATUS_UNSET
from cylsweep.store.reader import ResultFile, load
from cylsweep.store.resume_check import read_history


def _location(rf: ResultFile, index: tuple[int, ...]) -> dict[str, Any]:
    i, d, a, p = index
    return {
        "input": int(i),
        "input_spec": rf.input_specs[i],
        "D": float(rf.D[d]),
        "A": float(rf.A[a]),
        "P": float(rf.P[p]),
    }


#: The seed's threshold: "FIT above 90 %".
THRESHOLD = 90.0

#: Why a FIT is undefined, beside the `FitReason` names (in lower case): a FIT that is not
#: finite although its reason says ok (a file written before such FITs were marked
#: unresolved), a code that is no `FitReason`, and, for "min", a point whose undefined
#: channels have different reasons.
NOT_FINITE = "not_finite"
UNKNOWN = "unknown"
MIXED = "mixed"
_MIXED_CODE = -1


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


def reason_label(code: int) -> str:
    """The name an undefined FIT's stored reason code counts under (see `NOT_FINITE`)."""
    if code == _MIXED_CODE:
        return MIXED
    if code == FitReason.OK:
        return NOT_FINITE
    try:
        return FitReason(code).name.lower()
    except ValueError:
        return UNKNOWN


def _counts(codes: np.ndarray) -> dict[str, int]:
    out: dict[str, int] = {}
    for code, n in zip(*np.unique(codes, return_counts=True), strict=True):
        label = reason_label(int(code))
        out[label] = out.get(label, 0) + int(n)
    return out


def fit_entry(fit: np.ndarray, reason: np.ndarray, channel: str) -> dict[str, Any]:
    """The FIT statistics of one channel, or of "min", over some points, and why it is
    undefined where it is.

    **Arguments:**

    - `fit`, `reason`: FIT values in % and their `fit_reason` codes at the points to count,
      channels (in `CHANNELS` order) on the last axis.
    - `channel`: a name of `CHANNELS`, or "min" (see `minimum`).

    **Returns:** `fit_statistics` of the channel, and `undefined`: per reason (a `FitReason`
    name in lower case, or `NOT_FINITE`, `UNKNOWN`, `MIXED`), the count of the points where
    it is undefined (`defined` plus these counts is the number of points). For "min", a
    point is undefined where every channel is, and counts under its channels' common reason
    or `MIXED`; `partly_undefined` counts, the same way, the points where the min is defined
    but some channel is not (it is then the lowest of the other channels).
    """
    fit = np.asarray(fit, dtype=float)
    reason = np.asarray(reason).astype(int)
    undefined = ~np.isfinite(fit)
    if channel != "min":
        k = CHANNELS.index(channel)
        return fit_statistics(fit[..., k]) | {
            "undefined": _counts(reason[..., k][undefined[..., k]])
        }
    low = np.where(undefined, reason, np.iinfo(int).max).min(axis=-1)
    high = np.where(undefined, reason, np.iinfo(int).min).max(axis=-1)
    codes = np.where(low == high, low, _MIXED_CODE)
    every = undefined.all(axis=-1)
    some = undefined.any(axis=-1) & ~every
    return fit_statistics(min_over_channels(fit)) | {
        "undefined": _counts(codes[every]),
        "partly_undefined": _counts(codes[some]),
    }


def reason_text(counts: dict[str, int]) -> str:
    """Counts per reason as text: 'constant reference 6, unresolved integral 2'."""
    return ", ".join(f"{k.replace('_', ' ')} {n}" for k, n in counts.items())


def undefined_text(entry: dict[str, Any]) -> str:
    """The undefined counts of a `fit_entry` as text, '' if there are none: for example
    '6 undefined (constant reference 6)', and for "min" also '2 partly undefined (...)'."""
    parts = []
    for key in ("undefined", "partly_undefined"):
        counts = entry.get(key) or {}
        if counts:
            parts.append(f"{sum(counts.values())} {key.replace('_', ' ')} ({reason_text(counts)})")
    return "; ".join(parts)


def summarize(path: str | Path) -> dict[str, Any]:
    """The short summary of a result file, as `cylsweep run` prints it at the end.

    Read through the one reader (`cylsweep.store.reader.load`), finished or not: only the
    points marked done count, and a file with no point done gives no status counts and
    undefined FITs.

    **Arguments:**

    - `path`: the HDF5 result file.

    **Returns:** a JSON-ready dict: `file`, `points`, `points_done`; `status`, per model the
    count of done points per end status; `fit`, per channel and for `min` (the lowest
    defined FIT over the channels) the `fit_entry` of the done points (their statistics,
    and the counts of undefined and, for `min`, partly undefined points by reason) and,
    where any FIT is defined, `where` the lowest one is (input index and spec, D*, A*, P*);
    `failed_tiles`; `wall_time_s` and `trajectories_per_s` from the file's attributes
    (NaN if absent).

    **Raises:** `AnalysisError` for a file the reader refuses (missing, not a result file,
    damaged).
    """
    rf = load(path, partial=True)
    done, status, fit, reason = rf.done, rf.status, rf.fit, rf.fit_reason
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
    fit_min = min_over_channels(fit)
    for name in (*CHANNELS, "min"):
        entry = fit_entry(fit[done], reason[done], name)
        if entry["defined"]:
            values = fit_min if name == "min" else fit[..., CHANNELS.index(name)]
            values = np.where(done & np.isfinite(values), values, np.nan)
            index = np.unravel_index(int(np.nanargmin(values)), values.shape)
            entry["where"] = _location(rf, index)
        out["fit"][name] = entry
    out["failed_tiles"] = rf.attribute("failed_tiles") or []
    out |= _timing(rf.attrs, out["points_done"])
    return out


def _timing(attrs: Any, points_done: int) -> dict[str, Any]:
    """The time of the runs that finished on a file, and the rate of what they solved.

    A run that was interrupted records nothing: the points it solved count as done, not as
    timed. So the rate is the finished runs' trajectories over their wall time, never all
    trajectories over the last run's time, and the time is NaN where no run finished.
    """
    try:
        history = read_history(attrs)
        walls = [float(h["wall_s"]) for h in history]
        timed = sum(int(h["points"]) for h in history)
    except (ValueError, TypeError, KeyError):
        history, walls, timed = [], [], 0
    wall = sum(walls) if history else float("nan")
    return {
        "runs": len(history),
        "wall_time_s": wall,
        "points_timed": timed,
        "points_untimed": max(points_done - timed, 0),
        "trajectories_per_s": 2 * timed / wall if history and wall > 0 else float("nan"),
    }


def format_summary(summary: dict[str, Any]) -> str:
    """The summary of `summarize` as text for a terminal.

    **Arguments:**

    - `summary`: what `summarize` returned.

    **Returns:** lines without a final newline: points done, wall time and throughput;
    status counts per model; per channel the lowest FIT and where, the median, the share
    above 90 % of the points where it is defined, and how many points it is undefined at
    and why (if any); and, if tiles failed, how to retry them.
    """
    lines = [
        f"{summary['file']}: {summary['points_done']}/{summary['points']} points "
        f"(input x D* x A* x P*)",
        "  " + _timing_text(summary),
    ]
    for model, counts in summary["status"].items():
        parts = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        lines.append(f"  {model:12s} {parts}")
    rows = [("FIT [%]", "min", "where (input, D*, A*, P*)", "median", "share > 90 %", "")]
    for name, e in summary["fit"].items():
        undefined = undefined_text(e)
        if "min" not in e:
            rows.append((name, "undefined everywhere", "", "", "", undefined))
            continue
        w = e["where"]
        rows.append(
            (
                name,
                f"{e['min']:.3f}",
                f"{w['input']}, {w['D']:.3g}, {w['A']:.3g}, {w['P']:.3g}",
                f"{e['median']:.3f}",
                f"{100 * e['fraction_above_90']:.1f} % of {e['defined']} defined",
                undefined,
            )
        )
    lines += _aligned(rows)
    failed = summary.get("failed_tiles", [])
    if failed:
        first = failed[0]
        lines.append(
            f"  FAILED   {len(failed)} tile(s) after {first['attempts']} attempts each, their "
            f"points not done (tile {first['tile']}: {first['error']}); rerun with --resume"
        )
    return "\n".join(lines)


def _timing_text(summary: dict[str, Any]) -> str:
    runs, untimed = summary.get("runs", 0), summary.get("points_untimed", 0)
    if not runs:
        text = "time not recorded: no run on this file has finished"
    else:
        text = (
            f"{summary['wall_time_s']:.1f} s in {runs} run{'s' if runs > 1 else ''}, "
            f"{summary['trajectories_per_s']:.0f} trajectories/s"
        )
    if untimed:
        text += f"; {untimed} points solved by an interrupted run, whose time is not recorded"
    return text


def _aligned(rows: list[tuple[str, ...]]) -> list[str]:
    """Rows as columns: text left-aligned, numbers right-aligned, two spaces apart, then
    what is undefined; an "undefined everywhere" row spans the number columns."""
    widths = [max(len(r[k]) for r in rows if not _spanning(r)) for k in range(5)]
    out = []
    for r in rows:
        if _spanning(r):
            cells = [r[0].ljust(widths[0]), r[1]]
        else:
            cells = [
                r[0].ljust(widths[0]),
                r[1].rjust(widths[1]),
                r[2].ljust(widths[2]),
                r[3].rjust(widths[3]),
                r[4].rjust(widths[4]),
            ]
        line = "  " + "  ".join(cells).rstrip()
        if r[5]:
            line += (": " if _spanning(r) else "; ") + r[5]
        out.append(line)
    return out


def _spanning(row: tuple[str, ...]) -> bool:
    return row[1] == "undefined everywhere"
