"""Re-solve chosen points of a sweep with the sweep's own engine, at its settings or others.

The worst-case search, the certificate and the time-response figures all need the pair solve
at points of their choosing: off the grid, at other tolerances, or with denser samples. They
get it from the same `Engine.solve_points` that wrote the result file, with the job read back
from the file, so an analysis never solves a different problem than the sweep did.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from cylsweep.config.job import JobConfig
from cylsweep.engine.devices import sweep_devices
from cylsweep.engine.engine import Engine
from cylsweep.plan.resolve import plan_job
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.solve.fit import channel_and_gradient, min_over_channels


@dataclass(frozen=True)
class Tolerances:
    """A named set of solver settings to re-solve with."""

    label: str
    method: str
    rtol: float
    atol: float


def tighter(job: JobConfig, factor: float = 100.0) -> Tolerances:
    """The sweep's method at `factor` times smaller rtol and atol."""
    s = job.solver
    return Tolerances(f"{factor:g}x tighter", s.method, s.rtol / factor, s.atol / factor)


#: What a MATLAB user gets without touching the options: ode45 (Dormand-Prince 5(4)) at
#: RelTol 1e-3, AbsTol 1e-6. The seed used ode113 (Adams); diffrax has no Adams method, so the
#: Dormand-Prince pair stands in for "default tolerances of a variable-step explicit solver".
MATLAB_DEFAULTS = Tolerances("MATLAB-default-like", "dopri5", 1e-3, 1e-6)


@dataclass
class Evaluation:
    """Results at n points; per-model arrays in `MODELS` order."""

    fit: np.ndarray  # (n, channel)
    fit_reason: np.ndarray
    status: np.ndarray  # (n, model)
    t_e: np.ndarray  # (n, model)
    t_fit: np.ndarray  # (n,)
    num_steps: np.ndarray  # (n, model)
    samples: np.ndarray  # (n, model, sample, channel)
    times: np.ndarray  # (sample,) in T_s
    solver_pass: np.ndarray  # (n,)

    def fit_min(self) -> np.ndarray:
        return min_over_channels(self.fit)

    def to_json(self) -> dict[str, Any]:
        """The arrays as {field: {"dtype", "data"}} (NaN becomes null, `cache.write_json`)."""
        return {
            f.name: {"dtype": str(a.dtype), "data": a.tolist()}
            for f in fields(self)
            for a in [np.asarray(getattr(self, f.name))]
        }

    @classmethod
    def from_json(cls, value: dict[str, Any]) -> Evaluation:
        """The inverse of `to_json` (null back to NaN in floating-point fields)."""
        return cls(
            **{
                f.name: np.array(value[f.name]["data"], dtype=np.dtype(value[f.name]["dtype"]))
                for f in fields(cls)
            }
        )


@dataclass
class GradientEvaluation:
    """FIT and its derivatives along (log10 D*, A*, log10 P*) at n points, from the
    differentiated solve (`cylsweep.engine.tangents`)."""

    fit: np.ndarray  # (n, channel)
    fit_gradient: np.ndarray  # (n, channel, 3)
    gradient_reason: np.ndarray  # (n,) `GradientReason`

    def channel(self, channel: str) -> tuple[np.ndarray, np.ndarray]:
        """(value (n,), gradient (n, 3)) of one channel, or of "min": the gradient of the
        channel with the lowest FIT (NaN where no FIT is defined)."""
        return channel_and_gradient(self.fit, self.fit_gradient, channel)


class PointEvaluator:
    """Solves the pair at arbitrary (D*, A*, P*) for one job, at chosen tolerances.

    One evaluator holds one engine per (tolerances, samples) it was asked for; the kernels
    behind them are compiled once per process (`cylsweep.engine.kernels`).
    """

    def __init__(
        self,
        job: JobConfig,
        devices: list[Any] | None = None,
        progress: ProgressMeter = NO_PROGRESS,
    ):
        self.job = job
        self.devices = devices or sweep_devices()
        #: Told (`solved`) how many points each call solved.
        self.progress = progress
        self._engines: dict[tuple, Engine] = {}

    def _engine(self, tol: Tolerances | None, samples: int | None) -> Engine:
        key = (tol, samples)
        if key not in self._engines:
            job = self.job
            updates: dict[str, Any] = {}
            if tol is not None:
                updates["solver"] = job.solver.model_copy(
                    update={"method": tol.method, "rtol": tol.rtol, "atol": tol.atol}
                )
            if samples is not None:
                updates["samples"] = samples
            if updates:
                job = job.model_copy(update=updates)
            self._engines[key] = Engine(plan_job(job), self.devices)
        return self._engines[key]

    def __call__(
        self,
        input_index: int,
        D: Any,
        A: Any,
        P: Any,
        tolerances: Tolerances | None = None,
        samples: int | None = None,
    ) -> Evaluation:
        """Solve at the points (D[k], A[k], P[k]) of input `input_index`."""
        engine = self._engine(tolerances, samples)
        plan = engine.plan
        res = engine.solve_points(input_index, np.asarray(D), np.asarray(A), np.asarray(P))
        self.progress.solved(len(res.t_fit))
        order = plan.model_order
        return Evaluation(
            fit=res.fit,
            fit_reason=res.fit_reason,
            status=res.by_model("status", order),
            t_e=res.by_model("t_e", order),
            t_fit=res.t_fit,
            num_steps=res.by_model("num_steps", order),
            samples=res.by_model("samples", order),
            times=plan.times[input_index],
            solver_pass=res.solver_pass,
        )

    def with_gradient(self, input_index: int, D: Any, A: Any, P: Any) -> GradientEvaluation:
        """The FIT and its derivatives at the points, at the job's own settings: the sweep's
        solve, differentiated (`engine.tangents`)."""
        engine = self._engine(None, None)
        points = tuple(np.asarray(x, dtype=float).ravel() for x in (D, A, P))
        res = engine.solve_points(input_index, *points, sensitivities=True)
        sens = res.sensitivities
        assert sens is not None
        self.progress.solved(len(res.t_fit))
        return GradientEvaluation(sens.fit, sens.fit_gradient, sens.gradient_reason)
