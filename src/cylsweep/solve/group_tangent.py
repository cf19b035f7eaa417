"""The grouped pair solve differentiated in forward mode, chunk by chunk.

`group_tangent_core` runs one chunk of `cylsweep.solve.group.group_core` inside `jax.jvp`,
three tangents at once (one per coordinate of `PARAMETERS`), so that the derivatives ride
the group's own steps and SIMD lanes: a sweep with `sensitivities: true` solves each point
once, and its derivatives are those of the values it stores. The tangents of the state's
differentiable leaves (`DIFFERENTIABLE`) go in and come out of each chunk, as the state
does; the host strings them from chunk to chunk (`cylsweep.engine.group_pool`).

The parameters are perturbed as θ* = (D* 10^δ₀, A* + δ₁, P* 10^δ₂) about δ = 0, so the
values are computed from the very D*, A*, P* of the plain solve, and d/dδ is d/d(log10 D*,
A*, log10 P*). The points of a group are coupled only through the shared step, whose size
stops gradients (`group_core(..., tangents=True)`), so each point's tangents are its own.
"""

from __future__ import annotations

from dataclasses import fields

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.model.arraytypes import Reals, Scalar, Times
from cylsweep.model.equations import Formulation, State, outputs
from cylsweep.model.inputs import Signal
from cylsweep.model.params import ThetaStar
from cylsweep.solve.group import GroupChunk, GroupState, group_core
from cylsweep.solve.settings import Controls
from cylsweep.solve.single import initial_state

#: The leaves of a `GroupState` that depend smoothly on θ*, and so carry tangents.
DIFFERENTIABLE = ("x", "t_end", "t_fit", "s1", "s2", "err")

_LN10 = float(np.log(10.0))


class GroupTangentChunk(GroupChunk):
    """A `GroupChunk` and the tangents of its `DIFFERENTIABLE` leaves along `PARAMETERS`
    (`cylsweep.solve.tangent`), on a last axis of 3."""

    d_x: Reals  # (G, M, 4, 3)
    d_t_end: Reals  # (G, M, 3)
    d_t_fit: Reals  # (G, 3)
    d_s1: Reals  # (G, 5, 3)
    d_s2: Reals
    d_err: Reals


def perturbed(point: ThetaStar, delta: Reals) -> ThetaStar:
    """θ* moved by δ (G, 3) along (log10 D*, A*, log10 P*); exactly `point` at δ = 0."""
    return ThetaStar(
        point.D * jnp.exp(_LN10 * delta[:, 0]),
        point.A + delta[:, 1],
        point.P * jnp.exp(_LN10 * delta[:, 2]),
    )


def _basis(G: int, dtype) -> Reals:
    """(3, G, 3): direction k moves every point along coordinate k."""
    return jnp.broadcast_to(jnp.eye(3, dtype=dtype)[:, None, :], (3, G, 3))


def initial_tangents(
    initial: str | tuple[float, ...], point: ThetaStar
) -> tuple[Reals, Reals, Reals, Reals]:
    """(x0 (G, 2, 4), d_x0 (G, 2, 4, 3), shift (G, 5), d_shift (G, 5, 3)): both models' initial
    pressure state and the reference's outputs there (the FIT's shift), with their tangents."""
    G = jnp.shape(point.D)[0]

    def start(delta):
        theta = perturbed(point, delta).as_theta()
        x = jnp.stack(
            [jnp.asarray(c, dtype=float) * jnp.ones(G) for c in initial_state(initial, theta)], -1
        )
        shift = jnp.stack(outputs(State(*x.T), theta), -1)
        return jnp.stack([x, x], 1), shift

    zero = jnp.zeros((G, 3))
    (x0, shift), (d_x0, d_shift) = jax.vmap(
        lambda d: jax.jvp(start, (zero,), (d,)), out_axes=(None, -1)
    )(_basis(G, zero.dtype))
    return x0, d_x0, shift, d_shift


def group_tangent_core(
    forms: tuple[Formulation, ...],
    solver: diffrax.AbstractERK,
    signal: Signal,
    point: ThetaStar,
    state: GroupState,
    d_state: tuple[Reals, ...],
    shift: Reals,
    d_shift: Reals,
    ts: Times,
    t0: Scalar,
    t_stop: Scalar,
    t1: Scalar,
    budget: Scalar,
    controls: Controls,
) -> GroupTangentChunk:
    """One chunk of `group_core` for the points `point` (a `ThetaStar` of (G,) arrays) and
    its derivatives: `d_state` holds the tangents of `state`'s `DIFFERENTIABLE` leaves at
    `t0`, in that order, `d_shift` (G, 5, k) those of `shift`, along the first k of the
    three coordinates (3 for a sweep; fewer to time them, `scripts/tangent_breakdown.py`)."""
    G = state.x.shape[0]
    rest = {f.name: getattr(state, f.name) for f in fields(GroupState)}

    def chunk(delta, leaves, shift):
        st = GroupState(**{**rest, **dict(zip(DIFFERENTIABLE, leaves, strict=True))})
        theta = perturbed(point, delta).as_theta()
        out = group_core(
            forms, solver, signal, theta, st, shift, ts, t0, t_stop, t1, budget, controls,
            tangents=True,
        )  # fmt: skip
        return tuple(getattr(out, k) for k in DIFFERENTIABLE), out

    leaves = tuple(getattr(state, k) for k in DIFFERENTIABLE)
    zero = jnp.zeros((G, 3), state.x.dtype)

    def push(direction, d_leaves, d_shift):
        return jax.jvp(chunk, (zero, leaves, shift), (direction, d_leaves, d_shift), has_aux=True)

    directions = _basis(G, zero.dtype)[: d_shift.shape[-1]]
    _, tangents, out = jax.vmap(push, in_axes=(0, -1, -1), out_axes=(None, -1, None))(
        directions, tuple(d_state), d_shift
    )
    return GroupTangentChunk(
        **{f.name: getattr(out, f.name) for f in fields(GroupChunk)},
        **{f"d_{k}": v for k, v in zip(DIFFERENTIABLE, tangents, strict=True)},
    )
