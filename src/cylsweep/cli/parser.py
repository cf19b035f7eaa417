"""The command line: every command, its arguments and their help.

It imports no JAX, matplotlib or h5py (its choices come from `cylsweep.names`, the commands
import what they use), so that `--version`, `--help` and a bad argument answer at once
(docs/performance.md; tests/test_startup.py).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import shtab

from cylsweep import __version__
from cylsweep.cli import commands
from cylsweep.names import CHANNEL_CHOICES, EXECUTOR_KINDS, MODELS

#: What -o means wherever a command writes more than one file. Where it writes one (`run`,
#: `synth`), -o FILE is that file; everywhere else -o DIR is the directory.
OUTPUT_DIR = "the directory to write into"

#: --overwrite of the commands that replace their own earlier outputs.
OWN_OUTPUTS_HELP = (
    "also replace existing files that are not outputs of this command (without it, a file "
    "where the command writes is replaced only if the command wrote one of its kind there, "
    "e.g. a PNG where it draws a figure; anything else is refused)"
)


def _analysis_parser(add, name: str, help_text: str, func) -> argparse.ArgumentParser:
    cmd = add(name, help=help_text)
    cmd.add_argument("results", help="HDF5 result file of `cylsweep run`")
    cmd.add_argument(
        "-o", "--output", metavar="DIR", help=f"{OUTPUT_DIR} (default results/<file stem>/)"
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


def _executor_options(cmd: argparse.ArgumentParser, what: str) -> None:
    """--executor, --cluster and --scheduler of a command that solves on the job's executor."""
    cmd.add_argument(
        "--executor",
        choices=EXECUTOR_KINDS,
        help=f"where {what} are solved: this process (default), a Dask cluster, or Dask workers "
        "in SLURM jobs (settings: the job file's executor.slurm block, docs/cluster.md)",
    )
    cmd.add_argument(
        "--cluster",
        metavar="local:N",
        help="a Dask LocalCluster of N worker processes on loopback (implies --executor dask)",
    )
    cmd.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://host:8786 (implies --executor dask)",
    )


def _verbosity() -> argparse.ArgumentParser:
    """-v, accepted before or after the command."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=argparse.SUPPRESS,
        help="log what the command does to stderr (-vv: more)",
    )
    return common


class CommandLine(argparse.ArgumentParser):
    """The top-level parser: an argument that no part of the command line knows is reported
    with the usage of the command it was given to, not with the top-level usage."""

    commands: dict[str, argparse.ArgumentParser]

    def parse_args(self, args: Sequence[str] | None = None, namespace: Any = None) -> Any:
        parsed, extra = self.parse_known_args(args, namespace)
        if extra:
            owner = self.commands.get(getattr(parsed, "command", None) or "", self)
            owner.error(f"unrecognized arguments: {' '.join(extra)}")
        return parsed


def build_parser() -> CommandLine:
    common = _verbosity()
    parser = CommandLine(
        prog="cylsweep",
        description="Compare the conventional and the proposed hydraulic-cylinder models.",
        epilog="Shell completion: cylsweep --print-completion bash > "
        "~/.local/share/bash-completion/completions/cylsweep (or zsh, tcsh).",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"cylsweep {__version__}")
    shtab.add_argument_to(parser, ["--print-completion"], help="print a shell completion script")
    sub = parser.add_subparsers(dest="command", required=True)
    parser.commands = {}

    def add(name: str, **kwargs: Any) -> argparse.ArgumentParser:
        parser.commands[name] = sub.add_parser(name, parents=[common], **kwargs)
        return parser.commands[name]

    info = add("info", help="show θ*, the scales and the non-dimensional input")
    info.add_argument("config", help="YAML file with a theta: block (and optionally input:)")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=commands.info)

    run = add("run", help="run a sweep job and write its HDF5 result file")
    run.add_argument("config", help="YAML job file (see the README)")
    run.add_argument("--resume", action="store_true", help="continue an interrupted result file")
    run.add_argument(
        "--allow-other-version",
        action="store_true",
        help="with --resume: continue a file that another version of cylsweep wrote (the file "
        "then records that its points come from two versions)",
    )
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
    run.add_argument(
        "-o", "--output", metavar="FILE", help="the result file (overrides the job's output)"
    )
    run.add_argument("--tile-size", type=int, help="points per tile (overrides tile_size)")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _executor_options(run, "tiles")
    run.set_defaults(func=commands.run)

    fitmap = _analysis_parser(
        add, "fitmap", "FIT heatmaps over (D*, A*, P*) and the share above 90 %%", commands.fitmap
    )
    _format_option(fitmap)
    fitmap.add_argument(
        "--gradients",
        action="store_true",
        help="also draw |grad FIT| and the dominant parameter of each map (a file of a job "
        "with sensitivities: true)",
    )
    fitmap.add_argument(
        "--input",
        metavar="INDICES",
        help="draw only the maps of these inputs, comma-separated indices (default: all)",
    )
    fitmap.add_argument(
        "--channel",
        metavar="CHANNELS",
        help="draw only the maps of these channels, comma-separated, of "
        f"{', '.join(CHANNEL_CHOICES)} (default: all)",
    )
    worst = _analysis_parser(
        add,
        "worst",
        "worst FIT on the grid, refined by a direct search and by a gradient method",
        commands.worst,
    )
    worst.add_argument(
        "--no-gradient",
        action="store_true",
        help="refine by the compass search only, not also by L-BFGS-B with forward-mode "
        "gradients (which compiles the differentiated solve first)",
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
    _format_option(worst)
    certify = _analysis_parser(
        add,
        "certify",
        "re-solve a sample at tighter and at MATLAB-like tolerances",
        commands.certify,
    )
    certify.add_argument("--seed", type=int, default=0, help="seed of the random sample")

    sobol = _analysis_parser(
        add,
        "sobol",
        "Sobol indices: which of D*, A*, P* drives the FIT over the box",
        commands.sobol,
    )
    sobol.add_argument(
        "--channel",
        default="min",
        choices=CHANNEL_CHOICES,
        help="channel whose FIT is analysed (default: the minimum over the channels)",
    )
    sobol.add_argument(
        "--base",
        type=int,
        default=512,
        help="base samples per input, a power of two; 5 solves each (default 512)",
    )
    sobol.add_argument("--seed", type=int, default=0, help="seed of the sample and bootstrap")

    boundary = add(
        "boundary",
        help="where FIT = LEVEL over the job's box, found by adaptive sampling with gradients",
    )
    boundary.add_argument("config", help="YAML job file: its box, inputs and solver")
    boundary.add_argument(
        "--level", type=float, default=90.0, help="the FIT level in %% (default 90)"
    )
    boundary.add_argument(
        "--channel",
        default="min",
        choices=CHANNEL_CHOICES,
        help="channel whose FIT is compared with the level (default: the minimum)",
    )
    boundary.add_argument(
        "--input",
        metavar="I,J",
        help="the job's inputs to search, comma-separated indices (default: all)",
    )
    boundary.add_argument(
        "--base",
        type=int,
        default=3,
        help="first round: 2^BASE + 1 points per axis (default 3: 9)",
    )
    boundary.add_argument(
        "--levels",
        type=int,
        default=2,
        help="refinements of the crossed cells after it, at most (default 2: 33 points per axis)",
    )
    boundary.add_argument(
        "--splits",
        type=int,
        default=2,
        help="halvings after them of each crossed edge whose crossing is not located within "
        "the tolerance (the FIT jumps there, or an end has no gradient); the finest lattice "
        "has 2^(BASE + LEVELS + SPLITS) + 1 points per axis (default 2: 129)",
    )
    boundary.add_argument(
        "--tolerance",
        type=float,
        default=1e-3,
        help="refine a crossed cell, or split a crossed edge, only where its crossings' "
        "Hermite and linear locations differ by more than this fraction of the box (default "
        "1e-3; 0: refine every crossed cell and split every crossed edge)",
    )
    boundary.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        help="the search's result file (default: the job's output with _boundary); its "
        "figures go beside it, FILE-stem_input<I>.png",
    )
    boundary.add_argument("--resume", action="store_true", help="continue an interrupted search")
    boundary.add_argument(
        "--overwrite", action="store_true", help="replace an existing search and its figures"
    )
    _executor_options(boundary, "points")
    boundary.add_argument("--json", action="store_true", help="print one JSON object")
    _format_option(boundary)
    boundary.set_defaults(func=commands.boundary)

    report = add("report", help="one self-contained HTML page of a sweep")
    report.add_argument("results", help="HDF5 result file of `cylsweep run`")
    report.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help=f"{OUTPUT_DIR}: report.html and the steps' outputs (default results/<file stem>/; "
        "a name ending in .html names the page itself)",
    )
    report.add_argument("--sample", type=int, default=64, help="certificate sample (default 64)")
    report.add_argument(
        "--sobol-base",
        type=int,
        default=512,
        help="Sobol indices' base samples per input, a power of two (default 512)",
    )
    report.add_argument("--theta", help="YAML file with a theta: block for the figure's units")
    report.add_argument("--overwrite", action="store_true", help=OWN_OUTPUTS_HELP)
    report.set_defaults(func=commands.report)

    bench = add("bench", help="throughput of the solver against baselines")
    bench.add_argument("--quick", action="store_true", help="a smaller run, about a minute")
    bench.add_argument("--json", action="store_true", help="print bench.json to stdout")
    bench.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        default="results/bench",
        help=f"{OUTPUT_DIR} (default results/bench/)",
    )
    bench.set_defaults(func=commands.bench)

    validate = add("validate", help="FIT of both models against measured data")
    validate.add_argument("config", help="YAML file with a theta: block (dimensional, SI)")
    validate.add_argument("--data", required=True, help="measured data: CSV, CSV.gz or HDF5")
    validate.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help=f"{OUTPUT_DIR} (default results/experiment/<data name>/)",
    )
    validate.add_argument("--json", action="store_true", help="print one JSON object")
    validate.add_argument("--overwrite", action="store_true", help=OWN_OUTPUTS_HELP)
    validate.set_defaults(func=commands.validate)

    ident = add("identify", help="identify parameters from measured data")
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
        metavar="DIR",
        help=f"{OUTPUT_DIR}: identified.yaml and identify.json "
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

    synth = add("synth", help="a realistic synthetic experiment from a richer truth")
    synth.add_argument("config", help="YAML file with theta: and synth: blocks")
    synth.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        required=True,
        help="the data file to write (.csv[.gz]/.h5)",
    )
    synth.add_argument("--experiment", help="name under synth.experiments (default: the first one)")
    synth.add_argument("--json", action="store_true", help="print one JSON object")
    synth.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing file at -o (without it, any existing file is refused)",
    )
    synth.set_defaults(func=commands.synth)
    show = add("show", help="both models' time responses at a point of a result file, as a figure")
    show.add_argument("results", help="HDF5 result file of `cylsweep run`")
    show.add_argument("--D", type=float, required=True, help="D* of the point")
    show.add_argument("--A", type=float, required=True, help="A* of the point")
    show.add_argument("--P", type=float, required=True, help="P* of the point")
    show.add_argument("--input", type=int, default=0, help="index of the test input (default 0)")
    show.add_argument(
        "--solve",
        action="store_true",
        help="solve exactly at the point with the sweep's job (on or off the grid), instead "
        "of showing the nearest grid point's stored responses",
    )
    show.add_argument(
        "--theta",
        help="YAML file with a theta: block whose units the figure uses "
        "(default: the seed's experimental θ)",
    )
    show.add_argument(
        "-o", "--output", metavar="DIR", help=f"{OUTPUT_DIR} (default results/<file stem>/)"
    )
    _format_option(show)
    show.add_argument(
        "--csv",
        nargs="?",
        const="file",
        choices=["file", "-"],
        metavar="-",
        help="also write the responses as CSV beside the figure; `--csv -` prints them to "
        "stdout instead (and the summary to stderr)",
    )
    show.add_argument("--json", action="store_true", help="print one JSON object")
    show.add_argument("--overwrite", action="store_true", help=OWN_OUTPUTS_HELP)
    show.set_defaults(func=commands.show)

    compare = add(
        "compare", help="two result files of one grid: ΔFIT maps, status changes, a table"
    )
    compare.add_argument("a", help="result file A")
    compare.add_argument("b", help="result file B (changes are B - A)")
    compare.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help=f"{OUTPUT_DIR}: the ΔFIT maps (default results/compare_<A>_<B>/)",
    )
    compare.add_argument(
        "--channel", choices=CHANNEL_CHOICES, default="min", help="channel of the maps"
    )
    compare.add_argument("--json", action="store_true", help="print one JSON object")
    compare.add_argument("--overwrite", action="store_true", help=OWN_OUTPUTS_HELP)
    compare.set_defaults(func=commands.compare)

    summary = add("summary", help="the summary of a result file, printed again")
    summary.add_argument("results", help="HDF5 result file of `cylsweep run`")
    summary.add_argument("--json", action="store_true", help="print one JSON object")
    summary.set_defaults(func=commands.summary)
    _complete_paths(parser.commands.values())
    return parser


def _complete_paths(commands: Any) -> None:
    """Shell completion offers files for every positional argument (result files, configs)
    and for -o/--output and the options that name a file."""
    for cmd in commands:
        for action in cmd._actions:
            names = set(action.option_strings)
            if (not names and action.dest != "help") or names & PATH_OPTIONS:
                action.complete = shtab.FILE  # type: ignore[attr-defined]


#: The options whose value is a path.
PATH_OPTIONS = {"-o", "--output", "--theta", "--data", "--validate"}


def _format_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--format",
        default="png",
        metavar="FORMATS",
        help="figure formats, comma-separated, of png and svg (default png; png,svg for both)",
    )
