"""A deadline for reading a file that may be damaged: HDF5 can busy-loop on some damaged
metadata instead of raising, and no Python code can interrupt it.

Under the command line (`cli.main` calls `enable`), a reader that does not return within the
deadline ends the process with one line and exit 2. In a library or notebook session nothing
is armed: ending the process would end the user's kernel.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from cylsweep.plumbing import stderr_filter

#: Seconds a file's metadata and per-point arrays may take to read (`CYLSWEEP_OPEN_TIMEOUT`).
DEFAULT_SECONDS = 120.0

_command: str | None = None


def enable(command: str) -> None:
    """Arm `deadline` for this process, whose errors begin `cylsweep COMMAND: error:`."""
    global _command
    _command = command


def disable() -> None:
    """Disarm `deadline` again (the command is over; the process may go on, as in tests)."""
    global _command
    _command = None


def _seconds() -> float:
    try:
        return float(os.environ.get("CYLSWEEP_OPEN_TIMEOUT", DEFAULT_SECONDS))
    except ValueError:
        return DEFAULT_SECONDS


@contextmanager
def deadline(path: object) -> Iterator[None]:
    """Guard the reading of `path` (a no-op unless `enable` was called)."""
    if _command is None:
        yield
        return
    seconds = _seconds()
    timer = threading.Timer(seconds, _give_up, args=(_command, path, seconds))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def _give_up(command: str, path: object, seconds: float) -> None:
    line = (
        f"cylsweep {command}: error: {path}: reading it did not finish in {seconds:.0f} s "
        "(HDF5 can loop on a damaged file); the file is damaged: rerun the sweep, or set "
        "CYLSWEEP_OPEN_TIMEOUT=SECONDS if it is only slow\n"
    )
    sys.stderr.write(line)
    stderr_filter.exit_now(2)
