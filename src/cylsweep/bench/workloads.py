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
from functools import lru_cache, partial
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.engine.batching import batch_kernel, resolve
from cylsweep.engine.engine import FIRST_STEP
from cylsweep.engine.kernel_store import StoredKernel
from cylsweep.model.equations import N_CHANNELS, formulation
from cylsweep.model.inputs import Sine, as_arrays
from cylsweep.model.params import ThetaStar
from cylsweep.solve.group import GroupState, group_core
from cylsweep.solve.settings import EXPLICIT, SOLVERS, Controls, SolverSettings
from cylsweep.solve.single import initial_state, solve_core
from cylsweep.solve.status import status_of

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
    """One batch of the steady kernel: outputs (B, samples, 5), status and step counts (B,).

    `paid` is what each lane paid in steps: under `group` batching every lane of a group pays
    the group's steps (accepted and rejected), and `num_accepted` is the point's own effort
    (the steps it would take alone, `cylsweep.solve.group`) with `num_rejected` 0; under
    `map` and `vmap` it is the lane's own accepted plus rejected steps.
    """

    outputs: Any
    status: Any
    num_accepted: Any
    num_rejected: Any
    paid: Any


#: Group size of the steady kernel under `group` batching, chosen by measurement
#: (docs/performance.md, version 12): the steady points cost nearly alike, so a group can be
#: wider than the sweep's, whose points do not.
STEADY_GROUP_SIZE = 64


@lru_cache(maxsize=16)
def steady_kernel(
    model: str,
    method: str,
    max_steps: int,
    coordinates: str = "pressure",
    batching: str = "auto",
    group_size: int = STEADY_GROUP_SIZE,
) -> Any:
    """`kernel(signal, D, A, P, t1, ts, controls) -> KernelOutput`, batched over D, A, P.

    The sweep's single-model solve, batched over points like the sweep's kernels
    (`cylsweep.engine.batching`; `auto`: `group` on a CPU backend, `vmap` on an accelerator):
    under `group`, groups of `group_size` consecutive points share one step
    (`cylsweep.solve.group.group_core` with one model: per-point domain exit, stall and step
    budget); under `map` and `vmap`, `cylsweep.solve.single.solve_core` (domain event, stall
    floor, `SaveAt(ts)`) per point. The initial state is built inside from the point, as the
    sweep builds it. Coordinate scales are 1: in the special representation
    (M = L = A_cap = b = 1) every scale of θ* is 1. `coordinates` picks the state the solver
    integrates (pressure, casimir, volume; see `cylsweep.model.equations.formulation`); the
    outputs are the same channels in every case.
    """
    form = formulation(model, coordinates)
    solver = SOLVERS[method]()
    unit = (1.0, 1.0, 1.0, 1.0)
    batching = resolve(batching)
    if batching == "group":
        if method not in EXPLICIT:
            raise ValueError(f"group batching needs an explicit solver, not {method}")
        jitted = jax.jit(partial(_grouped_steady, form, solver, max_steps, group_size))
        key = (model, method, max_steps, coordinates, batching, group_size)
        return StoredKernel("steady", key, jitted, KernelOutput)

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
            paid=out.num_accepted + out.num_rejected,
        )

    jitted = batch_kernel(point, (None, 0, 0, 0, None, None, None), batching)
    key = (model, method, max_steps, coordinates, batching)
    return StoredKernel("steady", key, jitted, KernelOutput)


def _grouped_steady(form, solver, max_steps, size, signal, D, A, P, t1, ts, controls):
    """The steady points in consecutive groups of `size` (the last padded with idle lanes),
    each group one `group_core` solve of the whole test period; `jax.lax.map` over groups."""
    n = D.shape[0]
    groups = -(-n // size)
    live = (jnp.arange(groups * size) < n).astype(D.dtype).reshape(groups, size)

    def grouped(x):
        return jnp.pad(x, (0, groups * size - n), mode="edge").reshape(groups, size)

    def one(lane):
        d, a, p, on = lane
        theta = ThetaStar(d, a, p).as_theta()
        x0 = jnp.stack(tuple(initial_state(STEADY.initial, theta)), -1)[:, None, :]
        start = GroupState.start(x0, on, FIRST_STEP * t1)
        zeros = jnp.zeros((size, N_CHANNELS), D.dtype)
        chunk = group_core(
            (form,), solver, signal, theta, start, zeros, ts, 0.0, t1, t1, max_steps, controls
        )
        return KernelOutput(
            outputs=chunk.samples[:, 0],
            status=status_of(chunk.ending[:, 0], chunk.boundary[:, 0]),
            num_accepted=jnp.ceil(chunk.effort).astype(jnp.int32),
            num_rejected=jnp.zeros(size, jnp.int32),
            paid=jnp.full(size, chunk.group_steps + chunk.group_rejected, jnp.int32),
        )

    out = jax.lax.map(one, (grouped(D), grouped(A), grouped(P), live))
    return jax.tree.map(lambda x: x.reshape(groups * size, *x.shape[2:])[:n], out)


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
