"""Global sensitivity of the FIT over the box: which of D*, A*, P* drives the loss (issue 27).

Sobol indices of a FIT channel (by default the lowest over the channels, `min`) over the
job's box, per input, from a sample drawn for them: Saltelli's scheme on a scrambled Sobol
sequence (SALib, the field's library), in the coordinates the grid is spaced in (log10 D*,
A*, log10 P*, as the worst-case search). The first-order index S1 of a parameter is the share
of the FIT's variance it explains alone, the total index ST the share it takes part in,
interactions included; each with a bootstrap 95 % confidence interval.

A point whose FIT is undefined (`fit_reason`) has no value to take a variance of: the whole
Saltelli block it belongs to (the D + 2 rows built from one base sample) is left out, which
keeps the estimator's structure, and the count is reported.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cylsweep.analysis.evaluate import PointEvaluator
from cylsweep.analysis.worst import SearchSpace
from cylsweep.errors import AnalysisError
from cylsweep.names import CHANNEL_CHOICES, CHANNELS
from cylsweep.solve.fit import min_over_channels
from cylsweep.store.reader import AXES, ResultFile

#: Base samples per input: a power of two (the Sobol sequence's balance); 5 solves each.
DEFAULT_BASE = 512


def indices(
    f: Callable[[np.ndarray], np.ndarray],
    bounds: np.ndarray,
    names: list[str],
    base: int = DEFAULT_BASE,
    seed: int = 0,
) -> dict[str, Any]:
    """Sobol indices of `f` over the box `bounds` ((d, 2): lower, upper per coordinate).

    **Arguments:**

    - `f`: the model, vectorised: an (n, d) array of points to n values (NaN where
      undefined).
    - `names`: a name per coordinate.
    - `base`: base samples, a power of two; `f` sees `base * (d + 2)` points.
    - `seed`: the seed of the scrambled sequence and of the bootstrap.

    **Returns:** a JSON-ready dict: per name `S1`, `S1_conf`, `ST`, `ST_conf` (the half-width
    of the 95 % interval), and `base`, `points`, `blocks_used`, `blocks_undefined`.

    **Raises:** `AnalysisError` if `base` is not a power of two of at least 8, or fewer than
    8 blocks have a defined value throughout.
    """
    from SALib.analyze import sobol as analyze
    from SALib.sample import sobol as sample

    if base < 8 or base & (base - 1):
        raise AnalysisError(f"--base must be a power of two, at least 8; got {base}")
    d = len(names)
    problem = {"num_vars": d, "names": list(names), "bounds": np.asarray(bounds).tolist()}
    x = sample.sample(problem, base, calc_second_order=False, scramble=True, seed=seed)
    y = np.asarray(f(x), dtype=float)
    block = d + 2
    defined = np.isfinite(y).reshape(base, block).all(axis=1)
    if defined.sum() < 8:
        raise AnalysisError(
            f"only {int(defined.sum())} of {base} Sobol blocks have a defined FIT; "
            "too few for indices (the box is mostly undefined)"
        )
    kept = y.reshape(base, block)[defined].ravel()
    result = analyze.analyze(problem, kept, calc_second_order=False, seed=seed)
    out: dict[str, Any] = {
        name: {
            "S1": float(result["S1"][k]),
            "S1_conf": float(result["S1_conf"][k]),
            "ST": float(result["ST"][k]),
            "ST_conf": float(result["ST_conf"][k]),
        }
        for k, name in enumerate(names)
    }
    out |= {
        "base": base,
        "points": len(y),
        "blocks_used": int(defined.sum()),
        "blocks_undefined": int(base - defined.sum()),
    }
    return out


def fit_sensitivity(
    rf: ResultFile,
    evaluator: PointEvaluator,
    channel: str = "min",
    base: int = DEFAULT_BASE,
    seed: int = 0,
) -> dict[str, Any]:
    """Sobol indices of the FIT of `channel` over the file's box, per input.

    **Returns:** a JSON-ready dict: `channel`, `coordinates` (the names, e.g. `log10 D*`),
    `box` (lower and upper per coordinate), and per input (`inputs`, in order) its
    `input_label` and the `indices` result.
    """
    if channel not in CHANNEL_CHOICES:
        raise AnalysisError(
            f"unknown channel {channel!r}; choose one of {', '.join(CHANNEL_CHOICES)}"
        )
    space = SearchSpace.of(rf)
    names = [f"log10 {a}*" if lg else f"{a}*" for a, lg in zip(AXES, space.log, strict=True)]
    bounds = np.stack([space.lower, space.upper], -1)
    per_input = []
    for i in range(rf.n_inputs):

        def fit_at(u: np.ndarray, i: int = i) -> np.ndarray:
            D, A, P = space.from_search(u).T
            ev = evaluator(i, D, A, P)
            if channel == "min":
                return min_over_channels(ev.fit)
            return ev.fit[:, CHANNELS.index(channel)]

        per_input.append(
            {
                "input_label": rf.input_label(i),
                "indices": indices(fit_at, bounds, names, base, seed),
            }
        )
    return {
        "channel": channel,
        "coordinates": names,
        "box": bounds.tolist(),
        "inputs": per_input,
    }


def dominant(entry: dict[str, Any], names: list[str]) -> str:
    """The coordinate with the largest total index of one input's `indices`."""
    return max(names, key=lambda n: entry[n]["ST"])
