"""Every error cylsweep reports to a person, and the exit code the command line gives it.

Each is a `CylsweepError`; `cylsweep.cli` catches that one class, prints its message as one
line and exits with its `exit_code`. The messages are written to be read on their own: they
name what is wrong and how to fix it. Errors that can be raised inside a pydantic validator
are also `ValueError`s, so that pydantic reports them with the key path of the value.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager


class CylsweepError(Exception):
    """A request that cylsweep cannot carry out; the message is one line."""

    exit_code: int = 2


class UsageError(CylsweepError):
    """A problem with the command line or its inputs."""


class ParameterError(CylsweepError, ValueError):
    """A parameter value that the models do not accept."""


class ConfigError(CylsweepError, ValueError):
    """A configuration file that cannot be used."""


class StoreError(CylsweepError):
    """A result file that cannot be used as asked."""


class DiskFullError(StoreError):
    """A run stopped because the disk could not take its next write; `--resume` continues."""


class ExecutorError(CylsweepError):
    """An executor that cannot start (bad cluster, unreachable scheduler)."""


class AnalysisError(CylsweepError):
    """A result file or request that cannot be analysed."""


class ExperimentError(CylsweepError):
    """Measured data or an experiment request that cannot be used."""


class BenchError(CylsweepError):
    """Bad input to the benchmark: an output directory it cannot write, a missing dependency."""


class AccuracyError(CylsweepError):
    """The benchmarked solve is less accurate than the benchmark's gate allows."""

    exit_code = 1


class UnsafeCacheError(CylsweepError):
    """The cache directory could let another user run code in this process."""


#: The command line's words for an option, and the Python API's for the same, in the order
#: they are replaced (longer phrases first). The library's messages name the command line's
#: options; `python_terms` rewords them for `cylsweep.sweep`, `show` and `fit_map`.
PYTHON_TERMS: tuple[tuple[str, str], ...] = (
    (
        r"\(cylsweep run CONFIG --resume -o (\S+)\)",
        r"(cylsweep.sweep(job, resume=True, output='\1'))",
    ),
    (r"--resume --allow-other-version", "resume=True, allow_other_version=True"),
    (r"--allow-other-version", "allow_other_version=True"),
    (r"--resume", "resume=True"),
    (r"--overwrite", "overwrite=True"),
    (r"--max-memory SIZE", "max_memory=BYTES"),
    (r"--max-memory", "max_memory"),
    (r"--max-disk SIZE", "max_disk=BYTES"),
    (r"--max-disk", "max_disk"),
    (r"--input (-?\d+):", r"input=\1 is out of range:"),
    (r"--input ", "input="),
    (r"--solve", "solve=True"),
    (r"(?<![\w-])-o(?![\w-])", "output=PATH"),
)


def in_python_terms(message: str) -> str:
    """`message` with the command line's options named as the Python API's parameters."""
    for pattern, replacement in PYTHON_TERMS:
        message = re.sub(pattern, replacement, message)
    return message


@contextmanager
def python_terms() -> Iterator[None]:
    """Reword the `CylsweepError`s raised inside it in the Python API's terms
    (`in_python_terms`); the error keeps its class, attributes and traceback."""
    try:
        yield
    except CylsweepError as exc:
        if exc.args and isinstance(exc.args[0], str):
            exc.args = (in_python_terms(exc.args[0]), *exc.args[1:])
        raise
