"""The persistent cache of compiled kernels: on by default, so that a machine compiles once.

JAX keeps compiled executables on disk, keyed by the program, the jaxlib version, the backend,
the flags and the devices, and reuses them in later processes; `cylsweep.engine.kernel_store` keeps
the traced kernels beside them, so that a later process skips tracing too. The `cylsweep`
command turns both on before it compiles anything (`bench` does not: it measures
compilation), in `$XDG_CACHE_HOME/cylsweep/jax`, else `~/.cache/cylsweep/jax` (`xla/` for
JAX's cache, `kernels/` for the traced kernels). `CYLSWEEP_COMPILATION_CACHE` overrides that:
`off` turns it off, `default` is the default directory, anything else is the directory to use.

- The kernels hold no host callback, which JAX refuses to cache: `cylsweep.runtime.xla_setup` sets
  `EQX_ON_ERROR=nan` before equinox is imported.
- jaxlib 0.10 prints an error-level line on every cache hit ("Target machine feature
  +prefer-no-gather is not supported on the host machine ... SIGILL"), a false positive on
  LLVM tuning flags, not instruction sets (openxla/xla#44565, jax-ml/jax#38445); the loader
  then uses the entry. The command drops exactly those lines (`cylsweep.runtime.stderr_filter`).
- The cache is trusted code: whoever can write to it can run code in your process. The
  directory is created private to the user, and an existing one that is not owned by the
  user, or that others can write to, is refused with a warning (the command then compiles).
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import jax

from cylsweep.engine import kernel_store
from cylsweep.errors import UnsafeCacheError

ENV_VAR = "CYLSWEEP_COMPILATION_CACHE"

#: Programs that compile faster than this are not worth a disk entry.
MIN_COMPILE_SECONDS = 0.5


def default_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cylsweep" / "jax"


def chosen_dir(path: str | os.PathLike[str] | None = None) -> Path | None:
    """The directory the cache would use: `path`, else as `CYLSWEEP_COMPILATION_CACHE` says
    (None: off)."""
    if path is not None:
        return Path(path).expanduser()
    setting = os.environ.get(ENV_VAR, "default").strip()
    if setting.lower() == "off":
        return None
    if setting.lower() in ("default", ""):
        return default_dir()
    return Path(setting).expanduser()


def check_private(directory: Path) -> None:
    """Raise `UnsafeCacheError` unless `directory` is owned by this user and writable by no
    one else."""
    info = directory.stat()
    if hasattr(os, "getuid") and info.st_uid != os.getuid():
        raise UnsafeCacheError(f"{directory} is owned by another user")
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeCacheError(
            f"{directory} is writable by other users; run `chmod go-w {directory}` or set "
            f"{ENV_VAR} to another directory"
        )


def enable(
    path: str | os.PathLike[str] | None = None, *, warn: bool = True, filter_stderr: bool = True
) -> Path | None:
    """Turn on JAX's persistent compilation cache (see the module docstring); returns its
    directory, or None if it is off or unusable.

    Must run before the first compilation of the process to take effect. A directory that
    cannot be created or written disables the cache rather than failing the command; an
    unsafe one does too, with a one-line warning on stderr when `warn`.
    """
    directory = chosen_dir(path)
    if directory is None:
        return None
    try:
        directory.mkdir(parents=True, exist_ok=True, mode=0o700)
        check_private(directory)
    except UnsafeCacheError as exc:
        if warn:
            print(f"warning: compilation cache not used: {exc}", file=sys.stderr)
        return None
    except OSError:
        return None
    if not os.access(directory, os.W_OK):
        return None
    xla = directory / "xla"
    try:
        xla.mkdir(exist_ok=True, mode=0o700)
        kernel_store.set_directory(directory / "kernels")
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(xla))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if filter_stderr and _false_sigill_warning():
        from cylsweep.runtime import stderr_filter

        stderr_filter.install()
    return directory


def _false_sigill_warning() -> bool:
    """Whether this jaxlib prints the false SIGILL line on a cache hit (jaxlib < 0.11)."""
    import jaxlib

    parts = jaxlib.__version__.split(".")
    return (int(parts[0]), int(parts[1])) < (0, 11)
