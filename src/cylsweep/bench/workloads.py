"""What the benchmark solves: the steady workload, its points, and cylsweep's kernel for it.

The steady workload is one model at one input over a box of (D*, A*, P*) where every point
completes the test period: the cost per point is nearly uniform (about 300 Tsit5 steps), so
the measurement shows the cost of the batched solver itself, not of grouping a heavy-tailed
grid (that is the sweep workload's job).

The points: `numpy.random.default_rng(0)` draws log10 D* ~ U[-1, 0], then A* ~ U[0.7, 0.9],
then log10 P* ~ U[-2.5, -2], each as one vector of `STEADY_POINTS` (4096) values. `--quick`
takes the first points of the same draw, so its points are a subset of the full run's.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.engine.batching import batch_kernel, resolve
from cylsweep.engine.kernel_store import StoredKernel
from cylsweep.model.equations import formulation
from cylsweep.model.inputs import Sine, as_arrays
from cylsweep.model.params import ThetaStar
from cylsweep.solve.settings import SOLVERS, Controls, SolverSettings
from cylsweep.solve.single import initial_state, solve_core

#: Number of points of the steady draw, and its seed.
STEADY_POINTS = 4096
STEADY_SEED = 0

#: The box of the draw: (low, high) of log10 D*, A*, log10 P*.
BOX = {"log10_D": (-1.0, 0.0), "A": (0.7, 0.9), "log10_P": (-2.5, -2.0)}


@dataclass(frozen=True)
class Steady:
    """The steady workload's problem: the proposed model, a sine, the balanced state.

    Tolerances and solver are the shipped sweeps' primary solver (Tsit5, rtol 1e-8, atol 1e-10),
    so that the benchmark measures the configuration the sweeps run.
    """

    model: str = "proposed"
    amplitude: float = 0.01
    frequency: float = 0.15
    periods: float = 5.0
    samples: int = 200
    initial: str = "balanced"
    method: str = "tsit5"
    rtol: float = 1e-8
    atol: float = 1e-10
    max_steps: int = 100_000

    @property
    def duration(self) -> float:
        """T_u* = periods / f*."""
        return self.periods / self.frequency

    def times(self) -> np.ndarray:
        """The sample times, evenly spaced over [0, T_u*] including both ends."""
        return np.linspace(0.0, self.duration, self.samples)

    def signal(self) -> Sine:
        return as_arrays(Sine(self.amplitude, self.frequency))

    def settings(self, rtol: float | None = None, atol: float | None = None) -> SolverSettings:
        return SolverSettings(
            method=self.method,
            rtol=self.rtol if rtol is None else rtol,
            atol=self.atol if atol is None else atol,
            max_steps=self.max_steps,
        )

    def controls(self, rtol: float | None = None, atol: float | None = None) -> Controls:
        return Controls.from_settings(self.settings(rtol, atol), self.duration)

    def initial_state(self, D: float, A: float, P: float) -> np.ndarray:
        """x*(0) = (s, v, p_cap, p_rod) at one point, as cylsweep defines it."""
        theta = ThetaStar(D, A, P).as_theta()
        return np.asarray([float(x) for x in initial_state(self.initial, theta)])


STEADY = Steady()


def draw_points(n: int = STEADY_POINTS, seed: int = STEADY_SEED) -> tuple[np.ndarray, ...]:
    """(D*, A*, P*) of the steady workload: the first `n` of the seeded draw of 4096.

    The draw is always of 4096 values per axis (D, then A, then P), so a smaller `n` is a
    prefix of the full set, not a different sample.
    """
    if not 1 <= n <= STEADY_POINTS:
        raise ValueError(f"the steady draw has 1 to {STEADY_POINTS} points, asked for {n}")
    rng = np.random.default_rng(seed)
    log_d = rng.uniform(*BOX["log10_D"], STEADY_POINTS)
    a = rng.uniform(*BOX["A"], STEADY_POINTS)
    log_p = rng.uniform(*BOX["log10_P"], STEADY_POINTS)
    return 10.0 ** log_d[:n], a[:n], 10.0 ** log_p[:n]


class KernelOutput(eqx.Module):
    """One batch of the steady kernel: outputs (B, samples, 5), status and step counts (B,)."""

    outputs: Any
    status: Any
    num_accepted: Any
    num_rejected: Any


@lru_cache(maxsize=8)
def steady_kernel(
    model: str,
    method: str,
    max_steps: int,
    coordinates: str = "pressure",
    batching: str = "auto",
) -> Any:
    """`kernel(signal, D, A, P, t1, ts, controls) -> KernelOutput`, batched over D, A, P.

    The sweep's single-model core (`cylsweep.solve.single.solve_core`: domain event, stall floor,
    `SaveAt(ts)`), batched over points like the sweep's kernels (`cylsweep.engine.batching`; `auto`:
    `map` on a CPU backend, `vmap` on an accelerator). The initial
    state is built inside from the point, as the sweep builds it. Coordinate scales are 1:
    in the special representation (M = L = A_cap = b = 1) every scale of θ* is 1.
    `coordinates` picks the state the solver integrates (pressure, casimir, volume; see
    `cylsweep.model.equations.formulation`); the outputs are the same channels in every case.
    """
    form = formulation(model, coordinates)
    solver = SOLVERS[method]()
    unit = (1.0, 1.0, 1.0, 1.0)

    def point(signal, d, a, p, t1, ts, controls) -> KernelOutput:
        theta = ThetaStar(d, a, p).as_theta()
        x0 = initial_state(STEADY.initial, theta)
        out = solve_core(
            form, solver, max_steps, signal, theta, x0, jnp.zeros_like(t1), t1, ts, controls, unit
        )
        return KernelOutput(
            outputs=jnp.stack(out.outputs, axis=-1),
            status=out.status,
            num_accepted=out.num_accepted,
            num_rejected=out.num_rejected,
        )

    batching = resolve(batching)
    jitted = batch_kernel(point, (None, 0, 0, 0, None, None, None), batching)
    key = (model, method, max_steps, coordinates, batching)
    return StoredKernel("steady", key, jitted, KernelOutput)


def steady_tail(
    work: Steady = STEADY, rtol: float | None = None, atol: float | None = None
) -> tuple:
    """The unbatched trailing arguments (t1, ts, controls) of `steady_kernel`."""
    return (
        jnp.asarray(work.duration),
        jnp.asarray(work.times()),
        work.controls(rtol, atol),
    )


def solve_steady(
    D: np.ndarray,
    A: np.ndarray,
    P: np.ndarray,
    work: Steady = STEADY,
    rtol: float | None = None,
    atol: float | None = None,
) -> KernelOutput:
    """One unsplit call of the steady kernel on the default device, as host arrays.

    For tests and small checks; the benchmark itself calls the kernel through `DeviceSplit`.
    """
    kernel = steady_kernel(work.model, work.method, work.max_steps)
    batched = (jnp.asarray(D), jnp.asarray(A), jnp.asarray(P))
    out = kernel(work.signal(), *batched, *steady_tail(work, rtol, atol))
    return jax.tree.map(np.asarray, out)
