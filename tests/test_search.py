"""The batched compass search, the choice of separated start points, and the search space.

The landscapes are synthetic, with minima known in closed form.
"""

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from cylsweep.analysis.search import compass_search
from cylsweep.analysis.worst import SearchSpace, separated_minima
from cylsweep.store.reader import ResultFile


class Recorder:
    """An objective that remembers every batch it was given."""

    def __init__(self, f):
        self.f = f
        self.batches = []

    def __call__(self, points):
        points = np.array(points, dtype=float)
        assert points.ndim == 2
        self.batches.append(points.copy())
        return np.array([self.f(p) for p in points], dtype=float)


def batched(f):
    """A point function as an objective: points (k, n) -> values (k,)."""
    return lambda points: np.array([f(p) for p in np.asarray(points)], dtype=float)


def bowl(centre, weights):
    centre, weights = np.asarray(centre, float), np.asarray(weights, float)
    return lambda x: float(np.sum(weights * (x - centre) ** 2)) + 3.0


LOWER = np.array([-2.0, -1.0, 0.0])
UPPER = np.array([2.0, 1.0, 5.0])
STEP = np.array([0.5, 0.25, 1.0])
MIN_STEP = STEP / 64


def test_shifted_bowl_inside_the_box_is_found_within_the_final_step():
    centre = np.array([0.3137, -0.4219, 3.71])
    f = Recorder(bowl(centre, [1.0, 7.0, 0.2]))
    r = compass_search(f, np.array([[-1.5, 0.8, 0.5]]), LOWER, UPPER, STEP, MIN_STEP, 200)
    # For a separable convex bowl a poll x ± h e_i fails only when |x_i - c_i| <= h/2, and the
    # search stops right after a failed poll at step 2 h_final < 2 min_step.
    assert np.all(np.abs(r.x - centre) <= MIN_STEP), (r.x, centre)
    assert r.value == pytest.approx(f.f(r.x))
    assert r.value >= 3.0
    assert r.start == 0
    assert r.iterations < 200  # it stopped on its step floor, not on the budget
    # history: the best value after each iteration, never increasing
    assert len(r.history) == r.iterations + 1
    assert np.all(np.diff(r.history) <= 0)
    assert r.history[-1] == r.value


def test_minimum_outside_the_box_ends_on_its_face_and_corner():
    # centre beyond the upper face in x0 and beyond the lower face in x2; x1 inside
    centre = np.array([3.5, 0.2, -4.0])
    f = Recorder(bowl(centre, [1.0, 1.0, 1.0]))
    r = compass_search(f, np.array([[0.0, 0.0, 2.5]]), LOWER, UPPER, STEP, MIN_STEP, 200)
    assert r.x[0] == UPPER[0]
    assert r.x[2] == LOWER[2]
    assert abs(r.x[1] - 0.2) <= MIN_STEP[1]
    for batch in f.batches:  # never evaluated outside the box
        assert np.all(batch >= LOWER) and np.all(batch <= UPPER)
    # a corner: minimum beyond the box in every coordinate
    f = Recorder(bowl([-9.0, 9.0, 9.0], [1.0, 1.0, 1.0]))
    r = compass_search(f, np.array([[0.0, 0.0, 2.5]]), LOWER, UPPER, STEP, MIN_STEP, 200)
    np.testing.assert_array_equal(r.x, [LOWER[0], UPPER[1], UPPER[2]])


def test_starts_outside_the_box_are_clipped_into_it():
    f = Recorder(bowl([0.0, 0.0, 1.0], [1.0, 1.0, 1.0]))
    compass_search(f, np.array([[10.0, -10.0, 2.0]]), LOWER, UPPER, STEP, MIN_STEP, 5)
    np.testing.assert_array_equal(f.batches[0], [[UPPER[0], LOWER[1], 2.0]])


def test_nan_region_is_never_chosen():
    # The bowl's centre lies in a NaN region (x0 > 0.5); the lowest defined value is on its
    # edge x0 = 0.5. A NaN poll sits next to the best poll at every step near the edge.
    centre = np.array([1.2, 0.1, 2.0])
    base = bowl(centre, [1.0, 1.0, 1.0])

    def f(x):
        return np.nan if x[0] > 0.5 else base(x)

    rec = Recorder(f)
    r = compass_search(rec, np.array([[-1.7, -0.8, 4.5]]), LOWER, UPPER, STEP, MIN_STEP, 300)
    assert np.isfinite(r.value)
    assert r.x[0] <= 0.5
    assert np.isfinite(f(r.x)) and r.value == pytest.approx(f(r.x))
    # The constrained minimum: x0 on the edge, the others at the centre. f falls towards the
    # edge, so the last failed poll x0 + h_prev lay beyond it: 0.5 - x0 < h_prev = 2 h_final.
    assert 0.5 - r.x[0] < 2 * MIN_STEP[0]
    assert np.all(np.abs(r.x[1:] - centre[1:]) <= MIN_STEP[1:])
    assert all(np.isfinite(h) for h in r.history)
    # and the search really did poll the NaN region
    polled = np.concatenate(rec.batches)
    assert np.any(polled[:, 0] > 0.5)


def test_a_nan_start_moves_to_a_defined_poll_and_minus_inf_counts_as_nan():
    def f(x):
        if x[0] < -1.0:
            return np.nan
        if x[1] > 0.2:
            return -np.inf  # not a value either: must never win
        return (x[0] - 1.0) ** 2 + x[1] ** 2 + (x[2] - 1.0) ** 2

    rec = Recorder(f)
    r = compass_search(rec, np.array([[-1.2, 0.0, 1.0]]), LOWER, UPPER, STEP, MIN_STEP, 300)
    assert np.isfinite(r.value)
    assert np.all(np.abs(r.x - [1.0, 0.0, 1.0]) <= MIN_STEP)
    polled = np.concatenate(rec.batches)
    assert np.any(polled[:, 1] > 0.2)  # the -inf region was polled, and not taken


def two_wells(x):
    """Shallow well (value 1) at a, deep well (value 0) at b, each a bowl of its own."""
    a, b = np.array([-1.0, -0.5, 1.0]), np.array([1.2, 0.5, 4.0])
    return min(np.sum((x - a) ** 2) + 1.0, np.sum((x - b) ** 2))


def test_best_of_several_starts_wins_on_a_two_well_landscape():
    step = np.array([0.2, 0.1, 0.2])
    min_step = step / 64
    shallow = np.array([[-1.5, -0.9, 0.5], [-0.4, -0.1, 1.6]])
    deep = np.array([[1.6, 0.8, 4.6]])
    # alone, the shallow-basin starts end in the shallow well (so they really are in it)
    alone = compass_search(batched(two_wells), shallow, LOWER, UPPER, step, min_step, 300)
    assert alone.value == pytest.approx(1.0, abs=1e-6)
    assert np.all(np.abs(alone.x - [-1.0, -0.5, 1.0]) <= min_step)
    # with the deep-basin start among them, that start wins
    starts = np.concatenate([shallow[:1], deep, shallow[1:]])
    r = compass_search(batched(two_wells), starts, LOWER, UPPER, step, min_step, 300)
    assert r.start == 1
    assert r.value == pytest.approx(0.0, abs=1e-6)
    assert np.all(np.abs(r.x - [1.2, 0.5, 4.0]) <= min_step)


def test_batching_contract():
    """Every call after the first gets the 2·dim polls of every active start in one batch."""
    f = bowl([0.11, 0.23, 2.9], [1.0, 3.0, 0.5])
    starts = np.array([[0.11, 0.23, 2.9], [-1.9, 0.9, 0.2], [1.0, -0.5, 4.4], [0.4, 0.1, 3.1]])
    dim = starts.shape[1]
    # How many iterations each start needs on its own: starts do not interact.
    own = []
    for s in starts:
        alone = compass_search(batched(f), s[None], LOWER, UPPER, STEP, MIN_STEP, 100)
        own.append(alone.iterations)
    assert len(set(own)) > 1  # the starts finish at different iterations

    rec = Recorder(f)
    r = compass_search(rec, starts, LOWER, UPPER, STEP, MIN_STEP, 100)
    sizes = [len(b) for b in rec.batches]
    assert r.calls == len(rec.batches) == r.iterations + 1
    assert r.iterations == max(own)
    assert r.evaluations == sum(sizes)
    np.testing.assert_array_equal(rec.batches[0], starts)  # the first call: the starts
    for k, batch in enumerate(rec.batches[1:], start=1):
        active = sum(n >= k for n in own)
        assert len(batch) == 2 * dim * active, (k, len(batch), active)
        # each block of 2·dim rows is x ± h_i e_i around one centre
        for block in batch.reshape(active, 2 * dim, dim):
            plus, minus = block[:dim], block[dim:]
            centre = (plus + minus) / 2
            offsets = (plus - minus) / 2
            inside = np.all((block > LOWER) & (block < UPPER))
            if inside:  # no clipping: one common centre, offsets along the axes only
                np.testing.assert_allclose(centre, np.repeat(centre[:1], dim, 0), atol=1e-12)
                np.testing.assert_allclose(offsets, np.diag(np.diag(offsets)), atol=1e-12)
                assert np.all(np.diag(offsets) > 0)


def test_max_iterations_bounds_the_calls():
    rec = Recorder(bowl([0.0, 0.0, 2.0], [1.0, 1.0, 1.0]))
    r = compass_search(rec, np.array([[1.9, 0.9, 4.9]]), LOWER, UPPER, STEP, STEP / 1e6, 3)
    assert r.iterations == 3 and r.calls == 4 and len(rec.batches) == 4
    assert r.evaluations == 1 + 3 * 6


# --- separated_minima ------------------------------------------------------------------------


def test_separated_minima_hand_made():
    v = np.full((3, 3, 5), 10.0)
    v[0, 0, 0] = -5.0
    v[1, 1, 1] = -4.0  # diagonal neighbour of (0, 0, 0): skipped
    v[2, 2, 2] = np.nan  # ignored, never "lowest"
    v[0, 0, 3] = -3.0
    v[2, 2, 4] = -2.0
    v[1, 0, 3] = -2.5  # neighbour of (0, 0, 3): skipped
    assert separated_minima(v, 3) == [(0, 0, 0), (0, 0, 3), (2, 2, 4)]
    assert separated_minima(v, 1) == [(0, 0, 0)]
    assert separated_minima(v, 0) == []
    # all NaN: nothing
    assert separated_minima(np.full((2, 2, 2), np.nan), 3) == []


def test_separated_minima_on_a_cube_where_all_points_are_neighbours():
    v = 7.0 - np.arange(8.0).reshape(2, 2, 2)  # lowest at (1, 1, 1)
    assert separated_minima(v, 3) == [(1, 1, 1)]


@pytest.mark.parametrize("seed", range(5))
def test_separated_minima_properties(seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(6, 5, 7))
    v[rng.random(v.shape) < 0.2] = np.nan
    count = 6
    chosen = separated_minima(v, count)
    assert 0 < len(chosen) <= count
    values = [v[c] for c in chosen]
    assert all(np.isfinite(values))
    assert values == sorted(values)
    for a, b in itertools.combinations(chosen, 2):
        assert max(abs(i - j) for i, j in zip(a, b, strict=True)) > 1, (a, b)
    # greedy: every defined point lower than the last chosen one, and not chosen, is a
    # neighbour of a chosen point with a lower value
    last = values[-1] if len(chosen) == count else np.inf
    for idx in zip(*np.nonzero(np.isfinite(v)), strict=True):
        idx = tuple(int(k) for k in idx)
        if idx in chosen or v[idx] >= last:
            continue
        assert any(
            max(abs(i - j) for i, j in zip(idx, c, strict=True)) <= 1 and v[c] <= v[idx]
            for c in chosen
        ), idx


# --- SearchSpace ------------------------------------------------------------------------------


def fake_result(D, A, P, spacing):
    rf = SimpleNamespace(D=np.asarray(D), A=np.asarray(A), P=np.asarray(P), spacing=spacing)
    rf.is_log = lambda axis: ResultFile.is_log(rf, axis)
    return rf


def test_search_space_of_a_grid_and_round_trip():
    rf = fake_result(
        np.logspace(-2, 0, 5),
        np.linspace(0.6, 1.0, 3),
        [1e-3, 1e-2, 1e-1],  # given as values, but geometric: searched in log10
        {"D": "logspace", "A": "linspace", "P": "values"},
    )
    space = SearchSpace.of(rf)
    assert space.log == (True, False, True)
    np.testing.assert_allclose(space.lower, [-2.0, 0.6, -3.0], atol=1e-12)
    np.testing.assert_allclose(space.upper, [0.0, 1.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(space.spacing, [0.5, 0.2, 1.0], atol=1e-12)

    dap = np.array([[0.01, 0.6, 1e-3], [0.5, 0.85, 0.0316], [1.0, 1.0, 0.1]])
    u = space.to_search(dap)
    np.testing.assert_allclose(u[:, 0], np.log10(dap[:, 0]), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(u[:, 1], dap[:, 1])
    np.testing.assert_allclose(u[:, 2], [-3.0, np.log10(0.0316), -1.0], atol=1e-15)
    np.testing.assert_allclose(space.from_search(u), dap, rtol=1e-14)
    # one point as a 1-D array
    one = space.from_search(space.to_search(dap[1]))
    assert one.shape == (1, 3)
    np.testing.assert_allclose(one[0], dap[1], rtol=1e-14)
    # the box corners map back to the grid's extreme values
    np.testing.assert_allclose(space.from_search(space.lower)[0], [0.01, 0.6, 1e-3], rtol=1e-14)
    np.testing.assert_allclose(space.from_search(space.upper)[0], [1.0, 1.0, 0.1], rtol=1e-14)


def test_search_space_values_axes_that_are_not_geometric_stay_linear():
    rf = fake_result([0.1, 0.2, 0.4, 0.5], [0.7], [0.01, 0.02], {a: "values" for a in "DAP"})
    space = SearchSpace.of(rf)
    assert space.log == (False, False, False)  # D not geometric; A one value; P two values
    assert space.spacing[1] == 0.0
    dap = np.array([[0.3, 0.7, 0.015]])
    np.testing.assert_array_equal(space.to_search(dap), dap)
    np.testing.assert_array_equal(space.from_search(dap), dap)
