"""A bounded, batched compass search (a pattern search) for the minimum of an expensive function.

Every iteration polls x ± h_i e_i along each coordinate, for every start at once, and hands
all these candidates to the objective in one call: the objective is a vmapped solve, whose
cost hardly depends on how many lanes of a batch are used, so polling 2n points costs about
what one point does. A start moves to its best poll point when that improves on it;
otherwise its step halves. A start stops when every step is below its floor.

Compass search converges to a local minimiser on smooth functions (Kolda, Lewis and Torczon,
SIAM Review 45, 2003), needs no derivatives, and copes with the kinks a FIT landscape has
where a model's existence interval changes. NaN values count as +inf (never better).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass
class SearchResult:
    x: np.ndarray  # best point found
    value: float
    start: int  # which start found it
    iterations: int
    evaluations: int  # points evaluated, the starts included
    calls: int  # calls of the objective (batches)
    history: list[float] = field(default_factory=list)  # best value after each iteration


def _clean(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    return np.where(np.isfinite(values), values, np.inf)


def compass_search(
    objective: Callable[[np.ndarray], np.ndarray],
    starts: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    step: np.ndarray,
    min_step: np.ndarray,
    max_iterations: int = 40,
    on_iteration: Callable[[int, float], None] | None = None,
) -> SearchResult:
    """Minimise `objective` inside the box [lower, upper] from each row of `starts`.

    `objective` maps points (k, n) to values (k,). `step` and `min_step` are per coordinate.
    `on_iteration(k, best)`, if given, is called after each iteration with the best value.
    """
    x = np.clip(np.atleast_2d(np.asarray(starts, dtype=float)), lower, upper)
    n_starts, dim = x.shape
    h = np.tile(np.asarray(step, dtype=float), (n_starts, 1))
    min_step = np.asarray(min_step, dtype=float)
    fx = _clean(objective(x))
    calls, evaluations = 1, n_starts
    history = [float(fx.min())]
    active = np.ones(n_starts, dtype=bool)
    iterations = 0
    directions = np.concatenate([np.eye(dim), -np.eye(dim)])  # (2n, n)
    while active.any() and iterations < max_iterations:
        iterations += 1
        which = np.flatnonzero(active)
        polls = x[which, None, :] + directions[None, :, :] * h[which, None, :]
        polls = np.clip(polls, lower, upper)  # (k, 2n, n)
        flat = polls.reshape(-1, dim)
        values = _clean(objective(flat)).reshape(len(which), -1)
        calls += 1
        evaluations += len(flat)
        for row, s in enumerate(which):
            best = int(np.argmin(values[row]))
            if values[row, best] < fx[s]:
                x[s], fx[s] = polls[row, best], values[row, best]
            else:
                h[s] /= 2.0
            if np.all(h[s] < min_step):
                active[s] = False
        history.append(float(fx.min()))
        if on_iteration is not None:
            on_iteration(iterations, history[-1])
    best = int(np.argmin(fx))
    return SearchResult(
        x=x[best].copy(),
        value=float(fx[best]),
        start=best,
        iterations=iterations,
        evaluations=evaluations,
        calls=calls,
        history=history,
    )
