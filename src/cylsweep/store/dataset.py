"""A result file as an `xarray.Dataset`, ready for a notebook, and its dimensional image.

`open_results` opens the file with xarray's h5netcdf engine, lazily as xarray does: nothing
but the coordinates, the `done` marks and the input specs is read until a selection asks for
it (`chunks=` makes the variables dask arrays instead, where dask is installed). It makes the
file what an analysis wants: every per-point variable masked where the point is not done
(NaN), `time` a coordinate of the trajectories, the test inputs as coordinates (`input_kind`,
`input_amplitude`, `input_frequency`, `input_label`), each status and FIT reason also as its
label (`status_label`, `fit_reason_label`), decoded from the variable's CF flags, and the
channels of the command line and the API (`cylsweep.names.CHANNEL_CHOICES`): the five outputs
and "min", the lowest defined FIT over them (`cylsweep.solve.fit.min_over_channels`),
computed on reading. The file itself has the five outputs only; the trajectories and the FIT
reasons are NaN at "min".

Every quantity of the file is non-dimensional (the special representation of Proposition 7).
`to_si` turns time and outputs into seconds and SI units with the scales of a dimensional θ,
and adds the dimensional parameters of each grid point (D [N s/m], A_rod [m^2], P [Pa]); as
in the seed, only the units change: the points solved are the non-dimensional ones. Since
the five outputs have five units and a CF variable has one, `to_si` gives each output its own
variable (`s`, `v`, `p_cap`, `p_rod`, `f`), whose long_name and units label its plots.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Hashable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cylsweep.errors import StoreError
from cylsweep.names import CHANNEL_CHOICES, CHANNELS
from cylsweep.store.layout import (
    CHANNEL_NAMES,
    COORDINATES,
    DONE,
    FIT,
    FIT_GRADIENT,
    INPUT_SPEC,
    POINT,
    STATUS,
    TIME,
    TRAJECTORIES,
    VARIABLES,
)

if TYPE_CHECKING:
    import xarray as xr

    from cylsweep.model.params import Theta

#: Variables masked by `done`: everything with a point's dimensions.
_PER_POINT = tuple(v.name for v in VARIABLES if set(POINT) <= set(v.dims) and v is not DONE)

#: Variables smaller than this (bytes) are read at once; the others when selected.
_SMALL = 2**16

#: The dimensions of a result file, in order.
_DIMS = tuple(COORDINATES)

#: SI units of each output channel, in `CHANNELS` order.
SI_UNITS = {"s": "m", "v": "m s-1", "p_cap": "Pa", "p_rod": "Pa", "f": "N"}

#: The long names of the time variables in seconds (the file's say "in units of T_s").
SI_LONG_NAMES = {
    "time": "time t",
    "T_u": "test period T_u",
    "t_e": "end of numerical existence t_e",
    "t_fit": "T_e: end of the FIT window (earliest t_e of the two models)",
}

#: What `chunks=` says without dask.
NO_DASK = (
    "chunks= needs dask, which is not installed: pip install 'cylsweep[dask]' (or the "
    "cluster extra), or leave chunks out to read lazily without it"
)


def input_label(spec: dict[str, Any], index: int) -> str:
    """A short label of a test input, such as 'sine f* = 0.002'."""
    kind = spec.get("kind", "input")
    if "frequency" in spec:
        return f"{kind} f* = {spec['frequency']:g}"
    if "f0" in spec:
        return f"{kind} f* = {spec['f0']:g} to {spec['f1']:g}"
    return f"{kind} #{index}"


def open_results(
    path: str | Path,
    *,
    trajectories: bool = True,
    chunks: int | str | Mapping[Hashable, Any] | None = None,
) -> xr.Dataset:
    """A sweep's result file as a lazy `xarray.Dataset`, masked where points are not done.

    **Arguments:**

    - `path`: an HDF5 file written by `cylsweep run` (or `cylsweep.sweep`), finished or not.
    - `trajectories`: include the sampled outputs (read only where a selection asks for them).
    - `chunks`: as `xarray.open_dataset`'s (`{}` for the file's chunks, `"auto"`, `-1`, or
      sizes by dimension): every variable a dask array; needs dask. None (the default) reads
      lazily without dask: a variable is read, the selected part only, when its values are
      asked for (`.values`, `.load()`, a plot, arithmetic).

    **Returns:** an `xarray.Dataset` with dimensions (model, input, D, A, P, channel, sample,
    tile); `channel` is "s", "v", "p_cap", "p_rod", "f" and "min". Per-point variables are NaN
    where `done` is 0; `fit` at "min" is the lowest defined FIT over the five channels;
    `trajectories` and `fit_reason` are NaN there (a trajectory has no "min"). `status_label`
    and `fit_reason_label` hold the flags' meanings ("" where not done); `time` is a
    coordinate (input, sample); the inputs are coordinates along `input`. Attributes are the
    file's; `encoding["source"]` is its path. The file stays open until the dataset is closed
    (`ds.close()`, or `with cs.open(path) as ds:`).

    **Raises:** `StoreError` if the file is missing or is not a result file, or if `chunks` is
    given without dask or does not fit the file.
    """
    import xarray as xr

    from cylsweep.errors import AnalysisError
    from cylsweep.store.reader import check_header

    path = Path(path)
    if not path.is_file():
        raise StoreError(f"{path}: no such result file; write one with `cylsweep run CONFIG`")
    try:  # the one reader's checks: a file the commands refuse, this refuses alike
        check_header(path)
    except AnalysisError as exc:
        raise StoreError(str(exc)) from None
    if chunks is not None:
        _require_dask()
    drop = [] if trajectories else [TRAJECTORIES.name]
    try:
        src = xr.open_dataset(path, engine="h5netcdf", drop_variables=drop, phony_dims="access")
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path} cannot be read as a result file ({exc})") from None
    if DONE.name not in src or STATUS.name not in src:
        src.close()
        raise StoreError(f"{path}: not a cylsweep result file (no done/status variables)")
    try:
        ds = _view(src, chunks)
    except BaseException:
        src.close()
        raise
    ds.set_close(src.close)
    ds.encoding = dict(src.encoding)
    return ds


def _require_dask() -> None:
    """Refuse `chunks=` in one line where dask cannot be imported."""
    try:
        import dask.array  # noqa: F401
    except ImportError:
        raise StoreError(NO_DASK) from None


def _view(src: xr.Dataset, chunks: Any) -> xr.Dataset:
    """The dataset `open_results` returns, built lazily on the file's variables `src`."""
    import xarray as xr

    done = np.asarray(src[DONE.name].values) == 1
    variables: dict[Hashable, xr.Variable] = {}
    for name, var in src.variables.items():
        if name == "channel":
            var = xr.Variable("channel", np.array(CHANNEL_CHOICES), var.attrs, var.encoding)
        elif var.dims == (name,):
            pass  # a dimension's coordinate
        elif name in _PER_POINT:
            var = _masked(var, done)
        elif var.nbytes < _SMALL:
            var = var.load()
        if name == FIT_GRADIENT.name:
            var = _gradient_with_min(var, src[FIT.name].variable)
        elif "channel" in var.dims and name != "channel":
            var = _with_min(var, name)
        variables[name] = var
    for name in (STATUS.name, "fit_reason", "gradient_reason"):
        if name in variables:
            variables[f"{name}_label"] = _labels(variables[name])
    specs = [json.loads(s) for s in np.asarray(src[INPUT_SPEC.name].values, dtype=str)]
    inputs = {
        "input_kind": [s.get("kind", "") for s in specs],
        "input_amplitude": [float(s.get("amplitude", np.nan)) for s in specs],
        "input_frequency": [float(s.get("frequency", np.nan)) for s in specs],
        "input_label": [input_label(s, i) for i, s in enumerate(specs)],
    }
    for name, values in inputs.items():
        variables[name] = xr.Variable("input", np.asarray(values))
    coords = {*src.coords, *inputs, TIME.name}
    if chunks is not None:
        variables = {k: _chunk(k, v, chunks) for k, v in variables.items()}
    data = {k: v for k, v in variables.items() if k not in coords}
    return xr.Dataset(data, {k: v for k, v in variables.items() if k in coords}, src.attrs)


def _masked(var: xr.Variable, done: np.ndarray) -> xr.Variable:
    """`var`, NaN where the point is not done, computed on reading."""
    from cylsweep.store.lazy import derived, outer, take

    axes = [var.dims.index(d) for d in POINT]
    assert axes == list(range(axes[0], axes[0] + len(POINT))), var.dims

    def read(key: tuple) -> np.ndarray:
        values = take(var, key)
        ok = outer(done, key[axes[0] : axes[-1] + 1])
        ok = ok.reshape((1,) * axes[0] + ok.shape + (1,) * (var.ndim - axes[-1] - 1))
        return np.where(ok, values, np.nan)

    dtype = np.result_type(var.dtype, np.float32)
    return derived(var.dims, var.shape, dtype, read, var.attrs, var.encoding)


def _with_min(var: xr.Variable, name: Hashable) -> xr.Variable:
    """`var` with the channel "min" after the five: the lowest defined FIT for `fit`, "" for
    the channel units, NaN for the others (trajectories and FIT reasons have no "min")."""
    import xarray as xr

    from cylsweep.solve.fit import min_over_channels
    from cylsweep.store.lazy import derived, take

    assert var.dims[-1] == "channel" and var.shape[-1] == len(CHANNELS), (name, var.dims)
    if var.dtype.kind in "OSU":  # channel_units: five short strings, in memory
        values = np.append(np.asarray(var.values, dtype=str), "")
        return xr.Variable(var.dims, values, var.attrs, var.encoding)
    n = len(CHANNELS)

    def read(key: tuple) -> np.ndarray:
        picked = np.arange(n + 1)[key[-1]]
        if not (picked == n).any():
            return take(var, (*key[:-1], picked))
        values = take(var, (*key[:-1], slice(None)))
        extra = min_over_channels(values) if name == FIT.name else np.nan
        extra = np.broadcast_to(extra, values.shape[:-1])[..., None]
        return np.concatenate([values, extra.astype(values.dtype)], axis=-1)[..., picked]

    attrs = dict(var.attrs)
    if name == FIT.name:
        attrs["comment"] = 'channel "min": the lowest defined FIT over the five channels'
    else:
        attrs["comment"] = 'NaN at channel "min", which is a FIT channel only'
    shape = (*var.shape[:-1], n + 1)
    return derived(var.dims, shape, var.dtype, read, attrs, _channel_extended(var.encoding))


def _channel_extended(encoding: dict[str, Any]) -> dict[str, Any]:
    """The encoding of a variable given the channel "min": the file's chunks along
    `channel` no longer fit it."""
    encoding = dict(encoding)
    if "preferred_chunks" in encoding:
        encoding["preferred_chunks"] = {
            d: c for d, c in encoding["preferred_chunks"].items() if d != "channel"
        }
    return encoding


def _gradient_with_min(grad: xr.Variable, fit: xr.Variable) -> xr.Variable:
    """`fit_gradient` (masked) with the channel "min": the gradient of the channel whose FIT
    is the lowest at the point (the derivative of the minimum where that channel is the
    only lowest one), NaN where every FIT is undefined."""
    from cylsweep.solve.fit import channel_and_gradient
    from cylsweep.store.lazy import derived, take

    assert grad.dims[-2:] == ("channel", "parameter"), grad.dims
    n = len(CHANNELS)

    def read(key: tuple) -> np.ndarray:
        picked = np.arange(n + 1)[key[-2]]
        if not (picked == n).any():
            return take(grad, (*key[:-2], picked, key[-1]))
        values = take(grad, (*key[:-2], slice(None), key[-1]))  # (..., channel, parameter)
        fits = take(fit, (*key[:-2], slice(None)))
        _, extra = channel_and_gradient(fits, values, "min")
        return np.concatenate([values, extra[..., None, :]], axis=-2)[..., picked, :]

    attrs = dict(grad.attrs)
    attrs["comment"] = (
        'channel "min": the gradient of the channel with the lowest FIT; ' + attrs["comment"]
    )
    shape = (*grad.shape[:-2], n + 1, grad.shape[-1])
    return derived(grad.dims, shape, grad.dtype, read, attrs, _channel_extended(grad.encoding))


def _labels(codes: xr.Variable) -> xr.Variable:
    """The CF flag meaning of each code ("" where masked or unknown), computed on reading."""
    from cylsweep.store.lazy import derived, take

    values = [int(v) for v in np.atleast_1d(codes.attrs.get("flag_values", []))]
    meanings = str(codes.attrs.get("flag_meanings", "")).split()
    table = dict(zip(values, meanings, strict=False))

    def read(key: tuple) -> np.ndarray:
        raw = take(codes, key)
        out = np.full(raw.shape, "", dtype=object)
        finite = np.isfinite(raw)
        for value, meaning in table.items():
            out[finite & (raw == value)] = meaning
        return out.astype(str)

    dtype = f"<U{max([len(m) for m in meanings], default=1)}"
    long_name = f"{codes.attrs.get('long_name', 'flag')} (label)"
    return derived(codes.dims, codes.shape, dtype, read, {"long_name": long_name})


def _chunk(name: Hashable, var: xr.Variable, chunks: Any) -> xr.Variable:
    """`var` as a dask array, chunked as `xarray.open_dataset(chunks=chunks)` would."""
    if var.ndim == 0 or var.dims == (name,):
        return var
    if isinstance(chunks, Mapping):
        unknown = set(chunks) - set(_DIMS)
        if unknown:
            raise StoreError(
                f"chunks={dict(chunks)!r}: no dimension {sorted(map(str, unknown))} in a result "
                f"file; its dimensions are {', '.join(_DIMS)}"
            )
        preferred = var.encoding.get("preferred_chunks", {})
        spec: Any = {d: preferred[d] for d in var.dims if d in preferred}
        spec.update({d: c for d, c in chunks.items() if d in var.dims})
    else:
        spec = chunks
    try:
        return var.chunk(spec, name=f"cylsweep-{name}-{uuid.uuid4().hex}")
    except (ValueError, TypeError, NotImplementedError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise StoreError(f"chunks={chunks!r} cannot chunk {name} ({first})") from None


def _scaled(var: xr.Variable, factor: float, attrs: Mapping[str, Any]) -> xr.Variable:
    """`var` times `factor`, lazily (a dask array stays one)."""
    from cylsweep.store.lazy import derived, take

    if var.chunks is not None:
        scaled = var * factor
        scaled.attrs = dict(attrs)
        return scaled
    return derived(
        var.dims,
        var.shape,
        np.result_type(var.dtype, np.float64),
        lambda key: take(var, key) * factor,
        attrs,
    )


def to_si(ds: xr.Dataset, theta: Theta) -> xr.Dataset:
    """The dataset with time in seconds and outputs in SI units, by the scales of θ.

    **Arguments:**

    - `ds`: a dataset from `open_results`.
    - `theta`: a dimensional `Theta` (SI); its scales T_s, L, b and A_cap convert, as the seed
      does for its figures (`cylsweep.EXPERIMENT_THETA` is the seed's cylinder).

    **Returns:** a new dataset, as lazy as `ds`: `time`, `t_e`, `t_fit` and `T_u` in s;
    in place of `trajectories` (whose five channels have five units, while a CF variable has
    one), one variable per output, `s` [m], `v` [m s-1], `p_cap` [Pa], `p_rod` [Pa] and
    `f` [N], dimensions (model, input, D, A, P, sample), each with its own long_name and
    units, so `si.p_cap.isel(...).plot(x="time")` is labelled "cap-side pressure p_cap [Pa]"
    over "time t [s]"; coordinates `D_si` [N s/m], `A_rod_si` [m^2] and `P_si` [Pa] give the
    dimensional parameters of each grid point with θ's M, L, A_cap and b.
    """
    from cylsweep.model.params import scales  # here: θ is a JAX module; reading a file is not

    sc = scales(theta)
    t_s = float(sc.time)
    out = ds.copy()
    for name, long_name in SI_LONG_NAMES.items():
        if name in out.variables:
            attrs = {**out[name].attrs, "long_name": long_name, "units": "s"}
            out[name] = _scaled(out[name].variable, t_s, attrs)
    if TRAJECTORIES.name in out:
        trajectories = out[TRAJECTORIES.name].variable
        for i, (channel, factor) in enumerate(zip(CHANNELS, sc.output_scales(), strict=True)):
            attrs = {"long_name": f"{CHANNEL_NAMES[channel]} {channel}", "units": SI_UNITS[channel]}
            out[channel] = _scaled(trajectories[..., i], float(factor), attrs)
        out = out.drop_vars(TRAJECTORIES.name)
    d_scale = 1.0 / float(np.sqrt(theta.L / (theta.M * theta.b * theta.A_cap)))
    out = out.assign_coords(
        D_si=("D", out.D.values * d_scale, {"units": "N s m-1", "long_name": "damping D"}),
        A_rod_si=(
            "A",
            out.A.values * float(theta.A_cap),
            {"units": "m2", "long_name": "rod-side area A_rod"},
        ),
        P_si=("P", out.P.values * float(theta.b), {"units": "Pa", "long_name": "supply P"}),
    )
    out.attrs["units_of"] = f"SI, scales of θ (T_s = {t_s:.6g} s)"
    return out
