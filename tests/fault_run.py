"""`cylsweep run` with the disk filled at a chosen moment: the fault-injection tests run it
in a subprocess, since a failed HDF5 write may leave the library unable to exit cleanly.

    python fault_run.py BALLAST WHEN N [--fake-full] [--no-check] -- ARGS...

fills the filesystem of BALLAST (a file it creates there) to the last byte at the moment WHEN
(or, for `kill`, ends the process with SIGKILL after N tiles were written):
`tile` (after N tiles were written, before the next is solved and written) or `flush` (just
before the Nth flush of the result file, whose earlier writes sit in HDF5's caches). With
`--no-check` the free-space check before each tile is disabled, so that the write itself meets
the full disk. With `--fake-full` nothing is filled: the free-space check is told the disk is
full from that moment (for machines where no small filesystem can be mounted).
"""

import os
import signal
import sys

import h5py

from cylsweep.cli import main as cli
from cylsweep.store import writer as store


def fill(path: str) -> None:
    """Write to `path` until the filesystem takes no more bytes."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    try:
        for size in (1 << 20, 1 << 12, 1):
            try:
                while True:
                    os.write(fd, b"\1" * size)
            except OSError:
                pass
    finally:
        os.close(fd)


def main() -> int:
    ballast, when, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    rest = sys.argv[4:]
    fake = rest[0] == "--fake-full"
    if fake:  # no filesystem to fill: the free-space check alone sees a full disk
        rest = rest[1:]
        free_bytes = store.free_bytes
        store.free_bytes = lambda path: 0 if full else free_bytes(path)
    if rest[0] == "--no-check":
        store.ResultStore._check_room = lambda self, need: None
        rest = rest[1:]
    assert rest[0] == "--"
    count = {"tiles": 0, "flushes": 0}
    full = False

    def fill_now() -> None:
        nonlocal full
        full = True
        if not fake:
            fill(ballast)

    if when in ("tile", "kill"):
        write_tile = store.ResultStore.write_tile

        def counted(self, *args, **kwargs):
            if count["tiles"] == n:
                if when == "kill":
                    os.kill(os.getpid(), signal.SIGKILL)
                fill_now()
            write_tile(self, *args, **kwargs)
            count["tiles"] += 1

        store.ResultStore.write_tile = counted
    else:
        flush = h5py.File.flush

        def counted_flush(self):
            count["flushes"] += 1
            if count["flushes"] == n:
                fill_now()
            flush(self)

        h5py.File.flush = counted_flush
    return cli.main(rest[1:])


if __name__ == "__main__":
    sys.exit(main())
