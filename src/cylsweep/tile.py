"""Solve one tile: a batch of (D*, A*, P*) points for one input, both models, FIT included.

`solve_tile` is jit-compiled once per (formulations, solver, step budget, initial state kind,
input kind, batch size); parameters, input values, tolerances and sample times are traced. It
returns float64 arrays in memory; the store decides what to keep and at which precision.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from cylsweep.fit import fit_from_integrals
from cylsweep.inputs import Signal
from cylsweep.models import Formulation, outputs
from cylsweep.pair import continue_survivors, merge, pair_core
from cylsweep.params import ThetaStar
from cylsweep.solve import Controls, initial_state


class TileOutput(eqx.Module):
    """Per point of the tile; the model axis is (reference, candidate)."""

    fit: Any  # (B, 5)
    fit_reason: Any  # (B, 5) uint8
    status: Any  # (B, 2) uint8
    t_e: Any  # (B, 2)
    num_steps: Any  # (B, 2)
    t_fit: Any  # (B,) T_e, the window of the FIT
    samples: Any  # (B, 2, S, 5)


def _solve_point(
    forms: tuple[Formulation, Formulation],
    solver: diffrax.AbstractSolver,
    max_steps: int,
    initial: str | Sequence[float],
    signal: Signal,
    D: Any,
    A: Any,
    P: Any,
    t1: Any,
    ts: Any,
    controls: Controls,
) -> TileOutput:
    theta = ThetaStar(D, A, P).as_theta()
    x0 = initial_state(initial, theta)
    pair = pair_core(forms[0], forms[1], solver, max_steps, signal, theta, x0, x0, t1, ts, controls)
    cont = continue_survivors(forms, solver, max_steps, signal, theta, pair, t1, ts, controls)
    ref, cand = merge(pair, cont, ts)
    fit, reason = fit_from_integrals(
        pair.s1, pair.s2, pair.err, jnp.stack(outputs(x0, theta)), pair.t_end
    )
    return TileOutput(
        fit=fit,
        fit_reason=reason,
        status=jnp.stack([ref.status, cand.status]),
        t_e=jnp.stack([ref.t_e, cand.t_e]),
        num_steps=jnp.stack([ref.num_steps, cand.num_steps]),
        t_fit=pair.t_end,
        samples=jnp.stack([jnp.stack(ref.samples, axis=-1), jnp.stack(cand.samples, axis=-1)]),
    )


@eqx.filter_jit
def solve_tile(
    forms: tuple[Formulation, Formulation],
    solver: diffrax.AbstractSolver,
    max_steps: int,
    initial: str | tuple[float, ...],
    signal: Signal,
    D: Any,
    A: Any,
    P: Any,
    t1: Any,
    ts: Any,
    controls: Controls,
) -> TileOutput:
    """Solve a batch of points (D, A, P of shape (B,)) for one input; see `TileOutput`."""
    point = jax.vmap(
        lambda d, a, p: _solve_point(
            forms, solver, max_steps, initial, signal, d, a, p, t1, ts, controls
        )
    )
    return point(D, A, P)
