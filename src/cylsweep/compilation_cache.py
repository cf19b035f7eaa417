"""An opt-in persistent cache of compiled kernels, so that later runs skip compilation.

Compiling the pair kernel takes 6–15 s per device and the stiff-fallback kernel about 30 s
(docs/performance.md). JAX can keep compiled executables on disk, keyed by the program, the
jaxlib version, the backend, the flags and the devices, and reuse them in later processes:
measured on the 2-core machine, the quick job's sweep goes from 101 s (cold) to 70 s (warm),
and its peak RSS from 2.2 GB to 1.0 GB.

It is off by default, because jaxlib 0.10's CPU loader prints a long error-level message on
every cache hit ("Target machine feature +prefer-no-gather is not supported on the host
machine ... could lead to execution errors such as SIGILL"): a false positive on tuning
flags, reported as openxla/xla#44565 and jax-ml/jax#38445, which the loader then ignores.
Only `TF_CPP_MIN_LOG_LEVEL=3` silences it, and that hides every other XLA error too.

Turn it on with `CYLSWEEP_COMPILATION_CACHE=default` (the directory
`$XDG_CACHE_HOME/cylsweep/jax`, else `~/.cache/cylsweep/jax`) or `=DIR`. Then:

- `cylsweep/__init__.py` sets `EQX_ON_ERROR=nan` before equinox is imported, because JAX
  refuses to cache programs with host callbacks and equinox's runtime checks are callbacks
  otherwise; a failed check then yields NaN, which the sweep records as a failed point.
- The `cylsweep` command calls `enable` before it compiles anything (`bench` does not: it
  measures compilation).

The cache is trusted code: a directory others can write to lets them run code in your
process, so it is created private to the user.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

ENV_VAR = "CYLSWEEP_COMPILATION_CACHE"

#: Programs that compile faster than this are not worth a disk entry.
MIN_COMPILE_SECONDS = 1.0


def default_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cylsweep" / "jax"


def enable(path: str | os.PathLike[str] | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache at `path`, or as `CYLSWEEP_COMPILATION_CACHE`
    says; returns its directory, or None if off.

    Must run before the first compilation of the process to take effect. A directory that
    cannot be created disables the cache rather than failing the command.
    """
    setting = os.environ.get(ENV_VAR, "off")
    if path is None and setting.lower() == "off":
        return None
    chosen = path or (default_dir() if setting.lower() == "default" else setting)
    directory = Path(chosen).expanduser()
    try:
        directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError:
        return None
    if not os.access(directory, os.W_OK):
        return None
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return directory
