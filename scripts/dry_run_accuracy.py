"""How close `run --dry-run`'s time estimate comes to the run it estimates, on this machine.

    python scripts/dry_run_accuracy.py [configs/quick.yaml configs/paper.yaml] [--reps 2]

For each job and repetition: `cylsweep run JOB --dry-run --json`, then `cylsweep run JOB` into a
temporary file, each in its own process. Printed: the estimate (and its standard error), the
run's solving time (its `run_history` wall, which excludes start-up and the file's creation),
the process's wall, and estimate / solving time. Run it warm (after one run of each job), as the
estimate's compilation is timed apart.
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


def _cylsweep() -> list[str]:
    return [sys.executable, "-m", "cylsweep"]


def once(job: Path) -> dict[str, float]:
    dry = subprocess.run(
        [*_cylsweep(), "run", str(job), "--dry-run", "--json"],
        check=True,
        capture_output=True,
        text=True,
    )
    estimate = json.loads(dry.stdout)
    with tempfile.TemporaryDirectory(prefix="cylsweep-dry-run-") as work:
        out = Path(work) / "job.h5"
        t0 = time.perf_counter()
        subprocess.run(
            [*_cylsweep(), "run", str(job), "-o", str(out), "-q"],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        process_s = time.perf_counter() - t0
        with h5py.File(out, "r") as f:
            history = json.loads(f.attrs["run_history"])
    solve_s = sum(h["wall_s"] for h in history)
    return {
        "estimate_s": estimate["estimated_run_s"],
        "error_s": estimate.get("estimated_run_error_s", float("nan")),
        "compile_s": estimate["estimated_compile_s"],
        "solve_s": solve_s,
        "process_s": process_s,
        "ratio": estimate["estimated_run_s"] / solve_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("jobs", nargs="*", type=Path, default=[Path("configs/quick.yaml")])
    parser.add_argument("--reps", type=int, default=2)
    args = parser.parse_args()
    print("job | estimate s (± s) | compile s | run's solving s | run process s | ratio")
    for job in args.jobs:
        rows = [once(job) for _ in range(args.reps)]
        for r in rows:
            print(
                f"{job.name} | {r['estimate_s']:.1f} (± {r['error_s']:.1f}) | "
                f"{r['compile_s']:.1f} | {r['solve_s']:.1f} | {r['process_s']:.1f} | "
                f"{r['ratio']:.2f}"
            )
        print(f"{job.name} median ratio {statistics.median(r['ratio'] for r in rows):.2f}")


if __name__ == "__main__":
    main()
