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
    with h5py.File(result, "r") as f:
        time, t_e, stored = f["time"][...], f["t_e"][...], f["trajectories"][...]
        done = f["done"][...].astype(bool)
    np.testing.assert_allclose(si.time.values, time * float(sc.time))
    t_e = np.where(done[None], t_e, np.nan)
    np.testing.assert_allclose(si.t_e.values, t_e * float(sc.time), equal_nan=True)
    # Each output is its own variable, in SI units: the file's channel times its scale.
    factors = {"s": theta.L, "v": theta.L / sc.time, "p_cap": theta.b, "p_rod": theta.b}
    factors["f"] = theta.b * theta.A_cap
    stored = np.where(done[None, ..., None, None], stored, np.nan)
    for i, (channel, factor) in enumerate(factors.items()):
        assert si[channel].dims == ("model", "input", "D", "A", "P", "sample"), channel
        expected = stored[..., i] * float(factor)
        np.testing.assert_allclose(si[channel].values, expected, rtol=1e-6, equal_nan=True)
    assert "trajectories" not in si  # five units cannot label one CF variable
    # D* = D sqrt(L / (M b A_cap)): back to N s/m with θ's M, L, A_cap and b.
    b = float(theta.b)
    d_star = si.D_si.values * np.sqrt(float(theta.L) / (float(theta.M) * b * float(theta.A_cap)))
    np.testing.assert_allclose(d_star, ds.D.values)
    np.testing.assert_allclose(si.P_si.values, ds.P.values * b)
    assert ds.time.attrs["units"] == "1"  # the original is left as it was


def test_to_si_labels_its_data_in_si_units_and_so_do_its_plots(result):
    import matplotlib

    matplotlib.use("Agg")
    si = cs.to_si(cs.open(result), cs.EXPERIMENT_THETA)
    named = [n for n in si.variables if "units" in si[n].attrs and "long_name" in si[n].attrs]
    labels = {n: (si[n].attrs["long_name"], si[n].attrs["units"]) for n in named}
    assert labels["time"] == ("time t", "s")
    assert labels["t_e"] == ("end of numerical existence t_e", "s")
    assert labels["T_u"] == ("test period T_u", "s")
    assert labels["p_cap"] == ("cap-side pressure p_cap", "Pa")
    assert labels["s"] == ("piston displacement s", "m")
    assert labels["v"] == ("piston velocity v", "m s-1")
    assert labels["f"] == ("driving force f", "N")
    for name, (long_name, units) in labels.items():
        if units in ("s", "m", "m s-1", "Pa", "N"):
            assert "T_s" not in long_name and "*" not in long_name, name
        assert "see " not in units, name
        assert _parses(units), (name, units)
    lines = si.p_cap.isel(model=1, input=0, D=0, A=1, P=2).plot(x="time")
    axes = lines[0].axes
    assert axes.get_xlabel() == "time t [s]"
    assert axes.get_ylabel() == "cap-side pressure p_cap [Pa]"
    matplotlib.pyplot.close(axes.figure)


def test_the_dataset_offers_the_channels_of_the_cli_and_the_api(result):
    from cylsweep.names import CHANNEL_CHOICES
    from cylsweep.solve.fit import min_over_channels

    ds = cs.open(result)
    assert tuple(ds.channel.values) == CHANNEL_CHOICES
    with h5py.File(result, "r") as f:
        fit, reason = f["fit"][...], f["fit_reason"][...]
        done = f["done"][...].astype(bool)
    expected = np.where(done, min_over_channels(fit), np.nan)
    np.testing.assert_array_equal(ds.sel(channel="min").fit.values, expected)
    np.testing.assert_array_equal(
        ds.fit.sel(channel="p_cap").values, np.where(done, fit[..., 2], np.nan)
    )
    assert "min" in ds.fit.attrs["comment"]
    # A selection of several channels in any order reads the same values.
    picked = ds.fit.sel(channel=["min", "s"]).values
    np.testing.assert_array_equal(picked[..., 0], expected)
    np.testing.assert_array_equal(picked[..., 1], np.where(done, fit[..., 0], np.nan))
    # Trajectories and FIT reasons have no "min": NaN there, and their attributes say so.
    assert np.isnan(ds.trajectories.sel(channel="min").values).all()
    assert np.isnan(ds.fit_reason.sel(channel="min").values).all()
    assert (ds.fit_reason_label.sel(channel="min").values == "").all()
    np.testing.assert_array_equal(
        ds.fit_reason.sel(channel="f").values, np.where(done, reason[..., 4], np.nan)
    )
    for name in ("trajectories", "fit_reason"):
        assert 'NaN at channel "min"' in ds[name].attrs["comment"], name
    assert list(ds.channel_units.values) == ["L", "L/T_s", "b", "b", "b A_cap", ""]


def test_the_min_channel_is_the_lowest_defined_fit(result, tmp_path):
    changed = tmp_path / "undefined.h5"
    changed.write_bytes(result.read_bytes())
    with h5py.File(changed, "r+") as f:
        fit = f["fit"][...]
        f["fit"][0, 1, 0, 2, 1] = np.nan  # v undefined: the min is over the four others
        f["fit"][0, 0, 1, 0, :] = np.nan  # none defined: no min
    with cs.open(changed) as ds:
        lowest = ds.fit.sel(channel="min")
        assert lowest.isel(input=0, D=1, A=0, P=2).item() == np.delete(fit[0, 1, 0, 2], 1).min()
        assert np.isnan(lowest.isel(input=0, D=0, A=1, P=0).item())
        assert lowest.isel(input=0, D=0, A=0, P=0).item() == fit[0, 0, 0, 0].min()


def test_open_refuses_a_missing_or_foreign_file_in_one_line(tmp_path):
    with pytest.raises(cs.CylsweepError, match="no such result file"):
        cs.open(tmp_path / "nothing.h5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    # the one reader's message, as every command gives it (`cylsweep.store.reader`)
    with pytest.raises(cs.CylsweepError, match="not one written by `cylsweep run`"):
        cs.open(other)
    with pytest.raises(cs.CylsweepError, match="not an HDF5 file"):
        cs.open(tmp_path / "text.h5") if (tmp_path / "text.h5").write_text("x") else None


def test_summary_prints_the_runs_summary_again(result, capsys):
    from cylsweep.analysis.summary import format_summary, summarize

    ran = cli(capsys, "summary", result)
    assert ran.rc == 0
    assert ran.out.strip() == format_summary(summarize(result)).strip()
    assert "points" in ran.out
    ran = cli(capsys, "summary", result.with_name("missing.h5"))
    assert ran.rc == 2 and len(ran.err.strip().splitlines()) == 1
