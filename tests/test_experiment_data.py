"""The measured-data format: round trips, and one clear error per kind of malformed file."""

from __future__ import annotations

import gzip

import h5py
import numpy as np
import pytest

from conftest import ROOT
from cylsweep.cli.main import main
from cylsweep.errors import ConfigError, ExperimentError
from cylsweep.experiment.config import load_synth_config
from cylsweep.experiment.data import UNITS, Measurement, load, write


def _measurement(n: int = 50, supply: bool = True) -> Measurement:
    t = np.arange(n) * 1e-3
    return Measurement(
        time=t,
        u=1e-4 * np.sin(2 * np.pi * 3 * t),
        s=1e-3 * np.sin(2 * np.pi * 2 * t),
        p_cap=3e6 + 1e5 * np.cos(t),
        p_rod=4e6 - 1e5 * np.cos(t),
        p_supply=np.full(n, 7e6) if supply else None,
    )


def _csv(tmp_path, header: str, units: str, rows: list[str], name: str = "d.csv"):
    path = tmp_path / name
    path.write_text("\n".join(["# a comment", header, units, *rows]) + "\n")
    return path


GOOD_HEADER = "time,u,s,p_cap,p_rod"
GOOD_UNITS = "s,m,m,Pa,Pa"


def _rows(n: int = 20) -> list[str]:
    return [f"{k * 1e-3},1e-5,{k * 1e-6},3e6,4e6" for k in range(n)]


@pytest.mark.parametrize("name", ["d.csv", "d.csv.gz", "d.h5"])
def test_round_trip(tmp_path, name):
    m = _measurement()
    back = load(write(m, tmp_path / name, comment="two\nlines"))
    for column, values in m.columns.items():
        np.testing.assert_allclose(getattr(back, column), values, rtol=1e-11, atol=0)
    assert back.dt == pytest.approx(1e-3)


def test_optional_supply_column_may_be_absent(tmp_path):
    back = load(write(_measurement(supply=False), tmp_path / "d.csv"))
    assert back.p_supply is None


def test_gzip_output_is_reproducible(tmp_path):
    a = write(_measurement(), tmp_path / "a.csv.gz").read_bytes()
    b = write(_measurement(), tmp_path / "b.csv.gz").read_bytes()
    assert a == b
    assert gzip.decompress(a).decode().splitlines()[1] == "s,m,m,Pa,Pa,Pa"


def test_column_order_is_free_and_extra_columns_are_ignored(tmp_path):
    rows = [f"3e6,{k * 1e-3},4e6,1e-5,{k * 1e-6},99" for k in range(20)]
    back = load(_csv(tmp_path, "p_cap,time,p_rod,u,s,force", "Pa,s,Pa,m,m,N", rows))
    np.testing.assert_allclose(back.time, np.arange(20) * 1e-3)
    np.testing.assert_allclose(back.s, np.arange(20) * 1e-6)


def test_missing_columns_are_named(tmp_path):
    path = _csv(tmp_path, "time,u,s", "s,m,m", [f"{k * 1e-3},0,0" for k in range(20)])
    with pytest.raises(ExperimentError, match=r"missing columns p_cap, p_rod"):
        load(path)


def test_nan_names_the_line_and_column(tmp_path):
    rows = _rows()
    rows[7] = "0.007,1e-5,nan,3e6,4e6"
    with pytest.raises(ExperimentError, match=r"line 11: column s is nan"):
        load(_csv(tmp_path, GOOD_HEADER, GOOD_UNITS, rows))  # comment, header, units: +4


def test_text_that_is_no_number_names_the_line(tmp_path):
    rows = _rows()
    rows[3] = "0.003,1e-5,abc,3e6,4e6"
    with pytest.raises(ExperimentError, match=r"line 7: column s: 'abc' is not a number"):
        load(_csv(tmp_path, GOOD_HEADER, GOOD_UNITS, rows))


def test_non_monotone_time_names_the_line(tmp_path):
    rows = _rows()
    rows[11], rows[12] = rows[12], rows[11]  # 0.010, 0.012, 0.011
    with pytest.raises(ExperimentError, match=r"line 16: time .* does not increase"):
        load(_csv(tmp_path, GOOD_HEADER, GOOD_UNITS, rows))


def test_repeated_time_is_not_increasing(tmp_path):
    rows = _rows()
    rows[5] = rows[4]
    with pytest.raises(ExperimentError, match=r"line 9: time .* does not increase"):
        load(_csv(tmp_path, GOOD_HEADER, GOOD_UNITS, rows))


def test_non_uniform_time_is_refused(tmp_path):
    rows = [f"{k * 1e-3 + (0.0004 if k >= 9 else 0)},1e-5,0,3e6,4e6" for k in range(20)]
    with pytest.raises(ExperimentError, match=r"line 13: time step 0.0014 s differs"):
        load(_csv(tmp_path, GOOD_HEADER, GOOD_UNITS, rows))


def test_clock_jitter_within_tolerance_is_accepted(tmp_path):
    rng = np.random.default_rng(0)
    t = np.arange(100) * 1e-3 + rng.uniform(-2e-6, 2e-6, 100)
    rows = [f"{float(x)!r},1e-5,0,3e6,4e6" for x in t]
    assert len(load(_csv(tmp_path, GOOD_HEADER, GOOD_UNITS, rows)).time) == 100


@pytest.mark.parametrize(
    ("units", "message"),
    [
        ("s,m,mm,Pa,Pa", r"line 3: column s has unit 'mm', expected 'm'"),
        ("s,m,m,bar,Pa", r"column p_cap has unit 'bar', expected 'Pa'"),
        ("s,m,m,Pa", r"the units row has 4 entries for 5 columns"),
    ],
)
def test_wrong_units_row(tmp_path, units, message):
    with pytest.raises(ExperimentError, match=message):
        load(_csv(tmp_path, GOOD_HEADER, units, _rows()))


def test_a_file_without_units_row_is_refused(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text(GOOD_HEADER + "\n" + "\n".join(_rows()) + "\n")
    with pytest.raises(ExperimentError, match=r"column time has unit '0.0', expected 's'"):
        load(path)


def test_hdf5_units_are_checked(tmp_path):
    path = write(_measurement(), tmp_path / "d.h5")
    with h5py.File(path, "a") as f:
        f["p_rod"].attrs["units"] = "MPa"
    with pytest.raises(ExperimentError, match=r"column p_rod has unit 'MPa', expected 'Pa'"):
        load(path)
    with h5py.File(path, "a") as f:
        del f["p_rod"].attrs["units"]
    with pytest.raises(ExperimentError, match=r"dataset p_rod has no units attribute"):
        load(path)


def test_hdf5_nan_names_the_sample(tmp_path):
    m = _measurement()
    p = m.p_cap.copy()
    p[17] = np.inf
    bad = Measurement(m.time, m.u, m.s, p, m.p_rod)
    with pytest.raises(ExperimentError, match=r"sample 17: column p_cap is inf"):
        load(write(bad, tmp_path / "d.h5"))


def test_too_few_samples_and_missing_file(tmp_path):
    with pytest.raises(ExperimentError, match=r"3 samples; at least 10"):
        load(_csv(tmp_path, GOOD_HEADER, GOOD_UNITS, _rows(3)))
    with pytest.raises(ExperimentError, match=r"no such file"):
        load(tmp_path / "absent.csv")


def test_units_table_covers_every_column():
    assert set(UNITS) == {"time", "u", "s", "p_cap", "p_rod", "p_supply"}


def test_cli_reports_bad_data_on_one_line(tmp_path, capsys, repo_root):
    rows = _rows()
    rows[2] = "0.002,1e-5,0,nan,4e6"
    path = _csv(tmp_path, GOOD_HEADER, GOOD_UNITS, rows)
    config = str(repo_root / "configs" / "synth.yaml")
    out_dir = tmp_path / "out"
    code = main(["validate", config, "--data", str(path), "-o", str(out_dir)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "line 6: column p_cap is nan" in err
    assert not out_dir.exists()  # nothing half-written


def _synth_yaml(tmp_path, old: str, new: str):
    text = (ROOT / "configs" / "synth.yaml").read_text()
    assert old in text
    path = tmp_path / "synth.yaml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("coulomb:", "colomb:", r"synth.friction.colomb: unknown key"),
        ("s: [-0.05, 0.05]", "s: [0.05, -0.05]", r"synth.ranges: .*s: a range needs"),
        ("leakage: 2.0e-13", "leakage: -1.0", r"synth.leakage: .*greater than or equal to 0"),
        ("kind: multisine", "kind: square", r"synth.experiments.crossval.input"),
    ],
)
def test_synth_config_errors_name_the_key(tmp_path, old, new, message):
    with pytest.raises(ConfigError, match=message):
        load_synth_config(_synth_yaml(tmp_path, old, new))


def test_synth_command_refuses_an_unknown_experiment(tmp_path, capsys):
    config = str(ROOT / "configs" / "synth.yaml")
    code = main(["synth", config, "-o", str(tmp_path / "x.csv"), "--experiment", "nope"])
    err = capsys.readouterr().err
    assert code == 2 and "no experiment 'nope'" in err and err.count("\n") == 1
    assert not (tmp_path / "x.csv").exists()
