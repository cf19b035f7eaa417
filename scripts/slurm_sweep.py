"""Run a cylsweep job on a SLURM cluster through dask-jobqueue (docs/cluster.md).

    pip install -e ".[cluster]"
    python scripts/slurm_sweep.py configs/paper.yaml --jobs 4 --cores 32 --memory 96GB \\
        --walltime 02:00:00 --venv "$PWD/.venv" [--account A] [--queue Q] [--resume]
    python scripts/slurm_sweep.py configs/paper.yaml --print-job-script   # submit nothing

This process is the driver and the only writer of the result file; run it where the file
should be written (a login node or a small job of its own). Each SLURM job runs `--cores`
Dask worker processes of one thread and one host device each.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", help="YAML job file")
    parser.add_argument("--jobs", type=int, default=2, help="SLURM jobs of workers")
    parser.add_argument("--cores", type=int, default=32, help="cores (= worker processes) per job")
    parser.add_argument("--memory", default="96GB", help="memory per job (3 GB per worker is safe)")
    parser.add_argument("--walltime", default="02:00:00")
    parser.add_argument("--venv", required=True, help="virtual environment with cylsweep")
    parser.add_argument("--account")
    parser.add_argument("--queue")
    parser.add_argument("--interface", help="network interface of the nodes, e.g. ib0")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted file")
    parser.add_argument("--print-job-script", action="store_true", help="print it, submit nothing")
    args = parser.parse_args(argv)

    from dask_jobqueue import SLURMCluster

    from cylsweep.config import ExecutorSpec, load_job
    from cylsweep.dask_executor import DaskExecutor, worker_environment
    from cylsweep.runner import run
    from cylsweep.summary import format_summary

    exports = [f"export {k}='{v}'" for k, v in worker_environment({}).items()]
    hours, minutes, *_ = (int(x) for x in f"{args.walltime}:0:0".split(":"))
    lifetime = max(hours * 60 + minutes - 10, 1)
    cluster = SLURMCluster(
        cores=args.cores,
        processes=args.cores,  # one thread per worker process
        memory=args.memory,
        walltime=args.walltime,
        account=args.account,
        queue=args.queue,
        interface=args.interface,
        python=f"{args.venv}/bin/python",
        job_extra_directives=["--exclusive"],
        job_script_prologue=[f"source {args.venv}/bin/activate", *exports],
        # Retire workers before the walltime kills them; their tiles move elsewhere.
        worker_extra_args=["--lifetime", f"{lifetime}m", "--lifetime-stagger", "4m"],
    )
    try:
        if args.print_job_script:
            print(cluster.job_script())
            return 0
        cluster.scale(jobs=args.jobs)
        job, _ = load_job(args.config)
        spec = ExecutorSpec(kind="dask", scheduler=cluster.scheduler_address, retries=2)
        executor = DaskExecutor(spec)
        try:
            summary = run(job, resume=args.resume, overwrite=False, executor=executor)
        finally:
            executor.close()
        print(format_summary(summary))
        return 1 if summary["failed_tiles"] else 0
    finally:
        cluster.close()


if __name__ == "__main__":
    sys.exit(main())
