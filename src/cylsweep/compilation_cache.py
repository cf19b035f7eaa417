"""A persistent cache of compiled kernels, so that later runs on a machine skip compilation.

Compiling the pair kernel takes 6–15 s per device and the stiff-fallback kernel about 30 s
(docs/performance.md); a sweep of the quick job spends about half its first run compiling.
JAX can keep compiled executables on disk, keyed by the program, the jaxlib version, the
backend, the flags and the devices, and reuse them in any later process.

Two things make it work here:

- JAX refuses to cache programs with host callbacks, and equinox's runtime checks are host
  callbacks unless `EQX_ON_ERROR=nan`. `cylsweep/__init__.py` sets that default before
  equinox is imported: a failed check then yields NaN, which the sweep records as a failed
  point, instead of raising (a failed solve is data, never an exception).
- The cache is enabled by the `cylsweep` command (`enable`). It lives in
  `$XDG_CACHE_HOME/cylsweep/jax` (default `~/.cache/cylsweep/jax`); the environment variable
  `CYLSWEEP_COMPILATION_CACHE` names another directory, or `off` disables it.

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
    """Turn on JAX's persistent compilation cache; returns its directory, or None if off.

    Must run before the first compilation of the process to take effect. A directory that
    cannot be created disables the cache rather than failing the command.
    """
    setting = os.environ.get(ENV_VAR, "")
    if path is None and setting.lower() == "off":
        return None
    directory = Path(path or setting or default_dir()).expanduser()
    try:
        directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError:
        return None
    if not os.access(directory, os.W_OK):
        return None
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return directory
