"""How `fitmap` draws (issue 24, item 1): formats on request, part of the maps, maps reused by
the report, drawn in worker processes that load no JAX, and figures that keep what they show.

The tests draw the reference file (2 inputs x 4 x 4 x 4 points) with the certificate's
solves left out (slow, and covered by test_analysis_cli.py).
"""

import io
import json
import logging
import shutil
import subprocess

import matplotlib.image
import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.contour import ContourSet

from browser import is_blank
from cli_helpers import COARSE, cli
from cylsweep.analysis import certificate, drawpool, fitmap, mapdraw
from cylsweep.analysis.commands import FIGURES_FILE, Session
from cylsweep.cli.progress import terminal_steps
from cylsweep.progress import Callbacks
from cylsweep.store.reader import CHANNEL_CHOICES, load

#: No warning leaks from numpy (or anything else computing) into an analysis command.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def no_solves(monkeypatch):
    """A certificate of 0.01 % without re-solving a point."""
    monkeypatch.setattr(certificate, "certify", lambda *a, **k: {"uncertainty": 0.01})


@pytest.fixture
def coarse(tmp_path, repo_root):
    path = tmp_path / "coarse.h5"
    shutil.copy(repo_root / COARSE, path)
    return path


def names(directory, pattern="fitmap_*_input*.*"):
    return sorted(p.name for p in directory.glob(pattern))


def expected(inputs, channels, formats):
    return sorted(f"fitmap_{c}_input{i}.{f}" for i in inputs for c in channels for f in formats)


def pixels(data: bytes) -> np.ndarray:
    return 255 * np.asarray(matplotlib.image.imread(io.BytesIO(data), format="png"))[..., :3]


# --- formats, and part of the maps -----------------------------------------------------------


def test_png_by_default_and_svg_on_request(coarse, tmp_path, capsys, no_solves):
    out = tmp_path / "out"
    rc, stdout, err = cli(capsys, "fitmap", coarse, "-o", out, "--input", "0")
    assert rc == 0, err
    assert names(out) == expected([0], CHANNEL_CHOICES, ["png"])
    assert f"{len(CHANNEL_CHOICES)} figures in {out}/" in stdout
    summary = json.loads((out / "fitmap_summary.json").read_text())
    assert sorted(p.rsplit("/", 1)[-1] for p in summary["figures"]) == names(out)
    assert len(summary["inputs"]) == 2  # the summary is of the whole file

    rc, _, err = cli(capsys, "fitmap", coarse, "-o", out, "--input", "0", "--format", "png,svg")
    assert rc == 0, err
    assert names(out) == expected([0], CHANNEL_CHOICES, ["png", "svg"])
    assert (out / "fitmap_min_input0.svg").read_bytes().lstrip().startswith(b"<?xml")

    rc, _, err = cli(capsys, "fitmap", coarse, "-o", out, "--channel", "min", "--format", "svg")
    assert rc == 0, err
    assert "fitmap_min_input1.svg" in names(out) and "fitmap_min_input1.png" not in names(out)


def test_input_and_channel_draw_only_those_maps(coarse, tmp_path, capsys, no_solves):
    out = tmp_path / "out"
    rc, _, err = cli(capsys, "fitmap", coarse, "-o", out, "--input", "1", "--channel", "s,min")
    assert rc == 0, err
    assert names(out) == expected([1], ["s", "min"], ["png"])
    for name in names(out):
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and not is_blank(out / name), name


@pytest.mark.parametrize(
    "option, value, words",
    [
        ("--input", "2", ["'2'", "choose from 0, 1"]),
        ("--input", "first", ["'first'", "choose from 0, 1"]),
        ("--input", ",", ["no input given", "0, 1"]),
        ("--channel", "pressure", ["'pressure'", ", ".join(CHANNEL_CHOICES)]),
        ("--format", "jpg", ["'jpg'", "choose from png, svg"]),
        ("--format", "png,pdf", ["'pdf'", "choose from png, svg"]),
    ],
)
def test_a_bad_choice_is_one_line_naming_the_valid_ones(
    coarse, tmp_path, capsys, no_solves, option, value, words
):
    out = tmp_path / "out"
    rc, _, err = cli(capsys, "fitmap", coarse, "-o", out, option, value)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"cylsweep fitmap: error: {option}")
    for word in words:
        assert word in lines[0]
    assert not out.exists()  # refused before any work


# --- the report's reuse ----------------------------------------------------------------------


def _drawn(monkeypatch):
    """The names of the maps `render_all` is asked to draw, call by call."""
    calls = []
    render_all = drawpool.render_all

    def counting(specs, formats, processes=None):
        calls.append([s.name for s in specs])
        return render_all(specs, formats, processes)

    monkeypatch.setattr(drawpool, "render_all", counting)
    return calls


def _stamps(directory):
    return {p.name: p.stat().st_mtime_ns for p in directory.glob("fitmap_*_input*.*")}


def test_the_report_reuses_the_maps_fitmap_drew(coarse, tmp_path, monkeypatch, no_solves):
    out = tmp_path / "out"
    calls = _drawn(monkeypatch)
    Session(coarse, out).fitmap(sample=1, formats=["png", "svg"], inputs=[0])
    assert len(calls[-1]) == len(CHANNEL_CHOICES)
    before = _stamps(out)

    # as the report asks: every map, PNG; input 0's are up to date, input 1's are drawn
    stats = Session(coarse, out).fitmap(sample=1, reuse=True)
    assert calls[-1] == [fitmap.figure_name(c, 1) for c in CHANNEL_CHOICES]
    assert {k: v for k, v in _stamps(out).items() if k in before} == before
    assert len(stats["figures"]) == 2 * len(CHANNEL_CHOICES)
    stats = Session(coarse, out).fitmap(sample=1, reuse=True)
    assert calls[-1] == []  # nothing drawn a third time
    assert names(out) == sorted([*before, *expected([1], CHANNEL_CHOICES, ["png"])])

    # a map whose file changed since is drawn again, and only that one
    (out / "fitmap_s_input0.png").write_bytes((out / "fitmap_v_input0.png").read_bytes())
    Session(coarse, out).fitmap(sample=1, reuse=True)
    assert calls[-1] == ["fitmap_s_input0"]
    # fitmap itself always draws
    Session(coarse, out).fitmap(sample=1, channels=["min"], inputs=["1"])
    assert calls[-1] == ["fitmap_min_input1"]


def test_maps_of_another_certificate_are_drawn_again_and_old_svgs_go(
    coarse, tmp_path, monkeypatch, no_solves
):
    out = tmp_path / "out"
    calls = _drawn(monkeypatch)
    Session(coarse, out).fitmap(sample=1, formats=["png", "svg"], channels=["min"])
    # PNG only, same key: the SVGs drawn beside them are still up to date, so they stay
    Session(coarse, out).fitmap(sample=1, channels=["min"])
    assert names(out) == expected([0, 1], ["min"], ["png", "svg"])
    record = json.loads((out / FIGURES_FILE).read_text())["value"]
    assert sorted(record["fitmap_min_input0"]) == ["png", "svg"]

    # another uncertainty (a changed sweep, another sample): the text of every map changes
    monkeypatch.setattr(certificate, "certify", lambda *a, **k: {"uncertainty": 0.02})
    Session(coarse, out).fitmap(sample=2, channels=["min"], reuse=True)
    assert calls[-1] == ["fitmap_min_input0", "fitmap_min_input1"]
    assert names(out) == expected([0, 1], ["min"], ["png"])  # the SVGs were out of date


# --- drawing in worker processes -------------------------------------------------------------


def _specs(path, maps):
    rf = load(path)
    norm = fitmap.colour_norm(rf)
    return [fitmap.map_spec(rf, i, c, norm, "numerical FIT uncertainty ≤ 0.01 %") for i, c in maps]


def test_the_maps_drawn_in_parallel_are_those_drawn_here(coarse, tmp_path, monkeypatch):
    maps = [(0, c) for c in CHANNEL_CHOICES]
    assert [len(s) for s in drawpool.split(list(range(len(maps))), 2)] == [4, 2]  # a worker
    started = []
    popen = subprocess.Popen

    def counting(*args, **kwargs):
        started.append(args)
        return popen(*args, **kwargs)

    monkeypatch.setattr(subprocess, "Popen", counting)
    rf = load(coarse)
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    serial.mkdir(), parallel.mkdir()
    one = fitmap.write_maps(rf, serial, "u", ["png", "svg"], maps, processes=1)
    assert started == []
    two = fitmap.write_maps(rf, parallel, "u", ["png", "svg"], maps, processes=2)
    assert len(started) == 1
    assert (
        [p.name for p in one]
        == [p.name for p in two]
        == [f"{fitmap.figure_name(c, i)}.{f}" for i, c in maps for f in ("png", "svg")]
    )
    for a, b in zip(one, two, strict=True):
        if a.suffix == ".png":
            x, y = pixels(a.read_bytes()), pixels(b.read_bytes())
            assert x.shape == y.shape and not is_blank(b)
            assert np.mean(np.abs(x - y)) < 1.0, a.name  # the same picture
        else:
            assert abs(len(a.read_bytes()) - len(b.read_bytes())) < 0.01 * len(a.read_bytes())


def test_a_worker_loads_neither_jax_nor_the_package_init(coarse, tmp_path):
    specs = _specs(coarse, [(1, "min")])
    worker = drawpool._Worker(specs, ("png",), tmp_path, 1)
    try:
        files, meta = worker.result()
    finally:
        worker.stop()
    assert files["fitmap_min_input1"]["png"].startswith(PNG)
    assert meta["jax_imported"] is False
    assert set(meta["cylsweep_modules"]) <= {
        "cylsweep",
        "cylsweep.analysis",
        "cylsweep.analysis.drawpool",
        "cylsweep.plumbing.figures",
        "cylsweep.analysis.mapdraw",
        "cylsweep.names",  # the formats: the one JAX-free home of the names
        "cylsweep.plumbing",
        "cylsweep.plumbing.outputs",
    }


def test_a_failed_worker_has_its_maps_drawn_here(coarse, monkeypatch, caplog):
    monkeypatch.setattr(drawpool, "_BOOT", "import sys; sys.exit('no such luck')")
    specs = _specs(coarse, [(0, c) for c in CHANNEL_CHOICES])
    with caplog.at_level(logging.WARNING, logger="cylsweep.analysis.drawpool"):
        drawn = dict((s.name, files) for s, files in drawpool.render_all(specs, ("png",), 2))
    assert sorted(drawn) == sorted(s.name for s in specs)
    assert all(files["png"].startswith(PNG) for files in drawn.values())
    assert "a map worker failed" in caplog.text and "no such luck" in caplog.text


def test_one_core_draws_everything_here(coarse, monkeypatch):
    monkeypatch.setattr(drawpool, "available_cores", lambda: 1)

    def no_process(*a, **k):
        raise AssertionError("a worker was started")

    monkeypatch.setattr(subprocess, "Popen", no_process)
    specs = _specs(coarse, [(0, "s"), (0, "min")])
    assert [s.name for s, _ in drawpool.render_all(specs, ("png",))] == [s.name for s in specs]


# --- what the figures show -------------------------------------------------------------------


def test_a_map_drawn_after_another_in_the_same_figure_is_the_same_picture(coarse):
    first, second = _specs(coarse, [(0, "min"), (1, "p_cap")])
    again = dict((s.name, f["png"]) for s, f in mapdraw.render_many([first, second], ("png",)))
    assert again[second.name] == mapdraw.render(second, ("png",))["png"]


def test_the_map_keeps_its_log_axis_contour_star_and_crosses_with_few_ticks(coarse):
    rf = load(coarse)
    spec = _specs(coarse, [(1, "min")])[0]
    fig = fitmap.draw(rf, 1, "min", fitmap.colour_norm(rf), "numerical FIT uncertainty ≤ 0.01 %")
    fig.canvas.draw()
    panels = [ax for ax in fig.axes if ax.get_title().startswith("P* = ")]
    assert len(panels) == len(rf.P) == 4
    assert all(ax.get_xscale() == "log" and ax.get_yscale() == "linear" for ax in panels)
    contours = [c for ax in panels for c in ax.collections if isinstance(c, ContourSet)]
    assert contours and all(list(c.levels) == [90.0] for c in contours)
    marks = [c for ax in panels for c in ax.collections if isinstance(c, PathCollection)]
    stars = [c for c in marks if c.get_zorder() == 4]
    crosses = sum(len(c.get_offsets()) for c in marks if c not in stars)
    exists = rf.exists_whole_period()[1]
    assert crosses == int((~exists & rf.done[1]).sum()) > 0
    assert len(stars) == 1
    assert tuple(stars[0].get_offsets()[0]) == pytest.approx(
        (rf.D[spec.worst[0]], rf.A[spec.worst[1]])
    )
    title = fig.get_suptitle()
    assert "worst ★" in title and "black line: 90 %" in title and "≤ 0.01 %" in title
    ticks = sum(
        len(axis.get_majorticklocs()) + len(axis.get_minorticklocs())
        for ax in fig.axes
        for axis in (ax.xaxis, ax.yaxis)
    )
    assert ticks < 200  # the default minor ticks of the log axes alone were many more
    labels = [t.get_text() for t in panels[0].xaxis.get_ticklabels(minor=True)]
    assert not any(labels)  # the ticks between the labelled decades have no labels
    assert fig.get_layout_engine() is None  # a fixed layout: nothing solved when saved


# --- what it says ----------------------------------------------------------------------------


def test_fitmap_says_each_map_drawn_and_logs_it(coarse, tmp_path, caplog, no_solves):
    said = []
    maps = [(0, c) for c in CHANNEL_CHOICES]
    with caplog.at_level(logging.INFO, logger="cylsweep.steps"):
        Session(coarse, tmp_path / "out", progress=Callbacks(on_stage=said.append)).fitmap(
            sample=1, inputs=[0]
        )
        # the command's own display logs every stage it shows (`-v`)
        steps = terminal_steps("fitmap")  # stderr is not a terminal here: log only
        Session(coarse, tmp_path / "out", progress=steps).fitmap(sample=1, reuse=True)
    n = len(maps)
    assert said == [f"fitmap: drawing {n} maps"] + [
        f"fitmap: maps drawn {k} of {n}" for k in range(1, n + 1)
    ]
    logged = [r.getMessage() for r in caplog.records if r.name == "cylsweep.steps"]
    # the second session: the certificate and input 0's maps are reused, input 1's drawn
    assert logged[0] == "certificate: reused from certificate.json"
    assert logged[1] == f"fitmap: {n} maps drawn before, reused"
    assert logged[2:] == [f"fitmap: drawing {n} maps"] + [
        f"fitmap: maps drawn {k} of {n}" for k in range(1, n + 1)
    ]
