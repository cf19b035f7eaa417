"""Measure the SLURM executor on the SLURM this machine submits to (docs/cluster.md, "Measured").

    python scripts/bench_slurm.py JOB.yaml [--runs 3] [--tasks 50]

JOB.yaml needs `executor: {kind: slurm, slurm: {...}}`. Each run starts the executor afresh
(`slurm.jobs` worker jobs) and measures, printing one JSON line:

- `first_worker_s`: from the submission of the jobs to the first worker in the scheduler;
- `ready_s`: to the executor ready (the first worker has JAX configured);
- `first_window_s`: from ready to the first window of JOB.yaml solved (compiles, or loads the
  kernels from the cache);
- `task_overhead_ms`: the median round trip of an empty task, one at a time (`--tasks`);
- `sweep_s`: the whole sweep of JOB.yaml on the warm workers;
- `cancelled_sweep_s`, `replaced_s`: the same sweep with one worker's job cancelled (`scancel`)
  as its first window starts, and the time from the cancel to its replacement's worker joined.

The medians of the runs follow on a last line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _noop() -> int:
    return 0


def one_run(job_path: str, tasks: int) -> dict[str, float]:
    from cylsweep.config.job import load_job
    from cylsweep.progress import Callbacks
    from cylsweep.run.executors.slurm import SlurmExecutor
    from cylsweep.run.runner import apply_overrides, run

    job, _ = load_job(job_path)
    out_dir = Path(tempfile.mkdtemp(prefix="cylsweep-bench-slurm-"))
    result: dict[str, float] = {}
    t0 = time.perf_counter()
    ex = SlurmExecutor(job.executor)
    try:
        result["first_worker_s"] = ex.first_worker_s
        result["ready_s"] = time.perf_counter() - t0
        first: list[float] = []
        t1 = time.perf_counter()
        progress = Callbacks(on_written=lambda n: first.append(time.perf_counter() - t1))
        run(
            apply_overrides(job, str(out_dir / "a.h5"), None),
            resume=False,
            overwrite=False,
            executor=ex,
            progress=progress,
        )
        result["first_window_s"] = first[0]
        times = []
        for _ in range(tasks):
            t = time.perf_counter()
            ex.client.submit(_noop, pure=False).result()
            times.append(time.perf_counter() - t)
        result["task_overhead_ms"] = 1000 * statistics.median(times)
        t = time.perf_counter()
        run(
            apply_overrides(job, str(out_dir / "b.h5"), None),
            resume=False,
            overwrite=False,
            executor=ex,
        )
        result["sweep_s"] = time.perf_counter() - t

        while len(ex.client.scheduler_info()["workers"]) < ex.slurm.jobs:
            time.sleep(0.1)
        before = len(ex.replaced)
        victim = next(j.job_id for j in ex.slurm_cluster.workers.values() if j.job_id)
        cancelled: dict[str, float] = {}

        def cancel_once(points: int) -> None:
            if not cancelled:
                cancelled["at"] = time.perf_counter()
                subprocess.run(["scancel", victim], check=True)

        t = time.perf_counter()
        run(
            apply_overrides(job, str(out_dir / "c.h5"), None),
            resume=False,
            overwrite=False,
            executor=ex,
            progress=Callbacks(on_written=cancel_once),
        )
        result["cancelled_sweep_s"] = time.perf_counter() - t
        deadline = time.time() + 600
        while (
            len(ex.replaced) == before or len(ex.client.scheduler_info()["workers"]) < ex.slurm.jobs
        ):
            if time.time() > deadline:
                raise RuntimeError("the cancelled job was not replaced in 600 s")
            time.sleep(0.1)
        result["replaced_s"] = time.perf_counter() - cancelled["at"]
    finally:
        ex.close()
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", help="job file with executor kind: slurm")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--tasks", type=int, default=50, help="empty tasks for the overhead")
    args = parser.parse_args(argv)
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    from cylsweep.run.executors.dask import prepare_driver

    prepare_driver()
    runs = []
    for _ in range(args.runs):
        runs.append(one_run(args.config, args.tasks))
        print(json.dumps({k: round(v, 3) for k, v in runs[-1].items()}), flush=True)
    medians = {k: round(statistics.median(r[k] for r in runs), 3) for k in runs[0]}
    print(json.dumps({"median": medians, "runs": len(runs)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
