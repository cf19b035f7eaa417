"""The `cylsweep` command. It parses arguments and calls the library; nothing else lives here."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from cylsweep.config import ConfigError
from cylsweep.params import ParameterError
from cylsweep.store import StoreError


class UsageError(Exception):
    """A problem with the command line or its inputs, reported on one line with exit code 2."""


def _cmd_info(args: argparse.Namespace) -> int:
    from cylsweep.config import load_info_config
    from cylsweep.info import describe

    cfg = load_info_config(args.config)
    signal = cfg.input.to_signal() if cfg.input is not None else None
    summary = describe(cfg.theta.to_theta(), signal)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"θ* = (D*, A*, P*) = ({summary['D_star']:.6g}, {summary['A_star']:.6g}, "
        f"{summary['P_star']:.6g})"
    )
    print(f"T_s = {summary['T_s']:.6g} s    U_s = {summary['U_s']:.6g} m")
    print(
        f"velocity scale {summary['velocity_scale']:.6g} m/s, force scale "
        f"{summary['force_scale']:.6g} N, flow scale {summary['flow_scale']:.6g} m^3/s"
    )
    if signal is not None:
        fields = ", ".join(
            f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = [...]"
            for k, v in summary["input_star"].items()
        )
        print(f"input ({summary['input_kind']}, non-dimensional): {fields}")
        print(f"test period T_u* = {summary['duration_star']:.6g}")
    return 0


def _rich_progress():
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from cylsweep.runner import Progress as Hooks

    bar = Progress(
        TextColumn("[bold]sweep"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("points"),
        TextColumn("{task.fields[tiles]}"),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        transient=False,
    )
    state = {"task": None, "t0": 0.0, "done0": 0, "done": 0, "tiles": 0, "tiles_total": 0}

    def start(total, done, tiles_total=0, tiles_done=0):
        import time

        bar.start()
        state.update(t0=time.perf_counter(), done0=done, done=done)
        state.update(tiles=tiles_done, tiles_total=tiles_total)
        state["task"] = bar.add_task(
            "sweep",
            total=total,
            completed=done,
            rate="",
            tiles=f"tiles {tiles_done}/{tiles_total}",
        )

    def advance(points):
        import time

        state["done"] += points
        state["tiles"] += 1
        elapsed = time.perf_counter() - state["t0"]
        rate = 2 * (state["done"] - state["done0"]) / elapsed if elapsed > 0 else 0.0
        bar.update(
            state["task"],
            advance=points,
            rate=f"{rate:.1f} traj/s",
            tiles=f"tiles {state['tiles']}/{state['tiles_total']}",
        )

    return Hooks(start=start, advance=advance, stop=bar.stop)


def _cmd_run(args: argparse.Namespace) -> int:
    from cylsweep.config import load_job
    from cylsweep.devices import configure_cpu_devices
    from cylsweep.runner import apply_overrides, dry_run, run
    from cylsweep.summary import format_summary
    from cylsweep.sweep import plan

    job, _ = load_job(args.config)
    job = apply_overrides(job, args.output, args.tile_size)
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other; choose one")
    configure_cpu_devices()
    if args.dry_run:
        estimate = dry_run(plan(job))
        if args.json:
            print(json.dumps(estimate, indent=2))
        else:
            for key, value in estimate.items():
                print(f"{key:24s} {value}")
        return 0
    progress = None if args.quiet else _rich_progress()
    summary = run(job, resume=args.resume, overwrite=args.overwrite, progress=progress)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cylsweep",
        description="Compare the conventional and the proposed hydraulic-cylinder models.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="show θ*, the scales and the non-dimensional input")
    info.add_argument("config", help="YAML file with a theta: block (and optionally input:)")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=_cmd_info)

    run = sub.add_parser("run", help="run a sweep job and write its HDF5 result file")
    run.add_argument("config", help="YAML job file (see the README)")
    run.add_argument("--resume", action="store_true", help="continue an interrupted result file")
    run.add_argument("--overwrite", action="store_true", help="replace an existing result file")
    run.add_argument("--dry-run", action="store_true", help="print size and time estimate only")
    run.add_argument("-o", "--output", help="result file (overrides the job's output)")
    run.add_argument("--tile-size", type=int, help="points per tile (overrides tile_size)")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, ParameterError, StoreError, UsageError) as exc:
        print(f"cylsweep {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cylsweep {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
