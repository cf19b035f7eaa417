"""`cylsweep --version`, `--help`, every command's `--help` and the errors found before a
command computes (a missing file, a bad config, a bad option) import neither JAX nor
matplotlib, and answer as before (issue 24, item 3; docs/performance.md).

Each command runs as a user starts it, `python -m cylsweep`, under `-X importtime`, which
lists on stderr every module the process imported. How long they take is measured by
scripts/startup_times.py, not here.
"""

from __future__ import annotations

import os
import subprocess
import sys
import typing
from pathlib import Path
from types import SimpleNamespace
from typing import NamedTuple

import pytest

import cylsweep
from cli_helpers import COMMANDS
from cylsweep import names

ROOT = Path(__file__).resolve().parent.parent
QUICK = ROOT / "configs" / "quick.yaml"
SYNTH = ROOT / "configs" / "synth.yaml"

#: What none of these command lines may import.
HEAVY = ("jax", "jaxlib", "equinox", "diffrax", "matplotlib", "xarray")
#: Nor these, where no result file is opened.
NO_FILE = ("h5py",)


MISSING_RESULTS = "missing.h5: no such file; give the HDF5 file that `cylsweep run` wrote"


class Ran(NamedTuple):
    rc: int
    out: str
    err: str  # stderr without the -X importtime lines
    imported: frozenset[str]  # top-level packages the process imported


@pytest.fixture
def run_cylsweep(tmp_path):
    """`python -X importtime -m cylsweep *args` in an empty directory, with the compilation
    cache pointed at a directory of its own (which a command that fails early never makes)."""
    work = tmp_path / "work"
    work.mkdir()
    env = {
        **os.environ,
        "PYTHONWARNINGS": "ignore",
        "CYLSWEEP_COMPILATION_CACHE": str(tmp_path / "cache"),
    }

    def run(*args) -> Ran:
        done = subprocess.run(
            [sys.executable, "-X", "importtime", "-m", "cylsweep", *map(str, args)],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        lines = done.stderr.splitlines()
        timing = [line for line in lines if line.startswith("import time:")]
        imported = {line.rsplit("|", 1)[-1].strip().split(".")[0] for line in timing}
        imported.discard("package")  # the header line
        err = "\n".join(line for line in lines if not line.startswith("import time:"))
        assert not (tmp_path / "cache").exists(), "the compilation cache was turned on"
        return Ran(done.returncode, done.stdout, err, frozenset(imported))

    run.work = work
    return run


def _light(ran: Ran, also: tuple[str, ...] = NO_FILE) -> None:
    assert "cylsweep" in ran.imported  # the listing works
    heavy = sorted(m for m in (*HEAVY, *also) if m in ran.imported)
    assert not heavy, f"imported {heavy}"


def test_version(run_cylsweep):
    ran = run_cylsweep("--version")
    assert (ran.rc, ran.out) == (0, f"cylsweep {cylsweep.__version__}\n")
    _light(ran, (*NO_FILE, "numpy", "pydantic"))


def test_help(run_cylsweep):
    ran = run_cylsweep("--help")
    assert ran.rc == 0 and ran.out.startswith("usage: cylsweep")
    for command in COMMANDS:
        assert command in ran.out
    _light(ran, (*NO_FILE, "numpy", "pydantic"))


@pytest.mark.parametrize("command", COMMANDS)
def test_command_help(run_cylsweep, command):
    ran = run_cylsweep(command, "--help")
    assert ran.rc == 0 and ran.out.startswith(f"usage: cylsweep {command}")
    _light(ran, (*NO_FILE, "numpy", "pydantic"))


def test_the_choices_come_from_the_names(run_cylsweep):
    """The parser offers the names of `cylsweep.names` (and imports nothing to know them)."""
    worst = run_cylsweep("worst", "--help").out
    assert "{" + ",".join(names.CHANNEL_CHOICES) + "}" in worst
    assert "{" + ",".join(names.EXECUTOR_KINDS) + "}" in run_cylsweep("run", "--help").out
    models = "{" + ",".join(sorted(names.MODELS, reverse=True)) + "}"
    assert models in run_cylsweep("identify", "--help").out


# --- errors found before a command computes ------------------------------------------------


def test_a_missing_job_file(run_cylsweep):
    ran = run_cylsweep("run", "missing.yaml")
    assert (ran.rc, ran.out) == (2, "")
    assert ran.err == "cylsweep run: error: missing.yaml: no such file"
    _light(ran)


def test_a_bad_job_file(run_cylsweep):
    bad = run_cylsweep.work / "bad.yaml"
    bad.write_text(
        QUICK.read_text().replace(
            "A: {linspace: [0.05, 1.0], num: 12}", "A: {linspace: [0.05, 2.0], num: 12}"
        )
    )
    ran = run_cylsweep("run", bad)
    assert ran.rc == 2
    assert ran.err == f"cylsweep run: error: {bad}: grid.A.linspace: A* must lie in (0, 1]"
    _light(ran)


def test_a_job_file_that_is_not_yaml(run_cylsweep):
    bad = run_cylsweep.work / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    ran = run_cylsweep("run", bad)
    assert ran.rc == 2 and ran.err.startswith(f"cylsweep run: error: {bad}: malformed YAML")
    _light(ran)


def test_a_missing_info_file(run_cylsweep):
    ran = run_cylsweep("info", "missing.yaml")
    assert (ran.rc, ran.err) == (2, "cylsweep info: error: missing.yaml: no such file")
    _light(ran)


def test_a_bad_option_value(run_cylsweep):
    ran = run_cylsweep("run", QUICK, "--tile-size", "x")
    assert ran.rc == 2 and "argument --tile-size: invalid int value: 'x'" in ran.err
    _light(ran, (*NO_FILE, "numpy", "pydantic"))
    ran = run_cylsweep("worst", "missing.h5", "--channel", "q")
    assert ran.rc == 2 and "argument --channel: invalid choice: 'q'" in ran.err
    _light(ran)


def test_conflicting_options(run_cylsweep):
    ran = run_cylsweep("run", QUICK, "--resume", "--overwrite")
    assert ran.rc == 2
    assert ran.err == (
        "cylsweep run: error: --resume and --overwrite exclude each other; choose one"
    )
    _light(ran)
    ran = run_cylsweep("run", QUICK, "--cluster", "local:0")
    assert ran.rc == 2
    assert ran.err == (
        "cylsweep run: error: --cluster: local:N needs N >= 1 worker processes, got 'local:0'"
    )
    _light(ran)


@pytest.mark.parametrize(
    "args",
    [
        ["fitmap", "missing.h5"],
        ["worst", "missing.h5"],
        ["certify", "missing.h5"],
        ["report", "missing.h5"],
        ["summary", "missing.h5"],
        ["compare", "missing.h5", "other.h5"],
        ["show", "missing.h5", "--D", "0.01", "--A", "0.8", "--P", "0.01"],
    ],
    ids=lambda args: args[0],
)
def test_a_missing_result_file(run_cylsweep, args):
    ran = run_cylsweep(*args)
    assert (ran.rc, ran.out) == (2, "")
    assert ran.err == f"cylsweep {args[0]}: error: {MISSING_RESULTS}"
    _light(ran)


def test_a_bad_theta_file_before_the_result_file(run_cylsweep):
    ran = run_cylsweep("worst", "missing.h5", "--theta", "theta.yaml")
    assert (ran.rc, ran.err) == (2, "cylsweep worst: error: theta.yaml: no such file")
    _light(ran)


def test_a_file_that_is_not_hdf5(run_cylsweep):
    text = run_cylsweep.work / "notes.h5"
    text.write_text("not HDF5\n")
    for command in ("summary", "fitmap"):
        ran = run_cylsweep(command, text)
        assert ran.rc == 2
        assert ran.err == (
            f"cylsweep {command}: error: {text}: not an HDF5 file; give the result file of "
            "`cylsweep run`"
        )
        _light(ran, ())  # h5py says what the file is


#: The commands whose checks are made outside `cylsweep.cli` (`cylsweep.run.sizing`,
#: `cylsweep.experiment.commands`).
PENDING = [
    pytest.param(
        ["run", QUICK, "--max-disk", "5X", "--dry-run"],
        "cylsweep run: error: --max-disk: expected a size such as 500M, 20G or 2T, got '5X'",
        id="run-max-disk",
    ),
    pytest.param(
        ["validate", SYNTH, "--data", "missing.csv"],
        "cylsweep validate: error: missing.csv: no such file",
        id="validate",
    ),
    pytest.param(
        ["identify", SYNTH, "--data", "missing.csv"],
        "cylsweep identify: error: missing.csv: no such file",
        id="identify",
    ),
    pytest.param(
        ["synth", "missing.yaml", "-o", "out.csv"],
        "cylsweep synth: error: missing.yaml: no such file",
        id="synth",
    ),
]


@pytest.mark.parametrize(("args", "message"), PENDING)
def test_errors_of_the_other_commands(run_cylsweep, args, message):
    ran = run_cylsweep(*args)
    assert (ran.rc, ran.err) == (2, message)  # as before, whatever it imports
    _light(ran)


# --- one source of each name -----------------------------------------------------------------


def test_the_modules_that_compute_use_the_same_names():
    from cylsweep.config import job
    from cylsweep.model import equations, params
    from cylsweep.plumbing import figures
    from cylsweep.solve import settings
    from cylsweep.store import reader as results

    assert (equations.MODELS, equations.CHANNELS) == (names.MODELS, names.CHANNELS)
    assert tuple(settings.SOLVERS) == names.SOLVER_NAMES
    assert typing.get_args(job.ExecutorKind) == names.EXECUTOR_KINDS
    assert typing.get_args(job.SolverName) == names.SOLVER_NAMES
    assert (params.THETA_FIELDS, params.THETA_UNITS) == (names.THETA_FIELDS, names.THETA_UNITS)
    assert (figures.VECTOR_FORMAT, figures.FORMATS) == (names.VECTOR_FORMAT, names.FIGURE_FORMATS)
    assert results.CHANNEL_CHOICES == names.CHANNEL_CHOICES == (*names.CHANNELS, "min")
    assert "done" in results.REQUIRED and "D" in results.REQUIRED


def test_abandoned_files_are_read_without_the_writer(monkeypatch, tmp_path):
    from cylsweep import store

    monkeypatch.delitem(sys.modules, "cylsweep.store.writer", raising=False)
    assert store.abandoned() == []
    writer = SimpleNamespace(ABANDONED=[tmp_path / "a.h5"])
    monkeypatch.setitem(sys.modules, "cylsweep.store.writer", writer)
    assert store.abandoned() == [tmp_path / "a.h5"]
