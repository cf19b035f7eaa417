"""How far the solver could move the FIT: re-solve a sample of points at other tolerances.

The sample is the grid's worst point of each input and `size` further grid points drawn at
random (seeded) among the finished ones. Each is re-solved

- at 100x tighter rtol and atol with the sweep's method: the change of FIT there bounds the
  sweep's own numerical error (if the tighter solve has converged, the change *is* the error);
  its maximum over the sample and the channels is the "numerical FIT uncertainty";
- at MATLAB-default-like tolerances: what a user who leaves the options alone would see. Where
  that change exceeds the model deficit 100 - FIT, the solver, not the model, decides the FIT.

Changes are over the five channels and their minimum. A point whose FIT is defined at one
tolerance and not at the other is counted apart (`undefined_changes`), not in the statistics.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cylsweep.analysis.evaluate import MATLAB_DEFAULTS, PointEvaluator, Tolerances, tighter
from cylsweep.analysis.worst import grid_worst
from cylsweep.codes import Status
from cylsweep.model.equations import CHANNELS
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.solve.fit import min_over_channels
from cylsweep.store.reader import ResultFile

DEFAULT_SAMPLE = 64
DEFAULT_SEED = 0


def sample_points(rf: ResultFile, size: int, seed: int) -> list[tuple[int, int, int, int]]:
    """Each input's grid worst, then `size` distinct random finished grid points."""
    worst = [grid_worst(rf, "min", i) for i in range(rf.n_inputs) if rf.done[i].any()]
    chosen = [tuple(w["index"]) for w in worst]
    candidates = np.argwhere(rf.done)
    rng = np.random.default_rng(seed)
    picks = rng.permutation(len(candidates))
    for k in picks:
        if len(chosen) >= size + len(worst):
            break
        idx = tuple(int(v) for v in candidates[k])
        if idx not in chosen:
            chosen.append(idx)
    return chosen


def _fits_at(
    rf: ResultFile, evaluator: PointEvaluator, points: list[tuple], tol: Tolerances
) -> tuple[np.ndarray, np.ndarray]:
    """FIT (n, channel) and both-completed flags (n,) at `points`, re-solved at `tol`."""
    fit = np.full((len(points), len(CHANNELS)), np.nan)
    completed = np.zeros(len(points), dtype=bool)
    points_arr = np.array(points)
    for i in np.unique(points_arr[:, 0]):
        rows = np.flatnonzero(points_arr[:, 0] == i)
        d, a, p = points_arr[rows, 1], points_arr[rows, 2], points_arr[rows, 3]
        ev = evaluator(int(i), rf.D[d], rf.A[a], rf.P[p], tolerances=tol)
        fit[rows] = ev.fit
        completed[rows] = np.all(ev.status == int(Status.COMPLETED), axis=1)
    return fit, completed


def _with_min(fit: np.ndarray) -> np.ndarray:
    return np.concatenate([fit, min_over_channels(fit)[..., None]], axis=-1)


def change_statistics(base: np.ndarray, other: np.ndarray) -> dict[str, Any]:
    """max and 95th percentile of |ΔFIT| per channel and over all, for FIT arrays (n, 6)."""
    names = [*CHANNELS, "min"]
    both = np.isfinite(base) & np.isfinite(other)
    delta = np.abs(other - base)
    per_channel = {}
    for k, name in enumerate(names):
        d = delta[both[:, k], k]
        per_channel[name] = {
            "max": float(d.max()) if d.size else float("nan"),
            "p95": float(np.percentile(d, 95)) if d.size else float("nan"),
        }
    pooled = np.where(both, delta, np.nan)
    point_max = np.nanmax(np.where(both.any(axis=1, keepdims=True), pooled, 0.0), axis=1)
    defined = both.any(axis=1)
    return {
        "per_channel": per_channel,
        "max": float(np.max(point_max[defined])) if defined.any() else float("nan"),
        "p95": float(np.percentile(point_max[defined], 95)) if defined.any() else float("nan"),
        "undefined_changes": int(np.sum(np.isfinite(base) != np.isfinite(other))),
        "point_max": point_max.tolist(),
    }


def certify(
    rf: ResultFile,
    evaluator: PointEvaluator,
    size: int = DEFAULT_SAMPLE,
    seed: int = DEFAULT_SEED,
    progress: ProgressMeter = NO_PROGRESS,
) -> dict[str, Any]:
    """The certificate of a result file (see the module docstring); `progress` is told (as a
    stage) what is being re-solved."""
    points = sample_points(rf, size, seed)
    stored = _with_min(np.array([rf.fit[p] for p in points]))
    exists = rf.exists_whole_period()
    stored_completed = np.array([bool(exists[p]) for p in points])
    out: dict[str, Any] = {
        "sample": {
            "size": size,
            "seed": seed,
            "points": len(points),
            "includes": "the grid worst (min over channels) of each input",
            "locations": [
                {
                    "input": int(i),
                    "D": float(rf.D[d]),
                    "A": float(rf.A[a]),
                    "P": float(rf.P[p]),
                    "fit_min": float(stored[k, -1]),
                }
                for k, (i, d, a, p) in enumerate(points)
            ],
        },
        "sweep_solver": {
            "method": rf.job.solver.method,
            "rtol": rf.job.solver.rtol,
            "atol": rf.job.solver.atol,
        },
    }
    for key, tol in (("tighter", tighter(rf.job)), ("matlab", MATLAB_DEFAULTS)):
        progress.stage(f"certificate: {len(points)} points at {tol.label} tolerances")
        fit, completed = _fits_at(rf, evaluator, points, tol)
        fit = _with_min(fit)
        stats = change_statistics(stored, fit)
        stats["tolerances"] = {
            "label": tol.label,
            "method": tol.method,
            "rtol": tol.rtol,
            "atol": tol.atol,
        }
        stats["existence_changes"] = int(np.sum(completed != stored_completed))
        stats["fit_min"] = fit[:, -1].tolist()
        out[key] = stats
    deficit = 100.0 - stored[:, -1]
    moves = np.asarray(out["matlab"]["point_max"])
    solver_dominated = np.isfinite(deficit) & (moves > deficit)
    out["matlab"]["solver_dominated_points"] = int(solver_dominated.sum())
    out["uncertainty"] = out["tighter"]["max"]
    out["verdict"] = verdict(out)
    return out


def _g(x: Any) -> str:
    """A number for a sentence; None (NaN from JSON) as 'undefined'."""
    return "undefined" if x is None or x != x else f"{x:.3g}"


def statement(cert: dict[str, Any]) -> str:
    """The sentence every figure and table carries."""
    return f"numerical FIT uncertainty ≤ {_g(cert['uncertainty'])} %"


def verdict(cert: dict[str, Any]) -> str:
    """One paragraph that says what the certificate shows."""
    t, m = cert["tighter"], cert["matlab"]
    n = cert["sample"]["points"]
    lines = [
        f"{statement(cert)} (largest FIT change over {n} re-solved points and all channels "
        f"when rtol and atol are 100x tighter; 95th percentile {_g(t['p95'])} %)."
    ]
    if t["existence_changes"]:
        lines.append(
            f"At {t['existence_changes']} of them the tighter solve changes whether both models "
            "exist over the whole test period."
        )
    dominated = m["solver_dominated_points"]
    lines.append(
        f"At MATLAB-default-like tolerances ({m['tolerances']['method']}, rtol "
        f"{m['tolerances']['rtol']:g}, atol {m['tolerances']['atol']:g}) the FIT moves by up to "
        f"{_g(m['max'])} % (95th percentile {_g(m['p95'])} %)"
        + (
            f"; at {dominated} of {n} points that move exceeds the model deficit 100 - FIT, so "
            "there the solver, not the model, decides the FIT."
            if dominated
            else "; nowhere in the sample does it exceed the model deficit 100 - FIT."
        )
    )
    return " ".join(lines)
