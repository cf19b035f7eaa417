"""Shipped inputs, and one `cylsweep` command run in this process or in a process of its own.

Both runners answer the same `Ran` (exit code, stdout, stderr) of that command alone.
"""

import json
import os
import subprocess
import sys
from typing import NamedTuple

from cylsweep.cli.main import main

SYNTH = "configs/synth.yaml"
COARSE = "results/reference/coarse.h5"
CROSSVAL = "results/experiment/crossval.csv.gz"

#: Every command of `cylsweep`, as a user reads them in `--help` (the parser is checked
#: against this list, tests/test_cli_help.py).
COMMANDS = [
    "info",
    "show",
    "compare",
    "summary",
    "run",
    "fitmap",
    "worst",
    "certify",
    "sobol",
    "boundary",
    "report",
    "bench",
    "validate",
    "identify",
    "synth",
]

#: `cylsweep` as a user starts it.
CYLSWEEP = (sys.executable, "-m", "cylsweep")
#: The environment of those processes: this one's, with Python's warnings off.
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


class Ran(NamedTuple):
    """What one `cylsweep` command did."""

    rc: int
    out: str
    err: str


def cli(capsys, *args) -> Ran:
    """`cylsweep *args` in this process: (exit code, stdout, stderr) of this call alone."""
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return Ran(rc, out, err)


def cli_json(capsys, *args):
    """`cylsweep *args` in this process, which must exit 0: its stdout, read as JSON."""
    rc, out, err = cli(capsys, *args)
    assert rc == 0, err
    return json.loads(out)


def cli_process(*args, env=ENV, **kw) -> Ran:
    """`cylsweep *args` in a process of its own, with `env` (other keywords go to
    `subprocess.run`): (exit code, stdout, stderr)."""
    done = subprocess.run(
        [*CYLSWEEP, *map(str, args)], capture_output=True, text=True, env=env, **kw
    )
    return Ran(done.returncode, done.stdout, done.stderr)
