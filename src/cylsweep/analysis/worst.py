"""The worst case: the grid's lowest FIT, refined by a direct search between the grid points,
and by a bounded gradient method.

Both searches run in (log10 D*, A*, log10 P*) — each axis in the coordinate its grid is
spaced in — inside the grid's bounds, from the lowest grid points of the chosen input that
are not neighbours of each other. The objective is the FIT of the chosen channel (by default
the minimum over the five), solved by the sweep's own engine at the sweep's tolerances.

- `refine`: the batched compass search (`cylsweep.analysis.search`), no derivatives.
- `refine_by_gradient`: scipy's L-BFGS-B on the box, with the FIT's gradient from the
  forward-mode differentiated solve (`cylsweep.engine.tangents`): one solve with three
  tangents per evaluation. Where the derivative is undefined (a stall, a change of exit
  kind, `GradientReason`), the start stops at the best point it has seen, and says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cylsweep.analysis.evaluate import Evaluation, PointEvaluator
from cylsweep.analysis.search import SearchResult, compass_search
from cylsweep.codes import Status
from cylsweep.errors import AnalysisError
from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.store.reader import AXES, ResultFile

#: The search stops when each step is below this fraction of the grid spacing.
MIN_STEP_FRACTION = 1 / 64


def channel_value(ev: Evaluation, channel: str) -> np.ndarray:
    return ev.fit_min() if channel == "min" else ev.fit[:, CHANNELS.index(channel)]


def _status_labels(codes: np.ndarray) -> dict[str, str]:
    return {m: Status(int(c)).label for m, c in zip(MODELS, codes, strict=True)}


def location(
    rf: ResultFile,
    input_index: int,
    D: float,
    A: float,
    P: float,
    channel: str,
    fit: float,
    fit_channels: np.ndarray,
    status: np.ndarray,
    t_e: np.ndarray,
    t_fit: float,
    source: str,
) -> dict[str, Any]:
    """One worst-case record, as `--json` prints it."""
    return {
        "input": int(input_index),
        "input_label": rf.input_label(input_index),
        "D": float(D),
        "A": float(A),
        "P": float(P),
        "channel": channel,
        "fit": float(fit),
        "fit_channels": {c: float(v) for c, v in zip(CHANNELS, fit_channels, strict=True)},
        "status": _status_labels(status),
        "t_e": {m: float(v) for m, v in zip(MODELS, t_e, strict=True)},
        "t_fit": float(t_fit),
        "T_u": float(rf.T_u[input_index]),
        "source": source,
    }


def grid_location(rf: ResultFile, index: tuple[int, int, int, int], channel: str) -> dict:
    i, d, a, p = index
    record = location(
        rf,
        i,
        rf.D[d],
        rf.A[a],
        rf.P[p],
        channel,
        rf.values(channel)[index],
        rf.fit[index],
        rf.status[(slice(None), *index)],
        rf.t_e[(slice(None), *index)],
        rf.t_fit[index],
        "grid",
    )
    record["index"] = [int(k) for k in index]
    return record


def grid_worst(rf: ResultFile, channel: str, input_index: int | None = None) -> dict[str, Any]:
    """The grid point of lowest FIT, over all inputs or in one."""
    values = rf.values(channel)
    if input_index is not None:
        if not 0 <= input_index < rf.n_inputs:
            raise AnalysisError(
                f"--input {input_index} is out of range; the file has inputs 0..{rf.n_inputs - 1}"
            )
        mask = np.zeros(values.shape, dtype=bool)
        mask[input_index] = True
        values = np.where(mask, values, np.nan)
    if not np.isfinite(values).any():
        raise AnalysisError(f"{rf.path}: FIT of channel {channel!r} is undefined everywhere")
    index = np.unravel_index(int(np.nanargmin(values)), values.shape)
    return grid_location(rf, tuple(int(k) for k in index), channel)


def separated_minima(values: np.ndarray, count: int) -> list[tuple[int, int, int]]:
    """Up to `count` indices of the lowest finite values of a 3-D array, no two neighbours."""
    order = np.argsort(np.where(np.isfinite(values), values, np.inf), axis=None)
    chosen: list[tuple[int, int, int]] = []
    for flat in order:
        if not np.isfinite(values.flat[flat]) or len(chosen) == count:
            break
        idx = tuple(int(k) for k in np.unravel_index(flat, values.shape))
        if all(max(abs(a - b) for a, b in zip(idx, c, strict=True)) > 1 for c in chosen):
            chosen.append(idx)
    return chosen


@dataclass(frozen=True)
class SearchSpace:
    """The map between (D*, A*, P*) and the search coordinates, and the box and steps."""

    log: tuple[bool, bool, bool]
    lower: np.ndarray
    upper: np.ndarray
    spacing: np.ndarray  # typical grid spacing in search coordinates

    @classmethod
    def of(cls, rf: ResultFile) -> SearchSpace:
        log = tuple(rf.is_log(a) for a in AXES)
        axes = [
            np.log10(getattr(rf, a)) if lg else getattr(rf, a)
            for a, lg in zip(AXES, log, strict=True)
        ]
        lower = np.array([ax.min() for ax in axes])
        upper = np.array([ax.max() for ax in axes])
        spacing = np.array(
            [(hi - lo) / max(len(ax) - 1, 1) for ax, lo, hi in zip(axes, lower, upper, strict=True)]
        )
        return cls(log=log, lower=lower, upper=upper, spacing=spacing)

    def to_search(self, dap: np.ndarray) -> np.ndarray:
        dap = np.atleast_2d(dap)
        return np.stack(
            [np.log10(c) if lg else c for c, lg in zip(dap.T, self.log, strict=True)], -1
        )

    def from_search(self, u: np.ndarray) -> np.ndarray:
        u = np.atleast_2d(u)
        return np.stack([10.0**c if lg else c for c, lg in zip(u.T, self.log, strict=True)], -1)

    def from_unit(self, unit: np.ndarray) -> np.ndarray:
        """(D*, A*, P*) (k, 3) of points (k, 3) of the box scaled to the unit cube."""
        return self.from_search(self.lower + np.asarray(unit) * (self.upper - self.lower))

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray, tuple[bool, ...]]:
        """(lower, upper, log): the box as `cylsweep.plan.octree` takes it."""
        return self.lower, self.upper, self.log

    @property
    def coordinates(self) -> str:
        """The search coordinates, as a record names them: 'log10 D*, A*, log10 P*'."""
        return ", ".join(
            f"log10 {a}*" if lg else f"{a}*" for a, lg in zip(AXES, self.log, strict=True)
        )


def _seeds(rf: ResultFile, channel: str, input_index: int, starts: int) -> list:
    """The searches' starts: the lowest grid points of one input, no two neighbours."""
    seeds = separated_minima(rf.values(channel)[input_index], starts)
    if not seeds:
        raise AnalysisError(f"{rf.path}: no defined FIT for input {input_index}")
    return seeds


def _found(
    rf: ResultFile,
    evaluator: PointEvaluator,
    space: SearchSpace,
    channel: str,
    input_index: int,
    u: np.ndarray,
    seeds: list,
    source: str,
    method: str,
) -> dict[str, Any]:
    """The record of a search's best point `u` (search coordinates), re-solved by the sweep's
    own solve, with the search's method, coordinates and starts under `search`."""
    D, A, P = space.from_search(u)[0]
    ev = evaluator(input_index, [D], [A], [P])
    record = location(
        rf, input_index, D, A, P, channel, channel_value(ev, channel)[0], ev.fit[0],
        ev.status[0], ev.t_e[0], ev.t_fit[0], source,
    )  # fmt: skip
    record["search"] = {
        "method": f"{method} in {space.coordinates}",
        "starts": [[float(rf.D[d]), float(rf.A[a]), float(rf.P[p])] for d, a, p in seeds],
    }
    return record


def refine(
    rf: ResultFile,
    evaluator: PointEvaluator,
    channel: str,
    input_index: int,
    starts: int = 3,
    max_iterations: int = 40,
    progress: ProgressMeter = NO_PROGRESS,
) -> tuple[dict[str, Any], SearchResult]:
    """Direct search for the lowest FIT of one input, from its lowest grid points; `progress`
    is told (as a stage) each iteration and the best FIT so far."""
    space = SearchSpace.of(rf)
    seeds = _seeds(rf, channel, input_index, starts)
    grid = np.array([[rf.D[d], rf.A[a], rf.P[p]] for d, a, p in seeds])
    # A degenerate axis (one value) has zero spacing and is not searched.
    step = np.where(space.spacing > 0, space.spacing, 0.0)
    min_step = np.where(step > 0, step * MIN_STEP_FRACTION, np.inf)

    def objective(u: np.ndarray) -> np.ndarray:
        dap = space.from_search(u)
        ev = evaluator(input_index, dap[:, 0], dap[:, 1], dap[:, 2])
        return channel_value(ev, channel)

    result = compass_search(
        objective,
        space.to_search(grid),
        space.lower,
        space.upper,
        step,
        min_step,
        max_iterations=max_iterations,
        on_iteration=lambda k, best: progress.stage(
            f"worst: input {input_index}, iteration {k} of at most {max_iterations}, "
            f"best FIT {best:.4g} %"
        ),
    )
    refined = _found(
        rf, evaluator, space, channel, input_index, result.x, seeds, "direct search",
        "batched compass search",
    )  # fmt: skip
    refined["search"] |= {
        "iterations": result.iterations,
        "evaluations": result.evaluations,
        "batched_calls": result.calls,
        "history": result.history,
    }
    return refined, result


class _UndefinedDerivativeError(Exception):
    """The objective's derivative is undefined at a point (its `GradientReason`)."""


def refine_by_gradient(
    rf: ResultFile,
    evaluator: PointEvaluator,
    channel: str,
    input_index: int,
    starts: int = 3,
    max_evaluations: int = 60,
    progress: ProgressMeter = NO_PROGRESS,
) -> dict[str, Any]:
    """L-BFGS-B for the lowest FIT of one input, from the same starts as `refine`, with the
    forward-mode gradient; the record of the best point found, as `refine` gives it."""
    from scipy.optimize import minimize

    from cylsweep.solve.tangent import GradientReason, gradient_along

    space = SearchSpace.of(rf)
    seeds = _seeds(rf, channel, input_index, starts)
    searched = space.spacing > 0
    best: dict[str, Any] = {"value": np.inf, "u": None}
    runs: list[dict[str, Any]] = []
    evaluations = 0

    def objective(active: np.ndarray, base: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal evaluations
        u = base.copy()
        u[searched] = active
        dap = space.from_search(u)
        got = evaluator.with_gradient(input_index, dap[:, 0], dap[:, 1], dap[:, 2])
        evaluations += 1
        value, grad = got.channel(channel)
        if np.isfinite(value[0]) and value[0] < best["value"]:
            best.update(value=float(value[0]), u=u)
        progress.stage(
            f"worst: input {input_index}, gradient search, {evaluations} solves, "
            f"best FIT {best['value']:.4g} %"
        )
        reason = int(got.gradient_reason[0])
        if reason != int(GradientReason.OK) or not np.all(np.isfinite(grad)):
            raise _UndefinedDerivativeError(GradientReason(reason).name.lower())
        return float(value[0]), gradient_along(grad, dap, space.log)[0][searched]

    bounds = list(zip(space.lower[searched], space.upper[searched], strict=True))
    grid = np.array([[rf.D[d], rf.A[a], rf.P[p]] for d, a, p in seeds])
    for start in space.to_search(grid):
        before = evaluations
        try:
            res = minimize(
                objective,
                start[searched],
                args=(start,),
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
                options={"maxfun": max_evaluations, "ftol": 1e-12, "gtol": 1e-6},
            )
            run = {"message": str(res.message), "iterations": int(res.nit)}
        except _UndefinedDerivativeError as exc:
            run = {"message": f"stopped where the derivative is undefined ({exc})"}
        runs.append({**run, "solves": evaluations - before})
    if best["u"] is None:
        raise AnalysisError(f"{rf.path}: the gradient search found no defined FIT")
    record = _found(
        rf, evaluator, space, channel, input_index, best["u"], seeds, "gradient search",
        "L-BFGS-B on the box with forward-mode gradients,",
    )  # fmt: skip
    record["search"] |= {
        "solves": evaluations,
        "runs": runs,
        "best_fit_of_differentiated_solve": best["value"],
    }
    return record


def compare_searches(
    rf: ResultFile, compass: dict[str, Any], gradient: dict[str, Any]
) -> dict[str, Any]:
    """How the two refinements of one input compare: FIT, solves, and whether they agree
    (their FITs within 0.01 % and their points within one grid cell of each other)."""
    space = SearchSpace.of(rf)
    u = space.to_search(np.array([[r["D"], r["A"], r["P"]] for r in (compass, gradient)]))
    spacing = np.where(space.spacing > 0, space.spacing, np.inf)  # a degenerate axis: 0 cells
    cells = np.abs(u[0] - u[1]) / spacing
    difference = float(gradient["fit"] - compass["fit"])
    return {
        "compass_fit": compass["fit"],
        "gradient_fit": gradient["fit"],
        "compass_solves": compass["search"]["evaluations"],
        "gradient_solves": gradient["search"]["solves"],
        "fit_difference": difference,
        "distance_in_grid_cells": float(np.max(cells)),
        "agree": bool(abs(difference) <= 0.01 and np.max(cells) <= 1.0),
    }
