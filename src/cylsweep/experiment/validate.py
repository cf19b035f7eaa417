"""Both nominal models against a measurement: the FIT table of the seed's Table I.

Each model (dimensional θ) is driven by the measured u(t) (`inputs.Tabulated`, linear
interpolation) from the measured initial state and sampled at the measured times. The initial
displacement and pressures are the values at the first sample of a parabola fitted to the
first `INITIAL_WINDOW` samples (noise averaging without the lag of a plain mean, and without
the bias of a straight line when the record starts accelerating); the initial velocity is that
parabola's slope for s (a one-sided difference at the first sample would carry the
displacement noise divided by 1 ms). Measured channels are s, v (`velocity`), p_cap,
p_rod and f = A_cap p_cap - A_rod p_rod (`models.driving_force`, θ's areas).

FIT is `cylsweep.solve.fit.fit_ratio`, the function of every sampled model-to-model comparison, with
the measurement as reference, over the samples in [t_0, T_e]: T_e is the end of the record where
both models exist over it, else the earlier t_e (physics.md §1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cylsweep.errors import ExperimentError, ParameterError
from cylsweep.experiment.data import Measurement
from cylsweep.experiment.drive import simulate_on_times
from cylsweep.experiment.velocity import HALF_WIDTH, differentiate
from cylsweep.model.equations import CHANNELS, MODELS, State, driving_force, formulation
from cylsweep.model.inputs import Tabulated
from cylsweep.model.params import Theta
from cylsweep.solve import fit as fit_metric
from cylsweep.solve.single import initial_state
from cylsweep.solve.status import Status

#: Samples of the straight-line fit that gives the initial state.
INITIAL_WINDOW = 21

#: The seed's Table I: FIT [%] of the proposed model against its experiment.
SEED_TABLE_I = {"s": 78.0, "v": 79.0, "p_cap": 52.0, "p_rod": 62.0, "f": 72.0}

VELOCITY_FILTER = (
    f"wide central difference over ±{HALF_WIDTH} samples (a {2 * HALF_WIDTH}-tap moving average "
    "of first differences; zero phase; first zero at 50 Hz for 1 ms sampling)"
)


def measured_outputs(m: Measurement, theta: Theta) -> np.ndarray:
    """The five channels (s, v, p_cap, p_rod, f) of a measurement, shape (samples, 5)."""
    v = differentiate(m.time, m.s)
    f = np.asarray(driving_force(m.p_cap, m.p_rod, theta))
    return np.column_stack([m.s, v, m.p_cap, m.p_rod, f])


def _curve_start(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(value, slope) at t[0] of the least-squares parabola through (t, y)."""
    _, slope, intercept = np.polyfit(t - t[0], y, 2)
    return float(intercept), float(slope)


def measured_initial_state(m: Measurement, theta: Theta) -> State:
    """x(t_0) estimated from the first samples; refused when it is not inside the domain."""
    n = min(INITIAL_WINDOW, len(m.time))
    t = m.time[:n]
    s0, v0 = _curve_start(t, m.s[:n])
    x0 = [s0, v0, _curve_start(t, m.p_cap[:n])[0], _curve_start(t, m.p_rod[:n])[0]]
    try:
        return initial_state(x0, theta)
    except ParameterError as exc:
        raise ExperimentError(f"{m.source}: the measured initial state: {exc}") from None


def measured_input(m: Measurement) -> Tabulated:
    """u(t) of the measurement, linearly interpolated (see `drive`)."""
    return Tabulated(m.time, m.u)


@dataclass(frozen=True)
class ModelRun:
    model: str
    outputs: np.ndarray  # (samples, 5), NaN after t_e
    t_e: float
    status: Status
    num_steps: int


def run_model(model: str, theta: Theta, m: Measurement, x0: State) -> ModelRun:
    raw = simulate_on_times(formulation(model), theta, measured_input(m), x0, m.time)
    return ModelRun(
        model=model,
        outputs=np.stack([np.asarray(c) for c in raw.outputs], axis=-1),
        t_e=float(raw.t_e),
        status=Status(int(raw.status)),
        num_steps=int(raw.num_steps),
    )


def fit_table(measured: np.ndarray, simulated: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    """FIT per channel of a model against the measurement (reference), over `mask`."""
    fit, reason = fit_metric.fit_ratio(measured, simulated, mask)
    return {
        c: (float(v) if np.isfinite(v) else None)
        for c, v in zip(CHANNELS, np.asarray(fit), strict=True)
    } | {"reasons": [fit_metric.FitReason(int(r)).name.lower() for r in np.asarray(reason)]}


@dataclass(frozen=True)
class Validation:
    """Both models against one measurement."""

    source: str
    time: np.ndarray
    measured: np.ndarray  # (samples, 5)
    runs: dict[str, ModelRun]
    initial: State
    t_end: float  # T_e
    mask: np.ndarray
    fit: dict[str, dict[str, Any]]  # model -> channel -> FIT
    supply_mean: float | None = None  # measured p_supply, if recorded [Pa]

    def summary(self) -> dict[str, Any]:
        return {
            "p_supply_mean_Pa": self.supply_mean,
            "data": self.source,
            "samples": len(self.time),
            "duration_s": float(self.time[-1] - self.time[0]),
            "T_e_s": self.t_end - float(self.time[0]),
            "samples_in_fit": int(self.mask.sum()),
            "initial_state": dict(zip(State._fields, map(float, self.initial), strict=True)),
            "models": {
                name: {
                    "status": r.status.label,
                    "t_e_s": r.t_e - float(self.time[0]),
                    "num_steps": r.num_steps,
                }
                for name, r in self.runs.items()
            },
            "fit": self.fit,
            "seed_table_I_proposed": SEED_TABLE_I,
            "velocity_filter": VELOCITY_FILTER,
        }


def existence_mask(time: np.ndarray, runs: dict[str, ModelRun]) -> tuple[float, np.ndarray]:
    """T_e = the earliest t_e of the models (the record's end where both exist over it)."""
    t_end = min(r.t_e for r in runs.values())
    return t_end, time <= t_end


def validate(theta: Theta, m: Measurement) -> Validation:
    """Simulate both models on the measurement and tabulate their FIT against it."""
    measured = measured_outputs(m, theta)
    x0 = measured_initial_state(m, theta)
    runs = {model: run_model(model, theta, m, x0) for model in MODELS}
    t_end, mask = existence_mask(m.time, runs)
    mask = mask & np.all(np.isfinite(measured), axis=-1)
    return Validation(
        source=m.source,
        time=m.time,
        measured=measured,
        runs=runs,
        initial=x0,
        t_end=t_end,
        mask=mask,
        fit={name: fit_table(measured, r.outputs, mask) for name, r in runs.items()},
        supply_mean=None if m.p_supply is None else float(np.mean(m.p_supply)),
    )
