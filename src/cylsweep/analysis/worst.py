"""The worst case: the grid's lowest FIT, refined by a direct search between the grid points.

The search runs in (log10 D*, A*, log10 P*) — each axis in the coordinate its grid is spaced
in — inside the grid's bounds, from the lowest grid points of the chosen input that are not
neighbours of each other. The objective is the FIT of the chosen channel (by default the
minimum over the five), solved by the sweep's own engine at the sweep's tolerances.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cylsweep.analysis.evaluate import Evaluation, PointEvaluator
from cylsweep.analysis.search import SearchResult, compass_search
from cylsweep.errors import AnalysisError
from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.solve.status import Status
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
    values = rf.values(channel)[input_index]
    seeds = separated_minima(values, starts)
    if not seeds:
        raise AnalysisError(f"{rf.path}: no defined FIT for input {input_index}")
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
    D, A, P = space.from_search(result.x)[0]
    ev = evaluator(input_index, [D], [A], [P])
    refined = location(
        rf,
        input_index,
        D,
        A,
        P,
        channel,
        channel_value(ev, channel)[0],
        ev.fit[0],
        ev.status[0],
        ev.t_e[0],
        ev.t_fit[0],
        "direct search",
    )
    refined["search"] = {
        "method": "batched compass search in "
        + ", ".join(
            f"log10 {a}*" if lg else f"{a}*" for a, lg in zip(AXES, space.log, strict=True)
        ),
        "starts": [[float(rf.D[d]), float(rf.A[a]), float(rf.P[p])] for d, a, p in seeds],
        "iterations": result.iterations,
        "evaluations": result.evaluations,
        "batched_calls": result.calls,
        "history": result.history,
    }
    return refined, result
