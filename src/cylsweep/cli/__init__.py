"""The `cylsweep` command. It parses arguments and calls the library; nothing else lives here."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from cylsweep.errors import CylsweepError, UsageError
from cylsweep.runtime import hang_guard, stderr_filter
from cylsweep.store import writer as store


def _cmd_info(args: argparse.Namespace) -> int:
    from cylsweep.config.info import load_info_config
    from cylsweep.model.nondimensional import describe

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

    from cylsweep.run.runner import Progress as Hooks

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
            for key, value in estimate.items():
                print(f"{key:24s} {value}")
        return 0
    progress = None if args.quiet else _rich_progress()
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


def _cmd_fitmap(args: argparse.Namespace) -> int:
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


def _cmd_worst(args: argparse.Namespace) -> int:
    s = _session(args)
    theta = _theta_arg(args.theta)
    out = s.worst(channel=args.channel, theta=theta, sample=args.sample)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{s.rf.path}: worst FIT ({args.channel}), {out['numerical_uncertainty_statement']}")
    for label, w in (("grid", out["grid_worst"]), ("refined", out["refined_worst"])):
        print(
            f"  {label:8s} FIT {w['fit']:9.4f} %  at D* = {w['D']:.5g}, A* = {w['A']:.5g}, "
            f"P* = {w['P']:.5g}  ({w['input_label']})"
        )
    for e in out["per_input"]:
        g, r = e["grid_worst"], e["refined_worst"]
        print(
            f"  input {g['input']} ({g['input_label']}): grid {g['fit']:.4f} %, refined "
            f"{r['fit']:.4f} % in {r['search']['iterations']} iterations, "
            f"{r['search']['batched_calls']} batched calls"
        )
    print(
        f"  refined worst at 100x tighter tolerances: {out['refined_fit_tighter']:.4f} %, "
        f"at MATLAB-default-like tolerances: {out['refined_fit_matlab']:.4f} %"
    )
    print(
        f"  max displacement error {out['max_displacement_error_mm']:.4g} mm "
        f"at t = {out['max_displacement_error_time_s']:.4g} s (experiment scale)"
    )
    print(f"  figures: {', '.join(out['figures'])}")
    return 0


def _cmd_certify(args: argparse.Namespace) -> int:
    s = _session(args)
    cert = s.certify(size=args.sample, seed=args.seed)
    if args.json:
        print(json.dumps(cert, indent=2))
        return 0
    from cylsweep.analysis.certificate import verdict

    print(f"{s.rf.path}: {verdict(cert)}")
    print(f"  written to {s.out_dir / 'certificate.json'}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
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


def _cmd_bench(args: argparse.Namespace) -> int:
    from cylsweep.engine.devices import configure_cpu_devices

    configure_cpu_devices()  # before JAX starts: one host device per core
    from pathlib import Path

    from cylsweep.bench.command import run_bench, stderr_log

    result = run_bench(quick=args.quick, out_dir=Path(args.output), log=stderr_log)
    if args.json:
        print((Path(args.output) / "bench.json").read_text(), end="")
    else:
        st, sw = result["steady"], result["sweep"]
        print(
            f"steady: {st['traj_per_s']:.0f} traj/s (batch {st['best']['batch']}, "
            f"{st['best']['devices']} device(s)); {st['speedup_vs_scipy_lsoda']:.1f}x scipy "
            f"LSODA, {st['speedup_vs_scipy_dop853']:.1f}x DOP853, "
            f"{st['speedup_vs_plain_vmap']:.2f}x plain vmap"
        )
        print(
            f"sweep:  {sw['traj_per_s']:.1f} traj/s, {sw['wall_s']:.1f} s compiled, "
            f"{sw['compile_s']:.1f} s compile, lockstep {sw['lockstep_efficiency']:.3f}"
        )
        print(f"files in {args.output}/")
    failure = result["accuracy"]["failure"]
    if failure:
        print(f"cylsweep bench: error: {failure}", file=sys.stderr)
        return 1
    return 0


def _fit_lines(fit: dict, indent: str = "  ") -> list[str]:
    from cylsweep.model.equations import CHANNELS

    def cell(value):
        return "     n/a" if value is None else f"{value:8.2f}"

    lines = [indent + f"{'FIT [%]':14s}" + "".join(f"{c:>9s}" for c in CHANNELS)]
    for model, table in fit.items():
        lines.append(indent + f"{model:14s}" + "".join(f" {cell(table[c])}" for c in CHANNELS))
    return lines


def _cmd_validate(args: argparse.Namespace) -> int:
    from cylsweep.experiment.commands import run_validate

    out = run_validate(args.config, args.data, args.output, overwrite=args.overwrite)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(
        f"{out['data']}: {out['samples']} samples, T_e = {out['T_e_s']:.4g} s of "
        f"{out['duration_s']:.4g} s ({out['samples_in_fit']} samples in the FIT)"
    )
    print("\n".join(_fit_lines(out["fit"])))
    print(f"  figures: {', '.join(out['figures'])}")
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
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
    state = "converged" if out["converged"] else "did NOT converge"
    print(
        f"{out['data']}: {state} in {out['iterations']} iterations, {out['wall_s']:.1f} s; "
        f"cost {out['cost_initial']:.4g} -> {out['cost_final']:.4g}"
    )
    for name in out["free"]:
        est, se = out["estimate"][name], out["standard_error"][name]
        print(f"  {name:6s} {est:.6g} ± {se:.3g}  (start {out['initial'][name]:.6g})")
    corr = out["correlation"]
    pairs = [
        f"{a}-{b} {corr[i][j]:+.2f}"
        for i, a in enumerate(out["free"])
        for j, b in enumerate(out["free"])
        if j > i
    ]
    if pairs:
        print(f"  correlations: {', '.join(pairs)}")
    print("  on the identification data:")
    print("\n".join(_fit_lines(out["fit"], "    ")))
    if "crossval_fit" in out:
        print(f"  cross-validation on {out['crossval_data']}:")
        print("\n".join(_fit_lines(out["crossval_fit"], "    ")))
    print(f"  identified θ written to {out['identified_config']}")
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from cylsweep.experiment.commands import run_synth

    out = run_synth(args.config, args.output, args.experiment, overwrite=args.overwrite)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(
        f"{out['output']}: experiment {out['experiment']!r}, {out['samples']} samples over "
        f"{out['duration_s']:.4g} s at {1e3 * out['sample_interval_s']:.4g} ms"
    )
    return 0


#: --overwrite of the commands that replace their own earlier outputs.
OWN_OUTPUTS_HELP = (
    "also replace existing files that are not outputs of this command (without it, a file "
    "where the command writes is replaced only if the command wrote one of its kind there, "
    "e.g. a PNG where it draws a figure; anything else is refused)"
)


def _analysis_parser(sub, name: str, help_text: str, func) -> argparse.ArgumentParser:
    cmd = sub.add_parser(name, help=help_text)
    cmd.add_argument("results", help="HDF5 result file of `cylsweep run`")
    cmd.add_argument(
        "-o", "--output", help="output directory (default results/<file stem>/)", default=None
    )
    cmd.add_argument(
        "--sample",
        type=int,
        default=64,
        help="random grid points the certificate re-solves (default 64)",
    )
    cmd.add_argument("--json", action="store_true", help="print one JSON object")
    cmd.add_argument("--overwrite", action="store_true", help=OWN_OUTPUTS_HELP)
    cmd.set_defaults(func=func)
    return cmd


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
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing result file once the new run completes (it writes "
        "NAME.partial meanwhile; the old file stays until then)",
    )
    run.add_argument("--dry-run", action="store_true", help="print size and time estimate only")
    run.add_argument(
        "--max-disk",
        metavar="SIZE",
        help="allow a result file up to SIZE (e.g. 50G) although the disk has less free "
        "(default: refuse a job whose uncompressed file exceeds the free space)",
    )
    run.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="allow an estimated memory use up to SIZE (default: the memory available now)",
    )
    run.add_argument("-o", "--output", help="result file (overrides the job's output)")
    run.add_argument("--tile-size", type=int, help="points per tile (overrides tile_size)")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--executor",
        choices=["local", "dask", "slurm"],
        help="where tiles are solved: this process (default), a Dask cluster, or Dask workers "
        "in SLURM jobs (settings: the job file's executor.slurm block, docs/cluster.md)",
    )
    run.add_argument(
        "--cluster",
        metavar="local:N",
        help="a Dask LocalCluster of N worker processes on loopback (implies --executor dask)",
    )
    run.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://host:8786 (implies --executor dask)",
    )
    run.set_defaults(func=_cmd_run)

    _analysis_parser(
        sub, "fitmap", "FIT heatmaps over (D*, A*, P*) and the share above 90 %%", _cmd_fitmap
    )
    worst = _analysis_parser(
        sub, "worst", "worst FIT on the grid, refined by a direct search", _cmd_worst
    )
    worst.add_argument(
        "--channel",
        default="min",
        choices=["s", "v", "p_cap", "p_rod", "f", "min"],
        help="channel whose FIT is minimised (default: the minimum over the channels)",
    )
    worst.add_argument(
        "--theta",
        help="YAML file with a theta: block whose scales give the figure's units "
        "(default: the seed's experimental θ)",
    )
    certify = _analysis_parser(
        sub, "certify", "re-solve a sample at tighter and at MATLAB-like tolerances", _cmd_certify
    )
    certify.add_argument("--seed", type=int, default=0, help="seed of the random sample")

    report = sub.add_parser("report", help="one self-contained HTML page of a sweep")
    report.add_argument("results", help="HDF5 result file of `cylsweep run`")
    report.add_argument(
        "-o", "--output", help="the HTML file (default results/<file stem>/report.html)"
    )
    report.add_argument("--sample", type=int, default=64, help="certificate sample (default 64)")
    report.add_argument("--theta", help="YAML file with a theta: block for the figure's units")
    report.add_argument("--overwrite", action="store_true", help=OWN_OUTPUTS_HELP)
    report.set_defaults(func=_cmd_report)

    bench = sub.add_parser("bench", help="throughput of the solver against baselines")
    bench.add_argument("--quick", action="store_true", help="a smaller run, about a minute")
    bench.add_argument("--json", action="store_true", help="print bench.json to stdout")
    bench.add_argument(
        "-o", "--output", default="results/bench", help="output directory (default results/bench/)"
    )
    bench.set_defaults(func=_cmd_bench)

    validate = sub.add_parser("validate", help="FIT of both models against measured data")
    validate.add_argument("config", help="YAML file with a theta: block (dimensional, SI)")
    validate.add_argument("--data", required=True, help="measured data: CSV, CSV.gz or HDF5")
    validate.add_argument(
        "-o", "--output", help="output directory (default results/experiment/<data name>/)"
    )
    validate.add_argument("--json", action="store_true", help="print one JSON object")
    validate.add_argument("--overwrite", action="store_true", help=OWN_OUTPUTS_HELP)
    validate.set_defaults(func=_cmd_validate)

    ident = sub.add_parser("identify", help="identify parameters from measured data")
    ident.add_argument("config", help="YAML file with a theta: block: the starting point")
    ident.add_argument("--data", required=True, help="identification data: CSV, CSV.gz or HDF5")
    ident.add_argument(
        "--free", default="D,b,C", help="comma-separated parameters to identify (default D,b,C)"
    )
    ident.add_argument("--validate", help="a second data file for cross-validation FIT")
    ident.add_argument(
        "--model",
        default="proposed",
        choices=["proposed", "conventional"],
        help="the model whose parameters are identified (default proposed)",
    )
    ident.add_argument(
        "-o",
        "--output",
        help="directory for identified.yaml and identify.json "
        "(default results/experiment/<data name>/)",
    )
    ident.add_argument("--json", action="store_true", help="print one JSON object")
    ident.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier identified.yaml and identify.json in the output directory "
        "(without it, either existing file is refused: the config may have been edited)",
    )
    ident.set_defaults(func=_cmd_identify)

    synth = sub.add_parser("synth", help="a realistic synthetic experiment from a richer truth")
    synth.add_argument("config", help="YAML file with theta: and synth: blocks")
    synth.add_argument("-o", "--output", required=True, help="data file to write (.csv[.gz]/.h5)")
    synth.add_argument("--experiment", help="name under synth.experiments (default: the first one)")
    synth.add_argument("--json", action="store_true", help="print one JSON object")
    synth.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing file at -o (without it, any existing file is refused)",
    )
    synth.set_defaults(func=_cmd_synth)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command != "bench":  # the benchmark measures compilation, so it never skips it
        from cylsweep.engine import compilation_cache

        compilation_cache.enable()
    hang_guard.enable(args.command)
    try:
        return args.func(args)
    except CylsweepError as exc:
        print(f"cylsweep {args.command}: error: {exc}", file=sys.stderr)
        if store.ABANDONED:
            stderr_filter.exit_now(exc.exit_code)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"cylsweep {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Whoever read the output stopped (`| head`). Point stdout at /dev/null so that the
        # interpreter's own flush at exit does not raise again, and exit as a shell reports a
        # command ended by SIGPIPE.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    finally:
        hang_guard.disable()


if __name__ == "__main__":
    sys.exit(main())
