"""What `sensitivities: true` costs against the plain sweep, on this machine.

    python scripts/sensitivity_cost.py [configs/quick.yaml] [--reps 3]
    python scripts/sensitivity_cost.py [configs/quick.yaml] --in-process [--reps 3]

Runs the job as it is and with `sensitivities: true`, alternately, each `cylsweep run` in its
own process into a temporary file, after one warm-up run of each (which compiles the kernels
into the kernel store). Printed: each run's solving time (its `run_history` wall, start-up and
the file's creation left out) and process wall, the medians, and their ratio.

`--in-process` instead times, in one warm process and per input, the job's whole grid solved
three ways, in turn in each repetition: plain (`Engine.solve_points`), with its derivatives
from the differentiated grouped solve (`sensitivities=True` under `group` batching), and
plain followed by the per-point tangent pass (`engine.tangents.solve_tangents`, what `map`
and `vmap` batching do). Printed: each way's median per input and in all, and its ratio to
plain.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import yaml


def once(job: dict, work: Path, name: str) -> tuple[float, float]:
    config = work / f"{name}.yaml"
    out = work / f"{name}.h5"
    config.write_text(yaml.safe_dump({**job, "output": str(out)}, sort_keys=False))
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "cylsweep", "run", str(config), "-q", "--overwrite"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    process_s = time.perf_counter() - t0
    with h5py.File(out, "r") as f:
        history = json.loads(f.attrs["run_history"])
    return sum(h["wall_s"] for h in history), process_s


def grouped_grid(job_path: Path):
    """(engine, (D, A, P)): the job's engine, which must batch as `group`, and every point of
    its grid as flat arrays (also `scripts/tangent_breakdown.py`'s)."""
    import numpy as np

    from cylsweep.config.job import load_job
    from cylsweep.engine.engine import Engine
    from cylsweep.plan.resolve import plan_job

    job, _ = load_job(str(job_path))
    engine = Engine(plan_job(job))
    if engine.batching != "group":
        raise SystemExit(f"{job_path}: batching resolves to {engine.batching!r}, not 'group'")
    grid = engine.plan.grid
    return engine, tuple(x.ravel() for x in np.meshgrid(grid.D, grid.A, grid.P, indexing="ij"))


def in_process(job_path: Path, reps: int) -> None:
    from cylsweep.engine.tangents import solve_tangents

    engine, (D, A, P) = grouped_grid(job_path)

    def plain(i: int) -> None:
        engine.solve_points(i, D, A, P)

    def grouped(i: int) -> None:
        engine.solve_points(i, D, A, P, sensitivities=True)

    def tangent_pass(i: int) -> None:
        solve_tangents(engine, i, (D, A, P), engine.solve_points(i, D, A, P))

    ways = {"plain": plain, "grouped derivatives": grouped, "plain + tangent pass": tangent_pass}
    inputs = range(len(engine.plan.signals))
    times = {(w, i): [] for w in ways for i in inputs}
    for i in inputs:
        for way in ways.values():
            way(i)  # warm-up: compiles or loads the kernels
    for _ in range(reps):
        for i in inputs:
            for name, way in ways.items():
                t0 = time.perf_counter()
                way(i)
                times[name, i].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    total = {w: sum(med[w, i] for i in inputs) for w in ways}
    print(f"{job_path.name}: {len(D)} points per input, medians of {reps}")
    for name in ways:
        per_input = ", ".join(
            f"input {i} {med[name, i]:.2f} s ({med[name, i] / med['plain', i]:.2f}x)"
            for i in inputs
        )
        print(f"{name}: {per_input}; all {total[name]:.2f} s ({total[name] / total['plain']:.2f}x)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("job", nargs="?", type=Path, default=Path("configs/quick.yaml"))
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--in-process", action="store_true", help="the three ways, in one process")
    args = parser.parse_args()
    if args.in_process:
        in_process(args.job, args.reps)
        return
    plain = yaml.safe_load(args.job.read_text())
    jobs = {"plain": plain, "sensitivities": {**plain, "sensitivities": True}}
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in jobs}
    with tempfile.TemporaryDirectory(prefix="cylsweep-sensitivity-cost-") as tmp:
        work = Path(tmp)
        for name, job in jobs.items():
            once(job, work, name)  # warm-up: compiles into the kernel store
        for rep in range(args.reps):
            for name, job in jobs.items():
                times[name].append(once(job, work, name))
                solve, process = times[name][-1]
                print(
                    f"{args.job.name} {name} {rep}: solving {solve:.1f} s, process {process:.1f} s"
                )
    med = {k: statistics.median(s for s, _ in v) for k, v in times.items()}
    print(
        f"median solving: plain {med['plain']:.1f} s, sensitivities {med['sensitivities']:.1f} s, "
        f"ratio {med['sensitivities'] / med['plain']:.2f}"
    )


if __name__ == "__main__":
    main()
