"""A result file as an xarray Dataset (`cylsweep.open`), its CF attributes, and `to_si`."""

from __future__ import annotations

import re

import h5py
import numpy as np
import pytest

import cylsweep as cs
from cli_helpers import cli
from cylsweep.cli.main import main
from cylsweep.model.params import scales
from cylsweep.solve.status import Status
from sweep_helpers import write_job

#: Two inputs of different kinds, so the input coordinates have something to tell apart.
JOB = {
    "inputs": [
        {"kind": "sine", "amplitude": 0.01, "frequency": 0.15},
        {"kind": "step", "amplitude": 0.004, "time": 1.0, "duration": 8.0},
    ],
    "duration": {"time": 8.0},
}


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    directory = tmp_path_factory.mktemp("dataset")
    path = write_job(directory, "ds", **JOB)
    assert main(["run", str(path), "-q"]) == 0
    return path.with_suffix(".h5")


def test_every_per_point_variable_is_masked_where_the_point_is_not_done(result, tmp_path):
    partial = tmp_path / "partial.h5"
    partial.write_bytes(result.read_bytes())
    with h5py.File(partial, "r+") as f:
        f["done"][0, 1, 0, 2] = 0  # its data stays written, as after a crash before `done`
        stored_fit = f["fit"][0, 1, 0, 2]
    assert np.isfinite(stored_fit).all()
    ds = cs.open(partial)
    point = {"input": 0, "D": 1, "A": 0, "P": 2}
    for name in ("fit", "t_fit", "t_e", "status", "num_steps", "solver_pass", "trajectories"):
        assert np.isnan(ds[name].isel(point).values).all(), name
    assert (ds.status_label.isel(point).values == "").all()
    others = ds.done.values.astype(bool)
    assert np.isfinite(ds.fit.values[others]).all()


def test_statuses_are_decoded_from_the_files_cf_flags(result):
    ds = cs.open(result)
    with h5py.File(result, "r") as f:
        codes = f["status"][...]
    labels = np.vectorize(lambda c: Status(int(c)).flag_meaning)(codes)
    assert (ds.status_label.values == labels).all()
    assert {"completed"} <= set(np.unique(labels))


def test_time_is_a_coordinate_and_the_inputs_are_coordinates(result):
    ds = cs.open(result)
    assert "time" in ds.trajectories.coords
    assert ds.time.dims == ("input", "sample")
    assert list(ds.input_kind.values) == ["sine", "step"]
    np.testing.assert_array_equal(ds.input_amplitude.values, [0.01, 0.004])
    assert ds.input_frequency.values[0] == 0.15 and np.isnan(ds.input_frequency.values[1])
    # The last sample time of each input is its test period.
    np.testing.assert_allclose(ds.time.isel(sample=-1).values, ds.T_u.values)


#: UDUNITS-2 accepts these; a unit string outside it fails the check below when cf_units is
#: missing, so the test does not silently pass on an unknown unit.
KNOWN_UNITS = {"1", "percent"}


def _parses(units: str) -> bool:
    try:
        import cf_units
    except ImportError:
        return units in KNOWN_UNITS
    try:
        cf_units.Unit(units)
    except ValueError:
        return False
    return True


def test_the_files_attributes_follow_the_cf_rules_that_can_be_checked(result):
    word = re.compile(r"^[A-Za-z0-9_.+\-@]+$")
    with h5py.File(result, "r") as f:
        assert f.attrs["Conventions"] == "CF-1.8"
        for name, ds in f.items():
            attrs = ds.attrs
            if "units" in attrs:
                assert _parses(str(attrs["units"])), (name, attrs["units"])
            if "flag_values" in attrs:
                meanings = str(attrs["flag_meanings"]).split(" ")
                assert all(word.match(m) for m in meanings), (name, meanings)
                assert len(meanings) == len(attrs["flag_values"]) == len(set(meanings))
                assert attrs["flag_values"].dtype == ds.dtype, name
            if "_FillValue" in attrs:
                assert attrs["_FillValue"].dtype == ds.dtype, name
                assert ds.fillvalue == attrs["_FillValue"] or (
                    np.isnan(ds.fillvalue) and np.isnan(attrs["_FillValue"])
                ), name
            if "coordinates" in attrs:
                for coordinate in str(attrs["coordinates"]).split():
                    assert coordinate in f, (name, coordinate)
                    own = {d.label for d in ds.dims}
                    assert {d.label for d in f[coordinate].dims} <= own, (name, coordinate)
        # Every numeric variable whose fill marks "not written" says so to CF readers.
        for name in ("fit", "t_e", "status", "num_steps", "trajectories", "fit_reason"):
            assert "_FillValue" in f[name].attrs, name
        assert "_FillValue" not in f["done"].attrs  # 0 there is a value, not missing


def test_to_si_scales_time_outputs_and_parameters_by_theta(result):
    theta = cs.EXPERIMENT_THETA
    ds = cs.open(result)
    si = cs.to_si(ds, theta)
    sc = scales(theta)
    np.testing.assert_allclose(si.time.values, ds.time.values * float(sc.time))
    np.testing.assert_allclose(si.t_e.values, ds.t_e.values * float(sc.time))
    b = float(theta.b)
    p_cap = si.trajectories.sel(channel="p_cap").values
    np.testing.assert_allclose(p_cap, ds.trajectories.sel(channel="p_cap").values * b)
    s = si.trajectories.sel(channel="s").values
    np.testing.assert_allclose(s, ds.trajectories.sel(channel="s").values * float(theta.L))
    # D* = D sqrt(L / (M b A_cap)): back to N s/m with θ's M, L, A_cap and b.
    d_star = si.D_si.values * np.sqrt(float(theta.L) / (float(theta.M) * b * float(theta.A_cap)))
    np.testing.assert_allclose(d_star, ds.D.values)
    np.testing.assert_allclose(si.P_si.values, ds.P.values * b)
    assert list(si.channel_si_units.values) == ["m", "m s-1", "Pa", "Pa", "N"]
    assert ds.time.attrs["units"] == "1"  # the original is left as it was


def test_open_refuses_a_missing_or_foreign_file_in_one_line(tmp_path):
    with pytest.raises(cs.CylsweepError, match="no such result file"):
        cs.open(tmp_path / "nothing.h5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(cs.CylsweepError, match="not a cylsweep result file"):
        cs.open(other)


def test_summary_prints_the_runs_summary_again(result, capsys):
    from cylsweep.analysis.summary import format_summary, summarize

    ran = cli(capsys, "summary", result)
    assert ran.rc == 0
    assert ran.out.strip() == format_summary(summarize(result)).strip()
    assert "points" in ran.out
    ran = cli(capsys, "summary", result.with_name("missing.h5"))
    assert ran.rc == 2 and len(ran.err.strip().splitlines()) == 1
