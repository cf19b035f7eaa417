"""Which file a run writes: a new one, the one it resumes, or one beside the file it replaces.

`--overwrite` never deletes the old result before the new one is whole. The new run writes
`NAME.partial` beside it, holds an exclusive lock on the old file meanwhile (so no other run
resumes it under the new one), and renames the partial file over the old one when every point
is done. Interrupted, it leaves the old file as it was; `--resume` then continues the partial
file, and `--overwrite` starts it again. Like the disk reserve (`cylsweep.store.disk`), the
partial file is never opened through what stands at its name: anything there but a regular
file (a symlink, a FIFO) is refused, and the file is created exclusively.

Every name a run may create (`run_files`) is checked against the filesystem's limit before
the run starts (`check_writable`), so an `--overwrite` cannot fail half way on a name that
the first run did not need.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from cylsweep.errors import StoreError
from cylsweep.store.disk import NotRegularError, Room, holds_file, reserve_path
from cylsweep.store.layout import Layout
from cylsweep.store.writer import ResultStore, held_elsewhere


def partial_path(output: Path) -> Path:
    return output.with_name(f"{output.name}.partial")


def run_files(output: Path) -> tuple[Path, ...]:
    """Every file a run may create for `output`: the result, the partial file of
    `--overwrite`, and the disk reserve of each. (Locks are `flock`s on the files themselves.)"""
    partial = partial_path(output)
    return (output, partial, reserve_path(output), reserve_path(partial))


def check_writable(output: Path) -> None:
    """Refuse early, before any work, if `output` or a file beside it cannot be created."""
    parent = output.parent if str(output.parent) else Path(".")
    try:
        if not parent.exists():
            raise StoreError(f"{output}: directory {parent} does not exist; create it first")
        if not os.access(parent, os.W_OK):
            raise StoreError(f"{output}: directory {parent} is not writable")
        if not parent.is_dir():
            raise StoreError(
                f"{output}: {parent} is not a directory; give a path inside a directory"
            )
        limit = os.pathconf(parent, "PC_NAME_MAX")
    except OSError as exc:
        raise StoreError(f"{output}: its directory cannot be used ({exc.strerror})") from None
    files = run_files(output)
    sizes = [len(os.fsencode(path.name)) for path in files]
    over = next((i for i, size in enumerate(sizes) if size > limit), None)
    if over is not None:
        what = (
            "its name is" if over == 0 else f"{files[over].name}, which a run writes beside it, is"
        )
        raise StoreError(
            f"{output}: {what} {sizes[over]} bytes and {parent} takes names of up to {limit} "
            f"bytes; give a shorter name, of at most {limit - max(sizes) + sizes[0]} bytes for "
            "the result file (output: in the job file, or -o)"
        )
    if output.is_dir():
        raise StoreError(f"{output} is a directory; give a file name")


class FileLock:
    """An exclusive `flock` on an existing file (HDF5 locks its files with `flock` too)."""

    def __init__(self, path: Path):
        self.fd = os.open(path, os.O_RDONLY)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self.fd)
            raise StoreError(held_elsewhere(path)) from None

    def release(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class Replacement:
    """A run writing `partial` to take the place of `output` when it is complete."""

    def __init__(self, output: Path, lock: FileLock | None):
        self.output = output
        self.lock = lock

    def commit(self, store: ResultStore) -> None:
        """Close the finished partial file and rename it over the old one."""
        store.close()
        os.replace(store.path, self.output)
        self.release()

    def release(self) -> None:
        if self.lock is not None:
            self.lock.release()


def _remove_stale_partial(partial: Path) -> None:
    FileLock(partial).release()  # refuses while another run writes it
    partial.unlink()


def _holds_partial(partial: Path) -> bool:
    """Whether an interrupted `--overwrite` left `partial`; anything there but a regular file
    is refused, and never opened."""
    try:
        return holds_file(partial)
    except NotRegularError as exc:
        raise StoreError(
            f"{exc}, where a run keeps the new file of --overwrite; remove it (or write the "
            "result elsewhere with -o) and rerun"
        ) from None


def open_store(
    output: Path,
    *,
    config_hash: str,
    layout: Layout,
    resume: bool,
    overwrite: bool,
    attrs: dict,
    code: str | None = None,
    room: Room | None = None,
) -> tuple[ResultStore, Replacement | None]:
    """Open or create the file a run writes, refusing what would lose or mix results.

    With `resume`, an interrupted `--overwrite` (`NAME.partial`) is continued if there is
    one, else `output` itself, else a new file is created. Without it, an existing `output`
    is refused unless `overwrite`; then the new results go to `NAME.partial`, and `output`
    is locked until they replace it. The caller has checked that `output` can be created
    (`check_writable`, through `cylsweep.run.runner.guard_size`).

    **Arguments:**

    - `output`: the result file's path.
    - `config_hash`: the plan's hash; a file is resumed only by the plan that made it.
    - `layout`: the layout of a file to create (`cylsweep.store.layout.Layout.of`).
    - `resume`: continue an existing file (or its partial replacement).
    - `overwrite`: replace an existing file once the new run is complete; a stale partial
      file is removed and started again.
    - `attrs`: provenance attributes of a file to create.
    - `code`: the running code's `provenance.code_id()`: a file to resume must have been
      written by it; None lets any code continue it.
    - `room`: the disk room to keep beside the file (`cylsweep.store.disk.Room.for_file`).

    **Returns:** `(store, replacement)`: the open `ResultStore` and, when the run writes a
    partial file to replace `output`, the `Replacement` to `commit` once every point is done
    (or `release` otherwise); else None.

    **Raises:** `StoreError` if `output` exists (or a partial file of it does) and neither
    `resume` nor `overwrite` is set, if a file to resume was written by another config or
    is damaged, if a file is in use by another process, or if something other than a
    regular file stands at `NAME.partial`; `DiskFullError` if there is no
    room for the disk reserve.
    """
    partial = partial_path(output)
    interrupted = _holds_partial(partial)
    if resume:
        if interrupted:
            store = ResultStore.open_for_resume(partial, config_hash, layout, code, room)
            try:
                lock = FileLock(output) if output.exists() else None
            except StoreError:
                store.close()
                raise
            return store, Replacement(output, lock)
        if output.exists():
            return ResultStore.open_for_resume(output, config_hash, layout, code, room), None
        return ResultStore.create(output, layout, attrs, room), None
    if not overwrite:
        if output.exists():
            raise StoreError(
                f"{output} exists; use --resume to continue it, --overwrite to replace it when "
                "the new run completes, or -o for another file"
            )
        if interrupted:
            raise StoreError(
                f"{partial} holds an interrupted --overwrite of {output.name}; use --resume "
                "to continue it or --overwrite to start it again"
            )
        return ResultStore.create(output, layout, attrs, room), None
    if not output.exists():
        if interrupted:
            _remove_stale_partial(partial)
        return ResultStore.create(output, layout, attrs, room), None
    lock = FileLock(output)
    try:
        if interrupted:
            _remove_stale_partial(partial)
        return ResultStore.create(partial, layout, attrs, room), Replacement(output, lock)
    except BaseException:
        lock.release()
        raise
