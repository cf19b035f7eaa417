"""The baselines cylsweep is measured against, on the same problem as the steady workload.

Each baseline solves the same model (`Steady.model`), from the same initial state, with the
same input and tolerances, and samples the same 200 times:

- **scipy** `solve_ivp` with LSODA or DOP853, one trajectory after another in this process,
  `t_eval` = the sample times. The right-hand side is plain Python on floats, written from
  docs/physics.md §2 (not from cylsweep's code), with the same continuous extension of the
  valve's square roots as cylsweep (max(argument, 0)). No events: no point of the steady box
  leaves the domain (the benchmark checks the statuses), and an event would only add cost to
  the baseline, which would flatter cylsweep's speedup.
- **plain vmap**: `jax.jit(jax.vmap(diffrax.diffeqsolve))` with the state as one (4,) array,
  Tsit5 + `PIDController(rtol, atol)`, `SaveAt(ts=...)`, otherwise diffrax's defaults (its
  default adjoint included), no events, no stall floor, one device. The vector field is
  `cylsweep.model.equations.state_rates`, so the two JAX solvers evaluate the same arithmetic
  and the comparison is one of solver machinery (scalar-tuple state, event, device split), not of
  right-hand sides.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.bench.measure import median_rate
from cylsweep.bench.workloads import STEADY, Steady
from cylsweep.model.equations import State, state_rates
from cylsweep.model.params import ThetaStar
from cylsweep.solve.single import initial_state

SCIPY_METHODS = ("LSODA", "DOP853")


def numpy_rhs(
    model: str, D: float, A: float, P: float, amplitude: float, frequency: float
) -> Callable[[float, Any], list[float]]:
    """dx*/dt* of physics.md §2 at one point, on Python floats (fast for scipy's loop)."""
    omega = 2.0 * math.pi * frequency
    proposed = model == "proposed"

    def root(x: float) -> float:
        return math.sqrt(x) if x > 0.0 else 0.0

    def rhs(t: float, x: Any) -> list[float]:
        s, v, pc, pr = x
        u = amplitude * math.sin(omega * t)
        if u > 0.0:
            qc, qr = root(P - pc) * u, root(pr) * u
        elif u < 0.0:
            qc, qr = root(pc) * u, root(P - pr) * u
        else:
            qc = qr = 0.0
        vc, vr = 0.5 + s, A * (0.5 - s)
        bc = math.sqrt(1.0 + 2.0 * pc) if proposed else 1.0
        br = math.sqrt(1.0 + 2.0 * pr) if proposed else 1.0
        return [v, -D * v + pc - A * pr, bc * (-bc * v + qc) / vc, br * (A * br * v - qr) / vr]

    return rhs


def with_force(states: np.ndarray, A: float) -> np.ndarray:
    """(samples, 4) states -> (samples, 5) outputs (s, v, p_cap, p_rod, f = p_cap - A* p_rod)."""
    return np.column_stack([states, states[:, 2] - A * states[:, 3]])


def scipy_solve(
    method: str,
    D: float,
    A: float,
    P: float,
    work: Steady = STEADY,
    rtol: float | None = None,
    atol: float | None = None,
) -> tuple[np.ndarray, int]:
    """One scipy trajectory: (outputs (samples, 5), function evaluations)."""
    from scipy.integrate import solve_ivp

    sol = solve_ivp(
        numpy_rhs(work.model, D, A, P, work.amplitude, work.frequency),
        (0.0, work.duration),
        work.initial_state(D, A, P),
        method=method,
        t_eval=work.times(),
        rtol=work.rtol if rtol is None else rtol,
        atol=work.atol if atol is None else atol,
    )
    if sol.status != 0 or sol.y.shape[1] != work.samples:
        raise RuntimeError(f"scipy {method} failed at D*={D}, A*={A}, P*={P}: {sol.message}")
    return with_force(sol.y.T, A), int(sol.nfev)


def scipy_baseline(
    method: str, points: tuple[np.ndarray, ...], repeats: int, work: Steady = STEADY
) -> tuple[dict[str, Any], np.ndarray]:
    """Time scipy on `points`, `repeats` times; (JSON-able result, outputs (n, samples, 5))."""
    D, A, P = points
    seconds, outputs, nfev = [], [], []
    for r in range(repeats):
        started = time.perf_counter()
        run = [scipy_solve(method, d, a, p, work) for d, a, p in zip(D, A, P, strict=True)]
        seconds.append(time.perf_counter() - started)
        if r == 0:
            outputs = [o for o, _ in run]
            nfev = [k for _, k in run]
    return {
        "method": method,
        "points": len(D),
        "repeats": repeats,
        "wall_s_repeats": seconds,
        "traj_per_s": median_rate(len(D), seconds),
        "nfev_mean": float(np.mean(nfev)),
    }, np.stack(outputs)


@lru_cache(maxsize=8)
def plain_vmap_kernel(model: str, rtol: float, atol: float, max_steps: int) -> Any:
    """`kernel(D, A, P, signal, ts) -> (ys (B, samples, 4), accepted, rejected)`.

    Written as a user would write it: tolerances as Python numbers, one (4,) state array.
    """

    def one(d, a, p, signal, ts):
        theta = ThetaStar(d, a, p).as_theta()

        def field(t, y, args):
            return jnp.stack(state_rates(model, State(*y), signal(t), theta))

        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            diffrax.Tsit5(),
            t0=0.0,
            t1=ts[-1],
            dt0=None,
            y0=jnp.stack(initial_state(STEADY.initial, theta)),
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
            max_steps=max_steps,
            throw=False,
        )
        return sol.ys, sol.stats["num_accepted_steps"], sol.stats["num_rejected_steps"]

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, None, None)))


def plain_vmap_solve(
    points: tuple[np.ndarray, ...],
    work: Steady = STEADY,
    rtol: float | None = None,
    atol: float | None = None,
    device: Any = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One call of the plain baseline: (outputs (n, samples, 5), steps (n,)) on the host."""
    kernel = plain_vmap_kernel(
        work.model,
        work.rtol if rtol is None else rtol,
        work.atol if atol is None else atol,
        work.max_steps,
    )
    device = device or jax.local_devices()[0]
    args = jax.device_put(
        (*(jnp.asarray(x) for x in points), work.signal(), jnp.asarray(work.times())), device
    )
    ys, accepted, rejected = jax.tree.map(np.asarray, kernel(*args))
    A = np.asarray(points[1])
    outputs = np.concatenate([ys, (ys[..., 2] - A[:, None] * ys[..., 3])[..., None]], axis=-1)
    return outputs, accepted + rejected


def plain_vmap_baseline(
    points: tuple[np.ndarray, ...], repeats: int, work: Steady = STEADY, device: Any = None
) -> tuple[dict[str, Any], np.ndarray]:
    """Time the plain baseline on all `points` as one batch; (JSON-able result, outputs)."""
    started = time.perf_counter()
    outputs, steps = plain_vmap_solve(points, work, device=device)
    first_s = time.perf_counter() - started
    seconds = []
    for _ in range(repeats):
        started = time.perf_counter()
        plain_vmap_solve(points, work, device=device)
        seconds.append(time.perf_counter() - started)
    n = len(points[0])
    rate = median_rate(n, seconds)
    return {
        "batch": n,
        "devices": 1,
        "repeats": repeats,
        "wall_s_repeats": seconds,
        "traj_per_s": rate,
        "element_steps_per_s": float(steps.sum()) * rate / n,
        "steps_mean": float(steps.mean()),
        "lockstep_efficiency": float(steps.mean() / steps.max()),
        "first_call_s": first_s,
        "compile_s": max(first_s - float(np.median(seconds)), 0.0),
    }, outputs
