"""The analysis commands end to end, in-process, on one tiny sweep made once for the module.

`cylsweep.cli.main` runs `run`, `fitmap`, `worst`, `certify` and `report` in this process, so
the JIT-compiled kernels are shared between the steps (and the steps share one output
directory, so later ones reuse the cached certificate and search). Every number the commands
print is checked against the HDF5 file read with h5py, against hand reasoning, or against
independent single-model solves (`cylsweep.simulate`) and the sampled FIT (`fit_ratio`).
"""

import base64
import json
import os
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
import yaml

import cylsweep as cs
from browser import chromium_path, is_blank, render
from cli_helpers import cli
from cylsweep.analysis import responses
from cylsweep.analysis.commands import Session
from cylsweep.analysis.evaluate import PointEvaluator
from cylsweep.analysis.responses import DENSE_SAMPLES
from cylsweep.cli.main import main
from cylsweep.model.equations import CHANNELS, MODELS
from cylsweep.model.params import EXPERIMENT_THETA, Theta
from cylsweep.solve.fit import fit_ratio
from cylsweep.solve.status import Status
from cylsweep.store.reader import load
from sweep_helpers import read_arrays, read_attrs

#: No warning leaks from numpy (or anything else computing) into an analysis command.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

NAME = "<script>alert(1)</script>"
ESCAPED_NAME = "&lt;script&gt;alert(1)&lt;/script&gt;"
FREQ = 0.15
T_U = 1 / FREQ  # one period
SAMPLES = 100
CHOICES = (*CHANNELS, "min")
WORST_KEYS = {"D", "A", "P", "input", "channel", "fit"}
SETTINGS = cs.SolverSettings(method="tsit5", rtol=1e-8, atol=1e-10, max_steps=100000)

JOB = {
    "name": NAME,
    "models": ["conventional", "proposed"],
    # P* = 10^-2.5 and 10^-0.5: the FIT is above 90 % at the small P*, below at the large one
    "grid": {
        "D": {"logspace": [-2, 0], "num": 2},
        "A": {"linspace": [0.6, 1.0], "num": 2},
        "P": {"logspace": [-2.5, -0.5], "num": 2},
    },
    "inputs": [{"kind": "sine", "amplitude": 0.01, "frequency": FREQ}],
    "duration": {"periods": 1},
    "samples": SAMPLES,
    "initial_state": "balanced",
    "solver": {
        "method": "tsit5",
        "rtol": 1.0e-8,
        "atol": 1.0e-10,
        "max_steps": 100000,
        "fallback": None,  # no stiff fallback: one kernel less to compile
    },
    "tile_size": 8,
}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    directory = tmp_path_factory.mktemp("analysis")
    h5 = directory / "tiny.h5"
    job = directory / "tiny.yaml"
    job.write_text(yaml.safe_dump({**JOB, "output": str(h5)}, sort_keys=False))
    assert main(["run", str(job), "-q"]) == 0
    data = read_arrays(h5, ("fit", "status", "t_e", "t_fit", "done", "D", "A", "P"))
    attrs = read_attrs(h5, "fit_reference", "fit_candidate")
    assert data["done"].all()
    data["fit"] = np.where(data["done"][..., None].astype(bool), data["fit"], np.nan)
    return SimpleNamespace(dir=directory, h5=h5, out=directory / "out", attrs=attrs, **data)


def own_values(sweep, channel):
    """(input, D, A, P) FIT of a channel, or the minimum over the channels, from h5py."""
    if channel == "min":
        finite = np.where(np.isfinite(sweep.fit), sweep.fit, np.inf).min(axis=-1)
        return np.where(np.isfinite(finite), finite, np.nan)
    return sweep.fit[..., CHANNELS.index(channel)]


def own_argmin(sweep, channel):
    v = own_values(sweep, channel)
    return tuple(int(k) for k in np.unravel_index(int(np.nanargmin(v)), v.shape))


def sampled_fit(d, a, p, initial, t_fit, n):
    """The sampled FIT over [0, t_fit] from independent single-model solves, and the solves."""
    sims = {
        m: cs.simulate(
            m,
            cs.ThetaStar(d, a, p),
            cs.Sine(0.01, FREQ),
            duration=T_U,
            samples=n,
            initial=initial,
            settings=SETTINGS,
        )
        for m in MODELS
    }
    ref, cand = sims["conventional"].outputs, sims["proposed"].outputs
    t = sims["conventional"].t

    def fit_over(end):
        mask = (t <= end) & np.all(np.isfinite(ref) & np.isfinite(cand), axis=-1)
        return np.asarray(fit_ratio(ref, cand, mask)[0])

    return fit_over, sims


#: Samples of the independent solves: (SAMPLES - 1) * 243 + 1, so every 243rd one falls on a
#: sample time of the sweep.
DENSE = (SAMPLES - 1) * 243 + 1


def sampling_tolerance(fit, t_fit):
    """How far the sampled FIT over [0, T_e] may be from the continuous one.

    fit_ratio's norms are Riemann sums with step dt of the integrals the sweep carries, and
    the window ends at the last sample before T_e: relative errors of order dt / T_e in both
    norms, which move FIT = 100 (1 - sqrt(E/V)) by about (100 - FIT) dt / T_e. A factor 10
    covers how much the integrands vary; 0.002 % covers two independent solves at rtol 1e-8
    (the certificate finds changes of ~1e-5 % at 100x tighter tolerances).
    """
    dt = T_U / (DENSE - 1)
    return 0.002 + 10 * (100 - np.asarray(fit)) * dt / t_fit


# --- fitmap ----------------------------------------------------------------------------------


def test_fitmap_writes_maps_and_a_summary_that_agrees_with_the_file(sweep, capsys):
    rc, out, err = cli(
        capsys, "fitmap", sweep.h5, "-o", sweep.out, "--sample", 4, "--format", "png,svg"
    )
    assert rc == 0, err
    assert "numerical FIT uncertainty ≤" in out
    summary = json.loads((sweep.out / "fitmap_summary.json").read_text())
    expected = {f"fitmap_{c}_input0.{ext}" for c in CHOICES for ext in ("png", "svg")}
    assert {p.rsplit("/", 1)[-1] for p in summary["figures"]} == expected
    for c in CHOICES:
        png = sweep.out / f"fitmap_{c}_input0.png"
        svg = sweep.out / f"fitmap_{c}_input0.svg"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert not is_blank(png), png
        root = ET.parse(svg).getroot()
        assert root.tag.endswith("svg")
        assert len(list(root.iter())) > 50  # a drawing, not an empty document
    nontrivial = 0
    for c in CHOICES:
        v = own_values(sweep, c)
        defined = v[np.isfinite(v)]
        fraction = float(np.mean(defined > 90.0))
        nontrivial += 0 < fraction < 1
        for stats in (summary["inputs"][0]["channels"][c], summary["all_inputs"][c]):
            assert stats["points"] == v.size
            assert stats["defined"] == defined.size
            assert stats["fraction_above_90"] == pytest.approx(fraction, abs=1e-12), c
            assert stats["min"] == pytest.approx(defined.min(), rel=1e-12)
            assert stats["median"] == pytest.approx(np.median(defined), rel=1e-12)
            assert stats["max"] == pytest.approx(defined.max(), rel=1e-12)
            # every FIT of this sweep is defined, and the summary says so
            assert stats["undefined"] == {} and stats.get("partly_undefined", {}) == {}, c
    assert nontrivial >= 1  # the grid straddles 90 %, so the fractions could have been wrong
    completed = np.all(sweep.status == int(Status.COMPLETED), axis=0)
    assert summary["exists_whole_period"] == pytest.approx(completed.mean())
    text = (sweep.out / "fitmap_summary.txt").read_text()
    assert "numerical FIT uncertainty ≤" in text
    assert "over the points with a defined FIT" in text and " undefined (" not in text


# --- worst -----------------------------------------------------------------------------------


def check_grid_worst(sweep, g, channel):
    i, d, a, p = own_argmin(sweep, channel)
    assert set(g) >= WORST_KEYS
    assert g["channel"] == channel
    assert (g["input"], g["D"], g["A"], g["P"]) == (
        i,
        pytest.approx(sweep.D[d], rel=1e-12),
        pytest.approx(sweep.A[a], rel=1e-12),
        pytest.approx(sweep.P[p], rel=1e-12),
    )
    assert g["fit"] == pytest.approx(own_values(sweep, channel)[i, d, a, p], rel=1e-12)
    assert g["fit"] == pytest.approx(np.nanmin(own_values(sweep, channel)), rel=1e-12)
    for m, model in enumerate(MODELS):
        assert g["status"][model] == Status(int(sweep.status[m, i, d, a, p])).label


def check_refined(sweep, r, g, channel):
    assert set(r) >= WORST_KEYS
    assert r["channel"] == channel and r["input"] == g["input"]
    # The search starts at grid points and moves only to lower values; 1e-9 % allows for the
    # round trip of the grid point through log10 and back.
    # The refined search solves points alone; a grid point was solved in its tile's groups,
    # which moves its FIT within the tolerances (docs/architecture.md, `group`).
    assert r["fit"] <= g["fit"] + 1e-6
    for axis in ("D", "A", "P"):
        values = getattr(sweep, axis)
        assert values.min() * (1 - 1e-12) <= r[axis] <= values.max() * (1 + 1e-12), axis
    channels = r["fit_channels"]
    if channel == "min":
        assert r["fit"] == pytest.approx(min(channels.values()), rel=1e-12)
    else:
        assert r["fit"] == pytest.approx(channels[channel], rel=1e-12)


def test_worst_json_grid_and_refined_worst(sweep, capsys):
    rc, out, err = cli(capsys, "worst", sweep.h5, "-o", sweep.out, "--sample", 4, "--json")
    assert rc == 0, err
    data = json.loads(out)  # exactly one JSON object on stdout
    assert isinstance(data, dict)
    g, r = data["grid_worst"], data["refined_worst"]
    check_grid_worst(sweep, g, "min")
    check_refined(sweep, r, g, "min")
    # the gradient search, from the same starts, is reported beside the compass search
    for entry in data["per_input"]:
        check_refined(sweep, entry["gradient_worst"], entry["grid_worst"], "min")
        assert entry["gradient_worst"]["source"] == "gradient search"
        c = entry["comparison"]
        assert c["gradient_solves"] == entry["gradient_worst"]["search"]["solves"] > 0
        assert c["compass_solves"] == entry["refined_worst"]["search"]["evaluations"]
        assert c["fit_difference"] == pytest.approx(
            entry["gradient_worst"]["fit"] - entry["refined_worst"]["fit"], rel=1e-12
        )
        assert c["agree"] == (abs(c["fit_difference"]) <= 0.01 and c["distance_in_grid_cells"] <= 1)
    assert data["gradient_worst"]["fit"] == min(
        e["gradient_worst"]["fit"] for e in data["per_input"]
    )
    assert np.isfinite(data["max_displacement_error_mm"])
    assert data["max_displacement_error_mm"] >= 0
    figures = [Path(f) for f in data["figures"]]
    assert {f.suffix for f in figures} == {".png"}  # SVG only on request
    for f in figures:
        assert f.parent == sweep.out and f.is_file()
        if f.suffix == ".png":
            assert not is_blank(f)
        else:
            assert ET.parse(f).getroot().tag.endswith("svg")

    # The refined record is the FIT at its reported point: compare with independent
    # single-model solves there, sampled densely over its [0, T_e].
    assert r["t_fit"] == pytest.approx(min(r["t_e"].values()), rel=1e-12)
    fit_over, _ = sampled_fit(r["D"], r["A"], r["P"], "balanced", r["t_fit"], DENSE)
    mine = fit_over(r["t_fit"])
    stored = np.array([r["fit_channels"][c] for c in CHANNELS])
    tol = sampling_tolerance(stored, r["t_fit"])
    assert np.all(np.abs(mine - stored) <= tol), (mine - stored, tol)


def test_worst_of_one_channel(sweep, capsys):
    rc, out, err = cli(
        capsys,
        "worst",
        sweep.h5,
        "-o",
        sweep.out,
        "--sample",
        4,
        "--json",
        "--channel",
        "s",
        "--format",
        "svg,png",
        "--no-gradient",
    )
    assert rc == 0, err
    data = json.loads(out)
    assert "gradient_worst" not in data and "gradient_worst" not in data["per_input"][0]
    check_grid_worst(sweep, data["grid_worst"], "s")
    check_refined(sweep, data["refined_worst"], data["grid_worst"], "s")
    figures = sorted(Path(f) for f in data["figures"])
    assert [f.name for f in figures] == ["worst_s_responses.png", "worst_s_responses.svg"]
    assert not is_blank(figures[0])
    assert ET.parse(figures[1]).getroot().tag.endswith("svg")
    # PNG alone again: the SVG, no longer drawn, goes
    rc, out, err = cli(
        capsys, "worst", sweep.h5, "-o", sweep.out, "--sample", 4, "--channel", "s", "--no-gradient"
    )
    assert rc == 0, err
    assert figures[0].is_file() and not figures[1].exists()


# --- certify ---------------------------------------------------------------------------------


def test_worst_again_solves_nothing_and_the_report_draws_nothing(sweep, monkeypatch):
    """The search and the dense responses are cached; the report reuses the figure drawn
    for the same file, point, θ and uncertainty (issue 24, item 2)."""
    first = Session(sweep.h5, sweep.out).worst(sample=4)
    solves, draws = [], []
    call = PointEvaluator.__call__
    monkeypatch.setattr(
        PointEvaluator,
        "__call__",
        lambda self, *a, **k: solves.append(k.get("samples")) or call(self, *a, **k),
    )
    draw = responses.draw
    monkeypatch.setattr(responses, "draw", lambda *a: draws.append(a) or draw(*a))

    again = Session(sweep.h5, sweep.out).worst(sample=4)
    assert (solves, len(draws)) == ([], 1)  # drawn again: the command was asked to
    assert again == first
    figure = sweep.out / "worst_min_responses.png"
    stamp = figure.stat().st_mtime_ns
    reused = Session(sweep.h5, sweep.out).worst(sample=4, reuse=True)
    assert (solves, len(draws)) == ([], 1) and figure.stat().st_mtime_ns == stamp
    assert reused == first

    # other units: drawn again, solved not; the displacement error scales with L
    theta = EXPERIMENT_THETA
    longer = Theta(**{**theta.as_dict(), "L": 2 * theta.as_dict()["L"]})
    other = Session(sweep.h5, sweep.out).worst(sample=4, theta=longer, reuse=True)
    assert (solves, len(draws)) == ([], 2)
    assert other["max_displacement_error_mm"] == pytest.approx(
        2 * first["max_displacement_error_mm"], rel=1e-12
    )
    # a figure changed since it was drawn is drawn again
    later = figure.stat().st_mtime_ns + 10**9
    os.utime(figure, ns=(later, later))
    Session(sweep.h5, sweep.out).worst(sample=4, theta=longer, reuse=True)
    assert len(draws) == 3
    # without the dense responses, the point is re-solved densely, and agrees
    (sweep.out / "worst_min_dense.json").unlink()
    assert Session(sweep.h5, sweep.out).worst(sample=4) == first
    assert solves == [DENSE_SAMPLES]


def test_certify_json(sweep, capsys):
    rc, out, err = cli(capsys, "certify", sweep.h5, "-o", sweep.out, "--sample", 4, "--json")
    assert rc == 0, err
    cert = json.loads(out)
    locations = cert["sample"]["locations"]
    assert cert["sample"]["points"] == len(locations) == 4 + 1  # sample + the grid worst
    keys = [(loc["input"], loc["D"], loc["A"], loc["P"]) for loc in locations]
    assert len(set(keys)) == len(keys)
    i, d, a, p = own_argmin(sweep, "min")
    worst = (i, sweep.D[d], sweep.A[a], sweep.P[p])
    assert any(np.allclose(k, worst, rtol=1e-12) for k in keys)
    own_min = own_values(sweep, "min")
    for loc in locations:
        d = int(np.argmin(np.abs(sweep.D - loc["D"])))
        a = int(np.argmin(np.abs(sweep.A - loc["A"])))
        p = int(np.argmin(np.abs(sweep.P - loc["P"])))
        assert (loc["D"], loc["A"], loc["P"]) == pytest.approx(
            (sweep.D[d], sweep.A[a], sweep.P[p]), rel=1e-12
        )  # a grid point
        assert loc["fit_min"] == pytest.approx(own_min[loc["input"], d, a, p], rel=1e-12)

    t, m = cert["tighter"], cert["matlab"]
    assert t["tolerances"]["rtol"] == pytest.approx(1e-10)  # 100x tighter than the sweep
    assert t["max"] < 0.01  # the sweep ran at rtol 1e-8: well below 1 %
    assert cert["uncertainty"] == t["max"]
    for stats in (t, m):
        assert 0 <= stats["p95"] <= stats["max"]
        assert stats["undefined_changes"] >= 0 and stats["existence_changes"] >= 0
        for c in CHOICES:
            entry = stats["per_channel"][c]
            assert 0 <= entry["p95"] <= entry["max"] <= stats["max"] * (1 + 1e-12)
        # max is over all points and channels, so it bounds each point's change of the min
        for loc, again in zip(locations, stats["fit_min"], strict=True):
            assert abs(again - loc["fit_min"]) <= stats["max"] * (1 + 1e-12) + 1e-15
    assert t["existence_changes"] == 0
    assert "numerical FIT uncertainty ≤" in cert["verdict"]


def test_certify_reports_its_stages_and_every_point_it_re_solves(sweep, tmp_path):
    from cylsweep.analysis.commands import Session
    from cylsweep.progress import Callbacks

    stages, solved = [], []
    meter = Callbacks(on_stage=stages.append, on_solved=solved.append)
    session = Session(sweep.h5, tmp_path, progress=meter)
    cert = session.certify(size=2)
    points = cert["sample"]["points"]
    assert stages == [
        f"certificate: {points} points at 100x tighter tolerances",
        f"certificate: {points} points at MATLAB-default-like tolerances",
    ]
    assert sum(solved) == 2 * points  # each point once per tolerance
    session.certify(size=2)  # from the cache: nothing re-solved, and it says so
    assert sum(solved) == 2 * points
    assert stages[2:] == ["certificate: reused from certificate.json"]


# --- report ----------------------------------------------------------------------------------


def test_report_is_one_self_contained_escaped_page(sweep, capsys, tmp_path):
    html = sweep.out / "report.html"
    # the maps that fitmap drew (in an earlier test) are embedded as they are, not redrawn
    maps = {p: p.stat().st_mtime_ns for p in sweep.out.glob("fitmap_*_input0.*")}
    rc, out, err = cli(capsys, "report", sweep.h5, "-o", html, "--sample", 4, "--sobol-base", 8)
    assert rc == 0, err
    assert {p: p.stat().st_mtime_ns for p in maps} == maps
    assert str(html) in out
    text = html.read_text(encoding="utf-8")
    assert "Which parameter drives the loss" in text and "first order S1" in text
    assert (sweep.out / "sobol_min.json").is_file()
    assert text.lstrip().startswith("<!DOCTYPE html>")
    assert not re.search(r"https?://", text)
    assert NAME not in text
    assert ESCAPED_NAME in text
    assert "<script" not in text.lower()
    assert "numerical FIT uncertainty ≤" in text
    links = re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', text)
    images = re.findall(r'<img[^>]*\ssrc="([^"]*)"', text)
    assert len(images) >= len(CHOICES) + 1  # the heatmaps and the worst-case responses
    assert all(link.startswith("data:") for link in links)
    for uri in images:
        head, payload = uri.split(",", 1)
        assert head == "data:image/png;base64"
        assert base64.b64decode(payload)[:8] == b"\x89PNG\r\n\x1a\n"
    if chromium_path() is None:
        pytest.skip("Chromium not installed: page not rendered")
    shot = tmp_path / "report.png"
    messages = render(html, shot)
    assert messages == []
    assert not is_blank(shot)


# --- T_e when a model leaves its domain early ----------------------------------------------


def test_fit_window_is_the_earlier_end_of_existence(sweep):
    """With the seed's initial state the cap pressure reaches zero at large P* and small A*.
    Two points of the fixture's job, re-solved with initial_state: paper:
    (1, 0.2, 10^-0.5): the conventional model leaves, the proposed one completes;
    (0.01, 0.3, 10^-0.5): both leave, the proposed one first."""
    # the stored sweep: T_e = the earlier t_e everywhere
    np.testing.assert_array_equal(sweep.t_fit, sweep.t_e.min(axis=0))
    assert sweep.attrs["fit_reference"] == "conventional"

    rf = load(sweep.h5)
    job = rf.job.model_copy(update={"initial_state": "paper"})
    points = np.array([(1.0, 0.2, 10**-0.5), (0.01, 0.3, 10**-0.5)])
    ev = PointEvaluator(job)(0, *points.T)
    conv, prop = MODELS.index("conventional"), MODELS.index("proposed")

    assert Status(int(ev.status[0, conv])).is_left_domain
    assert ev.status[0, prop] == Status.COMPLETED
    assert ev.t_e[0, conv] < 0.9 * T_U and ev.t_e[0, prop] == pytest.approx(T_U)
    assert Status(int(ev.status[1, conv])).is_left_domain
    assert Status(int(ev.status[1, prop])).is_left_domain
    assert ev.t_e[1, prop] < 0.99 * ev.t_e[1, conv]
    for k in range(2):
        assert ev.t_fit[k] == ev.t_e[k].min()

    for k, (d, a, p) in enumerate(points):
        fit_over, sims = sampled_fit(d, a, p, "paper", ev.t_fit[k], DENSE)
        for m, model in enumerate(MODELS):
            sim = sims[model]
            # each model keeps its own status and t_e (the two models' t_e differ by a factor
            # 3 at point 0 and by 6 % at point 1; independent solves at rtol 1e-8 agree on
            # them to ~1e-8, and on the trajectories to ~3e-7 of their peaks)
            assert ev.status[k, m] == sim.status, (k, model)
            assert ev.t_e[k, m] == pytest.approx(sim.t_e, rel=1e-6), (k, model)
            # and its own trajectory: NaN after its t_e only, equal to the single solve (for
            # the survivor also after T_e, where the pair solve continues it alone)
            y = ev.samples[k, m]
            assert np.all(np.isfinite(y[ev.times < ev.t_e[k, m] * (1 - 1e-9)]))
            assert np.all(np.isnan(y[ev.times > ev.t_e[k, m] * (1 + 1e-9)]))
            ref = sim.outputs[::243]
            np.testing.assert_allclose(sim.t[::243], ev.times, rtol=1e-12, atol=1e-12)
            both = np.isfinite(y[:, 0]) & np.isfinite(ref[:, 0])
            peak = np.max(np.abs(ref[both]), axis=0)
            assert np.all(np.max(np.abs(y[both] - ref[both]), axis=0) <= 1e-5 * peak), model
        mine = fit_over(ev.t_fit[k])
        tol = sampling_tolerance(ev.fit[k], ev.t_fit[k])
        assert np.all(np.abs(mine - ev.fit[k]) <= tol), (k, mine - ev.fit[k], tol)
        # the check can tell windows apart: 5 % shorter moves some channel beyond it
        shorter = fit_over(0.95 * ev.t_fit[k])
        assert np.any(np.abs(shorter - ev.fit[k]) > tol), k


# --- bad input -------------------------------------------------------------------------------


def _copy(sweep, path, edit):
    shutil.copy(sweep.h5, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def _no_fit_yet(f):
    f["done"][...] = 0


def _without(name):
    def edit(f):
        del f[name]

    return edit


def _foreign(path):
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(5.0)
        f.attrs["title"] = "something else"
    return path


BAD_FILES = {
    "missing": (lambda s, p: p, "no such file"),
    "text": (lambda s, p: (p.write_text("not a result\n"), p)[1], "not an HDF5 file"),
    "foreign": (lambda s, p: _foreign(p), "not one written by `cylsweep run`"),
    "no-fit-yet": (lambda s, p: _copy(s, p, _no_fit_yet), "no finished point"),
    "fit-deleted": (lambda s, p: _copy(s, p, _without("fit")), "(no fit)"),
}
COMMANDS = ("fitmap", "worst", "certify", "report")


def _refused(capsys, tmp_path, command, results, out_dir):
    """Run `command` on a bad file; check exit 2, one line naming it, nothing written."""
    before = sorted(p.name for p in tmp_path.iterdir())
    if command == "report":
        args = [command, results, "-o", out_dir / "report.html"]
    else:
        args = [command, results, "-o", out_dir, "--sample", 4]
    rc, _, err = cli(capsys, *args)
    lines = err.strip().splitlines()
    assert rc == 2
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith(f"cylsweep {command}: error: ")
    assert not out_dir.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert not (tmp_path / "results").exists()  # nor the default output directory
    return lines[0]


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("kind", list(BAD_FILES))
def test_bad_result_file_is_refused_in_one_line(
    sweep, capsys, tmp_path, monkeypatch, kind, command
):
    make, message = BAD_FILES[kind]
    results = make(sweep, tmp_path / f"{kind}.h5")
    monkeypatch.chdir(tmp_path)
    line = _refused(capsys, tmp_path, command, results, tmp_path / "out")
    assert message in line
    assert str(results) in line


@pytest.mark.parametrize("command", ["fitmap", "report"])
@pytest.mark.parametrize("kind", list(BAD_FILES))
def test_bad_result_file_with_the_default_output_writes_nothing(
    sweep, capsys, tmp_path, monkeypatch, kind, command
):
    make, message = BAD_FILES[kind]
    results = make(sweep, tmp_path / f"{kind}.h5")
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    rc, _, err = cli(capsys, command, results)  # would write under results/<stem>/
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err
    assert message in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize(
    "name",
    [
        "fit",
        "status",
        "done",
        "D",
        "A",
        "P",
        "input_spec",
        "T_u",
        "fit_reason",
        "t_e",
        "t_fit",
        "solver_pass",
    ],
)
def test_result_file_missing_a_dataset_is_refused_in_one_line(
    sweep, capsys, tmp_path, monkeypatch, name
):
    results = _copy(sweep, tmp_path / "partial.h5", _without(name))
    monkeypatch.chdir(tmp_path)
    line = _refused(capsys, tmp_path, "certify", results, tmp_path / "out")
    assert f"(no {name})" in line


def test_unknown_channel_is_a_usage_error(sweep, capsys, tmp_path):
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["worst", str(sweep.h5), "-o", str(tmp_path / "out"), "--channel", "nonsense"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "nonsense" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("output", "page"),
    [
        (None, "results/tiny/report.html"),  # the default directory, as every analysis's
        ("out", "out/report.html"),  # -o DIR, as every command that writes several files
        ("out/sub", "out/sub/report.html"),
        ("out/index.html", "out/index.html"),  # a page's own name
        ("out/INDEX.HTM", "out/INDEX.HTM"),
    ],
)
def test_report_writes_into_a_directory_or_names_its_page(
    sweep, capsys, tmp_path, monkeypatch, output, page
):
    from cylsweep.analysis import report

    monkeypatch.chdir(tmp_path)
    asked = []
    monkeypatch.setattr(report, "write", lambda results, target, **kw: asked.append(target))
    rc, _, err = cli(capsys, "report", sweep.h5, *(["-o", output] if output else []))
    assert rc == 0, err
    assert [Path(a) for a in asked] == [Path(page)]


def test_report_into_a_file_that_is_not_a_directory_is_refused(sweep, capsys, tmp_path):
    taken = tmp_path / "notes.txt"
    taken.write_text("keep me\n")
    rc, _, err = cli(capsys, "report", sweep.h5, "-o", taken)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err
    assert "notes.txt" in lines[0] and "not a directory" in lines[0]
    assert taken.read_text() == "keep me\n"


def test_output_directory_that_is_a_file_is_refused(sweep, capsys, tmp_path):
    target = tmp_path / "taken"
    target.write_text("keep me\n")
    rc, _, err = cli(capsys, "certify", sweep.h5, "-o", target, "--sample", 1)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "not a directory" in lines[0]
    assert target.read_text() == "keep me\n"
