"""The command line: every command, its arguments and their help."""

from __future__ import annotations

import argparse

from cylsweep.analysis.results import CHANNEL_CHOICES
from cylsweep.cli import commands
from cylsweep.config.job import EXECUTOR_KINDS
from cylsweep.model.equations import MODELS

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
    info.set_defaults(func=commands.info)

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
        choices=EXECUTOR_KINDS,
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
    run.set_defaults(func=commands.run)

    _analysis_parser(
        sub, "fitmap", "FIT heatmaps over (D*, A*, P*) and the share above 90 %%", commands.fitmap
    )
    worst = _analysis_parser(
        sub, "worst", "worst FIT on the grid, refined by a direct search", commands.worst
    )
    worst.add_argument(
        "--channel",
        default="min",
        choices=CHANNEL_CHOICES,
        help="channel whose FIT is minimised (default: the minimum over the channels)",
    )
    worst.add_argument(
        "--theta",
        help="YAML file with a theta: block whose scales give the figure's units "
        "(default: the seed's experimental θ)",
    )
    certify = _analysis_parser(
        sub,
        "certify",
        "re-solve a sample at tighter and at MATLAB-like tolerances",
        commands.certify,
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
    report.set_defaults(func=commands.report)

    bench = sub.add_parser("bench", help="throughput of the solver against baselines")
    bench.add_argument("--quick", action="store_true", help="a smaller run, about a minute")
    bench.add_argument("--json", action="store_true", help="print bench.json to stdout")
    bench.add_argument(
        "-o", "--output", default="results/bench", help="output directory (default results/bench/)"
    )
    bench.set_defaults(func=commands.bench)

    validate = sub.add_parser("validate", help="FIT of both models against measured data")
    validate.add_argument("config", help="YAML file with a theta: block (dimensional, SI)")
    validate.add_argument("--data", required=True, help="measured data: CSV, CSV.gz or HDF5")
    validate.add_argument(
        "-o", "--output", help="output directory (default results/experiment/<data name>/)"
    )
    validate.add_argument("--json", action="store_true", help="print one JSON object")
    validate.add_argument("--overwrite", action="store_true", help=OWN_OUTPUTS_HELP)
    validate.set_defaults(func=commands.validate)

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
        choices=sorted(MODELS, reverse=True),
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
    ident.set_defaults(func=commands.identify)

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
    synth.set_defaults(func=commands.synth)
    return parser
