"""Both models advanced as one system, with the FIT integrals computed alongside.

The model-to-model FIT compares the candidate with the reference over [0, T_e], where T_e is
the earlier end of existence of the two. Sampled norms alias the fast hydraulic oscillation
(physics.md §7), so the sweep computes the norms in continuous time: the state carries, per
output channel i,

    S1_i = ∫ (y_i - c_i) dt,   S2_i = ∫ (y_i - c_i)^2 dt,   E_i = ∫ (ŷ_i - y_i)^2 dt

with y the reference, ŷ the candidate and c = y(0) a shift that keeps S2 free of cancellation.
The solve stops at T_e, the first boundary crossing of either model, and `fit.fit_from_integrals`
turns the integrals into FIT.

A model that is still inside its domain at T_e is then continued alone to its own t_e
(`continue_survivors`), so that each model has its own status, t_e and trajectory. When the pair
stalls, both models are continued, and the one that cannot go on stalls again at once.
"""

from __future__ import annotations

from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from cylsweep.inputs import Signal
from cylsweep.models import CHANNELS, Formulation, State, outputs
from cylsweep.params import Theta
from cylsweep.solve import (
    TRACE_COUNTS,
    Controls,
    RawSolution,
    Status,
    domain_margins,
    integrate,
    solve_core,
    status_of,
)

N_CHANNELS = len(CHANNELS)


class PairSolution(eqx.Module):
    """Result of `pair_core` for one point (batched under vmap)."""

    t_end: Any  # T_e: where the pair solve ended
    result: Any  # diffrax result code of the pair solve
    exited: Any  # (2,) bool: which model reached its boundary at T_e (event endings only)
    status: Any  # (2,) int: the pair's ending assigned to each model, before continuation
    final: Any  # (State, State) at T_e
    samples: Any  # (ref outputs, cand outputs), each a tuple of 5 arrays over ts
    s1: Any  # (5,) ∫ (y - y(0)) dt over [0, T_e]
    s2: Any  # (5,) ∫ (y - y(0))^2 dt
    err: Any  # (5,) ∫ (ŷ - y)^2 dt
    num_steps: Any


def pair_core(
    ref_form: Formulation,
    cand_form: Formulation,
    solver: diffrax.AbstractSolver,
    max_steps: int,
    signal: Signal,
    theta: Theta,
    x0_ref: State,
    x0_cand: State,
    t1: Any,
    ts: Any,
    controls: Controls,
) -> PairSolution:
    """Solve reference and candidate together over [0, T_e], with the FIT integrals.

    The error control covers the two model states only; the integrals are quadratures of
    their outputs and inherit their accuracy.
    """
    TRACE_COUNTS[("pair", ref_form.model, cand_form.model, type(solver).__name__)] += 1
    c = jnp.stack(outputs(x0_ref, theta))

    def rhs(t, z):
        y_ref, y_cand, _ = z
        u = signal(t)
        o_ref = jnp.stack(outputs(ref_form.decode(y_ref, theta), theta))
        o_cand = jnp.stack(outputs(cand_form.decode(y_cand, theta), theta))
        dev = o_ref - c
        return (
            ref_form.rates(y_ref, u, theta),
            cand_form.rates(y_cand, u, theta),
            (dev, dev**2, (o_cand - o_ref) ** 2),
        )

    def margins(z):
        y_ref, y_cand, _ = z
        m_ref = jnp.min(jnp.stack(domain_margins(ref_form.decode(y_ref, theta), theta)))
        m_cand = jnp.min(jnp.stack(domain_margins(cand_form.decode(y_cand, theta), theta)))
        return m_ref, m_cand

    def sample(z):
        y_ref, y_cand, _ = z
        return (
            outputs(ref_form.decode(y_ref, theta), theta),
            outputs(cand_form.decode(y_cand, theta), theta),
        )

    def final(z):
        y_ref, y_cand, q = z
        return (tuple(ref_form.decode(y_ref, theta)), tuple(cand_form.decode(y_cand, theta)), q)

    zeros = jnp.zeros(N_CHANNELS)
    run = integrate(
        rhs,
        (ref_form.encode(x0_ref, theta), cand_form.encode(x0_cand, theta), (zeros, zeros, zeros)),
        lambda z: jnp.minimum(*margins(z)),
        sample,
        final,
        signal=signal,
        solver=solver,
        controls=controls,
        max_steps=max_steps,
        t0=jnp.zeros_like(t1),
        t1=t1,
        ts=ts,
        norm=lambda e: optx.rms_norm((e[0], e[1])),
    )
    end_ref, end_cand, (s1, s2, err) = run.end
    final_ref, final_cand = State(*end_ref), State(*end_cand)
    m_ref = jnp.min(jnp.stack(domain_margins(final_ref, theta)))
    m_cand = jnp.min(jnp.stack(domain_margins(final_cand, theta)))
    is_event = run.result == diffrax.RESULTS.event_occurred
    exited = jnp.stack([is_event & (m_ref <= m_cand), is_event & (m_cand < m_ref)])
    status = jnp.stack(
        [status_of(run.result, final_ref, theta), status_of(run.result, final_cand, theta)]
    )
    saved = jnp.isfinite(run.sample_ts)
    samples = jax.tree.map(lambda ch: jnp.where(saved, ch, jnp.nan), run.samples)
    return PairSolution(
        t_end=run.t_end,
        result=run.result,
        exited=exited,
        status=status,
        final=(final_ref, final_cand),
        samples=samples,
        s1=s1,
        s2=s2,
        err=err,
        num_steps=run.stats["num_steps"],
    )


def needs_continuation(pair: PairSolution) -> Any:
    """(2,) bool: which model goes on alone after T_e.

    After an event, the model that did not cross goes on. After a stall, both go on (the one
    that caused it stalls again at once). After a completed solve, or an exhausted step budget
    or a solver failure, neither does.
    """
    event = pair.result == diffrax.RESULTS.event_occurred
    stalled = pair.result == diffrax.RESULTS.dt_min_reached
    return (event & ~pair.exited) | stalled


def continue_survivors(
    forms: tuple[Formulation, Formulation],
    solver: diffrax.AbstractSolver,
    max_steps: int,
    signal: Signal,
    theta: Theta,
    pair: PairSolution,
    t1: Any,
    ts: Any,
    controls: Controls,
) -> tuple[RawSolution, RawSolution]:
    """Continue each model that is still alive from T_e to t1 (a zero-length solve otherwise)."""
    go_on = needs_continuation(pair)
    scales = (1.0, 1.0, 1.0, 1.0)
    out = []
    for i, form in enumerate(forms):
        t0 = jnp.where(go_on[i], pair.t_end, t1)
        out.append(
            solve_core(
                form, solver, max_steps, signal, theta, pair.final[i], t0, t1, ts, controls, scales
            )
        )
    return out[0], out[1]


class ModelResult(eqx.Module):
    """Per-model outcome of a pair solve and its continuation."""

    status: Any
    t_e: Any
    num_steps: Any
    samples: Any  # tuple of 5 arrays over ts


def merge(
    pair: PairSolution, cont: tuple[RawSolution, RawSolution], ts: Any
) -> tuple[ModelResult, ModelResult]:
    """Each model's status, t_e, steps and trajectory from the pair solve and its continuation."""
    go_on = needs_continuation(pair)
    results = []
    for i in range(2):
        c = cont[i]
        status = jnp.where(go_on[i], c.status, pair.status[i])
        # A continuation that stalls where it starts is the pair's own stall.
        t_e = jnp.where(go_on[i], c.t_e, pair.t_end)
        after = ts > pair.t_end
        samples = tuple(
            jnp.where(after & go_on[i], c_ch, p_ch)
            for c_ch, p_ch in zip(c.outputs, pair.samples[i], strict=True)
        )
        steps = pair.num_steps + jnp.where(go_on[i], c.num_steps, 0)
        results.append(
            ModelResult(status=status.astype(jnp.uint8), t_e=t_e, num_steps=steps, samples=samples)
        )
    return results[0], results[1]


__all__ = [
    "ModelResult",
    "PairSolution",
    "Status",
    "continue_survivors",
    "merge",
    "needs_continuation",
    "pair_core",
]
