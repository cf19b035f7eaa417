"""Traced kernels kept on disk, so that a later process skips tracing as well as compiling.

JAX's persistent compilation cache (`cylsweep.engine.compilation_cache`) saves XLA's compilation,
but every process still traces its kernels in Python first, and tracing diffrax is slow: the
Kvaerno5 pair kernel takes longer to trace than to compile (docs/performance.md). A
`StoredKernel` therefore keeps each kernel it traces as a serialized `jax.export` module
(StableHLO) in `<cache>/kernels`, one file per (kernel, argument shapes and types, versions),
and a later process deserializes it instead of tracing. Compiling the deserialized module
then hits the compilation cache, since it is the same program every time.

The key of a file holds everything that decides the traced program: the kernel's name and
build arguments, the argument structure, shapes and dtypes, the versions of jax, jaxlib,
diffrax, equinox, optimistix and lineax, whether float64 is on, the platform, and a hash of
cylsweep's own source files, so that an edited engine never runs a stale kernel.

A stored kernel is code this process runs, so a file is used only if it proves itself. It is a
header of three lines, then the serialized module:

    cylsweep-kernel/1
    <sha256 of the key, hex: the file's name holds its first 32 digits>
    <sha256 of the serialized module, hex>

A file that is not the user's own private regular file (opened without following a symbolic
link, then checked: owned by the user, writable by no one else), or whose header is missing
(an older format), names another key, or does not match its checksum (a flipped bit, a
truncated write), is traced again and replaced, with one warning line on the
`cylsweep.kernels` logger. Files are written to a temporary name (mode 0600) and renamed, so
that concurrent processes see a whole file or none. `cylsweep.engine.compilation_cache` checks
the whole directory once more before it turns the store on.

The arguments and results cross the serialized boundary as flat lists of arrays; the results
are rebuilt on the host side into the kernel's own output class (an equinox module of arrays).
Without a store directory (cache off), a `StoredKernel` is its jitted function.

Each kernel a process first prepares (loaded from the store, or traced and compiled) is
logged (INFO on `cylsweep.kernels`) and told, as a stage, to the meter of the call that
prepares it (`cylsweep.progress.current`: the engine makes its calls under its own meter).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import importlib.metadata
import logging
import os
import stat
import tempfile
import threading
import weakref
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import jax

from cylsweep.model.equations import State
from cylsweep.plumbing.source import source_hash
from cylsweep.progress import current

_DIRECTORY: list[Path | None] = [None]

_log = logging.getLogger("cylsweep.kernels")


def _announce(text: str) -> None:
    """How a kernel is being prepared, once per process and kernel signature: logged, and
    told to the current meter (`cylsweep.progress.current`)."""
    _log.info(text)
    current().stage(text)


# A kernel may return a `State` (a named tuple), which jax.export serializes only by name.
jax.export.register_namedtuple_serialization(State, serialized_name="cylsweep.State")
_PACKAGES = ("jax", "jaxlib", "diffrax", "equinox", "optimistix", "lineax")


def set_directory(directory: Path | None) -> None:
    """Where kernels are stored from now on (None: nowhere, trace in every process)."""
    if directory is not None:
        directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    _DIRECTORY[0] = directory


def directory() -> Path | None:
    return _DIRECTORY[0]


@lru_cache(maxsize=1)
def _versions() -> str:
    out = []
    for name in _PACKAGES:
        try:
            out.append(f"{name}={importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            out.append(f"{name}=?")
    return ",".join(out)


#: Every kernel of this process (`forget_prepared`).
_KERNELS: weakref.WeakSet[StoredKernel] = weakref.WeakSet()


def forget_prepared() -> None:
    """Forget every kernel this process has loaded or compiled, so that the next call of each
    prepares it again, as a new process would: from the store where it is there. The dry run
    times that load after it had to compile (`cylsweep.run.runner.dry_run`)."""
    for kernel in list(_KERNELS):
        with kernel._lock:
            kernel._calls.clear()
            kernel._jitted_seen.clear()


class StoredKernel:
    """`kernel(*args)`: `jitted(*args)`, traced at most once per machine for each argument
    signature, with its result rebuilt as `output(**fields)`.

    `name` and `key` identify the kernel (its builder and the builder's arguments); `jitted`
    must return an instance of `output`, whose fields are arrays.
    """

    def __init__(self, name: str, key: tuple, jitted: Callable[..., Any], output: type):
        self.name = name
        self.key = key
        self.jitted = jitted
        self.output = output
        self._calls: dict[tuple, Callable[..., Any]] = {}  # stored: the exported module's call
        self._jitted_seen: set[tuple] = set()  # signatures run without a store
        self._lock = threading.Lock()
        _KERNELS.add(self)

    def __call__(self, *args: Any) -> Any:
        store = directory()
        leaves, treedef = jax.tree.flatten(args)
        signature = (str(treedef), tuple((jax.numpy.shape(x), _dtype(x)) for x in leaves))
        if store is None:
            if signature not in self._jitted_seen:
                with self._lock:  # one trace and compile, also when threads call at once
                    if signature not in self._jitted_seen:
                        _announce(f"compiling the {self.describe()} (no kernel store)")
                        out = self.jitted(*args)
                        self._jitted_seen.add(signature)
                        return out
            return self.jitted(*args)
        call = self._calls.get(signature)
        if call is None:
            with self._lock:  # one load (or trace) and compile, also when threads call at once
                call = self._calls.get(signature)
                if call is None:
                    call = self._load_or_export(store, signature, leaves, treedef)
                    out = call(*leaves)  # the first call compiles
                    self._calls[signature] = call
                    return self.output(**out)
        return self.output(**call(*leaves))

    def file_name(self, signature: tuple) -> str:
        return f"{self.name}-{self.key_digest(signature)[:32]}.jaxexport"

    def key_digest(self, signature: tuple) -> str:
        """sha256 (hex) of everything that decides the traced program (the module docstring)."""
        text = repr(
            (
                self.name,
                self.key,
                signature,
                _versions(),
                source_hash(),
                bool(jax.config.jax_enable_x64),
                jax.default_backend(),
            )
        )
        return hashlib.sha256(text.encode()).hexdigest()

    def _load_or_export(
        self, store: Path, signature: tuple, leaves: list, treedef: Any
    ) -> Callable[..., Any]:
        path = store / self.file_name(signature)
        key = self.key_digest(signature)
        exported, problem = _read(path, key)
        if exported is None:
            if problem is not None:
                _log.warning("%s %s: traced again and replaced", path, problem)
            _announce(
                f"compiling the {self.describe()}: traced now, kept for later runs on this machine"
            )
            exported = self._export(leaves, treedef)
            _write(path, _pack(key, exported.serialize()))
        else:
            _announce(f"loading the {self.describe()} from the kernel store")
        return jax.jit(exported.call)

    def describe(self) -> str:
        """'pair kernel (tsit5, map)': what is being prepared, for a person."""
        words = ", ".join(k for k in self.key if isinstance(k, str))
        return f"{self.name} kernel" + (f" ({words})" if words else "")

    def _export(self, leaves: list, treedef: Any) -> Any:
        jitted, output = self.jitted, self.output

        def flat(*flat_args: Any) -> dict[str, Any]:
            out = jitted(*jax.tree.unflatten(treedef, flat_args))
            if not isinstance(out, output):
                raise TypeError(f"{self.name} returned {type(out).__name__}, not {output}")
            return dict(vars(out))

        specs = [jax.ShapeDtypeStruct(jax.numpy.shape(x), _dtype(x)) for x in leaves]
        return jax.export.export(jax.jit(flat))(*specs)


def _dtype(x: Any) -> Any:
    return jax.numpy.result_type(x)


def unsafe(info: os.stat_result) -> str | None:
    """Why a file or directory with this `lstat` must not be trusted, or None."""
    if hasattr(os, "getuid") and info.st_uid != os.getuid():
        return "is owned by another user"
    if stat.S_ISLNK(info.st_mode):
        return "is a symbolic link"
    if not (stat.S_ISREG(info.st_mode) or stat.S_ISDIR(info.st_mode)):
        return "is not a regular file or directory"
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return "is writable by other users"
    return None


_MAGIC = b"cylsweep-kernel/1"


def _pack(key: str, payload: bytes | bytearray) -> bytes:
    digest = hashlib.sha256(payload).hexdigest()
    return b"\n".join([_MAGIC, key.encode(), digest.encode(), bytes(payload)])


def _read(path: Path, key: str) -> tuple[Any, str | None]:
    """(the stored module, None); (None, None) if there is no file; (None, why) if there is
    one that must not be used ("<path> <why>" reads as a sentence)."""
    # O_NOFOLLOW: a symbolic link fails (ELOOP) instead of being followed; O_NONBLOCK: a FIFO
    # does not hang the open (and is then refused as not a regular file).
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        return None, None
    except OSError as exc:
        return None, "is a symbolic link" if exc.errno == errno.ELOOP else _unreadable(exc)
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(f.fileno())
        problem = unsafe(info) or (None if stat.S_ISREG(info.st_mode) else "is not a file")
        if problem is not None:
            return None, problem
        try:
            data = f.read()
        except OSError as exc:
            return None, _unreadable(exc)
    parts = data.split(b"\n", 3)
    if len(parts) < 4 or parts[0] != _MAGIC:
        return None, "has no cylsweep-kernel/1 header (an older format or a foreign file)"
    if parts[1] != key.encode():
        return None, "holds another kernel"
    if hashlib.sha256(parts[3]).hexdigest().encode() != parts[2]:
        return None, "does not match its checksum (damaged or truncated)"
    try:
        return jax.export.deserialize(bytearray(parts[3])), None
    except Exception as exc:  # the checksum holds, so whoever wrote it wrote a broken module
        return None, f"cannot be deserialized ({type(exc).__name__})"


def _unreadable(exc: OSError) -> str:
    return f"cannot be read ({exc.strerror or type(exc).__name__})"


def _write(path: Path, data: bytes | bytearray) -> None:
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:  # a full or read-only disk: the kernel still runs, it is just not kept
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
