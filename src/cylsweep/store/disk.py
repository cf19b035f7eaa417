"""Disk space for a result file: the check before each write and the reserve behind it.

HDF5 cannot repair a file damaged by a failed write, and a write that fails half way (no
space left, quota) leaves the library holding metadata it can neither flush nor drop: closing
then fails again, and the interpreter's exit may crash. So a sweep never lets a write meet a
full disk if it can help it:

- before each tile is written, the free space is checked against the tile's uncompressed bytes
  plus a margin (`Room.margin`); short of that, the run stops before writing, with the file as
  the last flush left it (every `done` point complete);
- a *reserve* file beside the result (`.NAME.reserve`, `Room.reserve` bytes, allocated with
  `posix_fallocate`) is held while the file is open. If a write fails anyway (another process
  filled the disk between the check and the write), the reserve is deleted first, which gives
  the library the room to finish its flush and close the file whole.

Both are sized to the job (`Room.for_file`): up to 32 MB and 4 MB for a large file, less for a
small one, so that a small job runs on a nearly full disk.

The reserve is removed when the file is closed; one left by a killed run is replaced by the next.
It is created with `O_EXCL | O_NOFOLLOW`, never through whatever is at its name: a regular
file there (a killed run's reserve) is removed first, anything else (a symlink, a FIFO, a
directory) is refused with `NotRegularError`, so a planted link cannot make a run overwrite
its target, and a FIFO cannot hang it. The partial file of `--overwrite` is guarded the same
way (`cylsweep.store.choose`).
"""

from __future__ import annotations

import errno
import os
import shutil
import stat
from dataclasses import dataclass
from pathlib import Path

#: Room kept beyond a tile's own bytes for HDF5's metadata, chunk index and attributes.
MARGIN = 4 << 20

#: The reserve's size: several tiles' metadata and a chunk cache's worth of data.
RESERVE = 32 << 20

#: The least room kept, however small the job: the metadata of a small job's whole file
#: (object headers, chunk indexes, attributes) is about 64 KB, measured, and the attributes
#: written at the end (run history, timings) a few KB more.
FLOOR = 1 << 20

#: The errors of a full disk or an exceeded quota or file size limit.
NO_SPACE = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


@dataclass(frozen=True)
class Room:
    """The disk room a run keeps while it writes a result file: the reserve it holds and the
    margin it checks for beyond each tile's bytes."""

    reserve: int = RESERVE
    margin: int = MARGIN

    @classmethod
    def for_file(cls, file_bytes: int) -> Room:
        """The room for a file of at most `file_bytes` (`cylsweep.run.sizing.footprint`).

        What a failed write leaves for the library to flush, and what the writes after a tile
        add, are parts of the file: never more than the whole file's bytes and its metadata.
        So a small job keeps `FLOOR` plus its file's size, which covers even its last
        metadata writes, and a large one the fixed `RESERVE` and `MARGIN`.
        """
        small = FLOOR + file_bytes
        return cls(reserve=min(RESERVE, small), margin=min(MARGIN, small))

    @property
    def total(self) -> int:
        return self.reserve + self.margin


def human(n: float) -> str:
    """A byte count as `12 B`, `1.5 KB`, `3.0 MB` ... `TB`."""
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if abs(n) < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError


def reserve_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.reserve")


def free_bytes(path: Path) -> int:
    """Free bytes for this user on the filesystem that holds `path`."""
    return shutil.disk_usage(path.parent if str(path.parent) else Path(".")).free


def is_no_space(exc: BaseException) -> bool:
    """Whether an OSError, or an h5py error that quotes an errno, means the disk is full."""
    if isinstance(exc, OSError) and exc.errno in NO_SPACE:
        return True
    text = str(exc)
    return any(f"errno = {code}," in text for code in NO_SPACE) or "No space left" in text


class NotRegularError(Exception):
    """Something other than a regular file stands at a name a run writes beside its result."""


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def holds_file(path: Path) -> bool:
    """Whether a regular file stands at `path` (False: nothing does), never following a link;
    `NotRegularError` if anything else does."""
    try:
        found = os.lstat(path)
    except FileNotFoundError:
        return False
    if not stat.S_ISREG(found.st_mode):
        raise NotRegularError(f"{path} is {_kind(found.st_mode)}")
    return True


class Reserve:
    """`size` bytes held beside `path` until `release`."""

    def __init__(self, path: Path, size: int = RESERVE):
        self.path = reserve_path(path)
        self.size = size
        self.held = False

    def hold(self) -> None:
        """Allocate the reserve; an OSError if the disk has not the room, `NotRegularError`
        if its name holds something other than a regular file."""
        if holds_file(self.path):
            self.path.unlink()  # a killed run's reserve
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
        try:
            fd = os.open(self.path, flags, 0o600)
        except FileExistsError:  # something appeared there since the check
            raise NotRegularError(f"{self.path} appeared while the reserve was made") from None
        try:
            try:
                os.posix_fallocate(fd, 0, self.size)
            except OSError as exc:
                if exc.errno in NO_SPACE:
                    raise
                _write_zeros(fd, self.size)  # a filesystem without fallocate
            os.fsync(fd)
        except OSError:
            os.close(fd)
            self.path.unlink(missing_ok=True)
            raise
        os.close(fd)
        self.held = True

    def release(self) -> None:
        if self.held:  # never what someone else left at the name
            self.path.unlink(missing_ok=True)
        self.held = False


def _write_zeros(fd: int, size: int) -> None:
    block = b"\0" * (1 << 20)
    left = size
    while left > 0:
        left -= os.write(fd, block[: min(left, len(block))])
