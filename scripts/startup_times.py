"""Start-up time of the `cylsweep` command where it solves nothing (docs/performance.md).

    python scripts/startup_times.py [--runs N] [--json]

Runs each command N times (default 5) in a fresh process and prints the median, minimum and
maximum wall time, with its exit code: `--version`, `--help` and every command's `--help`,
and the errors found before any solve (a missing file, a bad config, a bad argument value).
The errors run in an empty temporary directory, so that the missing files are missing; the
bad config is written there. `-X importtime` says where the time goes:

    python -X importtime -c "import cylsweep.cli.main" 2>&1 | sort -t'|' -k2 -n | tail
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


#: A job file that fails validation: the grid's A* lies outside (0, 1].
BAD_CONFIG = (
    (ROOT / "configs" / "quick.yaml")
    .read_text()
    .replace("A: {linspace: [0.05, 1.0], num: 12}", "A: {linspace: [0.05, 2.0], num: 12}")
)


def cases(scratch: Path) -> list[tuple[str, list[str]]]:
    """(label, arguments) of every measured command line."""
    synth = str(ROOT / "configs" / "synth.yaml")
    quick = str(ROOT / "configs" / "quick.yaml")
    bad = scratch / "bad.yaml"
    bad.write_text(BAD_CONFIG)
    out = [("--version", ["--version"]), ("--help", ["--help"])]
    out += [(f"{c} --help", [c, "--help"]) for c in commands()]
    out += [
        ("run missing.yaml", ["run", "missing.yaml"]),
        ("run bad.yaml", ["run", str(bad)]),
        ("run --max-disk 5X", ["run", quick, "--max-disk", "5X", "--dry-run"]),
        ("run --tile-size x", ["run", quick, "--tile-size", "x"]),
        ("info missing.yaml", ["info", "missing.yaml"]),
        ("fitmap missing.h5", ["fitmap", "missing.h5"]),
        ("worst missing.h5", ["worst", "missing.h5"]),
        ("certify missing.h5", ["certify", "missing.h5"]),
        ("report missing.h5", ["report", "missing.h5"]),
        ("summary missing.h5", ["summary", "missing.h5"]),
        ("compare missing", ["compare", "missing_a.h5", "missing_b.h5"]),
        ("show missing.h5", ["show", "missing.h5", "--D", "0.01", "--A", "0.8", "--P", "0.01"]),
        ("validate --data missing", ["validate", synth, "--data", "missing.csv"]),
        ("identify --data missing", ["identify", synth, "--data", "missing.csv"]),
        ("synth missing.yaml", ["synth", "missing.yaml", "-o", "out.csv"]),
    ]
    return out


def commands() -> list[str]:
    """The commands of the `cylsweep` measured, from its parser."""
    from cylsweep.cli.parser import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return list(sub.choices)


def command() -> list[str]:
    """The installed `cylsweep` script beside this interpreter, else `python -m cylsweep`."""
    script = Path(sys.executable).with_name("cylsweep")
    return [str(script)] if script.exists() else [sys.executable, "-m", "cylsweep"]


def measure(argv: list[str], cwd: Path, runs: int) -> tuple[list[float], int]:
    times, code = [], 0
    for _ in range(runs):
        t0 = time.perf_counter()
        done = subprocess.run(argv, cwd=cwd, capture_output=True, check=False)
        times.append(time.perf_counter() - t0)
        code = done.returncode
    return times, code


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="runs per command (default 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="cylsweep-startup-"))
    rows = []
    if not args.json:
        head = f"{'command':26s} {'median':>7s} {'min':>7s} {'max':>7s} {'exit':>5s}"
        print(f"{head}  (s, {args.runs} runs)")
    try:
        for label, extra in cases(scratch):
            times, code = measure(command() + extra, scratch, args.runs)
            rows.append(
                {
                    "command": label,
                    "median_s": statistics.median(times),
                    "min_s": min(times),
                    "max_s": max(times),
                    "exit_code": code,
                }
            )
            if not args.json:
                r = rows[-1]
                print(
                    f"{label:26s} {r['median_s']:7.3f} {r['min_s']:7.3f} {r['max_s']:7.3f} "
                    f"{code:5d}",
                    flush=True,
                )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    if args.json:
        print(json.dumps({"runs": args.runs, "commands": rows}, indent=2))
    else:
        slowest = max(rows, key=lambda r: r["median_s"])
        print(f"slowest median: {slowest['command']} {slowest['median_s']:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
