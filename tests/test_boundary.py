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


def _search(lattice, f, g, level=90.0, tolerance=0.0, splits=0):
    """`cylsweep.run.boundary.search_input`'s rounds on a field: the lattice's levels are
    refinements of cells, but for the last `splits`, which halve crossed edges."""
    samples = octree.Samples(lattice)
    todo, cells = octree.first_points(lattice), octree.first_cells(lattice)
    for k in range(lattice.levels + 1):
        todo = todo[~samples.solved[tuple(todo.T)]]
        x = lattice.unit(todo)
        samples.put(todo, f(x), g(x))
        if k < lattice.levels - splits:
            reach = "corners" if k == 0 else "edges"
            flagged = octree.crossed(samples, cells, lattice.stride(k), level, reach=reach)
            if tolerance > 0:
                flagged &= ~octree.resolved(samples, cells, lattice.stride(k), level, tolerance)
            todo, cells = octree.refine(cells[flagged], lattice.stride(k))
        elif k < lattice.levels:
            todo = octree.split_points(octree.crossings(samples, level), tolerance)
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


JUMP = 0.41  # on no lattice point


def _jump(x):
    """95 % and more before x = JUMP, 85 % and less after it: the level set 90 is that
    plane, where the field jumps."""
    return np.where(x[:, 0] < JUMP, 95.0, 80.0) + 5 * x[:, 1]


def _no_gradient_past_the_jump(x):
    """As past a stall: the gradient is not given on one side."""
    g = np.zeros_like(x)
    g[:, 1] = 5.0
    g[x[:, 0] >= JUMP] = np.nan
    return g


def test_splitting_the_crossed_edges_locates_a_jump_to_the_finest_lattice():
    cells_only = _search(octree.Lattice(3, 2), _jump, _no_gradient_past_the_jump, tolerance=1e-3)
    split = _search(
        octree.Lattice(3, 4), _jump, _no_gradient_past_the_jump, tolerance=1e-3, splits=2
    )
    before, after = (octree.crossings(s, 90.0) for s in (cells_only, split))
    assert not before.hermite.any() and not after.hermite.any()  # linear across the jump
    error_before = np.abs(before.points[:, 0] - JUMP)
    error_after = np.abs(after.points[:, 0] - JUMP)
    assert error_before.max() <= 1 / 32 and error_before.max() > 1 / 128
    assert error_after.max() <= 1 / 128  # two halvings of the 1/32 edges
    # each split solves one midpoint per crossed edge: two rounds, at most two per edge
    assert split.count - cells_only.count <= 2 * len(before.points)
    assert len(after.points) == len(before.points)  # the same edges, each located closer


def test_crossings_located_within_the_tolerance_are_not_split():
    """The cells the tolerance spared keep edges longer than the finest interval; their
    crossings are located within it already, so nothing is split at that tolerance, and
    every one of them at tolerance 0."""
    samples = _search(octree.Lattice(3, 2), _field, _gradient, tolerance=1e-2)
    found = octree.crossings(samples, 90.0)
    long = (found.edges[:, 1] - found.edges[:, 0]).sum(axis=1) > 1
    assert long.sum() > 50 and found.hermite.all()
    assert len(octree.split_points(found, 1e-2)) == 0
    every = octree.split_points(found, 0.0)
    np.testing.assert_array_equal(every, np.unique(found.edges[long].sum(axis=1) // 2, axis=0))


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


def test_the_hermite_range_is_that_of_the_cubic_sampled_densely():
    rng = np.random.default_rng(3)
    f0, f1, d0, d1 = rng.normal(0, 5, (4, 2000))
    d0[:5] = d1[:5] = 0.0  # flat ends
    d0[5:10], d1[5:10] = f1[5:10] - f0[5:10], f1[5:10] - f0[5:10]  # a straight line
    low, high = octree._hermite_range(f0, f1, d0, d1)
    t = np.linspace(0, 1, 20001)[:, None]
    h00, h10, h01, h11 = (
        2 * t**3 - 3 * t**2 + 1,
        t**3 - 2 * t**2 + t,
        -2 * t**3 + 3 * t**2,
        t**3 - t**2,
    )
    p = h00 * f0 + h10 * d0 + h01 * f1 + h11 * d1
    np.testing.assert_allclose(low, p.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(high, p.max(axis=0), atol=1e-6)
    d0[0] = np.nan
    assert np.isnan(octree._hermite_range(f0, f1, d0, d1)[0][0])  # no gradient: no range


@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    from cylsweep.cli.main import main

    out = tmp_path_factory.mktemp("boundary") / "smoke_boundary.h5"
    args = ["boundary", "configs/smoke.yaml", "--base", "2", "--levels", "2", "--splits", "2"]
    assert main([*args, "--input", "1", "-o", str(out), "--json"]) == 0
    return out, args


def test_the_search_file_opens_with_the_reader_and_its_points_lie_on_the_level(searched):
    out, _ = searched
    bf = BoundaryFile.open(out)
    assert bf.level == 90.0 and bf.search["channel"] == "min"
    # 2^(2 + 2) cells' lattice, then two halvings of the crossed edges: 65 points per axis
    assert bf.rf.D.shape == (65,) and 0 < bf.rf.done[1].sum() < 17**3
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
    per_cell = np.abs(grad) * (upper - lower) / 16  # %/cell of the cells' finest lattice
    cells = np.abs(value - 90) / np.linalg.norm(per_cell, axis=1)
    assert np.median(cells) <= 0.01 and np.max(cells) <= 0.5, cells
    rounds = bf.record["inputs"][0]["rounds"]
    assert [r["kind"] for r in rounds][:3] == ["cells"] * 3
    edges = [r for r in rounds if r["kind"] == "edges"]
    assert edges and all(r["points"] <= rounds[2]["crossings"] for r in edges)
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
    summary = cli(capsys, *args, "--input", "1", "-o", out, "--resume")
    assert summary.rc == 0 and "lattice 5 -> 65 per axis" in summary.out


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
