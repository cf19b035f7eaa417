"""The analysis pipeline end to end: run, fitmap, worst, certify and report, each timed.

    python scripts/analysis_pipeline.py [configs/quick.yaml] [--reps 3] [--cylsweep EXE ...]

Each repetition runs, in a fresh working directory, the commands a user runs after the main
job, each with its default output directory (results/<file stem>/):

    cylsweep run JOB -o q.h5; cylsweep fitmap q.h5; cylsweep worst q.h5;
    cylsweep certify q.h5; cylsweep report q.h5

Every stage's wall and CPU seconds (of its process) are recorded. A first repetition warms
the kernel store and the compilation cache and is not counted. With several `--cylsweep`
executables (e.g. the `cylsweep` of an older checkout's environment) the repetitions
alternate between them, so that their medians are side by side on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGES = ("run", "fitmap", "worst", "certify", "report")


def _commands(exe: str, job: Path) -> list[tuple[str, list[str]]]:
    return [
        ("run", [exe, "run", str(job), "-o", "q.h5", "-q"]),
        ("fitmap", [exe, "fitmap", "q.h5"]),
        ("worst", [exe, "worst", "q.h5"]),
        ("certify", [exe, "certify", "q.h5"]),
        ("report", [exe, "report", "q.h5"]),
    ]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _label(exe: str) -> str:
    """The checkout an executable belongs to: its environment's parent directory."""
    parents = Path(exe).parents
    return parents[2].name if len(parents) > 2 else exe


def pipeline(exe: str, job: Path) -> dict[str, tuple[float, float]]:
    """(wall, CPU) seconds of each stage, in a temporary working directory."""
    times = {}
    work = Path(tempfile.mkdtemp(prefix="cylsweep-pipeline-"))
    try:
        for stage, cmd in _commands(exe, job):
            cpu0, wall0 = _children_cpu(), time.perf_counter()
            done = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
            times[stage] = (time.perf_counter() - wall0, _children_cpu() - cpu0)
            if done.returncode != 0:
                sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", default="configs/quick.yaml")
    parser.add_argument("--reps", type=int, default=3, help="counted repetitions per executable")
    parser.add_argument(
        "--cylsweep",
        action="append",
        help="a cylsweep executable (repeatable; default: the one beside this Python)",
    )
    args = parser.parse_args()
    job = Path(args.config).resolve()
    exes = args.cylsweep or [str(Path(sys.executable).with_name("cylsweep"))]
    for exe in exes:  # warm: kernels stored and compiled for each version
        pipeline(exe, job)
    runs: dict[str, list[dict[str, tuple[float, float]]]] = {exe: [] for exe in exes}
    for rep in range(args.reps):
        for exe in exes:
            runs[exe].append(pipeline(exe, job))
            total = sum(w for w, _ in runs[exe][-1].values())
            print(f"rep {rep + 1}: {exe}: {total:.1f} s", file=sys.stderr, flush=True)
    print(f"machine: {os.cpu_count()} cores; medians of {args.reps} repetitions, wall / CPU s")
    header = f"{'stage':8s}" + "".join(f"  {_label(e):>22s}" for e in exes)
    print(header)
    for stage in (*STAGES, "total"):
        row = f"{stage:8s}"
        for exe in exes:
            if stage == "total":
                wall = statistics.median(sum(w for w, _ in r.values()) for r in runs[exe])
                cpu = statistics.median(sum(c for _, c in r.values()) for r in runs[exe])
            else:
                wall = statistics.median(r[stage][0] for r in runs[exe])
                cpu = statistics.median(r[stage][1] for r in runs[exe])
            row += f"  {wall:10.1f} / {cpu:9.1f}"
        print(row)


if __name__ == "__main__":
    main()
