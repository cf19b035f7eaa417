"""The commands: each parses nothing, calls the library with its arguments, and prints.

Imports are inside each command, so that `cylsweep --help` and a bad argument answer at once,
and so that the process is set up before JAX starts (`cylsweep.engine.process.prepare`). A
command checks what it can without JAX first (its config file, its options, that its result
file exists), then `_start_jax` prepares the process, and only then does it import what
computes (docs/performance.md; tests/test_startup.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from cylsweep.cli import format
from cylsweep.cli.progress import TerminalBar, terminal_steps
from cylsweep.errors import UsageError
from cylsweep.progress import NO_PROGRESS, ProgressMeter


def _start_jax() -> None:
    """The command is about to import JAX and compile: set the process up first
    (`cylsweep.engine.process.prepare`: the CPU slots, the compilation cache and the kernel
    store; `bench` prepares without the cache, it measures compilation)."""
    from cylsweep.engine.process import prepare

    prepare()


def _answer(args: argparse.Namespace, out: Any, text: Callable[[Any], str]) -> int:
    """Print a command's result: one JSON object with --json, else as `text` writes it."""
    print(json.dumps(out, indent=2) if args.json else text(out))
    return 0


def info(args: argparse.Namespace) -> int:
    from cylsweep.config.info import load_info_config

    cfg = load_info_config(args.config)
    _start_jax()
    from cylsweep.model.nondimensional import describe

    signal = cfg.input.to_signal() if cfg.input is not None else None
    summary = describe(cfg.theta.to_theta(), signal)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(format.info(summary, signal is not None))
    return 0


def run(args: argparse.Namespace) -> int:
    from cylsweep.config.job import load_job
    from cylsweep.config.overrides import apply_overrides, with_command_line

    job, _ = load_job(args.config)
    job = apply_overrides(job, args.output, args.tile_size)
    job = with_command_line(job, args.executor, args.cluster, args.scheduler)
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other; choose one")
    if args.allow_other_version and not args.resume:
        raise UsageError("--allow-other-version goes with --resume; add --resume or drop it")
    if job.executor.kind in ("dask", "slurm") and not args.dry_run:
        from cylsweep.run.executors.dask import prepare_driver

        prepare_driver()  # before JAX starts here
    from cylsweep.run.sizing import parse_size

    disk = None if args.max_disk is None else parse_size(args.max_disk, "--max-disk")
    memory = None if args.max_memory is None else parse_size(args.max_memory, "--max-memory")
    _start_jax()
    from cylsweep.analysis.summary import format_summary, summarize
    from cylsweep.plan.resolve import plan_job
    from cylsweep.run.runner import Limits, dry_run, guard_size, run

    limits = Limits(disk=disk, memory=memory)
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
    progress = NO_PROGRESS if args.quiet else TerminalBar()
    try:
        written = run(
            job,
            resume=args.resume,
            overwrite=args.overwrite,
            progress=progress,
            limits=limits,
            allow_other_version=args.allow_other_version,
        )
    except KeyboardInterrupt:
        _report_interrupt(args, Path(job.output), args.overwrite)
        return 130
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


def _report_interrupt(args: argparse.Namespace, output: Path, overwrite: bool) -> None:
    """The interrupt's line: how many points are safe in which file, and the command that
    continues it (every tile handed to the writer is written before the run returns)."""
    import shlex

    from cylsweep.store.choose import partial_path
    from cylsweep.store.layout import DONE

    path = partial_path(output) if overwrite and partial_path(output).exists() else output
    kept = "no points are"
    try:
        import h5py
        import numpy as np

        with h5py.File(path, "r") as f:
            done = np.asarray(f[DONE.name][...], dtype=bool)
        kept = f"{int(done.sum())} of {done.size} points are"
    except Exception:  # no file yet, or one this line cannot read: it says no points
        pass
    again = ["cylsweep", "run", args.config, "--resume"]
    if args.output:
        again += ["-o", args.output]
    if args.tile_size:
        again += ["--tile-size", str(args.tile_size)]
    for flag in ("executor", "cluster", "scheduler"):
        if getattr(args, flag, None):
            again += [f"--{flag}", str(getattr(args, flag))]
    print(
        f"cylsweep run: interrupted; {kept} safe in {path}; continue with: "
        + shlex.join(str(a) for a in again),
        file=sys.stderr,
    )


@contextmanager
def _steps(command: str) -> Iterator[ProgressMeter]:
    """A progress display for the duration of a command's work, gone before it prints."""
    steps = terminal_steps(command)
    try:
        yield steps
    finally:
        steps.stop()


def _session(args: argparse.Namespace, steps: ProgressMeter):
    from cylsweep.store.reader import check_file

    check_file(args.results)  # the first checks of `Session`'s, before JAX
    _start_jax()
    from cylsweep.analysis.commands import Session

    return Session(args.results, args.output, overwrite=args.overwrite, progress=steps)


def _theta_arg(path: str | None):
    """The θ block of --theta, checked (a `ThetaBlock`: `.to_theta()` imports JAX), or None."""
    if path is None:
        return None
    from cylsweep.config.info import load_info_config

    return load_info_config(path).theta


def _theta(block) -> Any:
    """The `Theta` of a block of `_theta_arg`, or None."""
    return None if block is None else block.to_theta()


def _items(text: str | None) -> list[str] | None:
    """A comma-separated option as its items; None where the option is not given."""
    return None if text is None else [item for item in text.split(",") if item.strip()]


def fitmap(args: argparse.Namespace) -> int:
    with _steps("fitmap") as steps:
        s = _session(args, steps)
        stats = s.fitmap(
            sample=args.sample,
            formats=_items(args.format) or [],
            inputs=_items(args.input),
            channels=_items(args.channel),
            gradients=args.gradients,
        )
    if args.json:
        print(json.dumps(stats, indent=2))
        return 0
    from cylsweep.analysis.fitmap import format_summary

    print(format_summary(stats))
    print(f"  {stats['numerical_uncertainty']}")
    print(f"  {len(stats['figures'])} figures in {s.out_dir}/")
    if args.gradients:
        print(f"  {len(stats['gradient_figures'])} figures of the derivatives in {s.out_dir}/")
    return 0


def worst(args: argparse.Namespace) -> int:
    block = _theta_arg(args.theta)
    with _steps("worst") as steps:
        s = _session(args, steps)
        out = s.worst(
            channel=args.channel,
            theta=_theta(block),
            sample=args.sample,
            formats=_items(args.format) or [],
            gradient=not args.no_gradient,
        )
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(format.worst(s.rf.path, args.channel, out))
    return 0


def certify(args: argparse.Namespace) -> int:
    with _steps("certify") as steps:
        s = _session(args, steps)
        cert = s.certify(size=args.sample, seed=args.seed)
    if args.json:
        print(json.dumps(cert, indent=2))
        return 0
    from cylsweep.analysis.certificate import verdict

    print(f"{s.rf.path}: {verdict(cert)}")
    print(f"  written to {s.out_dir / 'certificate.json'}")
    return 0


def sobol(args: argparse.Namespace) -> int:
    with _steps("sobol") as steps:
        s = _session(args, steps)
        out = s.sobol(channel=args.channel, base=args.base, seed=args.seed)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(format.sobol(s.rf.path, out))
    print(f"  written to {s.out_dir / f'sobol_{args.channel}.json'}")
    return 0


def boundary(args: argparse.Namespace) -> int:
    from cylsweep.config.job import load_job
    from cylsweep.config.overrides import with_command_line

    job, _ = load_job(args.config)
    job = with_command_line(job, args.executor, args.cluster, args.scheduler)
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other; choose one")
    inputs = None
    if args.input is not None:
        try:
            inputs = [int(i) for i in _items(args.input) or []]
        except ValueError:
            raise UsageError(f"--input {args.input!r}: give input indices, e.g. 0,1") from None
    if job.executor.kind in ("dask", "slurm"):
        from cylsweep.run.executors.dask import prepare_driver

        prepare_driver()  # before JAX starts here
    from cylsweep.run.boundary import BoundarySpec

    spec = BoundarySpec(
        level=args.level,
        channel=args.channel,
        base=args.base,
        levels=args.levels,
        splits=args.splits,
        tolerance=args.tolerance,
    )
    from cylsweep.analysis.fitmap import check_formats

    formats = check_formats(_items(args.format) or ["png"])
    output = Path(args.output or Path(job.output).with_name(Path(job.output).stem + "_boundary.h5"))
    figures = [
        output.with_name(f"{output.stem}_input{i}.{fmt}")
        for i in (inputs if inputs is not None else range(len(job.inputs)))
        for fmt in formats
    ]
    clobbered = [f for f in figures if f.exists()]
    if clobbered and not (args.overwrite or args.resume):
        raise UsageError(f"{clobbered[0]} exists; pass --overwrite to replace the search")
    _start_jax()
    from cylsweep.analysis.boundary import BoundaryFile, draw
    from cylsweep.plumbing.figures import save
    from cylsweep.run.boundary import find_boundary

    with _steps("boundary") as steps:
        record = find_boundary(
            job,
            spec,
            output,
            inputs=inputs,
            resume=args.resume,
            overwrite=args.overwrite,
            progress=steps,
        )
        bf = BoundaryFile.open(output)
        written = []
        for entry in record["inputs"]:
            steps.stage(f"boundary: drawing input {entry['input']}")
            stem = output.with_name(f"{output.stem}_input{entry['input']}")
            written += save(draw(bf, entry["input"]), stem, formats)
    record["figures"] = [str(p) for p in written]
    if args.json:
        print(json.dumps(record, indent=2))
        return 0
    print(format.boundary(record))
    return 0


def report(args: argparse.Namespace) -> int:
    from cylsweep.store.reader import check_file

    block = _theta_arg(args.theta)
    # Before JAX. `write` checks -o first: where both are wrong, the file is named here first.
    check_file(args.results)
    _start_jax()
    from cylsweep.analysis.report import write
    from cylsweep.plumbing.outputs import default_output_dir

    out = Path(args.output) if args.output else default_output_dir(Path(args.results))
    # -o DIR as for every command that writes several files; a .html name is the page itself
    target = out if out.suffix.lower() in {".html", ".htm"} else out / "report.html"
    with _steps("report") as steps:
        path = write(
            args.results,
            target,
            theta=_theta(block),
            sample=args.sample,
            sobol_base=args.sobol_base,
            overwrite=args.overwrite,
            progress=steps,
        )
    print(f"report written to {path}")
    return 0


def bench(args: argparse.Namespace) -> int:

    from cylsweep.engine.process import prepare

    prepare(cache=False)  # before JAX starts: one slot per core; compilation is measured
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

    out = run_validate(
        args.config, args.data, args.output, overwrite=args.overwrite, before_jax=_start_jax
    )
    return _answer(args, out, format.validate)


def identify(args: argparse.Namespace) -> int:
    from cylsweep.experiment.commands import run_identify

    with _steps("identify") as steps:
        out = run_identify(
            args.config,
            args.data,
            args.free,
            args.validate,
            args.output,
            args.model,
            overwrite=args.overwrite,
            progress=steps,
            before_jax=_start_jax,
        )
    return _answer(args, out, format.identify)


def synth(args: argparse.Namespace) -> int:
    from cylsweep.experiment.commands import run_synth

    out = run_synth(
        args.config, args.output, args.experiment, overwrite=args.overwrite, before_jax=_start_jax
    )
    return _answer(args, out, format.synth)


def show(args: argparse.Namespace) -> int:
    from cylsweep.store.reader import load

    rf = load(args.results)
    block = _theta_arg(args.theta)
    _start_jax()
    from cylsweep.analysis.fitmap import check_formats
    from cylsweep.analysis.show import draw, point, write_csv
    from cylsweep.errors import AnalysisError
    from cylsweep.plumbing.figures import save
    from cylsweep.plumbing.outputs import (
        default_output_dir,
        refuse_foreign,
        replacing,
        writing_into,
    )

    theta = _theta(block)
    out_dir = Path(args.output) if args.output else default_output_dir(Path(args.results))
    pt = point(rf, args.D, args.A, args.P, input=args.input, solve=args.solve)
    # No dots in the stem: the figure's suffix replaces whatever follows the last one.
    values = zip("DAP", (pt.D, pt.A, pt.P), strict=True)
    numbers = "_".join(f"{k}{v:.4g}".replace(".", "p") for k, v in values)
    stem = out_dir / (
        f"show_input{pt.input}_{numbers}" + ("_solved" if pt.source == "solved" else "")
    )
    formats = check_formats(_items(args.format) or [])
    targets = {stem.with_suffix(f".{fmt}"): () for fmt in formats}
    if args.csv == "file":
        targets[stem.with_suffix(".csv")] = ("t_s,",)
    refuse_foreign(targets, args.overwrite, AnalysisError, "show")
    with writing_into(out_dir, AnalysisError):
        figure = draw(pt, rf.input_label(pt.input), theta)
        files = [str(p) for p in save(figure, stem, formats)]
        if args.csv == "file":
            with replacing(stem.with_suffix(".csv")) as tmp:
                write_csv(pt, tmp, theta)
            files.append(str(stem.with_suffix(".csv")))
    out = pt.summary() | {"files": files}
    text = json.dumps(out, indent=2) if args.json else format.point(out)
    if args.csv == "-":  # stdout holds the CSV alone, so that it can be piped
        with tempfile.TemporaryDirectory() as scratch:
            write_csv(pt, Path(scratch) / "responses.csv", theta)
            sys.stdout.write((Path(scratch) / "responses.csv").read_text())
        print(text, file=sys.stderr)
    else:
        print(text)
    return 0


def compare(args: argparse.Namespace) -> int:
    from cylsweep.store.reader import load

    a, b = load(args.a), load(args.b)
    _start_jax()
    from cylsweep.analysis.compare import compare as compare_files
    from cylsweep.analysis.compare import delta_map, format_comparison
    from cylsweep.errors import AnalysisError
    from cylsweep.plumbing.figures import save
    from cylsweep.plumbing.outputs import refuse_foreign, writing_into

    out = compare_files(a, b)
    default = Path("results") / f"compare_{Path(args.a).stem}_{Path(args.b).stem}"
    out_dir = Path(args.output) if args.output else default
    stems = [out_dir / f"delta_fit_{args.channel}_input{i}" for i in range(a.n_inputs)]
    targets = {s.with_suffix(ext): () for s in stems for ext in (".png", ".svg")}
    refuse_foreign(targets, args.overwrite, AnalysisError, "compare")
    files: list[str] = []
    with writing_into(out_dir, AnalysisError):
        for i, stem in enumerate(stems):
            fig = delta_map(a, b, args.channel, input=i)
            files += [str(p) for p in save(fig, stem)]
    out["figures"] = files
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(format_comparison(out))
        print(f"  figures: {', '.join(files)}")
    return 0


def summary(args: argparse.Namespace) -> int:
    from cylsweep.store.reader import load

    load(args.results)  # a missing, foreign or damaged file is refused in one line here
    _start_jax()
    from cylsweep.analysis.summary import format_summary, summarize

    out = summarize(args.results)
    print(json.dumps(out, indent=2) if args.json else format_summary(out))
    return 0
