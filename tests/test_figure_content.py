"""Figures that say what they show (issue 25): the FIT map's colour bar has its 90 % tick, no
axis runs past a bound its variable cannot cross, a map of some of the P* slices says which,
the response legend hides no data, and `compare` says first how the two runs differ and
hatches the points whose FIT is undefined.

The maps are drawn from the reference file (2 inputs x 4 x 4 x 4 points), or from the same
file with its P* slices repeated (12 slices, of which a map shows 8).
"""

from __future__ import annotations

import dataclasses
import io
import itertools
import shutil

import h5py
import numpy as np
import pytest
from matplotlib.collections import PolyQuadMesh

from cli_helpers import COARSE, cli
from conftest import ROOT
from cylsweep.analysis import compare, fitmap, mapdraw, responses
from cylsweep.store.reader import CHANNEL_CHOICES, load

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

UNCERTAINTY = "numerical FIT uncertainty ≤ 0.01 %"


@pytest.fixture(scope="module")
def rf():
    return load(ROOT / COARSE)


@pytest.fixture(scope="module")
def rf12(rf):
    """The reference file with 12 P* slices: each slice three times, at new P* values."""
    P = np.logspace(-3, 0, 3 * len(rf.P))
    return dataclasses.replace(
        rf,
        P=P,
        fit=np.repeat(rf.fit, 3, axis=3),
        fit_reason=np.repeat(rf.fit_reason, 3, axis=3),
        status=np.repeat(rf.status, 3, axis=4),
        t_e=np.repeat(rf.t_e, 3, axis=4),
        t_fit=np.repeat(rf.t_fit, 3, axis=3),
        done=np.repeat(rf.done, 3, axis=3),
        solver_pass=np.repeat(rf.solver_pass, 3, axis=3),
    )


def draw_map(rf, input_index=1, channel="min"):
    fig = fitmap.draw(rf, input_index, channel, fitmap.colour_norm(rf), UNCERTAINTY)
    fig.canvas.draw()
    return fig


def panels(fig):
    return [ax for ax in fig.axes if ax.get_title().startswith("P* = ")]


def colour_bar(fig):
    (bar,) = [ax for ax in fig.axes if ax.get_visible() and ax not in panels(fig)]
    return bar


# --- the colour bar --------------------------------------------------------------------------


def test_the_fit_colour_bar_has_a_90_tick_and_readable_labels(rf):
    fig = draw_map(rf)
    bar = colour_bar(fig)
    ticks = list(bar.yaxis.get_majorticklocs())
    assert 90.0 in ticks and 100.0 in ticks
    assert min(ticks) == fitmap.colour_norm(rf).vmin
    labels = [t for t in bar.yaxis.get_ticklabels() if t.get_text()]
    assert "90" in [t.get_text() for t in labels]
    boxes = [t.get_window_extent() for t in labels]
    for x, y in itertools.combinations(boxes, 2):
        assert not x.overlaps(y)  # no label printed over another


@pytest.mark.parametrize(
    "vmin, vcenter, vmax",
    [(0, 90, 100), (10, 90, 100), (50, 90, 100), (80, 90, 100), (-1.89, 0, 1.89)],
)
def test_bar_ticks_hold_the_centre_and_both_ends_in_few_round_steps(vmin, vcenter, vmax):
    ticks = mapdraw.bar_ticks(vmin, vcenter, vmax)
    assert vcenter in ticks and ticks[0] == vmin and ticks[-1] == vmax
    assert ticks == sorted(ticks)
    below = [t for t in ticks if t < vcenter]
    above = [t for t in ticks if t > vcenter]
    assert 1 <= len(below) <= 4 and 1 <= len(above) <= 4


# --- the axes' bounds ------------------------------------------------------------------------


def test_no_axis_runs_past_the_bound_of_its_variable(rf):
    assert rf.A.max() == 1.0 and not rf.is_log("A")  # the reference's A* grid ends at 1
    fig = draw_map(rf)
    for ax in panels(fig):
        lo, hi = ax.get_ylim()
        assert 0.0 <= lo < rf.A.min() and hi == 1.0  # cells cut at A* = 0 and 1, not hidden
        assert ax.get_xlim()[0] > 0
    mesh = panels(fig)[0].collections[0]
    assert mesh.get_coordinates()[:, :, 1].max() == 1.0


def test_linear_axes_are_clipped_at_their_bounds_and_marks_at_a_bound_drawn_whole():
    grid = mapdraw.GridAxes(
        D=np.array([0.02, 0.5, 1.0]),
        A=np.array([0.2, 0.6, 1.0]),
        P=np.array([0.1]),
        d_log=False,
        a_log=False,
    )
    values = np.full((3, 3, 1), 95.0)
    values[2, 2, 0] = 50.0  # the worst point at A* = 1
    none = np.zeros_like(values, dtype=bool)
    spec = mapdraw.MapSpec(
        "m", grid, (0,), values, none, none, none, (2, 2, 0), (40.0, 90.0, 100.0), 90.0, "t"
    )
    fig = mapdraw.draw(spec)
    (ax,) = panels(fig)
    assert ax.get_ylim() == (0.0, 1.0)
    assert ax.get_xlim()[0] == 0.0  # D* > 0: no cell left of 0 (unclipped: -0.22)
    assert mapdraw.cell_edges(grid.A, False)[-1] > 1  # what the clipping removes
    star = [c for c in ax.collections if c.get_zorder() == 4]
    assert star and not star[0].get_clip_on()


# --- the P* slices shown ---------------------------------------------------------------------


def test_a_map_of_some_p_slices_says_which_and_one_of_all_says_nothing(rf, rf12):
    fig = draw_map(rf12)
    shown = [ax.get_title() for ax in panels(fig)]
    assert len(shown) == fitmap.MAX_PANELS == 8 and len(rf12.P) == 12
    title = fig.get_suptitle()
    assert "8 of 12 P* slices shown: P* = " in title
    for ax in panels(fig):  # each panel's value named in the note
        assert ax.get_title().removeprefix("P* = ") in title.rsplit("shown: ", 1)[1]
    assert "slices shown" not in draw_map(rf).get_suptitle()


def test_a_map_drawn_into_a_reused_figure_keeps_its_own_slice_note(rf12):
    norm = fitmap.colour_norm(rf12)
    specs = [fitmap.map_spec(rf12, i, "min", norm, UNCERTAINTY) for i in (0, 1)]
    canvas = mapdraw.MapCanvas(specs[0])
    for spec in specs:
        if canvas.fits(spec):
            fig = canvas.draw(spec)
            note = mapdraw.slice_note(spec.grid, spec.panels)
            assert note and fig.get_suptitle().endswith(note)


def test_the_summary_says_which_p_slices_each_map_shows(rf, rf12):
    s = fitmap.summary(rf12)
    assert s["p_slices"]["total"] == 12
    assert sorted(s["p_slices"]["shown"]) == sorted(
        fitmap.figure_name(c, i) for i in range(2) for c in CHANNEL_CHOICES
    )
    assert all(len(v) == 8 for v in s["p_slices"]["shown"].values())
    text = fitmap.format_summary(s)
    assert "8 of 12 P* slices shown in each map" in text
    shown = ", ".join(f"{v:.3g}" for v in s["p_slices"]["shown"]["fitmap_min_input1"])
    assert f"    P* = {shown}" in text.splitlines()
    assert "p_slices" not in fitmap.summary(rf)
    assert "slices shown" not in fitmap.format_summary(fitmap.summary(rf))


# --- the response legend ---------------------------------------------------------------------


def test_the_response_legend_hides_no_data():
    t = np.linspace(0, 10, 3000)
    y = np.stack([np.sin(t[:, None] + np.arange(5)), 1.01 * np.sin(t[:, None] + np.arange(5))])
    fig = responses.draw(responses.Responses(t, y, 9.0), "title", "note")
    fig.canvas.draw()
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend()] + fig.legends
    assert len(legends) == 1
    box = legends[0].get_window_extent()
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent()), ax.get_ylabel()
    assert box.y1 <= fig.bbox.y1 and box.x1 <= fig.bbox.x1  # inside the figure
    texts = [t.get_text() for t in legends[0].get_texts()]
    assert texts == ["conventional", "proposed"]


# --- compare ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The reference file as A; as B, the same with another rtol and method stored, the FIT
    moved, one point's FIT undefined (input 0, D index 1, A index 2, every P*) and one point
    not done (input 0, D index 3, A index 0, P index 1)."""
    directory = tmp_path_factory.mktemp("pair")
    a, b = directory / "a.h5", directory / "b.h5"
    shutil.copy(ROOT / COARSE, a)
    shutil.copy(ROOT / COARSE, b)
    with h5py.File(b, "r+") as f:
        text = f.attrs["config_yaml"]
        text = text.decode() if isinstance(text, bytes) else text
        assert "rtol: 1.0e-08" in text and "method: tsit5" in text
        f.attrs["config_yaml"] = text.replace("rtol: 1.0e-08", "rtol: 1.0e-06").replace(
            "method: tsit5", "method: dopri5"
        )
        fit = f["fit"][...] + 0.25
        fit[0, 1, 2] = np.nan
        f["fit"][...] = fit
        done = f["done"][...]
        done[0, 3, 0, 1] = 0
        f["done"][...] = done
    return a, b


def test_compare_says_first_which_config_keys_differ(pair, capsys, tmp_path):
    a, b = pair
    out = compare.compare(a, b)
    assert out["config_changes"] == [
        {"key": "solver.method", "a": "tsit5", "b": "dopri5"},
        {"key": "solver.rtol", "a": 1e-08, "b": 1e-06},
    ]
    assert compare.compare(a, a)["config_changes"] == []
    ran = cli(capsys, "compare", a, b, "-o", tmp_path)
    assert ran.rc == 0, ran.err
    lines = ran.out.splitlines()
    assert lines[2] == "config: 2 keys differ (A → B)"
    assert lines[3:5] == ["  solver.method: tsit5 → dopri5", "  solver.rtol: 1e-08 → 1e-06"]
    same = compare.format_comparison(compare.compare(a, a)).splitlines()
    assert same[2] == "config: the same (output path aside)"


def test_the_delta_map_names_the_changes_and_hatches_the_undefined_points(pair):
    a, b = pair
    fig = compare.delta_map(a, b, "min", input=0)
    fig.canvas.draw()
    title = fig.get_suptitle()
    assert title.startswith("config, A → B: solver.method tsit5 → dopri5; solver.rtol 1e-08")
    assert "hatched: FIT undefined in A or B at 4 of 63 points" in title
    assert "blank: not done in both" in title
    hatched = [c for ax in panels(fig) for c in ax.collections if isinstance(c, PolyQuadMesh)]
    assert len(hatched) == 4  # one per panel: the point undefined at every P*
    assert all(c.get_hatch() == mapdraw.UNDEFINED_STYLE["hatch"] for c in hatched)
    assert sum(int((~c.get_array().mask).sum()) for c in hatched) == 4
    # not done: no colour at all, unlike the light grey of ΔFIT = 0
    mesh = panels(fig)[0].collections[0]
    assert mesh.get_cmap().get_bad()[3] == 0.0
    svg = io.BytesIO()
    fig.savefig(svg, format="svg")
    assert svg.getvalue().count(f'id="{mapdraw.UNDEFINED_GID}-P'.encode()) == 4
    other = compare.delta_map(a, b, "min", input=1)
    assert "hatched" not in other.get_suptitle()
    assert not [c for ax in panels(other) for c in ax.collections if isinstance(c, PolyQuadMesh)]
