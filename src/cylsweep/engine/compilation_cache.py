"""The persistent cache of compiled kernels: on by default, so that a machine compiles once.

JAX keeps compiled executables on disk, keyed by the program, the jaxlib version, the backend,
the flags and the devices, and reuses them in later processes; `cylsweep.engine.kernel_store` keeps
the traced kernels beside them, so that a later process skips tracing too. The `cylsweep`
command turns both on before it compiles anything (`bench` does not: it measures
compilation), in `$XDG_CACHE_HOME/cylsweep/jax`, else `~/.cache/cylsweep/jax` (`xla/` for
JAX's cache, `kernels/` for the traced kernels). `CYLSWEEP_COMPILATION_CACHE` overrides that:
`off` turns it off, `default` is the default directory, anything else is the directory to use.

- The kernels hold no host callback, which JAX refuses to cache: `cylsweep.plumbing.xla_setup` sets
  `EQX_ON_ERROR=nan` before equinox is imported.
- jaxlib 0.10 prints an error-level line on every cache hit ("Target machine feature
  +prefer-no-gather is not supported on the host machine ... SIGILL"), a false positive on
  LLVM tuning flags, not instruction sets (openxla/xla#44565, jax-ml/jax#38445); the loader
  then uses the entry. The command drops exactly those lines (`cylsweep.plumbing.stderr_filter`).
- The cache is trusted code: whoever can write to it can run code in your process. Its
  directories are created private to the user (0700), and its files are written 0600. Before
  the cache is turned on, the directory and everything in it (`xla/`, `kernels/` and each of
  their files) must be owned by the user, writable by no one else, and no symbolic link
  (the top directory itself may be one): otherwise the whole cache is refused with a one-line
  warning and the command compiles without it. Refusing rather than deleting leaves the
  decision to the user, since a file someone else could write may already have been changed.
  The kernel store checks each file again as it opens it (`cylsweep.engine.kernel_store`).
- JAX keeps an entry it cannot read (a flipped bit, a write cut short): it warns in two lines,
  compiles, and does not write the entry again, since one is there, so every later run pays
  the compilation and the warning. `enable` wraps jax's `get_executable_and_time` (the same
  name and first argument, the key, from jax 0.6 to 0.12) so that such an entry is removed,
  with one line on stderr, and the compilation that follows writes it anew. Where that
  function is missing, the fallback is to act on the warning itself: drop the entries of the
  program it names and print one line instead.
"""

from __future__ import annotations

import contextlib
import glob
import os
import stat
import sys
import warnings
from pathlib import Path
from typing import Any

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


def check_contents(directory: Path) -> None:
    """Raise `UnsafeCacheError` unless every directory and file under `directory` is owned by
    this user, writable by no one else, and no symbolic link."""
    for root, dirs, files in os.walk(directory):
        for name in dirs + files:
            path = Path(root, name)
            problem = kernel_store.unsafe(path.lstat())
            if problem is not None:
                raise UnsafeCacheError(
                    f"{path} {problem}; remove it (or run `chmod -R go-w {directory}`), or set "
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
        check_contents(directory)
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
    _repair_damaged_entries()
    if filter_stderr and _false_sigill_warning():
        from cylsweep.plumbing import stderr_filter

        stderr_filter.install()
    return directory


def _false_sigill_warning() -> bool:
    """Whether this jaxlib prints the false SIGILL line on a cache hit (jaxlib < 0.11)."""
    import jaxlib

    parts = jaxlib.__version__.split(".")
    return (int(parts[0]), int(parts[1])) < (0, 11)


_READ_ERROR = "Error reading persistent compilation cache entry for '"
_HOOKED: list[bool] = [False]


def _repair_damaged_entries() -> None:
    """Make jax remove an entry it cannot read, and write its entries 0600 (module docstring).
    Once per process."""
    if _HOOKED[0]:
        return
    _HOOKED[0] = True
    try:
        from jax._src import compilation_cache as jax_cache

        get = jax_cache.get_executable_and_time
        put = jax_cache.put_executable_and_time
    except (ImportError, AttributeError):
        _drop_on_warning()
        return

    def get_or_drop(cache_key: str, *args: Any, **kwargs: Any) -> Any:
        try:
            return get(cache_key, *args, **kwargs)
        except Exception as exc:
            for path in _entry_files(cache_key):
                with contextlib.suppress(OSError):
                    path.unlink()
            reason = (str(exc).splitlines() or [""])[0][:200]
            print(
                f"warning: compilation cache entry {cache_key} could not be read "
                f"({type(exc).__name__}: {reason}); removed, compiled again and rewritten",
                file=sys.stderr,
            )
            if getattr(jax.config, "jax_raise_persistent_cache_errors", False):
                raise
            return None, None

    def put_private(cache_key: str, *args: Any, **kwargs: Any) -> Any:
        out = put(cache_key, *args, **kwargs)
        for path in _entry_files(cache_key):
            with contextlib.suppress(OSError):
                path.chmod(0o600)  # jax writes with the umask's mode: 0664 under umask 002
        return out

    jax_cache.get_executable_and_time = get_or_drop
    jax_cache.put_executable_and_time = put_private


def _entry_files(cache_key: str) -> list[Path]:
    """The files of `cache_key` in jax's cache directory (named so from jax 0.6 to 0.12)."""
    from jax._src import compilation_cache as jax_cache

    base = getattr(getattr(jax_cache, "_cache", None), "_path", None)
    base = base or jax.config.jax_compilation_cache_dir
    if not base:
        return []
    return [Path(str(base), f"{cache_key}{suffix}") for suffix in ("-cache", "-atime")]


def _drop_on_warning() -> None:
    """The fallback: on jax's warning about an entry it cannot read, remove the entries of the
    program it names (every entry of that module name: the warning has no key) and print one
    line instead of the warning."""
    shown = warnings.showwarning

    def show(message: Any, category: Any, filename: str, lineno: int, *args: Any) -> None:
        text, base = str(message), jax.config.jax_compilation_cache_dir
        name = text[len(_READ_ERROR) :].split("'", 1)[0]
        if not (text.startswith(_READ_ERROR) and name and os.sep not in name and base):
            shown(message, category, filename, lineno, *args)
            return
        for path in Path(base).glob(f"{glob.escape(name)}-*"):
            with contextlib.suppress(OSError):
                path.unlink()
        print(
            f"warning: compilation cache entry for {name} could not be read; removed, compiled "
            "again and rewritten",
            file=sys.stderr,
        )

    warnings.showwarning = show
