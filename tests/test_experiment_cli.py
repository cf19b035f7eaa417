"""The three experiment commands end to end on the shipped example data, through the CLI."""

from __future__ import annotations

import json

import pytest

from cli_helpers import cli_json
from cylsweep.cli.main import main
from cylsweep.config.info import load_info_config
from cylsweep.model.equations import CHANNELS

SHIPPED = ("identification", "crossval")


@pytest.mark.parametrize("name", SHIPPED)
def test_synth_regenerates_the_shipped_data_bit_identically(
    tmp_path, capsys, repo_root, monkeypatch, name
):
    out = tmp_path / f"{name}.csv.gz"
    config = "configs/synth.yaml"
    summary = cli_json(
        capsys,
        "synth",
        str(repo_root / config),
        "-o",
        str(out),
        "--experiment",
        name,
        "--json",
    )
    assert summary["samples"] == 2001 and summary["sample_interval_s"] == pytest.approx(1e-3)
    shipped = repo_root / "results" / "experiment" / f"{name}.csv.gz"
    # The comment line names the config as given; write it as the shipped file did.
    regenerated = tmp_path / "same.csv.gz"
    monkeypatch.chdir(repo_root)
    assert main(["synth", config, "-o", str(regenerated), "--experiment", name]) == 0
    assert regenerated.read_bytes() == shipped.read_bytes()
    assert shipped.stat().st_size < 1_000_000


def test_validate_on_the_shipped_data(tmp_path, capsys, repo_root):
    data = repo_root / "results" / "experiment" / "crossval.csv.gz"
    out = cli_json(
        capsys,
        "validate",
        str(repo_root / "configs" / "synth.yaml"),
        "--data",
        str(data),
        "-o",
        str(tmp_path),
        "--json",
    )
    assert out["T_e_s"] == pytest.approx(2.0) and out["samples_in_fit"] == 2001
    assert out["p_supply_mean_Pa"] == pytest.approx(out["theta"]["P"], rel=1e-3)
    for model in ("conventional", "proposed"):
        assert out["models"][model]["status"] == "completed"
        fit = out["fit"][model]
        assert all(fit[c] is not None and fit[c] < 100 for c in CHANNELS)
        assert fit["s"] > 50  # friction and leakage, not a broken solve
    assert (tmp_path / "validation.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "validation.json").read_text())["fit"] == out["fit"]


def test_identify_on_the_richer_truth_and_cross_validate(tmp_path, capsys, repo_root, monkeypatch):
    from cylsweep.progress import Callbacks

    stages = []
    monkeypatch.setattr(
        "cylsweep.cli.commands.terminal_steps", lambda command: Callbacks(on_stage=stages.append)
    )
    config = repo_root / "configs" / "synth.yaml"
    data = repo_root / "results" / "experiment"
    out = cli_json(
        capsys,
        "identify",
        str(config),
        "--data",
        str(data / "identification.csv.gz"),
        "--free",
        "D,b,C",
        "--validate",
        str(data / "crossval.csv.gz"),
        "-o",
        str(tmp_path),
        "--json",
    )
    assert out["converged"]
    assert out["cost_final"] < out["cost_initial"]
    assert [s.split(" ")[0] for s in stages] == ["reading", "Levenberg–Marquardt", "validating"]
    assert f"({out['iterations']} steps)" in stages[-1]
    truth = load_info_config(config).theta
    # Coulomb friction acts on the nominal model like extra viscous damping.
    assert out["estimate"]["D"] > truth.D
    for name in ("D", "b", "C"):
        assert 0 < out["standard_error"][name] < out["estimate"][name]
    crossval = out["crossval_fit"]["proposed"]
    assert all(crossval[c] is not None for c in CHANNELS)
    assert crossval["s"] < 100 and crossval["v"] < 100  # friction matters there
    # The identified θ is a config that info and validate accept.
    identified = tmp_path / "identified.yaml"
    assert pytest.approx(out["estimate"]["D"]) == load_info_config(identified).theta.D
    info = cli_json(capsys, "info", identified, "--json")
    assert info["D_star"] > 0
    again = cli_json(
        capsys,
        "validate",
        str(identified),
        "--data",
        str(data / "crossval.csv.gz"),
        "-o",
        str(tmp_path / "v"),
        "--json",
    )
    assert again["fit"]["proposed"]["s"] == pytest.approx(crossval["s"], abs=1e-9)
