"""Where the differentiated grouped solve spends its time, on this machine, on one core.

    python scripts/tangent_breakdown.py kernels [configs/quick.yaml] [--input 0] [--reps 3]
    python scripts/tangent_breakdown.py step [--lanes 8] [--linear] [--steps 2000]
    python scripts/tangent_breakdown.py field [--lanes 64]

`kernels` solves one input of the job's grid plainly and with `sensitivities: true` (under
`group` batching), keeps every call of the group kernels, and replays them one after the
other (so without the host's work or a second slot): the plain kernel, and the
differentiated one with 0 to 3 tangent directions (0: the `tangents=True` program without
`jax.jvp`). Printed: each one's time, µs per group step, and ratio to plain, medians of
`--reps`.

`step` times one Tsit5 step of both models on `--lanes` points (a fixed step in a
`fori_loop`): plain, with one tangent, with three (vmapped, as the sweep does), and the
same derivatives as an augmented system (the sensitivity equations as states of their own,
no transform of the loop). `--linear` puts a linear vector field in the model's place, to
time the stage machinery alone.

`field` times the vector field of both models alone (chained evaluations in a `fori_loop`),
plain and with one tangent, per lane and evaluation.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path


def _median_time(f, reps: int) -> float:
    import jax

    jax.block_until_ready(f())  # compiles
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def kernels(job_path: Path, input_index: int, reps: int) -> None:
    import jax
    import numpy as np

    from sensitivity_cost import grouped_grid  # this script's neighbour in scripts/

    engine, (D, A, P) = grouped_grid(job_path)
    captured: dict[str, list] = {"group": [], "group_tangent": []}
    imap = engine.queue.imap

    def keep(kernel, shared, calls, tail):
        if kernel.name in captured:
            captured[kernel.name] += [(shared, call, tail) for call in calls]
        return imap(kernel, shared, calls, tail)

    engine.queue.imap = keep
    engine.solve_points(input_index, D, A, P)
    engine.solve_points(input_index, D, A, P, sensitivities=True)
    from cylsweep.engine.batching import batch_kernel
    from cylsweep.engine.kernels import group_kernel, group_tangent_kernel
    from cylsweep.solve.group import group_core
    from cylsweep.solve.settings import SOLVERS

    forms, method = engine.plan.forms, engine.plan.settings.method
    plain = jax.jit(group_kernel(forms, method).jitted)
    tangent = jax.jit(group_tangent_kernel(forms, method).jitted)
    solver = SOLVERS[method](scan_kind="lax")

    def undifferentiated(signal, point, state, d_state, shift, d_shift, *tail):
        return group_core(
            forms, solver, signal, point.as_theta(), state, shift, *tail, tangents=True
        )

    no_tangents = batch_kernel(undifferentiated, (None, *[0] * 5, *[None] * 6), "group")
    steps = sum(
        int(np.asarray(out.group_steps).sum() + np.asarray(out.group_rejected).sum())
        for out in (plain(*s, *c, *t) for s, c, t in captured["group"])
    )

    def replay(kernel, calls, directions=None):
        def run():
            out = None
            for shared, call, tail in calls:
                if directions is not None:
                    point, state, d_state, shift, d_shift = call
                    call = (
                        point,
                        state,
                        tuple(d[..., :directions] for d in d_state),
                        shift,
                        d_shift[..., :directions],
                    )
                out = kernel(*shared, *call, *tail)
            return out

        return run

    ways = {"plain": replay(plain, captured["group"])}
    ways["0 tangent directions"] = replay(no_tangents, captured["group_tangent"])
    for k in range(1, 4):
        ways[f"{k} tangent directions"] = replay(tangent, captured["group_tangent"], k)
    times = {name: _median_time(run, reps) for name, run in ways.items()}
    print(
        f"{job_path.name} input {input_index}: {len(captured['group'])} calls, "
        f"{steps} group steps (accepted and rejected), medians of {reps}, one after the other"
    )
    for name, t in times.items():
        print(
            f"{name}: {t:.3f} s, {1e6 * t / steps:.2f} µs per group step, "
            f"{t / times['plain']:.2f}x plain"
        )


def step(lanes: int, linear: bool, steps: int, reps: int) -> None:
    import diffrax
    import jax
    import jax.numpy as jnp

    from cylsweep.model.equations import PressureForm, State
    from cylsweep.model.inputs import Sine
    from cylsweep.model.params import ThetaStar
    from cylsweep.solve.group_tangent import perturbed

    forms = (PressureForm("conventional"), PressureForm("proposed"))
    signal = Sine(1.0, 0.002)
    G = lanes
    point = ThetaStar(
        jnp.linspace(0.01, 1.0, G), jnp.linspace(0.3, 0.9, G), jnp.linspace(0.01, 0.1, G)
    )
    alive = jnp.ones((G, 2), bool)
    basis = jnp.broadcast_to(jnp.eye(3)[:, None, :], (3, G, 3))
    zero = jnp.zeros((G, 3))
    h = 1e-3

    def rates(t, y, delta):
        theta = perturbed(point, delta).as_theta()
        if linear:
            return tuple(tuple(-theta.D * c for c in y[m]) for m in range(2))
        u = signal(t)
        return tuple(
            tuple(jnp.where(alive[:, m], r, 0.0) for r in f.rates(y[m], u, theta))
            for m, f in enumerate(forms)
        )

    def start(delta):
        theta = perturbed(point, delta).as_theta()
        x = State(jnp.zeros(G), jnp.zeros(G), 0.5 * theta.P, 0.4 * theta.P)
        return tuple(f.encode(x, theta) for f in forms)

    def loop(terms, y0):
        solver = diffrax.Tsit5(scan_kind="lax")

        def body(_, c):
            t, y, state = c
            y1, _, _, state, _ = solver.step(terms, t, t + h, y, alive, state, False)
            return t + h, y1, state

        init = (jnp.asarray(0.0), y0, solver.init(terms, 0.0, h, y0, alive))
        return jax.lax.fori_loop(0, steps, body, init)[1]

    def solve(delta):
        return loop(diffrax.ODETerm(lambda t, y, a: rates(t, y, delta)), start(delta))

    def augmented():
        def field(t, ys, a):
            y, s = ys
            return jax.vmap(
                lambda ds, d: jax.jvp(lambda y, e: rates(t, y, e), (y, zero), (ds, d)),
                out_axes=(None, 0),
            )(s, basis)

        y0, s0 = jax.vmap(lambda d: jax.jvp(start, (zero,), (d,)), out_axes=(None, 0))(basis)
        return loop(diffrax.ODETerm(field), (y0, s0))

    ways = {
        "plain": jax.jit(lambda: solve(zero)),
        "one tangent": jax.jit(lambda: jax.jvp(solve, (zero,), (basis[0],))),
        "three tangents (vmap)": jax.jit(
            lambda: jax.vmap(lambda d: jax.jvp(solve, (zero,), (d,)), out_axes=(None, 0))(basis)
        ),
        "three tangents (augmented system)": jax.jit(augmented),
    }
    print(
        f"one Tsit5 step, both models, {G} lanes, {'linear' if linear else 'the model'}, "
        f"jax {jax.__version__}, medians of {reps}"
    )
    for name, f in ways.items():
        print(f"{name}: {1e6 * _median_time(f, reps) / steps:.2f} µs per step")


def field(lanes: int, reps: int, evaluations: int = 20000) -> None:
    import jax
    import jax.numpy as jnp

    from cylsweep.model.equations import PressureForm, State
    from cylsweep.model.params import ThetaStar
    from cylsweep.solve.group_tangent import perturbed

    forms = (PressureForm("conventional"), PressureForm("proposed"))
    G = lanes
    point = ThetaStar(
        jnp.linspace(0.01, 1.0, G), jnp.linspace(0.3, 0.9, G), jnp.linspace(0.01, 0.1, G)
    )

    def run(delta):
        theta = perturbed(point, delta).as_theta()
        x = State(0.01 * jnp.ones(G), 0.01 * jnp.ones(G), 0.5 * theta.P, 0.4 * theta.P)
        y0 = tuple(f.encode(x, theta) for f in forms)

        def body(i, y):
            r = tuple(f.rates(y[m], 0.5 + 1e-9 * i, theta) for m, f in enumerate(forms))
            return jax.tree.map(lambda a, b: a + 1e-9 * b, y, r)

        return jax.lax.fori_loop(0, evaluations, body, y0)

    zero = jnp.zeros((G, 3))
    direction = zero.at[:, 0].set(1.0)
    ways = {
        "plain": jax.jit(lambda: run(zero)),
        "one tangent": jax.jit(lambda: jax.jvp(run, (zero,), (direction,))),
    }
    print(f"the vector field of both models, {G} lanes, jax {jax.__version__}, medians of {reps}")
    for name, f in ways.items():
        per = 1e9 * _median_time(f, reps) / evaluations / G
        print(f"{name}: {per:.1f} ns per lane and evaluation")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    k = sub.add_parser("kernels")
    k.add_argument("job", nargs="?", type=Path, default=Path("configs/quick.yaml"))
    k.add_argument("--input", type=int, default=0)
    k.add_argument("--reps", type=int, default=3)
    s = sub.add_parser("step")
    s.add_argument("--lanes", type=int, default=8)
    s.add_argument("--linear", action="store_true")
    s.add_argument("--steps", type=int, default=2000)
    s.add_argument("--reps", type=int, default=5)
    v = sub.add_parser("field")
    v.add_argument("--lanes", type=int, default=64)
    v.add_argument("--reps", type=int, default=5)
    args = parser.parse_args()
    if args.what == "kernels":
        kernels(args.job, args.input, args.reps)
    elif args.what == "step":
        step(args.lanes, args.linear, args.steps, args.reps)
    else:
        field(args.lanes, args.reps)


if __name__ == "__main__":
    main()
