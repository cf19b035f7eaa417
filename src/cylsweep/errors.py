"""Every error cylsweep reports to a person, and the exit code the command line gives it.

Each is a `CylsweepError`; `cylsweep.cli` catches that one class, prints its message as one
line and exits with its `exit_code`. The messages are written to be read on their own: they
name what is wrong and how to fix it. Errors that can be raised inside a pydantic validator
are also `ValueError`s, so that pydantic reports them with the key path of the value.
"""

from __future__ import annotations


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
