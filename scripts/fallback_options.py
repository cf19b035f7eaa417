"""Time the stiff fallback's options on the stiff points of a finished sweep.

    python scripts/fallback_options.py RESULTS.h5 [--input 0] [--method kvaerno5 --per-device 4
        --newton blocks --newton dense]...

Takes the points that the sweep re-solved with its stiff fallback (`solver_pass == 1`) for one
input, and solves them all in one `Engine.solve_points` call with the given implicit method as
the primary solver and the given batch size per device, after a warm-up call that compiles.
With `--newton dense` the implicit stages use diffrax's default dense LU instead of the pair's
block solver (`cylsweep.solve.pair_newton`). Prints the wall time, the step counts, the largest FIT
change against the sweep's own values and how many end-of-existence labels differ. This is how
the table "The stiff fallback: measured options" in docs/performance.md was made (on results
of configs/quick.yaml).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results")
    parser.add_argument("--input", type=int, default=0)
    parser.add_argument(
        "--method", action="append", default=None, help="kvaerno3|kvaerno4|kvaerno5 (repeatable)"
    )
    parser.add_argument("--per-device", type=int, action="append", default=None)
    parser.add_argument(
        "--newton",
        action="append",
        choices=("blocks", "dense"),
        default=None,
        help="linear solver of the implicit stages: the pair's block solver (the sweep's) or "
        "diffrax's default dense LU (repeatable)",
    )
    args = parser.parse_args(argv)
    newtons = args.newton or ["blocks"]
    methods = args.method or ["kvaerno5", "kvaerno4"]
    sizes = args.per_device or [4, 16]

    from cylsweep.engine.devices import configure_cpu_devices

    configure_cpu_devices()
    import diffrax
    import numpy as np

    from cylsweep.engine import kernels as tile
    from cylsweep.engine.engine import Engine
    from cylsweep.plan.resolve import plan_job
    from cylsweep.solve import single as solve
    from cylsweep.store.reader import load

    # Lower-order implicit methods are not among the sweep's choices; register them here.
    solve.SOLVERS.setdefault("kvaerno3", diffrax.Kvaerno3)
    solve.SOLVERS.setdefault("kvaerno4", diffrax.Kvaerno4)

    rf = load(args.results)
    idx = np.argwhere(rf.solver_pass[args.input] == 1)
    if not len(idx):
        print(f"{args.results}: no stiff points for input {args.input}", file=sys.stderr)
        return 2
    D, A, P = rf.D[idx[:, 0]], rf.A[idx[:, 1]], rf.P[idx[:, 2]]
    stored_fit = rf.fit[args.input][tuple(idx.T)]
    stored_status = np.moveaxis(rf.status[:, args.input][(slice(None), *idx.T)], 0, 1)
    print(f"{len(D)} stiff points of input {args.input} ({rf.input_label(args.input)})")
    blocks_solver = tile.pair_solver

    def dense_solver(method):  # diffrax's default Newton: a dense LU of the whole pair state
        return solve.SOLVERS[method]()

    for method, per_device, newton in itertools.product(methods, sizes, newtons):
        tile.pair_solver = blocks_solver if newton == "blocks" else dense_solver
        tile.pair_kernel.cache_clear()
        solver = rf.job.solver.model_copy(update={"method": method, "fallback": None})
        job = rf.job.model_copy(update={"solver": solver, "batch_size": per_device})
        engine = Engine(plan_job(job))
        warm = 2 * per_device
        engine.solve_points(args.input, D[:warm], A[:warm], P[:warm])
        started = time.perf_counter()
        res = engine.solve_points(args.input, D, A, P)
        wall = time.perf_counter() - started
        steps = res.data["num_steps"]
        status = res.by_model("status", engine.plan.model_order)
        change = np.nanmax(np.abs(res.data["fit"] - stored_fit))
        labels = int((status != stored_status).any(axis=1).sum())
        failures = int((status == int(solve.Status.SOLVER_FAILURE)).sum())
        print(
            f"{method:9s} {newton:6s} {per_device:3d}/device: {wall:6.1f} s, "
            f"steps mean {steps.mean():6.0f} max {steps.max():6d}, max |dFIT| {change:.1e} %, "
            f"labels changed {labels}, "
            f"solver_failure {failures}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
