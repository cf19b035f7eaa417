"""Points whose FIT is undefined are counted, by reason, in the summary and in `fitmap`: its
statistics are over the defined points, and nothing is dropped silently (issue 23, item 6).

Most tests edit a copy of the reference result file (2 inputs x 4 x 4 x 4 points, every FIT
defined); the last one sweeps real points whose reference is constant, at P* = 1e-9.
"""

import json
import shutil
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from cli_helpers import COARSE, cli, cli_json
from cylsweep.analysis import certificate, fitmap
from cylsweep.analysis.summary import format_summary, summarize
from cylsweep.model.equations import CHANNELS
from cylsweep.plumbing.figures import save
from cylsweep.solve.fit import FitReason
from cylsweep.store.reader import load
from sweep_helpers import read_arrays, write_job

P_CAP = CHANNELS.index("p_cap")
F = CHANNELS.index("f")
DONE = 128
#: What the edits of `edited` leave undefined, per channel and for "min" (see there).
UNDEFINED = {
    **{c: {"unresolved_integral": 1} for c in CHANNELS},
    "p_cap": {"constant_reference": 4, "unresolved_integral": 1},
    "f": {"not_finite": 1, "unresolved_integral": 1},
    "min": {"unresolved_integral": 1},
}
PARTLY = {"not_finite": 1, "constant_reference": 4}


@pytest.fixture
def edited(tmp_path, repo_root):
    """The reference file with, in input 0, p_cap of constant reference at the 4 points
    (D*, A* index 1, P* index 0) and every channel unresolved at one point; in input 1, one
    FIT of -inf flagged ok (as written before that was fixed) in f."""
    path = tmp_path / "edited.h5"
    shutil.copy(repo_root / COARSE, path)
    with h5py.File(path, "r+") as f:
        fit, reason = f["fit"][...], f["fit_reason"][...]
        assert np.isfinite(fit).all() and (reason == FitReason.OK).all()
        fit[0, :, 1, 0, P_CAP] = np.nan
        reason[0, :, 1, 0, P_CAP] = FitReason.CONSTANT_REFERENCE
        fit[0, 3, 3, 3, :] = np.nan
        reason[0, 3, 3, 3, :] = FitReason.UNRESOLVED_INTEGRAL
        fit[1, 0, 0, 0, F] = -np.inf
        f["fit"][...], f["fit_reason"][...] = fit, reason
    return path


def _line(text, name):
    return next(line for line in text.splitlines() if line.split()[:1] == [name])


def test_summary_counts_undefined_points_by_reason(edited):
    summary = summarize(edited)
    fit = read_arrays(edited, ("fit",))["fit"]
    for name, entry in summary["fit"].items():
        counts = entry["undefined"]
        assert counts == UNDEFINED[name], name
        assert entry["defined"] + sum(counts.values()) == DONE
        values = fit[..., CHANNELS.index(name)] if name != "min" else None
        if values is not None:  # the shares are over the defined points
            defined = values[np.isfinite(values)]
            assert entry["fraction_above_90"] == pytest.approx(np.mean(defined > 90))
            assert entry["min"] == pytest.approx(defined.min())
    assert summary["fit"]["min"]["partly_undefined"] == PARTLY
    assert summary["fit"]["min"]["defined"] == DONE - 1

    text = format_summary(summary)
    assert _line(text, "p_cap").endswith(
        "% of 123 defined; 5 undefined (constant reference 4, unresolved integral 1)"
    )
    assert "2 undefined (not finite 1, unresolved integral 1)" in _line(text, "f")
    assert _line(text, "min").endswith(
        "of 127 defined; 1 undefined (unresolved integral 1); "
        "5 partly undefined (not finite 1, constant reference 4)"
    )


def test_summary_of_a_file_with_every_fit_defined_says_nothing_undefined(repo_root):
    summary = summarize(repo_root / COARSE)
    for entry in summary["fit"].values():
        assert entry["defined"] == DONE and entry["undefined"] == {}
    assert summary["fit"]["min"]["partly_undefined"] == {}
    text = format_summary(summary)
    assert "undefined" not in text and text.count(f"of {DONE} defined") == len(summary["fit"])


def test_summary_of_a_channel_undefined_everywhere_counts_its_points(edited):
    with h5py.File(edited, "r+") as f:
        f["fit"][..., P_CAP] = np.nan
        f["fit_reason"][..., P_CAP] = FitReason.CONSTANT_REFERENCE
    summary = summarize(edited)
    assert summary["fit"]["p_cap"] == {
        "defined": 0,
        "undefined": {"constant_reference": DONE},
    }
    line = _line(format_summary(summary), "p_cap")
    assert line.endswith(f"undefined everywhere: {DONE} undefined (constant reference {DONE})")


def test_fitmap_summary_counts_undefined_points_per_input_and_overall(edited):
    s = fitmap.summary(load(edited))
    first, second = (e["channels"] for e in s["inputs"])
    assert first["p_cap"]["undefined"] == {"constant_reference": 4, "unresolved_integral": 1}
    assert first["p_cap"]["defined"] == 64 - 5 and first["p_cap"]["points"] == 64
    assert first["min"]["undefined"] == {"unresolved_integral": 1}
    assert first["min"]["partly_undefined"] == {"constant_reference": 4}
    assert second["f"]["undefined"] == {"not_finite": 1}
    assert second["min"]["undefined"] == {} and second["min"]["partly_undefined"] == {
        "not_finite": 1
    }
    for name, entry in s["all_inputs"].items():
        assert entry["undefined"] == UNDEFINED[name]
        assert entry["defined"] + sum(entry["undefined"].values()) == entry["points"] == DONE
    assert s["all_inputs"]["min"]["partly_undefined"] == PARTLY

    rows = [line for line in fitmap.format_summary(s).splitlines() if " p_cap " in line]
    assert rows[0].endswith("59  5 undefined (constant reference 4, unresolved integral 1)")
    assert rows[1].endswith(" 64")  # input 1: all defined, nothing more said
    assert rows[2].endswith("123  5 undefined (constant reference 4, unresolved integral 1)")


def _hatched(fig, gid):
    return sum(
        len(c.get_paths()) if gid == fitmap.UNDEFINED_GID else len(c.get_offsets())
        for ax in fig.axes
        for c in ax.collections
        if (c.get_gid() or "").startswith(f"{gid}-P")
    )


def test_fitmap_figures_hatch_and_caption_the_undefined_points(edited):
    rf = load(edited)
    norm = fitmap.colour_norm(rf)
    fig = fitmap.draw(rf, 0, "p_cap", norm, "")
    assert _hatched(fig, fitmap.UNDEFINED_GID) == 5
    assert _hatched(fig, fitmap.PARTLY_GID) == 0
    assert "hatched: FIT undefined at 5 of 64 done points (constant reference 4, " in (
        fig.get_suptitle()
    )
    fig = fitmap.draw(rf, 0, "min", norm, "")
    assert _hatched(fig, fitmap.UNDEFINED_GID) == 1
    assert _hatched(fig, fitmap.PARTLY_GID) == 4
    assert "some undefined at 4 points (constant reference 4)" in fig.get_suptitle()
    fig = fitmap.draw(rf, 1, "p_cap", norm, "")
    assert _hatched(fig, fitmap.UNDEFINED_GID) == 0
    assert "FIT defined at all 64 done points" in fig.get_suptitle()


def _quick_fitmap(monkeypatch):
    """`cylsweep fitmap` without the certificate's solves and with one map, of p_cap and input
    0, of the twelve (both slow, and covered by test_analysis_cli.py)."""

    def one_map(
        rf, out_dir, uncertainty, formats=("png",), maps=None, processes=None, progress=None
    ):
        fig = fitmap.draw(rf, 0, "p_cap", fitmap.colour_norm(rf), uncertainty)
        return save(fig, fitmap.figure_stem(out_dir, "p_cap", 0), formats)

    monkeypatch.setattr(certificate, "certify", lambda *a, **k: {"uncertainty": 0.01})
    monkeypatch.setattr(fitmap, "write_maps", one_map)


def test_fitmap_command_prints_stores_and_draws_the_counts(edited, tmp_path, capsys, monkeypatch):
    _quick_fitmap(monkeypatch)
    out_dir = tmp_path / "out"
    rc, out, err = cli(capsys, "fitmap", edited, "-o", out_dir, "--sample", 1, "--format", "svg")
    assert rc == 0, err
    stored = (out_dir / "fitmap_summary.txt").read_text()
    for text in (out, stored):
        assert "123  5 undefined (constant reference 4, unresolved integral 1)" in text
        assert "5 partly undefined (not finite 1, constant reference 4)" in text
    data = json.loads((out_dir / "fitmap_summary.json").read_text())
    assert data["all_inputs"]["p_cap"]["undefined"] == UNDEFINED["p_cap"]
    svg = ET.parse(out_dir / "fitmap_p_cap_input0.svg").getroot()
    ids = [e.get("id") for e in svg.iter() if (e.get("id") or "").startswith("fit-undefined")]
    assert ids == ["fit-undefined-P0", "fit-undefined-P3"]  # the P* slices that hold them
    words = " ".join(t for e in svg.iter() for t in (e.text, e.tail) if t)
    assert "FIT undefined at 5 of 64 done points" in words


def test_summary_command_counts_them(edited, capsys):
    data = cli_json(capsys, "summary", edited, "--json")
    assert data["fit"]["p_cap"]["undefined"] == UNDEFINED["p_cap"]
    rc, out, _ = cli(capsys, "summary", edited)
    assert rc == 0 and "5 undefined (constant reference 4, unresolved integral 1)" in out


def test_a_sweep_at_p_1e_9_counts_its_constant_references(tmp_path, capsys, monkeypatch):
    """With no input, the cylinder of A* = 1 stays at rest at P* = 1e-9: every channel of the
    reference is constant, so the FIT is undefined there; at A* = 0.05 it drifts off."""
    job = write_job(
        tmp_path,
        grid={"D": {"values": [1e-4, 10.0]}, "A": {"values": [0.05, 1.0]}, "P": {"values": [1e-9]}},
        inputs=[{"kind": "sine", "amplitude": 0.0, "frequency": 0.002}],
        duration={"periods": 1},
        samples=20,
        solver={
            "method": "tsit5",
            "rtol": 1e-8,
            "atol": 1e-10,
            "max_steps": 100000,
            "fallback": None,
        },
        tile_size=4,
    )
    rc, out, err = cli(capsys, "run", job, "-q")
    assert rc == 0, err
    h5 = tmp_path / "job.h5"
    data = read_arrays(h5, ("fit", "fit_reason", "done"))
    assert data["done"].all()
    constant = data["fit_reason"] == FitReason.CONSTANT_REFERENCE
    assert constant[:, :, 1].all() and not constant[:, :, 0].any()  # A* = 1, not 0.05
    assert np.isnan(data["fit"][constant]).all() and np.isfinite(data["fit"][~constant]).all()
    for name in (*CHANNELS, "min"):
        assert _line(out, name).endswith("of 2 defined; 2 undefined (constant reference 2)")
    summary = summarize(h5)
    assert summary["fit"]["min"]["undefined"] == {"constant_reference": 2}

    _quick_fitmap(monkeypatch)
    rc, out, err = cli(
        capsys, "fitmap", h5, "-o", tmp_path / "out", "--sample", 1, "--format", "png,svg"
    )
    assert rc == 0, err
    assert out.count("2  2 undefined (constant reference 2)") == 2 * len(summary["fit"])
    svg = ET.parse(tmp_path / "out" / "fitmap_p_cap_input0.svg").getroot()
    words = " ".join(" ".join(t for e in svg.iter() for t in (e.text, e.tail) if t).split())
    # (the title of a figure this narrow is wrapped to its width)
    assert "FIT undefined at 2 of 4 done points (constant reference 2)" in words
