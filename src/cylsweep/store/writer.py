"""Writing the HDF5 result file of a sweep: creation, crash-safe writes and resume.

What the file holds is `cylsweep.store.layout`. Every dataset is preallocated at creation and
filled tile by tile. A tile's data is written and flushed before its points are set in `done`,
and `done` is flushed after that; a killed run therefore leaves a file whose `done` points are
complete, and `--resume` recomputes the rest. Nothing is ever unpickled: metadata are plain
attributes, JSON or YAML text.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cylsweep.codes import PARAMETER_LONG_NAMES, PARAMETERS
from cylsweep.errors import DiskFullError, StoreError
from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.plan.grid import Tile
from cylsweep.plan.records import TileData, TileStats
from cylsweep.plumbing.hang_guard import deadline
from cylsweep.store import attributes
from cylsweep.store.disk import NotRegularError, Reserve, Room, free_bytes, human, is_no_space
from cylsweep.store.layout import (
    AXIS_LONG_NAMES,
    CHANNEL_UNITS,
    COORDINATES,
    DONE,
    FORMAT_VERSION,
    INPUT_SPEC,
    T_U,
    TILE_STATS_VARIABLES,
    TILE_VARIABLES,
    TIME,
    UNITS,
    Layout,
    Variable,
    stats_field,
)
from cylsweep.store.resume_check import check_resumable, one_line, read_history

#: Files whose HDF5 handle could not be closed after a failed write. The library would try
#: again at the interpreter's exit and may crash there; `cli.main` exits without that.
ABANDONED: list[Path] = []


class ResultStore:
    """An open result file. Use `create` or `open_for_resume`; close with `close`."""

    def __init__(self, file: h5py.File, path: Path, room: Room | None = None):
        self.file = file
        self.path = path
        self.room = room or Room()
        self.reserve = Reserve(path, self.room.reserve)
        #: Set when a write failed and the file could not be closed whole afterwards.
        self.abandoned = False
        self._done_points = int(np.count_nonzero(file[DONE.name][...]))
        self._points = int(np.prod(file[DONE.name].shape))
        # Held open for the file's life: a dataset object that h5py drops flushes its chunk
        # cache as it goes, and a failure there is printed and ignored instead of raised.
        self._datasets = {name: file[name] for name in file if isinstance(file[name], h5py.Dataset)}

    def hold_reserve(self) -> None:
        """Hold the disk reserve (see `cylsweep.store.disk`), or refuse to start in one line."""
        try:
            self.reserve.hold()
        except NotRegularError as exc:
            self.close()
            raise StoreError(
                f"{exc}, where a run keeps its disk reserve; remove it (or write the result "
                "elsewhere with -o) and rerun"
            ) from None
        except OSError as exc:
            self.close()
            raise DiskFullError(
                f"{self.path}: no room on the disk for the {human(self.reserve.size)} reserve "
                f"a safe run keeps beside the file ({exc.strerror}); free space and rerun"
                + (" with --resume" if self._done_points else "")
            ) from None

    # --- creation -----------------------------------------------------------------------

    @classmethod
    def create(
        cls, path: Path, layout: Layout, attrs: dict[str, Any], room: Room | None = None
    ) -> ResultStore:
        """Create a new result file, every dataset preallocated and no point done.

        The caller has checked that the file may be created and removed whatever stood at
        `path` (`cylsweep.store.choose.check_writable` and `open_store`). The file is created
        exclusively, so nothing that appears at `path` meanwhile (a symlink, a FIFO) is
        followed or overwritten.

        **Arguments:**

        - `path`: the file to create.
        - `layout`: its grid, tiles, sample times, dtype and compression
          (`cylsweep.store.layout.Layout.of`).
        - `attrs`: file attributes to set (provenance); `format_version` is added.
        - `room`: the disk room to keep (`cylsweep.store.disk.Room.for_file`); by default the
          room of a large file.

        **Returns:** the open `ResultStore`, holding the disk reserve beside the file.

        **Raises:** `StoreError` if something stands at `path`; `DiskFullError` if there is no
        room for the reserve; the new file is then removed, as it is when building it fails.
        """
        try:
            f = h5py.File(path, "x", libver=("earliest", "v110"))
        except FileExistsError:
            raise StoreError(
                f"{path}: something stands at this name (a link, or a file made since the run "
                "started); remove it and rerun"
            ) from None
        try:
            cls._build(f, layout, attrs)
            f.flush()
        except BaseException:
            f.close()
            path.unlink(missing_ok=True)
            raise
        store = cls(f, path, room)
        try:
            store.hold_reserve()
        except StoreError:  # no room, or no reserve can be made: leave no file either
            path.unlink(missing_ok=True)
            raise
        return store

    @staticmethod
    def _build(f: h5py.File, layout: Layout, attrs: dict[str, Any]) -> None:
        grid = layout.grid
        b_d, b_a, b_p = layout.block
        comp = {} if layout.compression is None else {"compression": layout.compression}
        if layout.compression == "gzip":
            # Byte shuffling, then the fastest deflate: smaller and about twice as fast to
            # write as deflate level 4 alone on a sweep's trajectories (docs/performance.md).
            comp.update(compression_opts=1, shuffle=True)

        def coord(name, values, **meta):
            ds = f.create_dataset(name, data=np.asarray(values, dtype=COORDINATES[name]))
            ds.make_scale(name)
            for k, v in meta.items():
                ds.attrs[k] = v
            return ds

        scales = {
            "model": coord("model", list(MODELS), long_name="model"),
            "input": coord("input", np.arange(grid.n_inputs), long_name="test input index"),
            **{
                name: coord(
                    name,
                    getattr(grid, name),
                    long_name=AXIS_LONG_NAMES[name],
                    units="1",
                    spacing=layout.axis_spacing[name],
                )
                for name in ("D", "A", "P")
            },
            "channel": coord("channel", list(CHANNELS), long_name="output channel"),
            "sample": coord("sample", np.arange(layout.samples), long_name="output sample index"),
            "tile": coord("tile", np.arange(len(layout.tiles)), long_name="tile index"),
        }
        if layout.sensitivities:
            scales["parameter"] = coord(
                "parameter",
                list(PARAMETERS),
                long_name="coordinate a derivative is taken along",
                labels=", ".join(PARAMETER_LONG_NAMES),
            )
        # A chunk is one tile's block: one model, one input, the block, every channel/sample.
        chunk_of = {
            "model": 1,
            "input": 1,
            "D": b_d,
            "A": b_a,
            "P": b_p,
            "channel": len(CHANNELS),
            "sample": layout.samples,
            "parameter": len(PARAMETERS),
        }
        datasets = layout.datasets()
        for v in layout.variables():
            shape, dtype = datasets[v.name]
            kwargs: dict[str, Any] = {}
            if v.chunked:  # a checksum per chunk: damage is an error on reading, not wrong data
                kwargs = {"chunks": tuple(chunk_of[d] for d in v.dims), **comp, "fletcher32": True}
            ds = f.create_dataset(v.name, shape=shape, dtype=dtype, fillvalue=v.fill, **kwargs)
            for i, d in enumerate(v.dims):
                ds.dims[i].attach_scale(scales[d])
            for k, value in v.cf_attributes(dtype).items():
                ds.attrs[k] = value
        f[TIME.name][...] = layout.times
        f[INPUT_SPEC.name][...] = [json.dumps(s, sort_keys=True) for s in layout.input_specs]
        f[T_U.name][...] = layout.times[:, -1]
        f[UNITS.name][...] = [CHANNEL_UNITS[c] for c in CHANNELS]
        for key, value in attributes.checked({**attrs, "format_version": FORMAT_VERSION}).items():
            f.attrs[key] = value

    # --- resume -------------------------------------------------------------------------

    @classmethod
    def open_for_resume(
        cls,
        path: Path,
        expected_hash: str,
        layout: Layout,
        code: str | None = None,
        room: Room | None = None,
    ) -> ResultStore:
        """Open an existing result file to continue it.

        The file is checked read-only first, so a refusal changes no byte
        (`check_resumable`): it must have been written by the same job (its `config_hash`)
        and code, have this `format_version`, the layout's datasets, shapes and dtypes, a
        readable `run_history`, and read back whole (`cylsweep.store.resume_check`).

        **Arguments:**

        - `path`: the file to resume.
        - `expected_hash`: the resuming plan's `Plan.hash` (`cylsweep.plan.resolve.config_hash`).
        - `layout`: the resuming plan's layout (`cylsweep.store.layout.Layout.of`); the file
          must have its datasets.
        - `code`: the resuming code's `provenance.code_id()`; the file's own (`code_id`)
          must be the same. None: any code may continue the file (`--allow-other-version`).
        - `room`: the disk room to keep, as for `create`.

        **Returns:** the `ResultStore`, open for writing and holding the disk reserve.

        **Raises:** `StoreError` if the file was written by another config or (with `code`)
        by other code, is damaged or not an HDF5 result, or is open in another process;
        `DiskFullError` if there is no room for the reserve.
        """
        with deadline(path), _open(path, "r") as f:
            check_resumable(f, path, expected_hash, layout, code)
        store = cls(_open(path, "r+"), path, room)
        store.hold_reserve()
        return store

    def done_mask(self) -> np.ndarray:
        return self._datasets[DONE.name][...].astype(bool)

    def run_history(self) -> list[dict[str, Any]]:
        """The runs that finished on this file (`run_history`), oldest first."""
        return read_history(self.file.attrs)

    # --- writing ------------------------------------------------------------------------

    def write_tile(self, tile: Tile, data: TileData, stats: TileStats) -> None:
        """Write one tile's arrays, flush, then mark its points done and flush again.

        This order is what makes a killed run safe: a point is marked `done` only once its
        data are on disk, so `--resume` recomputes exactly the points not done.

        **Arguments:**

        - `tile`: the tile of the file's grid that the data belong to.
        - `data`: its arrays, shaped like the tile's block, per model in `MODELS` order; each
          field fills the variable of its name (`cylsweep.store.layout`). Trajectories are
          skipped if the file stores none.
        - `stats`: how the tile was solved; fills the `tile_<field>` variables.

        **Returns:** nothing.

        **Raises:** `DiskFullError` (the store is then closed) if the disk has less room than
        the tile's uncompressed bytes plus a margin (`cylsweep.store.disk`), checked before
        writing, or if a write fails; the points done before it stay safe.
        """
        arrays = {
            v.name: np.asarray(getattr(data, v.name))
            for v in TILE_VARIABLES
            if getattr(data, v.name) is not None and v.name in self._datasets
        }
        self._check_room(sum(a.nbytes for a in arrays.values()))
        f = self._datasets
        try:
            for v in TILE_VARIABLES:
                if v.name in arrays:
                    f[v.name][v.region(tile)] = arrays[v.name]
            for v in TILE_STATS_VARIABLES:
                f[v.name][tile.index] = getattr(stats, stats_field(v))
            self.file.flush()
            f[DONE.name][tile.region] = 1
            self.file.flush()
        except (OSError, RuntimeError) as exc:
            self._write_failed(exc)
        self._done_points += tile.size

    def write_points(self, input_index: int, index: np.ndarray, arrays: dict[str, Any]) -> None:
        """Write the values of scattered points of one input, then mark them done (an
        adaptive search's, `cylsweep.run.boundary`): block by block of the file's tiles
        (its chunks), each touched block read, updated at its points and written back.

        **Arguments:**

        - `input_index`: the input the points belong to.
        - `index`: (k, 3) grid indices along D, A, P.
        - `arrays`: per-point variables by name, (k, ...) or, per model, (model, k, ...);
          a name the file lacks is skipped.

        **Raises:** `DiskFullError` as `write_tile`.
        """
        index = np.asarray(index, dtype=int).reshape(-1, 3)
        if len(index) == 0:
            return
        f = self._datasets
        block = np.array(json.loads(self.file.attrs["tile_block"]))
        shape = np.array(f[DONE.name].shape[1:])
        variables = [v for v in (*TILE_VARIABLES, DONE) if v.name in f]
        values = {v.name: np.asarray(arrays[v.name]) for v in variables if v.name in arrays}
        values[DONE.name] = np.ones(len(index), dtype=np.uint8)
        self._check_room(sum(a.nbytes for a in values.values()))
        # each touched block once: (the points' rows, its region of one input, their place in it)
        keys, inverse = np.unique(index // block, axis=0, return_inverse=True)
        blocks = []
        for t, key in enumerate(keys):
            rows = np.flatnonzero(inverse.ravel() == t)
            lo = key * block
            hi = np.minimum(lo + block, shape)
            region = (input_index, *(slice(a, b) for a, b in zip(lo, hi, strict=True)))
            blocks.append((rows, region, tuple((index[rows] - lo).T)))

        def update(v: Variable) -> None:
            for rows, region, local in blocks:
                where = (slice(None), *region) if v.per_model else region
                chunk = f[v.name][where]
                if v.per_model:
                    chunk[(slice(None), *local)] = values[v.name][:, rows]
                else:
                    chunk[local] = values[v.name][rows]
                f[v.name][where] = chunk

        try:
            for v in variables:
                if v.name in values and v is not DONE:
                    update(v)
            self.file.flush()
            update(DONE)  # done only once the data are on disk
            self.file.flush()
        except (OSError, RuntimeError) as exc:
            self._write_failed(exc)
        self._done_points += len(index)

    def _check_room(self, need: int) -> None:
        free = free_bytes(self.path)
        need += self.room.margin
        if free < need:
            self.close()
            raise DiskFullError(
                self._stopped(
                    f"the disk is full ({human(free)} free, the next tile needs up to "
                    f"{human(need)})"
                )
            )

    def _stopped(self, what: str) -> str:
        return (
            f"{self.path}: {what}; stopped before writing: the {self._done_points} of "
            f"{self._points} points done are safe; free space and rerun with --resume"
        )

    def _write_failed(self, exc: BaseException) -> None:
        """Give the library the reserve's room to close the file whole, then stop in one line."""
        reason = "no space left on the disk" if is_no_space(exc) else one_line(exc)
        self.reserve.release()
        try:
            self._datasets.clear()
            self.file.close()
        except Exception:
            self.abandoned = True
            ABANDONED.append(self.path)
            raise DiskFullError(
                f"{self.path}: a write failed ({reason}) and the file could not be closed "
                f"whole; points marked done before it were flushed: free space and rerun with "
                "--resume, which refuses the file if it is damaged"
            ) from None
        raise DiskFullError(
            f"{self.path}: a write failed ({reason}); the {self._done_points} of "
            f"{self._points} points done are safe; free space and rerun with --resume"
        ) from None

    def set_attrs(self, attrs: dict[str, Any]) -> None:
        """Write file attributes, each of the attribute table (`cylsweep.store.attributes`)."""
        attrs = attributes.checked(attrs)
        self._check_room(sum(len(str(v)) for v in attrs.values()))
        try:
            for key, value in attrs.items():
                self.file.attrs[key] = value
            self.file.flush()
        except (OSError, RuntimeError) as exc:
            self._write_failed(exc)

    def close(self) -> None:
        """Close the file (again is a no-op) and give back the reserve."""
        if not self.abandoned and self.file.id.valid:
            self.file.close()
        self.reserve.release()


#: What an HDF5 error says when another process holds the file's lock.
_LOCKED = ("unable to lock file", "errno = 11,", "Resource temporarily unavailable")


def _open(path: Path, mode: str) -> h5py.File:
    """`h5py.File`, with a lock held elsewhere and a damaged file as one-line `StoreError`s."""
    try:
        return h5py.File(path, mode)
    except BlockingIOError:
        raise StoreError(held_elsewhere(path)) from None
    except OSError as exc:
        if any(text in str(exc) for text in _LOCKED):
            raise StoreError(held_elsewhere(path)) from None
        raise StoreError(
            f"{path} cannot be read as an HDF5 file ({one_line(exc)}); it is damaged or not "
            "a result: rerun with --overwrite to replace it"
        ) from None


def held_elsewhere(path: Path) -> str:
    return (
        f"{path} is open in another process (a run writing it, or a reader); wait for it to "
        "finish or stop it, then retry"
    )
