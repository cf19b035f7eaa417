"""The local executor against a Dask LocalCluster on one machine, side by side in one process.

    python scripts/bench_executors.py [configs/quick.yaml] [--workers 2] [--reps 2] [-o DIR]

Runs the job with the local executor (this process, one host device per core) and with
`--executor dask --cluster local:N` (N worker processes, one thread and one host device
each), first cold (compilation included), then `--reps` more times each, alternating, with
the kernels compiled. Wall and CPU seconds (this process and its children: a shared,
loaded machine changes the first much more than the second). Then measures the Dask round
trip of a tile without work: a task that returns as many bytes as one tile's result, one at
a time. Writes `executors.json` to DIR
(default results/bench_executors/) and prints medians and ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from cylsweep.engine.devices import configure_cpu_devices


def _noop_tile(nbytes: int, started: float) -> tuple[float, object]:
    import numpy as np

    return time.time() - started, np.zeros(nbytes // 8)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", default="configs/quick.yaml")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--reps", type=int, default=2, help="compiled runs of each executor")
    parser.add_argument("--noop", type=int, default=40, help="round trips of an empty tile")
    parser.add_argument("-o", "--output", default="results/bench_executors")
    args = parser.parse_args(argv)
    cores = configure_cpu_devices()  # before JAX starts: the local executor's devices

    import numpy as np

    from cylsweep.config.job import ExecutorSpec, load_job
    from cylsweep.plan.resolve import plan_job
    from cylsweep.run.executors.dask import DaskExecutor
    from cylsweep.run.executors.local import LocalExecutor
    from cylsweep.run.runner import apply_overrides, run

    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix="bench_executors_"))
    job, _ = load_job(args.config)
    plan = plan_job(job)
    local = LocalExecutor()
    t0 = time.perf_counter()
    dask = DaskExecutor(ExecutorSpec(kind="dask", cluster=f"local:{args.workers}"))
    cluster_start = time.perf_counter() - t0

    cpu_s: dict[str, list[float]] = {"local": [], "dask": []}

    def timed(executor, label: str) -> float:
        target = apply_overrides(job, str(scratch / f"{label}.h5"), None)
        c, t = _cpu_seconds(), time.perf_counter()
        run(target, resume=False, overwrite=True, executor=executor)
        wall, cpu = time.perf_counter() - t, _cpu_seconds() - c
        cpu_s[executor.kind].append(cpu)
        print(f"{label:14s} {wall:8.1f} s wall {cpu:8.1f} s cpu", file=sys.stderr, flush=True)
        return wall

    walls: dict[str, list[float]] = {"local": [], "dask": []}
    cold = {"local": timed(local, "local_cold"), "dask": timed(dask, "dask_cold")}
    for rep in range(args.reps):
        for name, executor in (("local", local), ("dask", dask)):
            walls[name].append(timed(executor, f"{name}_{rep}"))
    cpu_cold = {k: v[0] for k, v in cpu_s.items()}
    cpu_warm = {k: statistics.median(v[1:]) for k, v in cpu_s.items()}
    handoff = list(dask.handoff_s[-len(plan.tiles) :])

    block = plan.block
    points = int(np.prod(block))
    traj_bytes = 2 * points * job.samples * 5 * np.dtype(job.store.dtype).itemsize
    trips = []
    for _ in range(args.noop):
        t = time.perf_counter()
        dask.client.submit(_noop_tile, traj_bytes, time.time(), pure=False).result()
        trips.append(time.perf_counter() - t)
    dask.close()
    shutil.rmtree(scratch)

    warm = {k: statistics.median(v) for k, v in walls.items()}
    result = {
        "config": args.config,
        "points": plan.grid.n_points,
        "tiles": len(plan.tiles),
        "cores": cores,
        "cpu": _cpu(),
        "load_average_1min_at_end": os.getloadavg()[0],
        "local": {"devices": cores, "cold_s": cold["local"], "warm_s": walls["local"]},
        "dask": {
            "workers": args.workers,
            "cluster_start_s": cluster_start,
            "cold_s": cold["dask"],
            "warm_s": walls["dask"],
        },
        "warm_median_s": warm,
        "cpu_s_cold": cpu_cold,
        "cpu_s_warm_median": cpu_warm,
        "cpu_s_note": "user + system seconds of this process and all its descendants (the "
        "cluster's worker processes exist, idle, during local runs too)",
        "dask_over_local_warm": warm["dask"] / warm["local"],
        "dask_over_local_cold": cold["dask"] / cold["local"],
        "tile_result_bytes": traj_bytes,
        "noop_round_trip_median_s": statistics.median(trips),
        "noop_round_trip_p90_s": float(np.percentile(trips, 90)),
        "handoff_median_s": statistics.median(handoff) if handoff else None,
        "handoff_max_s": max(handoff) if handoff else None,
        "note": "handoff: end of a task in its worker to the end of its tile's write by the "
        "driver (transfer, deserialisation, HDF5 write), last compiled dask run",
    }
    (out_dir / "executors.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


def _cpu_seconds() -> float:
    import psutil

    me = psutil.Process()
    total = 0.0
    for proc in [me, *me.children(recursive=True)]:
        try:
            times = proc.cpu_times()
        except psutil.NoSuchProcess:
            continue
        total += times.user + times.system
    return total


def _cpu() -> str:
    from cylsweep.store import provenance

    return provenance.cpu()


if __name__ == "__main__":
    sys.exit(main())
