"""G points as one system: one shared step, every point ending on its own.

On a CPU a diffrax loop costs its bookkeeping, not its arithmetic: one step of one 4-state
trajectory is mostly controller, save and event logic (docs/performance.md, version 12). Here
a *group* of G points is advanced as one system whose state is a pytree of (G,) arrays. One
step size is shared by the group, its error norm is the largest per-point RMS error, and so
every write has one index for the whole group: the loop has no scatter, XLA:CPU compiles it
as one function (`SmallWhileLoopHoistingPass`), and the arithmetic of a step runs on G SIMD
lanes while its bookkeeping is paid once.

The loop is cylsweep's own, around diffrax's solver steps (`solver.step`, the solver's dense
interpolation and error order), because each point must end on its own while the others go
on, which one `diffrax.diffeqsolve` of the whole group cannot do:

- **domain exit**: after each accepted step every live model's margin is checked at
  `CHECKS` fractions of the step on the dense interpolant, not only at its end, so a dip
  through a boundary inside a step is found; the first crossing is located by bisection on
  the interpolant, per point, and the model is frozen there;
- **stall**: a point whose own error asks for a step below the floor stalls at the last
  accepted time (the model nearer its boundary, as `engine.pools.first_to_end` says; the
  other goes on alone); the group's next step is the smallest that the remaining points ask
  for, so one stalling point never drags the group to the floor;
- **step budget**: per point, counted in the steps the point would have taken on its own.
  An accepted group step of size h counts min(1, h / h_own) for a point, where h_own is the
  step its own error asks for (the controller's step, unclipped): a point solved alone takes
  steps of about h_own, so its count matches a solo solve's, while an easy point that shares
  its group with a hard one is not charged for the hard one's small steps. This is also the
  point's `num_steps`, and its predicted cost.

A group solves the pair (reference, candidate) of each point, as the sweep does, or one
model alone (the benchmark's steady workload). A frozen model's rates are zero and its
error leaves the norm. The pair's FIT integrals
(`cylsweep.solve.pair`) are not states here: each accepted step adds a Gauss-Legendre
quadrature of its dense interpolant, per point over the part of the step before the point's
T_e, which costs `nodes` output evaluations per step instead of 15 extra states in every stage.
"""

from __future__ import annotations

from dataclasses import fields

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.model.arrays import namespace
from cylsweep.model.arraytypes import (
    ArrayTree,
    BoolArray,
    Bools,
    IntArray,
    IntLike,
    Ints,
    RealArray,
    Reals,
    Scalar,
    Times,
)
from cylsweep.model.domain import domain_margins
from cylsweep.model.equations import N_CHANNELS, Formulation, State, outputs
from cylsweep.model.inputs import Signal
from cylsweep.model.params import Theta
from cylsweep.solve.settings import Controls
from cylsweep.solve.single import TRACE_COUNTS
from cylsweep.solve.status import Ending

#: Fractions of an accepted step at which the domain margins are checked (the end included).
CHECKS = (0.25, 0.5, 0.75, 1.0)

#: Bisection halvings of a bracket of at most a quarter step: 2^-46 / 4 of a step, below the
#: time resolution of float64 at any t of a sweep.
BISECTIONS = 46

#: diffrax's PIDController defaults, as an I controller (its default coefficients).
SAFETY, FACTOR_MIN, FACTOR_MAX = 0.9, 0.2, 10.0


def quadrature_nodes(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1] for a solver of `order`: enough nodes that
    the quadrature error, O(h^(2n+1)) per step, stays below the solver's local error."""
    n = max(3, (order + 2) // 2)
    x, w = np.polynomial.legendre.leggauss(n)
    return (x + 1) / 2, w / 2


class GroupState(eqx.Module):
    """Where each point of a group stands between chunks (leading axis G), per model
    (reference, candidate) where there are two columns. A chunk takes it and returns it."""

    x: Reals  # (G, M, 4) pressure states; a model that ended keeps its final state
    alive: Bools  # (G, M) bool: the model still moves
    fit_on: Bools  # (G,) bool: the FIT integrals still accumulate (no model has ended)
    t_end: Reals  # (G, M) where an ended model ended
    ending: Ints  # (G, M) its `Ending` code
    boundary: Ints  # (G, M) index into `BOUNDARIES` of its smallest margin at t_end
    steps_at_end: Reals  # (G, M) the point's effort when the model ended
    effort: Reals  # (G,) steps the point would have taken on its own, estimated (above)
    dt_next: Reals  # (G,) the step the point last asked for
    t_fit: Reals  # (G,) T_e of the FIT, once it has ended
    s1: Reals  # (G, 5) the FIT integrals (`cylsweep.solve.pair`)
    s2: Reals
    err: Reals

    @classmethod
    def start(cls, x0: Reals, live: Reals, dt0: Scalar) -> GroupState:
        """The state at t = 0 of points starting from `x0` (G, M, 4), M models per point;
        lanes where `live` is 0 are padding: ended before they start."""
        G, M = x0.shape[:2]
        dtype = x0.dtype
        xp = namespace(x0, live, dt0)  # numpy from the host: nothing to compile
        alive = xp.broadcast_to((live > 0)[:, None], (G, M))
        zeros5 = xp.zeros((G, N_CHANNELS), dtype)
        return cls(
            x=x0,
            alive=alive,
            fit_on=live > 0,
            t_end=xp.zeros((G, M), dtype),
            ending=xp.full((G, M), int(Ending.COMPLETED), xp.int32),
            boundary=xp.zeros((G, M), xp.int32),
            steps_at_end=xp.zeros((G, M), dtype),
            effort=xp.zeros(G, dtype),
            dt_next=xp.full(G, dt0, dtype),
            t_fit=xp.zeros(G, dtype),
            s1=zeros5,
            s2=zeros5,
            err=zeros5,
        )


class GroupChunk(GroupState):
    """What one chunk of a group returns: the `GroupState` at its end (flat, so that a
    serialized kernel returns plain arrays), the samples it reached and the group's steps."""

    samples: Reals  # (G, M, S, 5) outputs at the sample times the chunk reached, else NaN
    group_steps: IntLike  # () accepted steps of the group
    group_rejected: IntLike  # () rejected steps of the group

    @property
    def state(self) -> GroupState:
        return GroupState(**{f.name: getattr(self, f.name) for f in fields(GroupState)})


class _Carry(eqx.Module):
    t: RealArray
    dt: RealArray
    y: ArrayTree
    solver_state: ArrayTree
    made_jump: BoolArray
    alive: Bools  # (G, M) bool
    fit_on: Bools  # (G,) bool
    t_end: Reals  # (G, M)
    ending: Ints  # (G, M) int32
    boundary: Ints  # (G, M) int32
    steps_at_end: Reals  # (G, M) the point's effort when the model ended
    effort: Reals  # (G,) steps the point would have taken on its own, estimated (below)
    dt_next: Reals
    t_fit: Reals
    s1: Reals
    s2: Reals
    err: Reals
    samples: RealArray  # (S, M, 5, G)
    next_sample: IntArray
    steps: IntArray
    rejected: IntArray


def group_core(
    forms: tuple[Formulation, ...],
    solver: diffrax.AbstractERK,
    signal: Signal,
    theta: Theta,
    state: GroupState,
    shift: RealArray,
    ts: Times,
    t0: Scalar,
    t_stop: Scalar,
    t1: Scalar,
    budget: Scalar,
    controls: Controls,
    *,
    tangents: bool = False,
) -> GroupChunk:
    """Advance M models of G points as one system from `t0` to `t_stop`, or until every
    model has ended.

    **Arguments:**

    - `forms`: the formulations: (reference, candidate) for the pair solve, whose FIT
      integrals are accumulated, or one model alone (no FIT; `shift` is unused).
    - `solver`: an explicit diffrax Runge-Kutta solver (Tsit5, Dopri5, Dopri8).
    - `signal`: the input, shared by the group.
    - `theta`: dimensional parameters, each a (G,) array.
    - `state`: where the points stand at `t0` (`GroupState.start` at t = 0); the first step
      is the smallest that a live point last asked for.
    - `shift`: (G, 5) the reference's outputs at t = 0, the c of the FIT integrals.
    - `ts`: (S,) increasing sample times in [0, t1], shared by the group.
    - `t0`, `t_stop`: the chunk's span; `t1`: the end of the test period (a model that
      reaches it has completed); `budget`: the most steps of a point (its effort).
    - `controls`: tolerances and the step floor.
    - `tangents`: made to be differentiated in forward mode (`group_tangent_core`): the
      step sizes and the samples stop gradients, and an exit time gets its implicit
      derivative. The values are those of the plain solve.

    **Returns:** a `GroupChunk`: the state at `t_stop` (models still moving there stay
    alive), the samples of the chunk, and the group's step counts.
    """
    TRACE_COUNTS[("group", *(f.model for f in forms), type(solver).__name__)] += 1
    M = len(forms)
    if M not in (1, 2) or state.x.shape[1] != M:
        raise ValueError(f"a group solves one model or a pair, got {M} for {state.x.shape}")
    pair = M == 2
    G = state.x.shape[0]
    S = ts.shape[0]
    dtype = state.x.dtype
    t1 = jnp.asarray(t1, dtype)
    order = solver.order(None)
    assert order is not None  # the offered solvers all have an order
    nodes, weights = quadrature_nodes(order)
    checks = jnp.asarray(CHECKS, dtype)
    jumps = signal.jump_times()

    def vector_field(t, y, alive):
        u = signal(t)
        return tuple(
            tuple(jnp.where(alive[:, m], r, 0.0) for r in f.rates(y[m], u, theta))
            for m, f in enumerate(forms)
        )

    def states(y):  # (G, M, 4) pressure states
        return jnp.stack(
            [jnp.stack(tuple(f.decode(yi, theta)), -1) for f, yi in zip(forms, y, strict=True)],
            1,
        )

    def channel_outputs(y):  # (G, M, 5)
        return jnp.stack(
            [
                jnp.stack(outputs(f.decode(yi, theta), theta), -1)
                for f, yi in zip(forms, y, strict=True)
            ],
            1,
        )

    def margins(y):  # (G, M, 6)
        return jnp.stack(
            [
                jnp.stack(domain_margins(f.decode(yi, theta), theta), -1)
                for f, yi in zip(forms, y, strict=True)
            ],
            1,
        )

    def per_point(interp, tau):
        """The interpolant at per-point times `tau` (G,): each point's leaves are the last
        axis of the interpolation's arrays."""
        axes = jax.tree.map(lambda a: None if jnp.ndim(a) == 0 else -1, interp)
        return jax.vmap(lambda i, t: i.evaluate(t), in_axes=(axes, 0), out_axes=-1)(interp, tau)

    def point_error(y0, y1, y_error):
        """(G,) RMS scaled error of each point over both models' states (as `pair`'s norm)."""

        def scaled(a, b, e):
            b = jnp.where(jnp.isnan(b), a, b)
            return (e / (controls.atol + jnp.maximum(jnp.abs(a), jnp.abs(b)) * controls.rtol)) ** 2

        leaves = jax.tree.leaves(jax.tree.map(scaled, y0, y1, y_error))
        r = jnp.sqrt(sum(leaves) / len(leaves))
        return jnp.where(jnp.isnan(r), jnp.inf, r)

    def end_models(c: _Carry, which, when, y_at, code) -> _Carry:
        """Freeze the models `which` (G, M) at times `when` (G, M) in the states `y_at`; a
        point's FIT ends with the first of its models to end; `y_at` may be a function that
        gives the states. Most steps end nothing, and then the branch skips the work."""
        return jax.lax.cond(
            which.any(), lambda c: _end_models(c, which, when, y_at, code), lambda c: c, c
        )

    def _end_models(c: _Carry, which, when, y_at, code) -> _Carry:
        if callable(y_at):  # the states are costly to find: only when a model ends
            y_at = y_at()
        m = margins(y_at)
        y = tuple(
            tuple(jnp.where(which[:, k], a, b) for a, b in zip(y_at[k], c.y[k], strict=True))
            for k in range(M)
        )
        ends_fit = c.fit_on & which.any(axis=1)
        first_end = jnp.min(jnp.where(which, when, jnp.inf), axis=1)
        return eqx.tree_at(
            lambda c: (
                c.y,
                c.alive,
                c.t_end,
                c.ending,
                c.boundary,
                c.steps_at_end,
                c.t_fit,
                c.fit_on,
                c.made_jump,
            ),
            c,
            (
                y,
                c.alive & ~which,
                jnp.where(which, when, c.t_end),
                jnp.where(which, code, c.ending),
                jnp.where(which, jnp.argmin(m, -1).astype(jnp.int32), c.boundary),
                jnp.where(which, c.effort[:, None], c.steps_at_end),
                jnp.where(ends_fit, first_end, c.t_fit),
                c.fit_on & ~ends_fit,
                # The solver's first stage (FSAL) was evaluated with the model still moving.
                c.made_jump | which.any(),
            ),
        )

    def save_samples(c: _Carry, upto, interp) -> _Carry:
        """Write the samples due in (t, upto] (all of [0, upto] at the start)."""

        def due(state):
            j, _ = state
            return (j < S) & (ts[jnp.minimum(j, S - 1)] <= upto)

        def save(state):
            j, buf = state
            y = interp(ts[j])
            value = jnp.moveaxis(channel_outputs(y), 0, -1)  # (M, 5, G)
            if tangents:
                value = jax.lax.stop_gradient(value)
            return j + 1, jax.lax.dynamic_update_slice(
                buf, value[None], (j, *(jnp.zeros((), j.dtype),) * 3)
            )

        j, buf = jax.lax.while_loop(due, save, (c.next_sample, c.samples))
        return eqx.tree_at(lambda c: (c.next_sample, c.samples), c, (j, buf))

    y0 = tuple(
        f.encode(State(*(state.x[:, m, k] for k in range(4))), theta) for m, f in enumerate(forms)
    )
    terms = diffrax.ODETerm(lambda t, y, args: vector_field(t, y, args))
    t0 = jnp.asarray(t0, dtype)
    t_stop = jnp.asarray(t_stop, dtype)
    dt0 = jnp.min(jnp.where(state.alive.any(axis=1), state.dt_next, jnp.inf))
    dt0 = jnp.where(jnp.isfinite(dt0), dt0, t_stop - t0)
    carry = _Carry(
        t=t0,
        dt=dt0,
        y=y0,
        solver_state=solver.init(terms, t0, t0 + dt0, y0, state.alive),
        made_jump=jnp.asarray(False),
        alive=state.alive,
        fit_on=state.fit_on,
        t_end=state.t_end,
        ending=state.ending,
        boundary=state.boundary,
        steps_at_end=state.steps_at_end,
        effort=state.effort,
        dt_next=state.dt_next,
        t_fit=state.t_fit,
        s1=state.s1,
        s2=state.s2,
        err=state.err,
        samples=jnp.full((S, M, N_CHANNELS, G), jnp.nan, dtype),
        next_sample=jnp.searchsorted(ts, t0, side="left").astype(jnp.int32),
        steps=jnp.zeros((), jnp.int32),
        rejected=jnp.zeros((), jnp.int32),
    )
    carry = save_samples(carry, t0, lambda t: y0)
    max_attempts = (
        4 * (budget - jnp.min(jnp.where(state.alive.any(axis=1), state.effort, budget))) + 1000
    )

    def running(c: _Carry):
        return c.alive.any() & (c.t < t_stop) & (c.steps + c.rejected < max_attempts)

    def step(c: _Carry) -> _Carry:
        t_next = jnp.minimum(c.t + c.dt, t_stop)
        if jumps is not None:
            ahead = jnp.where(jumps > c.t, jumps, jnp.inf)
            t_next = jnp.minimum(t_next, jnp.min(ahead))
        y1, y_error, dense, solver_state, _ = solver.step(
            terms, c.t, t_next, c.y, c.alive, c.solver_state, c.made_jump
        )
        h = t_next - c.t
        moving = c.alive.any(axis=1)
        r = jnp.where(moving, point_error(c.y, y1, y_error), 0.0)
        if tangents:  # the tangents are those of the discrete solution on its own steps
            r = jax.lax.stop_gradient(r)
        q = solver.error_order(terms)
        assert q is not None  # the offered solvers all have an error estimate

        def proposals(accept):
            lo = jnp.where(accept, 1.0, FACTOR_MIN)
            hi = jnp.where(accept, FACTOR_MAX, SAFETY)
            return h * jnp.clip(SAFETY * jnp.where(r > 0, r, 1e-300) ** (-1.0 / q), lo, hi)

        # A point stalls when its own error rejects the step and asks for one below the floor.
        stalling = moving & (r >= 1) & (proposals(False) < controls.dtmin)
        going = moving & ~stalling
        # A stalling point whose other model goes on retries the step with that model alone.
        retry = (stalling & c.alive.all(axis=1)).any()
        accept = (jnp.max(jnp.where(going, r, 0.0)) < 1) & going.any() & ~retry
        # The next step is the smallest that the points still going ask for.
        asked = proposals(accept)
        dt = jnp.min(jnp.where(going, asked, jnp.inf))
        dt = jnp.where(jnp.isfinite(dt), dt, h)
        c = eqx.tree_at(lambda c: c.dt_next, c, jnp.where(going, asked, c.dt_next))

        def on_accept(c: _Carry) -> _Carry:
            interp = solver.interpolation_cls(t0=c.t, t1=t_next, **dense)
            crossing, t_cross = _first_crossings(c, interp)
            fit_end = jnp.where(
                c.fit_on, jnp.minimum(t_next, jnp.min(jnp.where(crossing, t_cross, t_next), 1)), c.t
            )
            width = fit_end - c.t
            if pair:
                # Where every integrating point takes the whole step (nearly every step),
                # the nodes are common to the group: one evaluation of the interpolant each.
                whole = jnp.all(jnp.where(c.fit_on, width == h, True))
                s1, s2, err = jax.lax.cond(
                    whole,
                    lambda: _quadrature(c, width, lambda node: interp.evaluate(c.t + node * h)),
                    lambda: _quadrature(
                        c, width, lambda node: per_point(interp, c.t + node * width)
                    ),
                )
            else:
                s1, s2, err = c.s1, c.s2, c.err
            c = eqx.tree_at(
                lambda c: (
                    c.s1,
                    c.s2,
                    c.err,
                    c.steps,
                    c.effort,
                    c.t,
                    c.y,
                    c.solver_state,
                    c.made_jump,
                ),
                c,
                (
                    s1,
                    s2,
                    err,
                    c.steps + 1,
                    c.effort + jnp.where(moving, jnp.minimum(1.0, r ** (1.0 / q) / SAFETY), 0.0),
                    t_next,
                    tuple(
                        tuple(
                            jnp.where(c.alive[:, k], a, b)
                            for a, b in zip(y1[k], c.y[k], strict=True)
                        )
                        for k in range(M)
                    ),
                    solver_state,
                    jnp.asarray(False) if jumps is None else jnp.any(jumps == t_next),
                ),
            )
            c = save_samples(c, t_next, interp.evaluate)

            # Each crossing model ends at its crossing, in the state the interpolant gives.
            def y_end():
                return tuple(
                    per_point(interp, jnp.where(crossing[:, m], t_cross[:, m], t_next))[m]
                    for m in range(M)
                )

            c = end_models(c, crossing, t_cross, y_end, int(Ending.EVENT))
            done = c.alive & (t_next >= t1)
            c = end_models(c, done, jnp.full((G, M), t_next), y1, int(Ending.COMPLETED))
            spent = c.alive & (c.effort >= budget)[:, None]
            return end_models(c, spent, jnp.full((G, M), t_next), y1, int(Ending.MAX_STEPS))

        def _quadrature(c: _Carry, width, at):
            """The FIT integrals plus this step's Gauss-Legendre quadrature over each point's
            `width`, with the states at a node from `at(node)`."""
            s1, s2, err = c.s1, c.s2, c.err
            for node, weight in zip(nodes, weights, strict=True):
                o = channel_outputs(at(node))
                dev = o[:, 0] - shift
                w = (weight * width)[:, None]
                s1, s2, err = s1 + w * dev, s2 + w * dev**2, err + w * (o[:, 1] - o[:, 0]) ** 2
            return s1, s2, err

        def _first_crossings(c: _Carry, interp):
            """(crossing (G, M), t_cross (G, M)): which live models cross the boundary in the
            step, and where first."""
            at = [c.t + f * (t_next - c.t) for f in CHECKS]
            m = jnp.stack(
                [jnp.min(margins(interp.evaluate(a)), -1) for a in at],
                0,
            )  # (K, G, 2)
            below = (m < 0) & c.alive[None]
            crossing = below.any(0)
            k = jnp.argmax(below, 0)  # the first check below zero
            lo = c.t + jnp.where(k > 0, checks[jnp.maximum(k - 1, 0)], 0.0) * h
            hi = c.t + checks[k] * h

            def bisect(bracket):
                def halve(_, b):
                    lo, hi = b
                    mid = (lo + hi) / 2
                    inside = _smallest_margin(interp, mid) >= 0
                    return jnp.where(inside, mid, lo), jnp.where(inside, hi, mid)

                t_cross = jax.lax.fori_loop(0, BISECTIONS, halve, bracket)[1]
                return _implicit(t_cross, crossing, interp) if tangents else t_cross

            t_cross = jax.lax.cond(crossing.any(), bisect, lambda b: b[1], (lo, hi))
            return crossing, jnp.where(crossing, t_cross, jnp.inf)

        def _smallest_margin(interp, t):
            """(G, M): each model's smallest domain margin on the step's interpolant at its
            point's time `t` (G, M)."""
            return jnp.stack(
                [jnp.min(margins(per_point(interp, t[:, mm]))[:, mm], -1) for mm in range(M)], 1
            )

        def _implicit(t_cross, crossing, interp):
            """`t_cross` with the derivative of the crossing's time, -m_θ / m_t by the
            implicit function theorem (m the model's smallest margin on the interpolant),
            which the bisection's comparisons do not carry; its value is unchanged."""
            t = jax.lax.stop_gradient(t_cross)
            m, m_t = jax.jvp(lambda t: _smallest_margin(interp, t), (t,), (jnp.ones_like(t),))
            m_t = jax.lax.stop_gradient(m_t)
            slope = jnp.where(crossing & (m_t != 0), m_t, 1.0)
            return t - jnp.where(crossing, (m - jax.lax.stop_gradient(m)) / slope, 0.0)

        def on_reject(c: _Carry) -> _Carry:
            return eqx.tree_at(lambda c: c.rejected, c, c.rejected + 1)

        # A stalling point stops at the last accepted time: the model nearer its boundary
        # (both, if the other has already ended); the other goes on alone.
        near = jnp.argmin(jnp.min(margins(c.y), -1), 1)
        both = jnp.all(c.alive, axis=1)
        first = jnp.stack([near == m for m in range(M)], 1)
        stall = stalling[:, None] & c.alive & jnp.where(both[:, None], first, True)
        c = end_models(c, stall, jnp.broadcast_to(c.t, (G, M)), c.y, int(Ending.STALLED))
        c = jax.lax.cond(accept, on_accept, on_reject, c)
        return eqx.tree_at(lambda c: c.dt, c, dt)

    carry = jax.lax.while_loop(running, step, carry)
    # Points still moving short of `t_stop` ran out of attempts: they have spent their budget.
    short = carry.alive & (carry.t < t_stop)
    carry = end_models(
        carry, short, jnp.broadcast_to(carry.t, (G, M)), carry.y, int(Ending.MAX_STEPS)
    )
    samples = jnp.transpose(carry.samples, (3, 1, 0, 2))  # (G, M, S, 5)
    ended = ~carry.alive
    past = ts[None, None, :, None] > carry.t_end[:, :, None, None]
    samples = jnp.where(ended[:, :, None, None] & past, jnp.nan, samples)
    return GroupChunk(
        x=states(carry.y),
        alive=carry.alive,
        fit_on=carry.fit_on,
        t_end=carry.t_end,
        ending=carry.ending,
        boundary=carry.boundary,
        steps_at_end=carry.steps_at_end,
        effort=carry.effort,
        dt_next=carry.dt_next,
        t_fit=carry.t_fit,
        s1=carry.s1,
        s2=carry.s2,
        err=carry.err,
        samples=samples,
        group_steps=carry.steps,
        group_rejected=carry.rejected,
    )
