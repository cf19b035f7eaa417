"""A result file as an `xarray.Dataset`, ready for a notebook, and its dimensional image.

`open_results` reads the file with xarray's h5netcdf engine and makes it what an analysis
wants: every per-point variable masked where the point is not done (NaN), `time` a
coordinate of the trajectories, the test inputs as coordinates (`input_kind`,
`input_amplitude`, `input_frequency`, `input_label`), and each status and FIT reason also as
its label (`status_label`, `fit_reason_label`), decoded from the variable's CF flags.

Every quantity of the file is non-dimensional (the special representation of Proposition 7).
`to_si` turns time and outputs into seconds and SI units with the scales of a dimensional θ,
and adds the dimensional parameters of each grid point (D [N s/m], A_rod [m^2], P [Pa]); as
in the seed, only the units change: the points solved are the non-dimensional ones.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cylsweep.errors import StoreError
from cylsweep.model.equations import CHANNELS
from cylsweep.model.params import Theta, scales
from cylsweep.store.layout import DONE, INPUT_SPEC, POINT, STATUS, TIME, TRAJECTORIES, VARIABLES

#: Variables masked by `done`: everything with a point's dimensions.
_PER_POINT = tuple(v.name for v in VARIABLES if set(POINT) <= set(v.dims) and v is not DONE)

#: SI units of each output channel, in `CHANNELS` order.
SI_UNITS = {"s": "m", "v": "m s-1", "p_cap": "Pa", "p_rod": "Pa", "f": "N"}


def input_label(spec: dict[str, Any], index: int) -> str:
    """A short label of a test input, such as 'sine f* = 0.002'."""
    kind = spec.get("kind", "input")
    if "frequency" in spec:
        return f"{kind} f* = {spec['frequency']:g}"
    if "f0" in spec:
        return f"{kind} f* = {spec['f0']:g} to {spec['f1']:g}"
    return f"{kind} #{index}"


def open_results(path: str | Path, *, trajectories: bool = True) -> Any:
    """A sweep's result file as an `xarray.Dataset`, masked where points are not done.

    **Arguments:**

    - `path`: an HDF5 file written by `cylsweep run` (or `cylsweep.sweep`), finished or not.
    - `trajectories`: read the sampled outputs too (they are loaded into memory to mask them;
      leave them out for a quick look at a large file).

    **Returns:** an `xarray.Dataset` with dimensions (model, input, D, A, P, channel, sample,
    tile). Per-point variables are NaN where `done` is 0; `status_label` and
    `fit_reason_label` hold the flags' meanings ("" where not done); `time` is a coordinate
    (input, sample); the inputs are coordinates along `input`. Attributes are the file's.

    **Raises:** `StoreError` if the file is missing or is not a result file.
    """
    import xarray as xr

    path = Path(path)
    if not path.is_file():
        raise StoreError(f"{path}: no such result file; write one with `cylsweep run CONFIG`")
    drop = [] if trajectories else [TRAJECTORIES.name]
    try:
        ds = xr.open_dataset(path, engine="h5netcdf", drop_variables=drop, phony_dims="access")
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path} cannot be read as a result file ({exc})") from None
    if DONE.name not in ds or STATUS.name not in ds:
        ds.close()
        raise StoreError(f"{path}: not a cylsweep result file (no done/status variables)")
    with ds:
        ds = ds.load()
    done = ds[DONE.name] == 1
    for name in _PER_POINT:
        if name in ds:
            ds[name] = ds[name].where(done)
    for name in (STATUS.name, "fit_reason"):
        ds[f"{name}_label"] = _labels(ds[name])
    specs = [json.loads(s) for s in np.asarray(ds[INPUT_SPEC.name].values, dtype=str)]
    ds = ds.assign_coords(
        input_kind=("input", [s.get("kind", "") for s in specs]),
        input_amplitude=("input", [float(s.get("amplitude", np.nan)) for s in specs]),
        input_frequency=("input", [float(s.get("frequency", np.nan)) for s in specs]),
        input_label=("input", [input_label(s, i) for i, s in enumerate(specs)]),
    )
    if TIME.name in ds.data_vars:
        ds = ds.set_coords(TIME.name)
    return ds


def _labels(codes: Any) -> Any:
    """The CF flag meaning of each code ("" where masked or unknown)."""
    values = [int(v) for v in np.atleast_1d(codes.attrs.get("flag_values", []))]
    meanings = str(codes.attrs.get("flag_meanings", "")).split()
    table = dict(zip(values, meanings, strict=False))
    raw = codes.values
    out = np.full(raw.shape, "", dtype=object)
    finite = np.isfinite(raw)
    for value, meaning in table.items():
        out[finite & (raw == value)] = meaning
    return codes.copy(data=out.astype(str)).assign_attrs(
        long_name=f"{codes.attrs.get('long_name', codes.name)} (label)"
    )


def to_si(ds: Any, theta: Theta) -> Any:
    """The dataset with time in seconds and outputs in SI units, by the scales of θ.

    **Arguments:**

    - `ds`: a dataset from `open_results`.
    - `theta`: a dimensional `Theta` (SI); its scales T_s, L, b and A_cap convert, as the seed
      does for its figures (`cylsweep.EXPERIMENT_THETA` is the seed's cylinder).

    **Returns:** a new dataset: `time`, `t_e`, `t_fit` and `T_u` in s; `trajectories` in SI
    units per channel (m, m/s, Pa, Pa, N; the unit of each channel is the coordinate
    `channel_si_units`); coordinates `D_si` [N s/m], `A_rod_si` [m^2] and `P_si` [Pa] give the
    dimensional parameters of each grid point with θ's M, L, A_cap and b.
    """
    sc = scales(theta)
    t_s = float(sc.time)
    out = ds.copy()
    for name in ("time", "t_e", "t_fit", "T_u"):
        if name in out.variables:
            out[name] = (out[name] * t_s).assign_attrs({**out[name].attrs, "units": "s"})
    if TRAJECTORIES.name in out:
        factor = np.array([float(s) for s in sc.output_scales()])
        factors = out[TRAJECTORIES.name].channel.copy(data=factor)
        out[TRAJECTORIES.name] = (out[TRAJECTORIES.name] * factors).assign_attrs(
            {**out[TRAJECTORIES.name].attrs, "units": "see channel_si_units"}
        )
    d_scale = 1.0 / float(np.sqrt(theta.L / (theta.M * theta.b * theta.A_cap)))
    out = out.assign_coords(
        channel_si_units=("channel", [SI_UNITS[c] for c in CHANNELS]),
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
