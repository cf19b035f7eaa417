"""The HDF5 result file of a sweep: layout, provenance, crash-safe writes and resume.

The file follows netCDF-4 conventions through HDF5 dimension scales, so that
`xarray.open_dataset(path, engine="h5netcdf")` shows named dimensions and coordinates:

    model (2), input, D, A, P, channel (5), sample, tile

Every dataset is preallocated at creation and filled tile by tile. A tile's data is written and
flushed before its points are set in `done`, and `done` is flushed after that; a killed run
therefore leaves a file whose `done` points are complete, and `--resume` recomputes the rest.
Nothing is ever unpickled: metadata are plain attributes, JSON or YAML text.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cylsweep.errors import DiskFullError, StoreError
from cylsweep.job.grid import Grid, Tile
from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.runtime.hang_guard import deadline
from cylsweep.solve.fit import FitReason
from cylsweep.solve.status import Status, flag_attributes
from cylsweep.store.disk import MARGIN, Reserve, free_bytes, is_no_space, reserve_path

FORMAT_VERSION = "1"
STATUS_UNSET = 255
STRING = h5py.string_dtype(encoding="utf-8")

AXIS_LONG_NAMES = {
    "D": "D* = D sqrt(L/(M b A_cap))",
    "A": "A* = A_rod/A_cap",
    "P": "P* = P/b",
}
CHANNEL_UNITS = {"s": "L", "v": "L/T_s", "p_cap": "b", "p_rod": "b", "f": "b A_cap"}
CHANNEL_NAMES = {
    "s": "piston displacement",
    "v": "piston velocity",
    "p_cap": "cap-side pressure",
    "p_rod": "rod-side pressure",
    "f": "driving force",
}


#: Files whose HDF5 handle could not be closed after a failed write. The library would try
#: again at the interpreter's exit and may crash there; `cli.main` exits without that.
ABANDONED: list[Path] = []


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:300]


#: Job keys that say where and how a sweep runs, not what it computes.
SCHEDULING_KEYS = ("output", "batch_size", "window_size", "executor")


def config_hash(resolved: dict[str, Any]) -> str:
    """SHA-256 of the resolved job, without the keys of `SCHEDULING_KEYS`.

    Where a result lives, and how the work is cut into batches, windows or tasks, is not what
    is computed (they change the rounding at marginal points, not the computation), so a file
    resumes under other such settings.
    """
    identity = {k: v for k, v in resolved.items() if k not in SCHEDULING_KEYS}
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class Layout:
    """Everything needed to create the file."""

    grid: Grid
    tiles: Sequence[Tile]
    block: tuple[int, int, int]
    samples: int
    times: np.ndarray  # (input, sample), T_s units
    input_specs: list[dict[str, Any]]
    axis_spacing: dict[str, str]
    trajectories: bool
    dtype: str
    compression: str | None


class ResultStore:
    """An open result file. Use `create` or `open_for_resume`; close with `close`."""

    def __init__(self, file: h5py.File, path: Path):
        self.file = file
        self.path = path
        self.reserve = Reserve(path)
        #: Set when a write failed and the file could not be closed whole afterwards.
        self.abandoned = False
        self._done_points = int(np.count_nonzero(file["done"][...]))
        self._points = int(np.prod(file["done"].shape))
        # Held open for the file's life: a dataset object that h5py drops flushes its chunk
        # cache as it goes, and a failure there is printed and ignored instead of raised.
        self._datasets = {name: file[name] for name in file if isinstance(file[name], h5py.Dataset)}

    def hold_reserve(self) -> None:
        """Hold the disk reserve (see `cylsweep.store.disk`), or refuse to start in one line."""
        try:
            self.reserve.hold()
        except OSError as exc:
            self.close()
            raise DiskFullError(
                f"{self.path}: no room on the disk for the {self.reserve.size >> 20} MB reserve "
                f"a safe run keeps beside the file ({exc.strerror}); free space and rerun"
                + (" with --resume" if self._done_points else "")
            ) from None

    # --- creation -----------------------------------------------------------------------

    @classmethod
    def create(cls, path: Path, layout: Layout, attrs: dict[str, Any]) -> ResultStore:
        """Create a new file (the caller has checked that it may)."""
        f = h5py.File(path, "w", libver=("earliest", "v110"))
        try:
            cls._build(f, layout, attrs)
            f.flush()
        except BaseException:
            f.close()
            path.unlink(missing_ok=True)
            raise
        store = cls(f, path)
        try:
            store.hold_reserve()
        except DiskFullError:
            path.unlink(missing_ok=True)
            raise
        return store

    @staticmethod
    def _build(f: h5py.File, layout: Layout, attrs: dict[str, Any]) -> None:
        grid = layout.grid
        n_in = grid.n_inputs
        b_d, b_a, b_p = layout.block
        comp = {} if layout.compression is None else {"compression": layout.compression}
        if layout.compression == "gzip":
            comp["compression_opts"] = 4

        def coord(name, values, dtype, **meta):
            ds = f.create_dataset(name, data=np.asarray(values, dtype=dtype))
            ds.make_scale(name)
            for k, v in meta.items():
                ds.attrs[k] = v
            return ds

        scales = {
            "model": coord("model", list(MODELS), STRING, long_name="model"),
            "input": coord("input", np.arange(n_in), np.int32, long_name="test input index"),
            **{
                name: coord(
                    name,
                    getattr(grid, name),
                    np.float64,
                    long_name=AXIS_LONG_NAMES[name],
                    units="1",
                    spacing=layout.axis_spacing[name],
                )
                for name in ("D", "A", "P")
            },
            "channel": coord("channel", list(CHANNELS), STRING, long_name="output channel"),
            "sample": coord(
                "sample", np.arange(layout.samples), np.int32, long_name="output sample index"
            ),
            "tile": coord("tile", np.arange(len(layout.tiles)), np.int32, long_name="tile index"),
        }

        def var(name, dims, dtype, fill, chunks=None, long_name="", units=None, **extra):
            shape = tuple(len(scales[d]) for d in dims)
            kwargs = {"chunks": chunks} if chunks else {}
            if chunks:  # a checksum per chunk: damage is an error on reading, not wrong data
                kwargs |= comp | {"fletcher32": True}
            ds = f.create_dataset(name, shape=shape, dtype=dtype, fillvalue=fill, **kwargs)
            for i, d in enumerate(dims):
                ds.dims[i].attach_scale(scales[d])
            ds.attrs["long_name"] = long_name
            if units is not None:
                ds.attrs["units"] = units
            for k, v in extra.items():
                ds.attrs[k] = v
            return ds

        point = ("input", "D", "A", "P")
        point_chunks = (1, b_d, b_a, b_p)
        model_chunks = (1, *point_chunks)

        var("time", ("input", "sample"), np.float64, np.nan, long_name="time t*", units="T_s")
        f["time"][...] = layout.times
        var("input_spec", ("input",), STRING, "", long_name="test input (JSON)")
        f["input_spec"][...] = [json.dumps(s, sort_keys=True) for s in layout.input_specs]
        var("T_u", ("input",), np.float64, np.nan, long_name="test period T_u*", units="T_s")
        f["T_u"][...] = layout.times[:, -1]
        var("channel_units", ("channel",), STRING, "", long_name="scale of each channel")
        f["channel_units"][...] = [CHANNEL_UNITS[c] for c in CHANNELS]

        var(
            "fit",
            (*point, "channel"),
            np.float64,
            np.nan,
            (*point_chunks, len(CHANNELS)),
            long_name="FIT of the candidate model against the reference model",
            units="percent",
        )
        var(
            "fit_reason",
            (*point, "channel"),
            np.uint8,
            255,
            (*point_chunks, len(CHANNELS)),
            long_name="why the FIT is what it is",
            **flag_attributes(FitReason),
        )
        var(
            "t_fit",
            point,
            np.float64,
            np.nan,
            point_chunks,
            long_name="T_e: end of the FIT window (earliest t_e of the two models)",
            units="T_s",
        )
        var(
            "t_e",
            ("model", *point),
            np.float64,
            np.nan,
            model_chunks,
            long_name="end of numerical existence t_e",
            units="T_s",
        )
        var(
            "status",
            ("model", *point),
            np.uint8,
            STATUS_UNSET,
            model_chunks,
            long_name="how the solve ended",
            **flag_attributes(Status),
        )
        var(
            "num_steps",
            ("model", *point),
            np.int64,
            -1,
            model_chunks,
            long_name="solver steps (accepted and rejected)",
        )
        var(
            "solver_pass",
            point,
            np.uint8,
            255,
            point_chunks,
            long_name="which solver produced the point",
            flag_values=np.array([0, 1], dtype=np.uint8),
            flag_meanings="primary stiff_fallback",
        )
        if layout.trajectories:
            var(
                "trajectories",
                ("model", *point, "sample", "channel"),
                layout.dtype,
                np.nan,
                (*model_chunks, layout.samples, len(CHANNELS)),
                long_name="sampled outputs, NaN after t_e",
                units="see channel_units",
            )
        var(
            "done",
            point,
            np.uint8,
            0,
            point_chunks,
            long_name="point written completely (set after its data)",
        )
        for name, long_name, dtype, fill in [
            (
                "tile_lockstep_efficiency",
                "useful / paid lane-steps of the primary batches of the tile's window",
                np.float64,
                np.nan,
            ),
            (
                "tile_wall_s",
                "solve time of the tile's window, shared out by point count",
                np.float64,
                np.nan,
            ),
            ("tile_max_steps", "largest step count in the tile", np.int64, -1),
            ("tile_fallback_points", "points re-solved by the stiff fallback", np.int64, -1),
        ]:
            var(name, ("tile",), dtype, fill, long_name=long_name)
        for key, value in attrs.items():
            f.attrs[key] = value
        f.attrs["format_version"] = FORMAT_VERSION

    # --- resume -------------------------------------------------------------------------

    @classmethod
    def open_for_resume(cls, path: Path, expected_hash: str) -> ResultStore:
        """Open a file to continue it: checked read-only first, so a refusal changes no byte."""
        with deadline(path), _open(path, "r") as f:
            found = f.attrs.get("config_hash")
            if found != expected_hash:
                raise StoreError(
                    f"{path} was written by a different config (hash {str(found)[:12]}, this "
                    f"config {expected_hash[:12]}); use --overwrite to replace it or -o for "
                    "another file"
                )
            _check_whole(f, path)
        store = cls(_open(path, "r+"), path)
        store.hold_reserve()
        return store

    def done_mask(self) -> np.ndarray:
        return self._datasets["done"][...].astype(bool)

    # --- writing ------------------------------------------------------------------------

    def write_tile(self, tile: Tile, data: dict[str, np.ndarray], stats: dict[str, Any]) -> None:
        """Write one tile's arrays, flush, then mark its points done and flush again.

        `data` holds arrays shaped like the tile region: per-point arrays (bD, bA, bP, ...),
        per-model arrays (2, bD, bA, bP, ...), in model order `MODELS`. Refuses, before writing,
        when the disk has less room than the tile's uncompressed bytes (`cylsweep.store.disk`).
        """
        self._check_room(sum(np.asarray(v).nbytes for v in data.values()))
        f = self._datasets
        region = tile.region
        try:
            for name in ("fit", "fit_reason", "t_fit", "solver_pass"):
                f[name][region] = data[name]
            for name in ("t_e", "status", "num_steps"):
                f[name][(slice(None), *region)] = data[name]
            if "trajectories" in f and "trajectories" in data:
                f["trajectories"][(slice(None), *region)] = data["trajectories"]
            for key, value in stats.items():
                f[f"tile_{key}"][tile.index] = value
            self.file.flush()
            f["done"][region] = 1
            self.file.flush()
        except (OSError, RuntimeError) as exc:
            self._write_failed(exc)
        self._done_points += tile.size

    def _check_room(self, need: int) -> None:
        free = free_bytes(self.path)
        if free < need + MARGIN:
            self.close()
            raise DiskFullError(
                self._stopped(
                    f"the disk is full ({free >> 20} MB free, the next tile needs up to "
                    f"{(need + MARGIN) >> 20} MB)"
                )
            )

    def _stopped(self, what: str) -> str:
        return (
            f"{self.path}: {what}; stopped before writing: the {self._done_points} of "
            f"{self._points} points done are safe; free space and rerun with --resume"
        )

    def _write_failed(self, exc: BaseException) -> None:
        """Give the library the reserve's room to close the file whole, then stop in one line."""
        reason = "no space left on the disk" if is_no_space(exc) else _one_line(exc)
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
            f"{path} cannot be read as an HDF5 file ({_one_line(exc)}); it is damaged or not "
            "a result: rerun with --overwrite to replace it"
        ) from None


def held_elsewhere(path: Path) -> str:
    return (
        f"{path} is open in another process (a run writing it, or a reader); wait for it to "
        "finish or stop it, then retry"
    )


#: The datasets a resume reads or writes, besides `done`.
_RESUMED = ("fit", "fit_reason", "t_fit", "t_e", "status", "num_steps", "solver_pass", "done")


def _check_whole(f: h5py.File, path: Path) -> None:
    """Refuse, in one line, a file whose datasets cannot all be read back.

    The per-point datasets are read back whole (a few dozen bytes a point; each chunk carries a
    Fletcher-32 checksum, so zeroed or overwritten bytes fail the read). The trajectories'
    chunk index is walked and each chunk must lie inside the file, without decompressing the
    data: reading it all back costs about 30 s per GB here; a damaged trajectory chunk fails
    its checksum when it is read, rather than giving wrong numbers.
    """
    try:
        if f.attrs.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"format_version {f.attrs.get('format_version')!r}")
        for name in _RESUMED:
            f[name][...]
        if "trajectories" in f:
            size = path.stat().st_size
            outside = []

            def check(chunk: Any) -> None:
                if chunk.byte_offset + chunk.size > size:
                    outside.append(chunk.chunk_offset)

            f["trajectories"].id.chunk_iter(check)
            if outside:
                raise ValueError(f"{len(outside)} trajectory chunks lie outside the file")
    except Exception as exc:
        raise StoreError(
            f"{path} is damaged ({_one_line(exc)}); it cannot be resumed: rerun with "
            "--overwrite (a damaged HDF5 file cannot be repaired)"
        ) from None


def check_writable(path: Path) -> None:
    """Refuse early, before any work, if `path` cannot be created."""
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise StoreError(f"{path}: directory {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK):
        raise StoreError(f"{path}: directory {parent} is not writable")
    if not parent.is_dir():
        raise StoreError(f"{path}: {parent} is not a directory; give a path inside a directory")
    if path.exists() and path.is_dir():
        raise StoreError(f"{path} is a directory; give a file name")
    longest = max(len(os.fsencode(n)) for n in (path.name, reserve_path(path).name))
    limit = os.pathconf(parent, "PC_NAME_MAX")
    if longest > limit:
        raise StoreError(
            f"{path}: the file name is {len(os.fsencode(path.name))} bytes and this filesystem "
            f"takes names up to {limit - (longest - len(os.fsencode(path.name)))}; "
            "give a shorter name"
        )
