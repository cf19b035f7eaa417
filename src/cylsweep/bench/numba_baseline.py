"""The numba baseline: a compiled per-trajectory solver, on both of the benchmark's workloads.

Why: physics.md §7 says that a compiled per-trajectory solver does the whole quick sweep in
seconds on 2 cores, because each trajectory steps on its own and none waits for the slowest
lane of a batch. This baseline measures that claim on the same machine, in the same run, as
cylsweep's batched solver. The solver (`cylsweep.bench.numba_kernels`) is a scalar
Dormand–Prince 5(4) with FSAL, diffrax's error norm and factor limits, the 4th-order
continuous extension for samples, the domain event, the stall floor and a step budget; a
`prange` loop spreads the trajectories over numba's threads. It is compiled once per machine
(`cache=True`): the first call of a fresh checkout compiles and stores the machine code, later
processes load it.

Two workloads, each timed as the median of repeats after a first (compiling or loading) call:

- **steady**: the steady workload of `cylsweep.bench.workloads` (its points, model, balanced
  state, sine, duration, 200 samples, rtol 1e-8 / atol 1e-10, the stall floor and step budget
  of `STEADY.settings()`), with the domain event on, as cylsweep's steady kernel has it; no
  point of the steady box reaches the boundary, so the event costs six comparisons per step.
  Reported in trajectories per second beside cylsweep's.
- **grid**: a shipped job (configs/quick.yaml in the full benchmark, the smoke job under
  `--quick`, the same job as the sweep workload), read through `cylsweep.config.job.load_job` and
  `cylsweep.engine.engine.plan`: both models at every grid point and input, the job's initial state,
  samples, tolerances, stall floor and step budget, with the domain event. Reported in wall
  seconds beside the compiled sweep's. The sweep does more than solve (FIT, HDF5 writes, the
  stiff fallback solver), so the ratio is that of the whole job against bare solves.

numba is optional: importing this module does not import numba; `available()` says whether
it is installed and imports, and `cylsweep bench` skips this baseline, with a line that says
what to install, where it is not.
"""

from __future__ import annotations

import importlib.util
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cylsweep.bench.measure import median_rate, status_counts
from cylsweep.bench.workloads import STEADY, Steady
from cylsweep.config.job import JobConfig, load_job
from cylsweep.model.equations import MODELS
from cylsweep.model.params import ThetaStar
from cylsweep.plan.resolve import plan_job
from cylsweep.solve.single import initial_state

#: Trajectories per chunk of the parallel loop's dynamic schedule.
CHUNK = 4

#: What to install for the numba baseline; the benchmark prints it when numba is missing.
INSTALL_HINT = 'pip install -e ".[bench]"'


def available() -> bool:
    """Whether numba is installed and imports (an install that cannot import is missing too)."""
    if importlib.util.find_spec("numba") is None:
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def missing_message() -> str:
    """The one line `cylsweep bench` prints when it skips the numba baseline."""
    return f"numba baseline skipped: numba is not installed ({INSTALL_HINT} gives it)"


def threads() -> int:
    """The number of threads the `prange` loop runs on."""
    import numba

    return int(numba.get_num_threads())


@dataclass(frozen=True)
class NumbaSolution:
    """What a batch of numba solves returns, one row per trajectory.

    `states` has shape (n, samples, 4): (s, v, p_cap, p_rod) at the sample times, NaN after
    t_e. `status` is in `cylsweep.solve.status.Status` numbering; `last_dt` is the size of the last
    kept step (NaN if none was kept).
    """

    status: np.ndarray
    t_e: np.ndarray
    num_accepted: np.ndarray
    num_rejected: np.ndarray
    last_dt: np.ndarray
    states: np.ndarray

    @property
    def num_steps(self) -> np.ndarray:
        """Kept plus rejected steps, as diffrax counts `num_steps`."""
        return self.num_accepted + self.num_rejected

    def outputs(self, A: np.ndarray) -> np.ndarray:
        """The five channels (n, samples, 5): the states and f = p_cap - A* p_rod."""
        A = np.broadcast_to(np.asarray(A, dtype=float), self.status.shape)
        force = self.states[..., 2] - A[:, None] * self.states[..., 3]
        return np.concatenate([self.states, force[..., None]], axis=-1)


def solve(
    proposed: Any,
    D: Any,
    A: Any,
    P: Any,
    amplitude: Any,
    frequency: Any,
    x0: np.ndarray,
    times: np.ndarray,
    time_index: Any = 0,
    *,
    rtol: float,
    atol: float,
    stall_step: float = 1e-12,
    max_steps: int = 1_000_000,
    events: bool = True,
) -> NumbaSolution:
    """Solve n trajectories from t = 0, in parallel over numba's threads.

    **Arguments** (per-trajectory arguments are arrays of length n, or scalars for all):

    - `proposed`: True for the proposed model, False for the conventional one.
    - `D`, `A`, `P`: the point θ* = (D*, A*, P*).
    - `amplitude`, `frequency`: the sine u*(t*) = amplitude sin(2π frequency t*).
    - `x0`: initial states (n, 4) or one state (4,).
    - `times`: sample times, (m, samples) or one row (samples,); each row starts at 0 or later
      and its last time is the T_u of the trajectories that use it.
    - `time_index`: which row of `times` each trajectory uses.
    - `rtol`, `atol`: tolerances of the error norm (atol in non-dimensional units).
    - `stall_step`: the step-size floor as a fraction of T_u.
    - `max_steps`: the step budget, kept plus rejected steps.
    - `events`: stop at the boundary of the domain (status left_domain, t_e the crossing).
    """
    import numba

    from cylsweep.bench import numba_kernels

    D = np.atleast_1d(np.asarray(D, dtype=np.float64))
    n = D.shape[0]

    def per(x: Any, dtype: Any) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=dtype), (n,)))

    times = np.ascontiguousarray(np.atleast_2d(np.asarray(times, dtype=np.float64)))
    x0 = np.ascontiguousarray(np.broadcast_to(np.asarray(x0, dtype=np.float64), (n, 4)))
    index = per(time_index, np.int64)
    if index.min() < 0 or index.max() >= times.shape[0]:
        raise ValueError(f"time_index must lie in [0, {times.shape[0]}), got {index}")
    states = np.empty((n, times.shape[1], 4))
    status = np.empty(n, dtype=np.int32)
    t_e = np.empty(n)
    kept = np.empty(n, dtype=np.int64)
    rejected = np.empty(n, dtype=np.int64)
    last_dt = np.empty(n)
    # Costs are heavy-tailed (physics.md §7): hand out trajectories in small chunks, so that
    # no thread is left with a block of dear ones while the others idle.
    with numba.parallel_chunksize(CHUNK):
        numba_kernels.solve_batch(
            per(proposed, np.bool_),
            D,
            per(A, np.float64),
            per(P, np.float64),
            per(amplitude, np.float64),
            2.0 * math.pi * per(frequency, np.float64),
            x0,
            times,
            index,
            float(rtol),
            float(atol),
            float(stall_step),
            int(max_steps),
            bool(events),
            states,
            status,
            t_e,
            kept,
            rejected,
            last_dt,
        )
    return NumbaSolution(status, t_e, kept, rejected, last_dt, states)


def _median(seconds: list[float]) -> float:
    return statistics.median(seconds)


# --- steady workload -----------------------------------------------------------------------


def steady_solve(
    points: tuple[np.ndarray, ...],
    work: Steady = STEADY,
    rtol: float | None = None,
    atol: float | None = None,
) -> NumbaSolution:
    """The steady workload at `points` (D*, A*, P*), as `cylsweep.bench.workloads` defines it."""
    D, A, P = (np.asarray(x, dtype=float) for x in points)
    settings = work.settings(rtol, atol)
    x0 = _initial_states(work.initial, D, A, P)
    return solve(
        work.model == "proposed",
        D,
        A,
        P,
        work.amplitude,
        work.frequency,
        x0,
        work.times(),
        rtol=settings.rtol,
        atol=settings.atol,
        stall_step=settings.stall_step,
        max_steps=settings.max_steps,
    )


def steady_baseline(
    points: tuple[np.ndarray, ...], repeats: int, work: Steady = STEADY
) -> tuple[dict[str, Any], np.ndarray]:
    """Time the steady workload on all `points` as one parallel call, `repeats` times.

    **Returns:** the JSON-able result and the outputs (n, samples, 5) of the first call.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    started = time.perf_counter()
    first = steady_solve(points, work)
    first_s = time.perf_counter() - started
    seconds = []
    for _ in range(repeats):
        started = time.perf_counter()
        steady_solve(points, work)
        seconds.append(time.perf_counter() - started)
    n = len(points[0])
    steps = first.num_steps
    rate = median_rate(n, seconds)
    return {
        "solver": "numba DP5 (scalar, prange over trajectories), domain event, stall floor",
        "points": n,
        "threads": threads(),
        "repeats": repeats,
        "wall_s_repeats": seconds,
        "traj_per_s": rate,
        "element_steps_per_s": float(steps.sum()) * rate / n,
        "steps_mean": float(steps.mean()),
        "steps_max": int(steps.max()),
        "first_call_s": first_s,
        "compile_s": max(first_s - _median(seconds), 0.0),
        "status": status_counts(first.status),
    }, first.outputs(np.asarray(points[1]))


# --- grid workload -------------------------------------------------------------------------


@dataclass(frozen=True)
class GridProblem:
    """Every trajectory of a job, flattened in the order (model, input, D*, A*, P*).

    `shape` is (models, inputs, D, A, P); each per-trajectory array has prod(shape) entries.
    `times` has one row per input; `time_index` picks a trajectory's row.
    """

    config: str
    models: tuple[str, ...]
    shape: tuple[int, int, int, int, int]
    proposed: np.ndarray
    D: np.ndarray
    A: np.ndarray
    P: np.ndarray
    amplitude: np.ndarray
    frequency: np.ndarray
    x0: np.ndarray
    times: np.ndarray
    time_index: np.ndarray
    rtol: float
    atol: float
    stall_step: float
    max_steps: int

    @property
    def trajectories(self) -> int:
        return int(np.prod(self.shape))


class _Points(NamedTuple):
    """The fields of θ that `initial_state` reads for a named state, at many points at once.

    Used instead of a `Theta` of arrays because `Theta`'s validation formats the repr of every
    array for its error messages, whether or not it fails; at a few hundred points that costs
    more than the solves being timed.
    """

    A_cap: Any
    A_rod: Any
    P: Any


def _initial_states(kind: Any, D: np.ndarray, A: np.ndarray, P: np.ndarray) -> np.ndarray:
    """x*(0) (n, 4) at the points θ* = (D, A, P), by `cylsweep.solve.single.initial_state`."""
    D, A, P = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (D, A, P))
    if isinstance(kind, str):  # "paper" and "balanced" are formulas in θ: one vectorised call
        state = initial_state(kind, _Points(np.ones_like(A), A, P))  # type: ignore[arg-type]
        return np.stack([np.broadcast_to(np.asarray(x, dtype=float), D.shape) for x in state], 1)
    # An explicit state is checked against the domain of each point.
    return np.stack(
        [
            np.asarray([float(x) for x in initial_state(kind, ThetaStar(d, a, p).as_theta())])
            for d, a, p in zip(D, A, P, strict=True)
        ]
    )


def grid_problem(config: Path | str | JobConfig) -> GridProblem:
    """The trajectories of a job (a YAML path or a loaded `JobConfig`), through `plan`."""
    job = config if isinstance(config, JobConfig) else load_job(config)[0]
    name = job.name if isinstance(config, JobConfig) else Path(config).name
    plan = plan_job(job)
    for i, spec in enumerate(job.inputs):
        if spec.kind != "sine":
            raise ValueError(
                f"the numba baseline solves sine inputs only; inputs.{i} is {spec.kind}"
            )
    models = tuple(m for m in MODELS if m in job.models)
    g = plan.grid
    shape = (len(models), len(job.inputs), len(g.D), len(g.A), len(g.P))
    mi, ii, di, ai, pi = (x.ravel() for x in np.indices(shape))
    D, A, P = g.D[di].astype(float), g.A[ai].astype(float), g.P[pi].astype(float)
    amplitude = np.asarray([float(s.amplitude) for s in job.inputs])
    frequency = np.asarray([float(s.frequency) for s in job.inputs])
    # The initial state depends on the point only: compute it for one model and input.
    one = (mi == 0) & (ii == 0)
    x0 = np.tile(
        _initial_states(job.initial_state, D[one], A[one], P[one]), (shape[0] * shape[1], 1)
    )
    return GridProblem(
        config=name,
        models=models,
        shape=shape,
        proposed=np.asarray([models[m] == "proposed" for m in mi]),
        D=D,
        A=A,
        P=P,
        amplitude=amplitude[ii],
        frequency=frequency[ii],
        x0=x0,
        times=np.asarray(plan.times, dtype=float),
        time_index=ii,
        rtol=plan.settings.rtol,
        atol=plan.settings.atol,
        stall_step=plan.settings.stall_step,
        max_steps=plan.settings.max_steps,
    )


def grid_solve(problem: GridProblem) -> NumbaSolution:
    """Every trajectory of `problem`, with the domain event, in one parallel call."""
    return solve(
        problem.proposed,
        problem.D,
        problem.A,
        problem.P,
        problem.amplitude,
        problem.frequency,
        problem.x0,
        problem.times,
        problem.time_index,
        rtol=problem.rtol,
        atol=problem.atol,
        stall_step=problem.stall_step,
        max_steps=problem.max_steps,
    )


def grid_baseline(
    config: Path | str, repeats: int, log: Callable[[str], None] = lambda m: None
) -> dict[str, Any]:
    """Time the job at `config` as bare numba solves: a first call, then `repeats` timed ones.

    The wall time of a call includes building the inputs from the job (`grid_problem`), as the
    sweep's includes its planning.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    seconds: list[float] = []
    first_s = 0.0
    out: NumbaSolution | None = None
    problem: GridProblem | None = None
    for k in range(repeats + 1):
        started = time.perf_counter()
        problem = grid_problem(config)
        out = grid_solve(problem)
        elapsed = time.perf_counter() - started
        if k == 0:
            first_s = elapsed
        else:
            seconds.append(elapsed)
        log(f"numba grid {problem.config}: {'first' if k == 0 else 'timed'} call {elapsed:.2f} s")
    assert out is not None and problem is not None
    wall = _median(seconds)
    steps = out.num_steps.reshape(problem.shape)
    status = out.status.reshape(problem.shape)
    return {
        "config": problem.config,
        "solver": "numba DP5 (scalar, prange over trajectories), domain event, stall floor",
        "trajectories": problem.trajectories,
        "shape": {
            "models": problem.shape[0],
            "inputs": problem.shape[1],
            "points": problem.shape[2] * problem.shape[3] * problem.shape[4],
        },
        "samples": int(problem.times.shape[1]),
        "threads": threads(),
        "repeats": repeats,
        "wall_s": wall,
        "wall_s_repeats": seconds,
        "first_call_s": first_s,
        "compile_s": max(first_s - wall, 0.0),
        "traj_per_s": problem.trajectories / wall,
        "element_steps": int(steps.sum()),
        "element_steps_per_s": float(steps.sum()) / wall,
        "steps_mean": float(steps.mean()),
        "steps_max": int(steps.max()),
        "status": {m: status_counts(status[k]) for k, m in enumerate(problem.models)},
    }
