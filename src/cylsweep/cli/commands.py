"""The commands: each parses nothing, calls the library with its arguments, and prints.

Imports are inside each command, so that `cylsweep --help` and a bad argument answer at once,
and so that device settings are made before JAX starts (`configure_cpu_devices`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cylsweep.cli import format
from cylsweep.errors import UsageError
from cylsweep.run.progress import terminal_progress


def info(args: argparse.Namespace) -> int:
    from cylsweep.config.info import load_info_config
    from cylsweep.model.nondimensional import describe

    cfg = load_info_config(args.config)
    signal = cfg.input.to_signal() if cfg.input is not None else None
    summary = describe(cfg.theta.to_theta(), signal)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(format.info(summary, signal is not None))
    return 0


def run(args: argparse.Namespace) -> int:
    from cylsweep.analysis.summary import format_summary, summarize
    from cylsweep.config.job import load_job
    from cylsweep.engine.devices import configure_cpu_devices
    from cylsweep.job.plan import plan_job
    from cylsweep.run.executors.choice import with_command_line
    from cylsweep.run.runner import Limits, apply_overrides, dry_run, guard_size, run
    from cylsweep.run.sizing import parse_size

    job, _ = load_job(args.config)
    job = apply_overrides(job, args.output, args.tile_size)
    job = with_command_line(job, args.executor, args.cluster, args.scheduler)
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other; choose one")
    if job.executor.kind in ("dask", "slurm") and not args.dry_run:
        from cylsweep.run.executors.dask import prepare_driver

        prepare_driver()  # before JAX starts here
    limits = Limits(
        disk=None if args.max_disk is None else parse_size(args.max_disk, "--max-disk"),
        memory=None if args.max_memory is None else parse_size(args.max_memory, "--max-memory"),
    )
    configure_cpu_devices()
    if args.dry_run:
        guard_size(job, Path(job.output), resume=False, limits=limits)
        from cylsweep.run.executors.choice import planned_workers, window_size_for, work_split

        plan = plan_job(window_size_for(job, planned_workers(job.executor)))
        estimate = dry_run(plan)
        estimate |= {f"spread_{k}": v for k, v in work_split(plan, job.executor).items()}
        if args.json:
            print(json.dumps(estimate, indent=2))
        else:
            print(format.dry_run(estimate))
        return 0
    progress = None if args.quiet else terminal_progress()
    written = run(
        job, resume=args.resume, overwrite=args.overwrite, progress=progress, limits=limits
    )
    summary = summarize(written)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    if summary["failed_tiles"]:
        print(
            f"cylsweep run: {len(summary['failed_tiles'])} tile(s) failed; their points are "
            "not done and `--resume` retries them",
            file=sys.stderr,
        )
        return 1
    return 0


def _session(args: argparse.Namespace):
    from cylsweep.analysis.commands import Session
    from cylsweep.engine.devices import configure_cpu_devices

    configure_cpu_devices()
    return Session(args.results, args.output, overwrite=args.overwrite)


def _theta_arg(path: str | None):
    if path is None:
        return None
    from cylsweep.config.info import load_info_config

    return load_info_config(path).theta.to_theta()


def fitmap(args: argparse.Namespace) -> int:
    from cylsweep.analysis.fitmap import format_summary

    s = _session(args)
    stats = s.fitmap(sample=args.sample)
    if args.json:
        print(json.dumps(stats, indent=2))
        return 0
    print(format_summary(stats))
    print(f"  {stats['numerical_uncertainty']}")
    print(f"  {len(stats['figures'])} figures in {s.out_dir}/")
    return 0


def worst(args: argparse.Namespace) -> int:
    s = _session(args)
    theta = _theta_arg(args.theta)
    out = s.worst(channel=args.channel, theta=theta, sample=args.sample)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(format.worst(s.rf.path, args.channel, out))
    return 0


def certify(args: argparse.Namespace) -> int:
    s = _session(args)
    cert = s.certify(size=args.sample, seed=args.seed)
    if args.json:
        print(json.dumps(cert, indent=2))
        return 0
    from cylsweep.analysis.certificate import verdict

    print(f"{s.rf.path}: {verdict(cert)}")
    print(f"  written to {s.out_dir / 'certificate.json'}")
    return 0


def report(args: argparse.Namespace) -> int:
    from cylsweep.analysis.commands import default_output_dir
    from cylsweep.analysis.report import write
    from cylsweep.engine.devices import configure_cpu_devices

    configure_cpu_devices()
    from pathlib import Path

    target = args.output or str(default_output_dir(Path(args.results)) / "report.html")
    path = write(
        args.results,
        target,
        theta=_theta_arg(args.theta),
        sample=args.sample,
        overwrite=args.overwrite,
    )
    print(f"report written to {path}")
    return 0


def bench(args: argparse.Namespace) -> int:
    from cylsweep.engine.devices import configure_cpu_devices

    configure_cpu_devices()  # before JAX starts: one host device per core
    from pathlib import Path

    from cylsweep.bench.command import run_bench, stderr_log

    result = run_bench(quick=args.quick, out_dir=Path(args.output), log=stderr_log)
    if args.json:
        print((Path(args.output) / "bench.json").read_text(), end="")
    else:
        print(format.bench(result, args.output))
    failure = result["accuracy"]["failure"]
    if failure:
        print(f"cylsweep bench: error: {failure}", file=sys.stderr)
        return 1
    return 0


def validate(args: argparse.Namespace) -> int:
    from cylsweep.experiment.commands import run_validate

    out = run_validate(args.config, args.data, args.output, overwrite=args.overwrite)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(format.validate(out))
    return 0


def identify(args: argparse.Namespace) -> int:
    from cylsweep.experiment.commands import run_identify

    out = run_identify(
        args.config,
        args.data,
        args.free,
        args.validate,
        args.output,
        args.model,
        overwrite=args.overwrite,
    )
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(format.identify(out))
    return 0


def synth(args: argparse.Namespace) -> int:
    from cylsweep.experiment.commands import run_synth

    out = run_synth(args.config, args.output, args.experiment, overwrite=args.overwrite)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(format.synth(out))
    return 0
