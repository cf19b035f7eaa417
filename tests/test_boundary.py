"""The level set FIT = level by adaptive sampling (`cylsweep boundary`): the lattice search
against functions whose level sets are known, and the command end to end on a small job,
checked by re-solving the points where it says the level set lies."""

from __future__ import annotations

import numpy as np
import pytest

from cli_helpers import cli, cli_json
from cylsweep.analysis.boundary import BoundaryFile, distances
from cylsweep.analysis.evaluate import PointEvaluator
from cylsweep.plan import octree

CENTRE = np.array([0.3, 0.5, 0.6])


def _field(x):
    """A smooth field whose 90 level set is a deformed sphere."""
    return 100 - 150 * np.sum((x - CENTRE) ** 2, -1) + 20 * np.sin(7 * x[:, 0])


def _gradient(x):
    g = -300 * (x - CENTRE)
    g[:, 0] += 140 * np.cos(7 * x[:, 0])
    return g


def _search(lattice, f, g, level=90.0, tolerance=0.0):
    samples = octree.Samples(lattice)
    todo, cells = octree.first_points(lattice), octree.first_cells(lattice)
    for k in range(lattice.levels + 1):
        todo = todo[~samples.solved[tuple(todo.T)]]
        x = lattice.unit(todo)
        samples.put(todo, f(x), g(x))
        if k < lattice.levels:
            flagged = octree.crossed(samples, cells, lattice.stride(k), level)
            if tolerance > 0:
                flagged &= ~octree.resolved(samples, cells, lattice.stride(k), level, tolerance)
            todo, cells = octree.refine(cells[flagged], lattice.stride(k))
    return samples


def test_the_search_finds_a_smooth_level_set_to_first_order_zero():
    lattice = octree.Lattice(3, 2)
    samples = _search(lattice, _field, _gradient)
    found = octree.crossings(samples, 90.0)
    assert found.hermite.all() and len(found.points) > 500
    error = np.abs(_field(found.points) - 90) / np.linalg.norm(_gradient(found.points), axis=1)
    assert np.max(error) < 1e-5  # of the unit box; a 48^3 grid's linear crossings: ~5e-4
    assert samples.count < 0.3 * (lattice.n + 1) ** 3  # only near the level set


def test_the_tolerance_spares_cells_whose_crossings_are_located_already():
    lattice = octree.Lattice(3, 2)
    full = _search(lattice, _field, _gradient)
    spared = _search(lattice, _field, _gradient, tolerance=1e-2)
    assert spared.count < 0.5 * full.count
    found = octree.crossings(spared, 90.0).points
    error = np.abs(_field(found) - 90) / np.linalg.norm(_gradient(found), axis=1)
    assert np.max(error) < 1e-2 / 10  # the Hermite crossing kept beats the tolerance


def test_a_grid_locates_a_linear_level_set_exactly():
    axis = np.linspace(0, 1, 11)
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1)
    values = 80 + 20 * x[..., 0] + 5 * x[..., 2]  # 90 where 20 x + 5 z = 10
    points = octree.grid_crossings(values, 90.0)
    np.testing.assert_allclose(20 * points[:, 0] + 5 * points[:, 2], 10.0, atol=1e-12)


def test_the_gradients_find_a_fold_between_corners_that_agree():
    """One cell whose eight corners lie below the level while the field rises above it
    inside: the corners' sides miss it, their first-order models do not."""
    lattice = octree.Lattice(0, 1)  # one cell, corners at 0 and 1

    def f(x):
        return 89.0 + 4 * x[:, 0] * (1 - x[:, 0])  # 89 at both ends, 90 at the middle

    def g(x):
        out = np.zeros_like(x)
        out[:, 0] = 4 * (1 - 2 * x[:, 0])
        return out

    samples = octree.Samples(lattice)
    first = octree.first_points(lattice)
    samples.put(first, f(lattice.unit(first)), g(lattice.unit(first)))
    cells = octree.first_cells(lattice)
    assert octree.crossed(samples, cells, lattice.stride(0), 89.5).all()
    blind = octree.Samples(lattice)
    blind.put(first, f(lattice.unit(first)), np.full((len(first), 3), np.nan))
    assert not octree.crossed(blind, cells, lattice.stride(0), 89.5).any()


@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    from cylsweep.cli.main import main

    out = tmp_path_factory.mktemp("boundary") / "smoke_boundary.h5"
    args = ["boundary", "configs/smoke.yaml", "--base", "2", "--levels", "2"]
    assert main([*args, "--input", "1", "-o", str(out), "--json"]) == 0
    return out, args


def test_the_search_file_opens_with_the_reader_and_its_points_lie_on_the_level(searched):
    out, _ = searched
    bf = BoundaryFile.open(out)
    assert bf.level == 90.0 and bf.search["channel"] == "min"
    assert bf.rf.D.shape == (17,) and 0 < bf.rf.done[1].sum() < 17**3
    assert not bf.rf.done[0].any()  # only input 1 was searched
    found = bf.crossings(1)
    assert len(found.points) > 50
    # re-solved where the search says FIT = 90: a hundredth of the finest lattice's cell
    # away, to first order, at most of them; half a cell at a point where the FIT jumps
    rng = np.random.default_rng(0)
    pick = found.points[rng.choice(len(found.points), 8, replace=False)]
    dap = bf.space.from_unit(pick)
    got = PointEvaluator(bf.rf.job).with_gradient(1, dap[:, 0], dap[:, 1], dap[:, 2])
    value, grad = got.channel("min")
    lower, upper, _ = bf.box
    per_cell = np.abs(grad) * (upper - lower) / bf.lattice.n  # %/cell along each axis
    cells = np.abs(value - 90) / np.linalg.norm(per_cell, axis=1)
    assert np.median(cells) <= 0.01 and np.max(cells) <= 0.5, cells
    import cylsweep as cs

    with cs.open(out) as ds:
        assert int(ds.done.sum()) == bf.rf.done.sum()
        assert "fit_gradient" in ds and ds.attrs["title"].startswith("cylsweep boundary")


def test_the_search_resumes_without_solving_and_refuses_to_clobber(searched, capsys):
    out, args = searched
    ran = cli(capsys, *args, "--input", "1", "-o", out)
    assert ran.rc == 2 and "exists; pass --overwrite" in ran.err
    again = cli_json(capsys, *args, "--input", "1", "-o", out, "--resume", "--json")
    assert all(r["solved"] == 0 for r in again["inputs"][0]["rounds"])
    assert again["inputs"][0]["points"] == BoundaryFile.open(out).rf.done[1].sum()
    assert [p.endswith("_input1.png") for p in again["figures"]] == [True]


def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "b.h5"
    ran = cli(capsys, "boundary", "configs/smoke.yaml", "--input", "7", "-o", out)
    assert ran.rc != 0 and "input 7 is out of range" in ran.err and len(ran.err.splitlines()) == 1
    ran = cli(capsys, "boundary", "configs/smoke.yaml", "--levels", "9", "-o", out)
    assert ran.rc != 0 and "levels" in ran.err and len(ran.err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_distances_between_boundaries_are_in_grid_cells():
    """Two planes a known distance apart: the distance is measured in cells either way."""
    axis = np.linspace(0, 1, 21)
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1)
    grid_values = 80 + 20 * x[..., 0]  # 90 at x = 0.5
    grid = octree.grid_crossings(grid_values, 90.0)
    rng = np.random.default_rng(1)
    shifted = np.column_stack([np.full(400, 0.5 + 0.1), rng.uniform(0, 1, (400, 2))])
    got = distances(shifted, grid, grid_values, 90.0)
    assert got["adaptive_to_grid_cells"]["median"] == pytest.approx(2.0, rel=1e-6)  # 0.1 * 20
    assert got["grid_to_adaptive_cells"]["median"] >= 2.0
