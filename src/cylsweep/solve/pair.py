"""Both models advanced as one system, with the FIT integrals computed alongside.

The model-to-model FIT compares the candidate with the reference over [0, T_e], where T_e is
the earlier end of existence of the two. Sampled norms alias the fast hydraulic oscillation
(physics.md §7), so the sweep computes the norms in continuous time: the state carries, per
output channel i,

    S1_i = ∫ (y_i - c_i) dt,   S2_i = ∫ (y_i - c_i)^2 dt,   E_i = ∫ (ŷ_i - y_i)^2 dt

with y the reference, ŷ the candidate and c = y(0) a shift that keeps S2 free of cancellation.
`fit.fit_from_integrals` turns them into FIT.

A solve of the pair is a *segment*. The first segment starts both models at t = 0 and ends at
T_e, where the first of them leaves its domain or stalls. A second segment, with the same
compiled kernel, continues the other model alone (`alive` masks the one that ended: its rates
are zero and its boundary is ignored) to its own t_e, so that each model gets its own status,
t_e and trajectory. A segment may itself run in chunks of a bounded number of steps; the host
side, which strings chunks and segments together, is `cylsweep.engine.pools`.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax.numpy as jnp
import optimistix as optx

from cylsweep.model.arraytypes import IntArray, IntLike, RealArray, Scalar, Times
from cylsweep.model.domain import domain_margins
from cylsweep.model.equations import N_CHANNELS, Formulation, State, outputs
from cylsweep.model.inputs import Signal
from cylsweep.model.params import Theta
from cylsweep.solve.integrate import integrate
from cylsweep.solve.settings import Controls
from cylsweep.solve.single import TRACE_COUNTS
from cylsweep.solve.status import ending_of


class PairSolution(eqx.Module):
    """Result of one segment for one point (batched under vmap)."""

    t_end: RealArray  # where the segment ended
    ending: IntArray  # `Ending` code
    margin: RealArray  # (2,) each model's smallest domain margin at t_end
    boundary: IntArray  # (2,) index into `BOUNDARIES` of that margin
    final: RealArray  # (2, 4) pressure states at t_end
    samples: RealArray  # (2, S, 5) outputs at ts (clipped to [t0, t1]; NaN past t_end)
    s1: RealArray  # (5,)
    s2: RealArray  # (5,)
    err: RealArray  # (5,)
    num_steps: IntLike
    last_dt: RealArray  # size of the last accepted step: the first step of a continuation


def pair_core(
    forms: tuple[Formulation, Formulation],
    solver: diffrax.AbstractSolver,
    max_steps: int,
    signal: Signal,
    theta: Theta,
    x0: RealArray,  # (2, 4)
    alive: RealArray,  # (2,)
    fit_weight: Scalar,
    shift: RealArray,  # (5,)
    t0: Scalar,
    dt0: Scalar,
    t1: Scalar,
    ts: Times,
    controls: Controls,
    track_last_step: bool = True,
) -> PairSolution:
    """One segment of the pair (reference, candidate) from pressure states x0 (2, 4) at t0.

    `alive` (2,) is 1 for a model that moves and 0 for one that is frozen; `fit_weight` is 1
    to accumulate the FIT integrals and 0 not to; `shift` (5,) is the c of the integrals, the
    reference's outputs at t = 0 (a continued segment keeps its first chunk's). The error
    control covers the two model states only: the integrals are quadratures of their outputs
    and inherit their accuracy. `dt0` is the first step: a continued chunk starts with the
    last accepted step of the chunk before (diffrax's own first-step heuristic evaluates the
    vector field at an Euler step ahead, which can leave the domain near a boundary and make
    the whole chunk NaN). `track_last_step` is that of `solve.integrate`: without it
    `last_dt` is NaN, and a solve stopped by its step limit ends where diffrax says, which is
    its last accepted step when the point is solved on its own (not a lane of a vmap).
    """
    TRACE_COUNTS[("pair", forms[0].model, forms[1].model, type(solver).__name__)] += 1
    ref, cand = forms
    x_ref, x_cand = State(*x0[0]), State(*x0[1])
    c = shift

    def rhs(t, z):
        y_ref, y_cand, _ = z
        u = signal(t)
        o_ref = jnp.stack(outputs(ref.decode(y_ref, theta), theta))
        o_cand = jnp.stack(outputs(cand.decode(y_cand, theta), theta))
        dev = o_ref - c
        # `where`, not a product: a frozen model may sit where its rates are infinite.
        return (
            tuple(jnp.where(alive[0] > 0, r, 0.0) for r in ref.rates(y_ref, u, theta)),
            tuple(jnp.where(alive[1] > 0, r, 0.0) for r in cand.rates(y_cand, u, theta)),
            (fit_weight * dev, fit_weight * dev**2, fit_weight * (o_cand - o_ref) ** 2),
        )

    def model_margins(z):
        y_ref, y_cand, _ = z
        per_model = []
        for form, y in ((ref, y_ref), (cand, y_cand)):
            per_model.append(jnp.stack(domain_margins(form.decode(y, theta), theta)))
        return jnp.stack(per_model)  # (2, 6)

    def margin(z):
        smallest = jnp.min(model_margins(z), axis=1)
        return jnp.min(jnp.where(alive > 0, smallest, 1.0))

    def sample(z):
        y_ref, y_cand, _ = z
        return jnp.stack(
            [
                jnp.stack(outputs(ref.decode(y_ref, theta), theta)),
                jnp.stack(outputs(cand.decode(y_cand, theta), theta)),
            ]
        )

    def final(z):
        y_ref, y_cand, q = z
        states = jnp.stack(
            [
                jnp.stack(tuple(ref.decode(y_ref, theta))),
                jnp.stack(tuple(cand.decode(y_cand, theta))),
            ]
        )
        return states, model_margins(z), q

    zeros = jnp.zeros(N_CHANNELS)
    run = integrate(
        rhs,
        (ref.encode(x_ref, theta), cand.encode(x_cand, theta), (zeros, zeros, zeros)),
        margin,
        sample,
        final,
        signal=signal,
        solver=solver,
        controls=controls,
        max_steps=max_steps,
        t0=t0,
        t1=t1,
        ts=ts,
        norm=lambda e: optx.rms_norm((e[0], e[1])),
        dt0=dt0,
        track_last_step=track_last_step,
    )
    states, margins, (s1, s2, err) = run.end
    samples = jnp.where(run.saved[None, :, None], jnp.moveaxis(run.samples, 0, 1), jnp.nan)
    last_dt = run.last_dt if track_last_step else jnp.full((), jnp.nan)
    assert last_dt is not None  # `integrate` records it with `track_last_step`
    return PairSolution(
        t_end=run.t_end,
        ending=ending_of(run.result),
        margin=jnp.min(margins, axis=1),
        boundary=jnp.argmin(margins, axis=1),
        final=states,
        samples=samples,
        s1=s1,
        s2=s2,
        err=err,
        num_steps=run.stats["num_steps"],
        last_dt=last_dt,
    )
