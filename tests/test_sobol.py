"""Sobol indices of the FIT (`cylsweep.analysis.sobol`, `cylsweep sobol`).

The estimator is checked against a function whose indices are known in closed form (the
Ishigami function, the standard test of global sensitivity); the command on a real result
file for what it writes, reuses and refuses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cli_helpers import COARSE, cli, cli_json
from cylsweep.analysis import sobol
from cylsweep.errors import AnalysisError

A_ISHIGAMI, B_ISHIGAMI = 7.0, 0.1


def ishigami(x: np.ndarray) -> np.ndarray:
    return (
        np.sin(x[:, 0])
        + A_ISHIGAMI * np.sin(x[:, 1]) ** 2
        + B_ISHIGAMI * x[:, 2] ** 4 * np.sin(x[:, 0])
    )


def ishigami_exact() -> dict[str, tuple[float, float]]:
    """(S1, ST) per input, from the function's variance decomposition (Ishigami & Homma 1990)."""
    a, b, pi = A_ISHIGAMI, B_ISHIGAMI, math.pi
    v1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    v = v1 + v2 + v13
    return {"x1": (v1 / v, (v1 + v13) / v), "x2": (v2 / v, v2 / v), "x3": (0.0, v13 / v)}


def test_the_indices_of_the_ishigami_function_are_its_known_ones():
    got = sobol.indices(ishigami, np.array([[-math.pi, math.pi]] * 3), ["x1", "x2", "x3"], 2048)
    for name, (s1, st) in ishigami_exact().items():
        g = got[name]
        assert abs(g["S1"] - s1) < max(3 * g["S1_conf"], 0.03), (name, g, s1)
        assert abs(g["ST"] - st) < max(3 * g["ST_conf"], 0.03), (name, g, st)
        assert 0 < g["S1_conf"] < 0.1 and 0 < g["ST_conf"] < 0.1
    assert got["points"] == 2048 * 5 and got["blocks_undefined"] == 0


def test_a_block_with_an_undefined_value_is_left_out_whole():
    """NaN where x1 > 2.5 (about a tenth of the box): those blocks go, the rest still gives
    finite indices, and the counts add up."""

    def partly(x):
        y = ishigami(x)
        return np.where(x[:, 0] > 2.5, np.nan, y)

    got = sobol.indices(partly, np.array([[-math.pi, math.pi]] * 3), ["x1", "x2", "x3"], 256)
    assert got["blocks_used"] + got["blocks_undefined"] == 256
    # a block holds 5 points with x1 from two base samples: P(some x1 > 2.5) ≈ 1 - 0.9^2
    assert 0.05 < got["blocks_undefined"] / 256 < 0.4
    assert all(np.isfinite(got[n][k]) for n in ("x1", "x2", "x3") for k in ("S1", "ST"))


@pytest.mark.parametrize("base", [0, 6, 100])
def test_a_base_that_is_not_a_power_of_two_is_refused_in_one_line(base):
    with pytest.raises(AnalysisError, match="power of two"):
        sobol.indices(ishigami, np.array([[0, 1]] * 3), ["a", "b", "c"], base)


def test_the_command_writes_the_indices_reuses_them_and_refuses_bad_input(tmp_path, capsys):
    out = cli_json(capsys, "sobol", COARSE, "-o", str(tmp_path), "--base", "8", "--json")
    written = json.loads((tmp_path / "sobol_min.json").read_text())["value"]
    assert out == written
    assert written["coordinates"] == ["log10 D*", "A*", "log10 P*"]
    for entry in written["inputs"]:
        ind = entry["indices"]
        assert ind["points"] == 8 * 5
        for name in written["coordinates"]:
            assert np.isfinite(ind[name]["S1"]) and ind[name]["ST_conf"] >= 0
    stamp = (tmp_path / "sobol_min.json").stat().st_mtime_ns
    ran = cli(capsys, "sobol", COARSE, "-o", str(tmp_path), "--base", "8")
    assert ran.rc == 0 and "Sobol indices of the FIT (min)" in ran.out
    assert (tmp_path / "sobol_min.json").stat().st_mtime_ns == stamp  # reused, not re-solved
    bad = cli(capsys, "sobol", COARSE, "-o", str(tmp_path / "b"), "--base", "100")
    assert bad.rc == 2 and len(bad.err.strip().splitlines()) == 1 and "power of two" in bad.err
    assert not (tmp_path / "b").exists()
