"""What `sensitivities: true` costs against the plain sweep, on this machine.

    python scripts/sensitivity_cost.py [configs/quick.yaml] [--reps 3]

Runs the job as it is and with `sensitivities: true`, alternately, each `cylsweep run` in its
own process into a temporary file, after one warm-up run of each (which compiles the kernels
into the kernel store). Printed: each run's solving time (its `run_history` wall, start-up and
the file's creation left out) and process wall, the medians, and their ratio.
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("job", nargs="?", type=Path, default=Path("configs/quick.yaml"))
    parser.add_argument("--reps", type=int, default=3)
    args = parser.parse_args()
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
