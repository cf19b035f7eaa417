"""The one reader of a sweep's result file: checked, its per-point arrays in memory, its job.

Every command, the Python API and the benchmark read a result file here (the xarray view,
`cylsweep.store.dataset`, runs the same first checks). `load` refuses, with a one-line
`AnalysisError`, a path that does not exist, a file that is not HDF5, an HDF5 file that
`cylsweep run` did not write, a damaged file (one that h5py cannot read, or whose arrays do
not fit together), and a file with no FIT computed yet (unless a partial one is asked for).
The file's attributes are read through their table (`cylsweep.store.attributes`), the stored
config through the same strict loader as a job file (`cylsweep.config.job.job_from_mapping`).
Trajectories and the other large or rarely used variables are not loaded: `ResultFile.read`
reads one, or a part of one, checked against the variable table (`cylsweep.store.layout`).

Importing this module imports neither JAX nor h5py, and `check_file`, the first of `load`'s
checks, imports no JAX: a missing file is refused at once (docs/performance.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cylsweep.errors import AnalysisError, ConfigError
from cylsweep.names import CHANNEL_CHOICES, CHANNELS, MODELS
from cylsweep.plumbing.hang_guard import deadline

if TYPE_CHECKING:
    import h5py

    from cylsweep.config.job import JobConfig
    from cylsweep.store.layout import Variable

AXES = ("D", "A", "P")


def _required() -> tuple[str, ...]:
    """`REQUIRED`: the datasets an analysis reads; a file without one of them is refused."""
    from cylsweep.store import layout as lay

    read = (
        lay.FIT,
        lay.FIT_REASON,
        lay.STATUS,
        lay.T_E,
        lay.T_FIT,
        lay.DONE,
        lay.SOLVER_PASS,
        lay.T_U,
        lay.INPUT_SPEC,
    )
    return (*(v.name for v in read), *AXES)


def __getattr__(name: str) -> Any:
    # REQUIRED is named in the result file's layout, whose module imports JAX: on first use.
    if name == "REQUIRED":
        return _required()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class ResultFile:
    """The per-point arrays of a result file, laid out (input, D, A, P[, channel])."""

    path: Path
    job: JobConfig
    attrs: dict[str, Any]
    D: np.ndarray
    A: np.ndarray
    P: np.ndarray
    spacing: dict[str, str]  # per axis: linspace | logspace | values
    input_specs: list[dict[str, Any]]
    T_u: np.ndarray  # (input,)
    fit: np.ndarray  # (input, D, A, P, channel)
    fit_reason: np.ndarray
    status: np.ndarray  # (model, input, D, A, P), models in MODELS order
    t_e: np.ndarray
    t_fit: np.ndarray  # (input, D, A, P)
    done: np.ndarray  # (input, D, A, P) bool
    solver_pass: np.ndarray
    tiles: int  # the length of the tile dimension

    @property
    def n_inputs(self) -> int:
        return len(self.input_specs)

    @property
    def config_hash(self) -> str:
        return str(self.attrs.get("config_hash", ""))

    def values(self, channel: str) -> np.ndarray:
        """FIT of `channel` (or the minimum over channels), NaN where not done or undefined."""
        if channel not in CHANNEL_CHOICES:
            raise AnalysisError(
                f"unknown channel {channel!r}; choose one of {', '.join(CHANNEL_CHOICES)}"
            )
        if channel == "min":
            from cylsweep.solve.fit import min_over_channels

            v = min_over_channels(self.fit)
        else:
            v = self.fit[..., CHANNELS.index(channel)]
        return np.where(self.done, v, np.nan)

    def exists_whole_period(self) -> np.ndarray:
        """(input, D, A, P): both models completed the whole test period."""
        from cylsweep.codes import Status

        return np.all(self.status == int(Status.COMPLETED), axis=0)

    def is_log(self, axis: str) -> bool:
        """Whether an axis is logarithmic (its spacing, or its values, say so)."""
        if self.spacing.get(axis) == "logspace":
            return True
        if self.spacing.get(axis) == "linspace":
            return False
        v = getattr(self, axis)
        if len(v) < 3 or np.any(v <= 0):
            return False
        return bool(np.allclose(np.diff(np.log(v)), np.log(v[1] / v[0]), rtol=1e-6))

    def read(self, variable: Variable, index: Any = ()) -> np.ndarray:
        """A variable not loaded by `load` (trajectories, num_steps, time, the tile stats), or
        the part `index` of it, read from the file now.

        **Raises:** `AnalysisError` if the file no longer holds it with the shape the grid
        gives it, or it cannot be read.
        """
        import h5py

        expected = self._shape_of(variable)
        with deadline(self.path), h5py.File(self.path, "r") as f:
            if variable.name not in f:
                raise AnalysisError(f"{self.path}: holds no {variable.name}")
            ds = f[variable.name]
            if ds.shape != expected:
                raise AnalysisError(
                    damaged(self.path, f"{variable.name} has shape {ds.shape}, expected {expected}")
                )
            try:
                return np.asarray(ds[index])
            except (OSError, RuntimeError, ValueError) as exc:
                raise AnalysisError(damaged(self.path, " ".join(str(exc).split()))) from None

    def has(self, variable: Variable) -> bool:
        """Whether the file holds `variable` (trajectories are optional)."""
        import h5py

        with h5py.File(self.path, "r") as f:
            return variable.name in f

    def _shape_of(self, variable: Variable) -> tuple[int, ...]:
        sizes = {
            "model": len(MODELS),
            "input": self.n_inputs,
            "D": len(self.D),
            "A": len(self.A),
            "P": len(self.P),
            "channel": len(CHANNELS),
            "sample": self.job.samples,
            "tile": self.tiles,
            "parameter": 3,  # cylsweep.solve.tangent.PARAMETERS
        }
        return tuple(sizes[d] for d in variable.dims)

    def attribute(self, name: str) -> Any:
        """The attribute `name` of the table (`cylsweep.store.attributes`), parsed by its kind
        (JSON decoded, numbers as float), or None if the file has none."""
        from cylsweep.store import attributes

        value = self.attrs.get(name)
        return None if value is None else attributes.parse(name, value)

    def input_label(self, i: int) -> str:
        """A short label of input i, such as 'sine f* = 0.002'."""
        from cylsweep.store.dataset import input_label

        return input_label(self.input_specs[i], i)


def _require(f: h5py.File, path: Path, names: tuple[str, ...]) -> None:
    missing = [n for n in names if n not in f]
    if missing:
        raise AnalysisError(
            f"{path}: not a complete cylsweep result file (no {', '.join(missing)}); "
            "write it with `cylsweep run`"
        )


def load(path: str | Path, *, partial: bool = False) -> ResultFile:
    """Read the per-point arrays of a result file of `cylsweep run`, checked.

    Trajectories are not read. The stored job config is parsed back, and the arrays are
    checked to fit together, so a damaged file is refused here rather than giving wrong
    maps. A partial file (an interrupted run) is accepted if one point is done.

    **Arguments:**

    - `path`: the HDF5 file that `cylsweep run` wrote.
    - `partial`: accept a file with no point done yet (the summary of a run just started).

    **Returns:** a `ResultFile`, arrays laid out (input, D, A, P[, channel]), per-model
    arrays with the model axis first in `MODELS` order.

    **Raises:** `AnalysisError` if the file is missing, a directory, not HDF5, not written
    by `cylsweep run`, damaged (its stored config unreadable, missing datasets, shapes or
    values that no sweep writes), or has no finished point yet.
    """
    path = check_file(path)
    with deadline(path):
        return _load(path, partial)


def check_file(path: str | Path) -> Path:
    """The first checks of `load`, which read no more than the file's signature and import no
    JAX: a command checks its result file with them before it imports what it computes with.

    **Returns:** `path` as a `Path`.

    **Raises:** `AnalysisError` if the file is missing, a directory, or not HDF5.
    """
    path = Path(path)
    if not path.exists():
        raise AnalysisError(f"{path}: no such file; give the HDF5 file that `cylsweep run` wrote")
    if path.is_dir():
        raise AnalysisError(f"{path} is a directory; give the HDF5 result file")
    import h5py

    if not h5py.is_hdf5(path):
        raise AnalysisError(f"{path}: not an HDF5 file; give the result file of `cylsweep run`")
    return path


def _load(path: Path, partial: bool) -> ResultFile:
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise AnalysisError(f"{path}: cannot be opened ({exc})") from None
    try:
        with f:
            rf = _read(f, path, partial)
    except AnalysisError:
        raise
    except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
        # h5py reports a damaged file by the structure it could not read, as any of these
        detail = exc.args[0] if exc.args else type(exc).__name__
        raise AnalysisError(damaged(path, " ".join(str(detail).split()))) from None
    _check_consistent(rf)
    return rf


def damaged(path: Path, detail: str) -> str:
    return f"{path} is damaged or not a cylsweep result: {detail}; rerun the sweep"


def check_header(path: str | Path) -> tuple[dict[str, Any], JobConfig]:
    """`check_file`, then what marks a result file of `cylsweep run` without reading its
    arrays: its attributes (each of its kind), its stored job and the variables the reader
    needs. The xarray view (`cylsweep.store.dataset`) opens a file after these checks.

    **Returns:** `(attributes, job)`.

    **Raises:** `AnalysisError`, as `load` does.
    """
    import h5py

    path = check_file(path)
    with deadline(path):
        try:
            with h5py.File(path, "r") as f:
                return _header(f, path)
        except AnalysisError:
            raise
        except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
            detail = exc.args[0] if exc.args else type(exc).__name__
            raise AnalysisError(damaged(path, " ".join(str(detail).split()))) from None


def _header(f: h5py.File, path: Path) -> tuple[dict[str, Any], JobConfig]:
    if "config_yaml" not in f.attrs or "format_version" not in f.attrs:
        raise AnalysisError(
            f"{path}: an HDF5 file, but not one written by `cylsweep run` "
            "(no config_yaml/format_version attributes)"
        )
    from cylsweep.store import attributes

    _require(f, path, _required())
    try:
        attrs = attributes.read(f.attrs)
    except ValueError as exc:
        raise AnalysisError(damaged(path, str(exc))) from None
    return attrs, stored_job(attrs["config_yaml"], path)


def _read(f: h5py.File, path: Path, partial: bool = False) -> ResultFile:
    from cylsweep.store import layout as lay

    attrs, job = _header(f, path)
    done = f[lay.DONE.name][...]
    if not np.isin(done, (0, 1)).all():
        raise AnalysisError(damaged(path, "done holds values other than 0 and 1"))
    done = done.astype(bool)
    if not done.any() and not partial:
        raise AnalysisError(
            f"{path}: holds no finished point yet, so no FIT; run or resume the sweep first "
            f"(cylsweep run CONFIG --resume -o {path})"
        )
    spacing = {a: str(f[a].attrs.get("spacing", "values")) for a in AXES}
    return ResultFile(
        path=path,
        job=job,
        attrs=attrs,
        D=f["D"][...],
        A=f["A"][...],
        P=f["P"][...],
        spacing=spacing,
        input_specs=[json.loads(s) for s in f[lay.INPUT_SPEC.name].asstr()[...]],
        T_u=f[lay.T_U.name][...],
        fit=f[lay.FIT.name][...],
        fit_reason=f[lay.FIT_REASON.name][...],
        status=f[lay.STATUS.name][...],
        t_e=f[lay.T_E.name][...],
        t_fit=f[lay.T_FIT.name][...],
        done=done,
        solver_pass=f[lay.SOLVER_PASS.name][...],
        tiles=len(f["tile"]) if "tile" in f else 0,
    )


def stored_job(config_yaml: str, path: str | Path) -> JobConfig:
    """The job a result file stores, parsed and cross-checked as a job file is
    (`cylsweep.config.job.job_from_mapping`).

    **Raises:** `AnalysisError` if it does not read back as a valid job.
    """
    from cylsweep.config.job import job_from_mapping
    from cylsweep.config.loading import read_yaml_text

    source = f"{path} (stored config)"
    try:
        return job_from_mapping(read_yaml_text(config_yaml, source), source)
    except ConfigError as exc:
        raise AnalysisError(f"{path}: its stored config cannot be read ({exc})") from None


def _check_consistent(rf: ResultFile) -> None:
    """The arrays fit together and the grid is what a sweep writes; a damaged file fails here
    when h5py read it without noticing."""
    from cylsweep.codes import Status

    point = (rf.n_inputs, len(rf.D), len(rf.A), len(rf.P))
    expected = {
        "fit": (*point, len(CHANNELS)),
        "fit_reason": (*point, len(CHANNELS)),
        "status": (len(MODELS), *point),
        "t_e": (len(MODELS), *point),
        "t_fit": point,
        "done": point,
        "solver_pass": point,
        "T_u": (rf.n_inputs,),
    }
    for name, shape in expected.items():
        if getattr(rf, name).shape != shape:
            raise AnalysisError(
                damaged(rf.path, f"{name} has shape {getattr(rf, name).shape}, expected {shape}")
            )
    for axis in AXES:
        v = getattr(rf, axis)
        if v.ndim != 1 or not v.size or not np.all(np.isfinite(v) & (v > 0)):
            raise AnalysisError(damaged(rf.path, f"the grid axis {axis} is not positive"))
    if not np.all(np.isfinite(rf.T_u) & (rf.T_u > 0)):
        raise AnalysisError(damaged(rf.path, "the test periods T_u are not positive"))
    if not all(isinstance(s, dict) for s in rf.input_specs):
        raise AnalysisError(damaged(rf.path, "input_spec is not a list of inputs"))
    if not np.isin(rf.status[:, rf.done], [int(s) for s in Status]).all():
        raise AnalysisError(damaged(rf.path, "status holds codes no solve ends with"))
    if not np.isin(rf.solver_pass[rf.done], (0, 1)).all():
        raise AnalysisError(damaged(rf.path, "solver_pass holds values other than 0 and 1"))
