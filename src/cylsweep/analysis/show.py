"""Any point of a sweep on demand: its time responses, stored or solved afresh, and its maps.

`point` finds the requested (D*, A*, P*) of a result file: by default the nearest grid point,
whose stored trajectories are shown as they were written; with `solve=True` (or when the file
keeps no trajectories) the point is solved again with the sweep's own job, exactly where
asked, on or off the grid, densely sampled. `show` draws it like the worst-case figure, in the
units of a dimensional θ; `fit_map` draws one input's FIT map. Both return a matplotlib
`Figure` and leave the backend alone, so they work inline in a notebook.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cylsweep.analysis import fitmap, responses
from cylsweep.analysis.evaluate import Evaluation, PointEvaluator
from cylsweep.codes import Status
from cylsweep.errors import AnalysisError, python_terms
from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.model.params import EXPERIMENT_THETA, Theta, scales, to_star
from cylsweep.store.layout import TIME, TRAJECTORIES
from cylsweep.store.reader import CHANNEL_CHOICES, ResultFile, load

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass
class Point:
    """One point of a sweep and both models' responses there."""

    input: int
    D: float
    A: float
    P: float
    source: str  # "stored" (the grid point's written trajectories) or "solved"
    requested: tuple[float, float, float]
    fit: np.ndarray  # (channel,) percent
    status: list[str]  # per model, in MODELS order
    t_e: np.ndarray  # (model,) in T_s
    evaluation: Evaluation

    def summary(self) -> dict[str, Any]:
        return {
            "input": self.input,
            "D": self.D,
            "A": self.A,
            "P": self.P,
            "requested": list(self.requested),
            "source": self.source,
            "fit": dict(zip(CHANNELS, map(float, self.fit), strict=True)),
            "status": dict(zip(MODELS, self.status, strict=True)),
            "t_e": dict(zip(MODELS, map(float, self.t_e), strict=True)),
        }


def _nearest(values: np.ndarray, x: float, log: bool) -> int:
    v = np.log(values) if log else values
    target = np.log(x) if log else x
    return int(np.argmin(np.abs(v - target)))


def point(
    results: str | Path | ResultFile,
    D: float,
    A: float,
    P: float,
    *,
    input: int = 0,
    solve: bool = False,
) -> Point:
    """Both models' responses at (D*, A*, P*) of a result file.

    **Arguments:**

    - `results`: a result file of `cylsweep run` (or one already `load`ed).
    - `D`, `A`, `P`: the point θ* = (D*, A*, P*).
    - `input`: the index of the test input.
    - `solve`: solve exactly at the point with the sweep's job (densely sampled), instead
      of showing the nearest grid point's stored trajectories.

    **Returns:** a `Point`; `source` says which of the two it is.

    **Raises:** `AnalysisError` for an input that does not exist, a point outside the grid's
    range when it is not solved, or a grid point that is not done yet.
    """
    rf = results if isinstance(results, ResultFile) else load(results)
    _check_input(rf, input)
    try:
        requested = (float(D), float(A), float(P))
    except (TypeError, ValueError):
        raise AnalysisError(f"a point needs three numbers D, A, P; got {(D, A, P)!r}") from None
    if not (requested[0] > 0 and 0 < requested[1] <= 1 and requested[2] > 0):
        raise AnalysisError(
            f"a point needs D* > 0, 0 < A* <= 1 and P* > 0; got (D*, A*, P*) = {requested}"
        )
    d, a, p = (
        _nearest(getattr(rf, axis), x, rf.is_log(axis))
        for axis, x in zip(("D", "A", "P"), requested, strict=True)
    )
    if solve or not rf.has(TRAJECTORIES):
        samples = None
    elif not rf.done[input, d, a, p]:
        raise AnalysisError(
            f"{rf.path}: the grid point nearest to {requested} is not done yet; resume "
            "the sweep, or solve the point afresh (--solve)"
        )
    else:
        samples = rf.read(TRAJECTORIES, (slice(None), input, d, a, p)).astype(float)
        times = rf.read(TIME, input).astype(float)
    if samples is None:
        return _solved(rf, input, requested)
    index = (input, d, a, p)
    ev = Evaluation(
        fit=rf.fit[index][None],
        fit_reason=rf.fit_reason[index][None],
        status=rf.status[(slice(None), *index)][None],
        t_e=rf.t_e[(slice(None), *index)][None],
        t_fit=np.asarray([rf.t_fit[index]]),
        num_steps=np.zeros((1, len(MODELS)), dtype=np.int64),
        samples=samples[None],
        times=times,
        solver_pass=np.asarray([rf.solver_pass[index]]),
    )
    return Point(
        input=input,
        D=float(rf.D[d]),
        A=float(rf.A[a]),
        P=float(rf.P[p]),
        source="stored",
        requested=requested,
        fit=ev.fit[0],
        status=[Status(int(c)).label for c in ev.status[0]],
        t_e=ev.t_e[0],
        evaluation=ev,
    )


def _solved(rf: ResultFile, input: int, requested: tuple) -> Point:
    from cylsweep.engine.process import prepare

    prepare()
    D, A, P = requested
    ev = PointEvaluator(rf.job)(input, [D], [A], [P], samples=responses.DENSE_SAMPLES)
    return Point(
        input=input,
        D=D,
        A=A,
        P=P,
        source="solved",
        requested=requested,
        fit=ev.fit[0],
        status=[Status(int(c)).label for c in ev.status[0]],
        t_e=ev.t_e[0],
        evaluation=ev,
    )


def _check_input(rf: ResultFile, input: Any) -> None:
    """Refuse an input index the file does not have (in the command line's words; the
    Python API rewords it, `python_terms`)."""
    if isinstance(input, bool) or not isinstance(input, int | np.integer):
        raise AnalysisError(
            f"--input {input!r} is not an input index; the file has inputs 0 to {rf.n_inputs - 1}"
        )
    if not 0 <= input < rf.n_inputs:
        raise AnalysisError(f"--input {input}: the file has inputs 0 to {rf.n_inputs - 1}")


def draw(pt: Point, label: str, theta: Theta | None = None) -> Figure:
    """The responses of `pt` in the units of θ (the seed's experimental θ by default)."""
    theta = theta or EXPERIMENT_THETA
    r = responses.in_display_units(pt.evaluation, 0, theta)
    err, t_err = r.max_error("s")
    fit_min = float(np.nanmin(pt.fit)) if np.isfinite(pt.fit).any() else float("nan")
    where = "stored grid point" if pt.source == "stored" else "solved afresh"
    title = (
        f"(D*, A*, P*) = ({pt.D:.4g}, {pt.A:.4g}, {pt.P:.4g}), {label} ({where}): "
        f"min FIT {fit_min:.2f} %\nmax displacement error {err:.3g} mm at t = {t_err:.3g} s; "
        f"{', '.join(f'{m} {s}' for m, s in zip(MODELS, pt.status, strict=True))}"
    )
    star = to_star(theta)
    note = (
        f"conventional: dots, proposed: circles; dashed: T_e\nunits of θ with (D*, A*, P*) = "
        f"({float(star.D):.3g}, {float(star.A):.3g}, {float(star.P):.3g}), "
        f"L = {float(theta.L) * 1e3:g} mm, b = {float(theta.b) * 1e-6:g} MPa, "
        f"T_s = {float(scales(theta).time) * 1e3:.4g} ms"
    )
    return responses.draw(r, title, note)


def show(
    results: str | Path,
    D: float,
    A: float,
    P: float,
    *,
    input: int = 0,
    theta: Theta | None = None,
    solve: bool = False,
) -> Figure:
    """The time responses of both models at a point, as a matplotlib `Figure`.

    **Arguments:** those of `point`, and `theta`, the dimensional θ whose units the figure
    uses (the seed's experimental θ by default).

    **Returns:** the figure (not saved, not shown: in a notebook it displays as the cell's
    value).

    **Raises:** `AnalysisError` as `point` does, its message in these arguments' terms.
    """
    with python_terms():
        if theta is not None and not isinstance(theta, Theta):
            raise AnalysisError(
                f"theta must be a dimensional cylsweep.Theta or None, got {type(theta).__name__}"
            )
        rf = load(results)
        pt = point(rf, D, A, P, input=input, solve=solve)
        return draw(pt, rf.input_label(input), theta)


def fit_map(results: str | Path, channel: str = "min", *, input: int = 0) -> Figure:
    """One input's FIT map over (D*, A*, P*) as a matplotlib `Figure`.

    **Arguments:**

    - `results`: a result file of `cylsweep run`.
    - `channel`: one of s, v, p_cap, p_rod, f, or min (the minimum over the channels).
    - `input`: the index of the test input.

    **Raises:** `AnalysisError` for a file that cannot be analysed, an unknown channel or an
    input the file does not have.
    """
    with python_terms():
        if channel not in CHANNEL_CHOICES:
            raise AnalysisError(
                f"unknown channel {channel!r}; choose one of {', '.join(CHANNEL_CHOICES)}"
            )
        rf = load(results)
        _check_input(rf, input)
        return fitmap.draw(rf, input, channel, fitmap.colour_norm(rf), "")


def write_csv(pt: Point, path: Path, theta: Theta | None = None) -> None:
    """The responses of `pt` as CSV: time [s], then each model's channels in display units."""
    r = responses.in_display_units(pt.evaluation, 0, theta or EXPERIMENT_THETA)
    header = ["t_s"] + [
        f"{m}_{c}_{responses.DISPLAY[c][0].split('[')[-1].rstrip(']')}"
        for m in MODELS
        for c in CHANNELS
    ]
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(header)
        for k, t in enumerate(r.t):
            out.writerow([repr(float(t)), *(repr(float(v)) for v in r.y[:, k, :].ravel())])
