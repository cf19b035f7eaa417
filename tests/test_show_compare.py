"""`cylsweep show` (any point on demand) and `cylsweep compare` (two runs of one grid)."""

from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest

import cylsweep as cs
from cli_helpers import cli
from cylsweep.analysis.compare import compare
from cylsweep.analysis.show import point
from cylsweep.cli.main import main
from cylsweep.model.params import scales
from sweep_helpers import BASE, write_job


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The base job, and the same grid at 100 times looser tolerances."""
    directory = tmp_path_factory.mktemp("show")
    a = write_job(directory, "a")
    loose = {**BASE["solver"], "rtol": 1e-6, "atol": 1e-8}
    b = write_job(directory, "b", solver=loose)
    for path in (a, b):
        assert main(["run", str(path), "-q"]) == 0
    return a.with_suffix(".h5"), b.with_suffix(".h5"), directory


def test_show_at_a_grid_point_writes_its_stored_responses(runs, capsys, tmp_path):
    a, _, _ = runs
    ran = cli(
        capsys, "show", a, "--D", 0.01, "--A", 0.6, "--P", 0.01, "-o", tmp_path, "--csv", "--json"
    )
    assert ran.rc == 0, ran.err
    out = json.loads(ran.out)
    assert out["source"] == "stored" and out["D"] == 0.01 and out["A"] == 0.6
    csv_file = next(p for p in map(tmp_path.joinpath, out["files"]) if str(p).endswith(".csv"))
    with open(csv_file) as f:
        rows = list(csv.reader(f))
    header, values = rows[0], np.array(rows[1:], dtype=float)
    theta = cs.EXPERIMENT_THETA
    with h5py.File(a, "r") as f:
        d = int(np.argmin(abs(f["D"][...] - 0.01)))
        p = int(np.argmin(abs(f["P"][...] - 0.01)))
        stored = f["trajectories"][:, 0, d, 0, p]  # (model, sample, channel)
        t_star = f["time"][0]
    np.testing.assert_allclose(values[:, 0], t_star * float(scales(theta).time), rtol=1e-9)
    column = header.index("proposed_p_cap_MPa")
    expected = stored[1, :, 2] * float(theta.b) * 1e-6
    np.testing.assert_allclose(values[:, column], expected, rtol=1e-6, equal_nan=True)
    assert any(str(f).endswith(".png") for f in out["files"])


def test_a_point_solved_afresh_matches_the_stored_grid_point(runs):
    a, _, _ = runs
    stored = point(a, 0.01, 0.6, 0.01)
    solved = point(a, 0.01, 0.6, 0.01, solve=True)
    assert solved.source == "solved" and stored.source == "stored"
    assert solved.status == stored.status
    # The FIT is continuous in time, so the dense solve gives the stored values.
    # Solved alone, not in its tile's groups: the same within the tolerances (rtol 1e-8),
    # a few 1e-6 percentage points.
    np.testing.assert_allclose(solved.fit, stored.fit, rtol=0, atol=1e-4)


def test_show_off_the_grid_snaps_to_the_nearest_point_or_solves_exactly_there(runs, capsys):
    a, _, _ = runs
    near = point(a, 0.012, 0.62, 0.011)
    assert pytest.approx((0.01, 0.6, 0.01)) == (near.D, near.A, near.P)
    off = point(a, 0.05, 0.8, 0.01, solve=True)
    assert (off.D, off.A, off.P) == (0.05, 0.8, 0.01) and off.source == "solved"
    ran = cli(capsys, "show", a, "--D", 0.1, "--A", 0.6, "--P", 0.01, "--input", 3)
    assert ran.rc == 2 and "--input 3" in ran.err and len(ran.err.strip().splitlines()) == 1


def test_compare_of_a_file_with_itself_finds_no_change(runs):
    a, _, _ = runs
    out = compare(a, a)
    assert out["points_compared"] == 12
    for per_channel in out["fit"].values():
        assert all(s["max_abs"] == 0.0 for s in per_channel.values())
    assert out["status_changes"] == {"conventional": {}, "proposed": {}}


def test_compare_reports_the_change_of_fit_point_for_point(runs, capsys, tmp_path):
    a, b, _ = runs
    ran = cli(capsys, "compare", a, b, "-o", tmp_path, "--json")
    assert ran.rc == 0, ran.err
    out = json.loads(ran.out)
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        delta = fb["fit"][0, ..., 1] - fa["fit"][0, ..., 1]  # channel v
    label = next(iter(out["fit"]))
    assert out["fit"][label]["v"]["max_abs"] == pytest.approx(np.nanmax(abs(delta)))
    assert out["fit"][label]["v"]["median"] == pytest.approx(np.nanmedian(delta))
    assert out["fit"][label]["v"]["max_abs"] > 0  # looser tolerances move the FIT
    assert len(out["figures"]) == 2 and all((tmp_path / f).exists() or f for f in out["figures"])
    text = cli(capsys, "compare", a, b, "-o", tmp_path, "--overwrite")
    assert text.rc == 0 and "status changes, proposed" in text.out


def test_compare_says_first_how_the_two_runs_configs_differ(runs, capsys, tmp_path):
    a, b, _ = runs
    out = compare(a, b)
    # the output paths differ too, but A and B name them
    assert out["config_changes"] == [
        {"key": "solver.rtol", "a": 1e-08, "b": 1e-06},
        {"key": "solver.atol", "a": 1e-10, "b": 1e-08},
    ]
    ran = cli(capsys, "compare", a, b, "-o", tmp_path)
    assert ran.rc == 0, ran.err
    assert ran.out.splitlines()[2:5] == [
        "config: 2 keys differ (A → B)",
        "  solver.rtol: 1e-08 → 1e-06",
        "  solver.atol: 1e-10 → 1e-08",
    ]
    assert (
        json.loads(cli(capsys, "compare", a, a, "-o", tmp_path, "--json").out)["config_changes"]
        == []
    )


def test_compare_refuses_two_grids_in_one_line(runs, capsys, tmp_path):
    a, _, _ = runs
    other = write_job(tmp_path, "other", grid={**BASE["grid"], "P": {"values": [0.01]}})
    assert main(["run", str(other), "-q"]) == 0
    ran = cli(capsys, "compare", a, other.with_suffix(".h5"), "-o", tmp_path / "x")
    assert ran.rc == 2 and "different P* axes" in ran.err
    assert len(ran.err.strip().splitlines()) == 1 and not (tmp_path / "x").exists()
