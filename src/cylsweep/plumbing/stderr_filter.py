"""Drop jaxlib 0.10's false SIGILL lines from the process's stderr; pass everything else.

On every hit of the persistent compilation cache, jaxlib 0.10's CPU loader logs a long
error-level line from C++ (`cpu_aot_loader.cc`): "Target machine feature +prefer-no-gather is
not supported on the host machine ... SIGILL". The features it names are LLVM tuning
preferences, not instruction sets, and the loader uses the entry anyway (openxla/xla#44565).
Only `TF_CPP_MIN_LOG_LEVEL=3` silences it in jaxlib, and that hides every other XLA error.

`install` puts a pipe in front of file descriptor 2 and a thread that copies it to the real
stderr, dropping complete lines that hold both markers below. Output that cannot be the
start of such a line (a progress bar's carriage returns) is passed on at once; a line that
might be is held until its end. `faulthandler` writes to the real stderr directly, and the
original descriptor is put back at exit.
"""

from __future__ import annotations

import atexit
import contextlib
import faulthandler
import os
import re
import sys
import threading

MARKERS = (b"cpu_aot_loader.cc", b"Target machine feature +prefer-no-")
#: The start of an absl log line: severity letter and date (E1216 ...).
_LOG_START = re.compile(rb"[EWIF]\d{0,4}$|[EWIF]\d{4}[ \d:.]*")

_state: dict[str, int] = {}


def is_false_warning(line: bytes) -> bool:
    return all(marker in line for marker in MARKERS)


def filter_chunks(buffer: bytes) -> tuple[bytes, bytes]:
    """(what to pass on now, what to hold) for `buffer`, the bytes read so far."""
    out = bytearray()
    while buffer:
        newline = buffer.find(b"\n")
        if newline < 0:
            if _LOG_START.match(buffer):
                return bytes(out), buffer  # perhaps a log line: wait for its end
            out += buffer
            return bytes(out), b""
        line, buffer = buffer[: newline + 1], buffer[newline + 1 :]
        if not is_false_warning(line):
            out += line
    return bytes(out), b""


def _pump(read_fd: int, write_fd: int) -> None:
    held = b""
    while True:
        try:
            data = os.read(read_fd, 65536)
        except OSError:
            data = b""
        if not data:
            if held and not is_false_warning(held):
                os.write(write_fd, held)
            return
        out, held = filter_chunks(held + data)
        if out:
            with contextlib.suppress(OSError):
                os.write(write_fd, out)


def install() -> None:
    """Filter fd 2 for the rest of the process (idempotent).

    Not where `sys.stderr` has been replaced (a test runner capturing output, a notebook):
    there fd 2 is not the command's own stderr.
    """
    if _state or sys.stderr is not sys.__stderr__:
        return
    try:
        sys.stderr.flush()
        real = os.dup(2)
        read_fd, write_fd = os.pipe()
        os.dup2(write_fd, 2)
        os.close(write_fd)
    except OSError:
        return
    _state.update(real=real, read=read_fd)
    if faulthandler.is_enabled():
        faulthandler.enable(file=real)
    thread = threading.Thread(target=_pump, args=(read_fd, real), daemon=True)
    thread.start()

    def restore() -> None:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        os.dup2(real, 2)  # closes the pipe's write end held at fd 2: the pump sees EOF
        thread.join(timeout=2.0)

    _state["restore"] = restore
    atexit.register(restore)


def exit_now(code: int) -> None:
    """End the process at once (`os._exit`, no atexit handlers), after what was written to
    stdout and stderr has gone out through the filter."""
    with contextlib.suppress(OSError, ValueError):
        sys.stdout.flush()
        sys.stderr.flush()
    if "restore" in _state:
        _state["restore"]()
    os._exit(code)
