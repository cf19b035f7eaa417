"""FIT and t_e sensitivities by forward-mode differentiation (`sensitivities: true`).

Checked against central differences of the same solve at tight tolerance, against central
differences of an independent scipy computation (tests/scipy_reference.py) at the seed's
worst point, the space's worst and an exit, and for how undefined derivatives are marked.
"""

from __future__ import annotations

import numpy as np
import pytest

from cli_helpers import cli
from cylsweep.config.job import load_job
from cylsweep.engine.engine import Engine
from cylsweep.plan.resolve import plan_job
from cylsweep.solve.fit import fit_from_integrals, fit_tangent
from cylsweep.solve.status import Status
from cylsweep.solve.tangent import GradientReason, gradient_reasons
from scipy_reference import reference_fit
from sweep_helpers import write_job

#: (D*, A*, P*): the seed's worst case (section IV), the space's worst (P* = 1, docs/findings.md
#: §3), and a point where both models leave the domain (p_cap_min) at f* = 0.15.
POINTS = np.array([[0.00056, 0.79, 0.0049], [1.327, 0.6528, 1.0], [0.05, 0.4, 0.02]])
FAST = 1  # the quick job's f* = 0.15 input
#: A point where both models leave at p_cap_min at f* = 0.15 with the cap side draining, so
#: the crossing step's trial stages meet the orifice's floor (its derivatives were NaN when
#: the floor's derivative was sqrt'(0) * 0).
AT_THE_FLOOR = np.array([[0.01873817422860383, 0.6545454545454545, 0.001]])


def _engine(rtol: float = 1e-8, atol: float = 1e-10, batching: str = "auto") -> Engine:
    job, _ = load_job("configs/quick.yaml")
    solver = job.solver.model_copy(update={"rtol": rtol, "atol": atol, "batching": batching})
    return Engine(plan_job(job.model_copy(update={"solver": solver, "batch_size": 4})))


def _u(points: np.ndarray) -> np.ndarray:
    return np.column_stack([np.log10(points[:, 0]), points[:, 1], np.log10(points[:, 2])])


def _dap(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return 10.0 ** u[:, 0], u[:, 1], 10.0 ** u[:, 2]


def _solved(engine: Engine, input_index: int, u: np.ndarray):
    return engine.solve_points(input_index, *_dap(u), sensitivities=True)


def _tangents(engine: Engine, input_index: int, u: np.ndarray):
    return _solved(engine, input_index, u).sensitivities


def test_the_fit_tangent_is_the_derivative_of_the_fit_of_the_integrals():
    """fit_tangent against central differences of fit_from_integrals along random tangents."""
    rng = np.random.default_rng(1)
    s1, s2, err = rng.uniform(0.5, 1, 5), rng.uniform(3, 4, 5), rng.uniform(0.01, 0.1, 5)
    t, shift = 2.0, rng.uniform(-1, 1, 5)
    d = [rng.normal(size=(5, 2)), rng.normal(size=(5, 2)), rng.normal(size=(5, 2))]
    dt = rng.normal(size=2)
    got = fit_tangent(s1, s2, err, t, *d, dt)
    h = 1e-6
    for k in range(2):

        def fit(sign, k=k):
            moved = [x + sign * h * dx[:, k] for x, dx in zip((s1, s2, err), d, strict=True)]
            return fit_from_integrals(*moved, shift, t + sign * h * dt[k])[0]

        np.testing.assert_allclose(got[:, k], (fit(1) - fit(-1)) / (2 * h), rtol=1e-6)


def test_the_orifice_floor_has_a_zero_derivative_below_it():
    """Q_cap = C sqrt(p_cap) u for u < 0: its derivative in p_cap is C u / (2 sqrt(p_cap))
    inside the domain and 0 below the floor at p_cap = 0, where a trial stage past the
    boundary evaluates it, not NaN."""
    import jax

    from cylsweep.model.equations import valve_flows
    from cylsweep.model.params import ThetaStar

    theta = ThetaStar(0.05, 0.4, 0.02).as_theta()
    u, p_rod = -0.3, 0.5 * theta.P

    def q_cap(p_cap):
        return valve_flows(p_cap, p_rod, u, theta)[0]

    for p_cap in (0.2 * theta.P, 1e-6 * theta.P):
        expected = theta.C * u / (2 * np.sqrt(p_cap))
        np.testing.assert_allclose(jax.grad(q_cap)(p_cap), expected, rtol=1e-12)
    for p_cap in (-1e-3 * theta.P, 0.0):
        assert jax.grad(q_cap)(p_cap) == 0.0, p_cap


def test_derivatives_match_central_differences_at_tight_tolerance():
    """At rtol 1e-12 the FIT of the differentiated solve is smooth enough in u for central
    differences (fourth order, h = 2e-3; a smaller h meets the solve's noise) to check the
    tangents to 1e-4 of each value plus 1e-5 of the point's largest derivative. At the
    floor's point to 1e-3 and 1e-3: there the solve crosses the orifice's sqrt(head) at
    head = 0 within its last step, a kink of the discrete solution in θ* that the
    differences straddle (its derivatives at rtol 1e-8 stay within 2e-3 of these; its
    differences at rtol 1e-8 move by several %)."""
    engine = _engine(rtol=1e-12, atol=1e-14)
    u = _u(np.vstack([POINTS, AT_THE_FLOOR]))
    got = _tangents(engine, FAST, u)
    assert (got.gradient_reason == int(GradientReason.OK)).all()
    left = np.isfinite(got.t_e_gradient[..., 0])
    assert left[2:].all() and not left[:2].any(), "points 2 and 3 leave the domain, 0, 1 not"
    h = 2e-3
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        moved = {m: _solved(engine, FAST, u + m * step) for m in (-2, -1, 1, 2)}

        def fourth_order(values):  # the FIT's curvature at P* = 1 defeats second order
            return (8 * (values[1] - values[-1]) - (values[2] - values[-2])) / (12 * h)

        fd_fit = fourth_order({m: r.sensitivities.fit for m, r in moved.items()})
        scale = np.abs(got.fit_gradient).max(axis=(1, 2))[:, None]  # each point's largest
        miss = np.abs(got.fit_gradient[:, :, k] - fd_fit)
        tight = 1e-4 * np.abs(fd_fit) + 1e-5 * scale
        assert (miss[:3] <= tight[:3]).all(), (k, miss, fd_fit)
        assert (miss[3] <= 1e-3 * np.abs(fd_fit[3]) + 1e-3 * scale[3]).all(), (k, miss, fd_fit)
        # the exit times' derivative: the bisection's crossing, corrected by the implicit
        # function theorem, against differences of the exit times themselves
        fd_t_e = fourth_order({m: r.t_e[2:] for m, r in moved.items()})
        np.testing.assert_allclose(got.t_e_gradient[2, :, k], fd_t_e[0], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(got.t_e_gradient[3, :, k], fd_t_e[1], rtol=2e-3)


def test_the_grouped_derivatives_are_those_of_the_plain_sweep_and_of_a_solve_alone():
    """Under group batching the sweep's own solve is differentiated: its values are the
    plain solve's (the same steps, exits and statuses; the FIT and samples to rounding, as the
    differentiated program is compiled apart); its derivatives agree with those of each point
    solved on its own (map batching, a tangent pass after the sweep) within the solver's
    tolerances."""
    u = _u(POINTS)
    grouped = _engine()
    assert grouped.batching == "group"
    res = _solved(grouped, FAST, u)
    plain = grouped.solve_points(FAST, *_dap(u))
    for key in ("status", "t_e", "num_steps"):
        np.testing.assert_array_equal(getattr(res, key), getattr(plain, key), err_msg=key)
    for key in ("fit", "samples"):
        np.testing.assert_allclose(getattr(res, key), getattr(plain, key), rtol=1e-12, err_msg=key)
    per_point = _engine(batching="map")
    assert per_point.batching == "map"  # the per-point tangent pass, not the grouped solve
    alone = _tangents(per_point, FAST, u)
    np.testing.assert_array_equal(res.sensitivities.gradient_reason, alone.gradient_reason)
    # Two discretisations, each point's own steps against steps shared with its group-mates;
    # the tangents are not under error control: ~1e-4 of a point's largest derivative.
    scale = np.abs(alone.fit_gradient).max(axis=(1, 2))[:, None, None]
    miss = np.abs(res.sensitivities.fit_gradient - alone.fit_gradient)
    assert (miss <= 1e-4 * np.abs(alone.fit_gradient) + 2e-4 * scale).all(), miss / scale
    assert (miss > 1e-9 * scale).any()  # the two are solved apart, not one solve twice
    np.testing.assert_allclose(res.sensitivities.t_e_gradient, alone.t_e_gradient, rtol=1e-4)


def test_derivatives_match_an_independent_scipy_computation():
    """Central differences (h = 1e-3) of the FIT computed by scipy's DOP853 and Simpson's rule
    from physics.md alone, at the seed's worst point, the space's worst and an exit."""
    engine = _engine()
    u = _u(POINTS)
    got = _tangents(engine, FAST, u)
    t_u = engine.plan.durations[FAST]
    h = 1e-3
    for row in range(len(u)):
        for k in range(3):
            values = []
            for sign in (1, -1):
                moved = u[row].copy()
                moved[k] += sign * h
                D, A, P = 10.0 ** moved[0], moved[1], 10.0 ** moved[2]
                x0 = [0.0, 0.0, P / 2, A * P / 2]  # the job's "paper" initial state
                values.append(reference_fit(D, A, P, x0, 0.01, 0.15, t_u)[0])
            fd = (values[0] - values[1]) / (2 * h)
            np.testing.assert_allclose(
                got.fit_gradient[row, :, k], fd, rtol=1e-4, atol=5e-3, err_msg=f"{row} {k}"
            )


def test_a_stalled_point_is_marked_and_left_undefined():
    """(3.5, 0.57, 0.15) stalls at the end of the stroke at f* = 0.002 (tests/test_group.py):
    its t_e is the step floor's, so its derivatives are NaN and say why."""
    engine = _engine()
    got = _tangents(engine, 0, _u(np.array([[3.5, 0.57, 0.15]])))
    assert got.gradient_reason[0] == int(GradientReason.STALLED)
    assert np.isnan(got.fit_gradient).all() and np.isnan(got.t_e_gradient).all()


def test_reasons_name_ties_fallbacks_and_disagreements():
    left = Status.LEFT_DOMAIN_P_CAP_MIN
    status = np.array([[left, left]] * 5, dtype=np.uint8)
    t_e = np.array([[1.0, 2.0]] * 5)
    t_e[1] = [1.0, 1.0 + 1e-9]  # the two models end together: which ends the window changes
    margin = np.full((5, 2), 0.5)
    margin[2, 0] = 1e-9  # a second boundary at the exit
    passes = np.array([0, 0, 0, 1, 0])
    sweep = status.copy()
    sweep[4, 1] = Status.COMPLETED
    got = gradient_reasons(status, sweep, t_e, 10.0, margin, passes, np.ones(5, dtype=bool))
    expected = [
        GradientReason.OK,
        GradientReason.EXIT_KIND_TIE,
        GradientReason.EXIT_KIND_TIE,
        GradientReason.STIFF_FALLBACK,
        GradientReason.DIFFERS_FROM_SWEEP,
    ]
    assert got.tolist() == [int(r) for r in expected]


@pytest.fixture(scope="module")
def sensitivity_file(tmp_path_factory):
    directory = tmp_path_factory.mktemp("sensitivities")
    job = write_job(directory, sensitivities=True)
    from cylsweep.cli.main import main

    assert main(["run", str(job)]) == 0
    return directory / "job.h5"


def test_the_file_holds_the_derivatives_with_units_and_reasons(sensitivity_file):
    import cylsweep as cs

    with cs.open(sensitivity_file) as ds:
        grad = ds.fit_gradient
        assert grad.dims == ("input", "D", "A", "P", "channel", "parameter")
        assert list(ds.parameter.values) == ["log10_D", "A", "log10_P"]
        assert grad.attrs["units"] == "percent" and "derivative" in grad.attrs["long_name"]
        ok = ds.gradient_reason.values == int(GradientReason.OK)
        assert ok.any()
        assert set(np.unique(ds.gradient_reason_label.values)) <= {
            r.name.lower() for r in GradientReason
        }
        values = grad.sel(channel=["s", "v", "p_cap", "p_rod", "f"]).values
        fit = ds.fit.sel(channel=["s", "v", "p_cap", "p_rod", "f"]).values
        assert np.isfinite(values[ok & np.isfinite(fit).all(-1)]).all()
        assert np.isnan(values[~ok]).all()
        # "min" is the gradient of the channel with the lowest FIT
        lowest = np.nanargmin(np.where(np.isfinite(fit), fit, np.inf), axis=-1)
        expected = np.take_along_axis(values, lowest[..., None, None], axis=-2)[..., 0, :]
        np.testing.assert_array_equal(grad.sel(channel="min").values[ok], expected[ok])


def test_a_file_without_sensitivities_has_no_parameter_dimension(tmp_path, capsys):
    job = write_job(tmp_path)
    assert cli(capsys, "run", job).rc == 0
    import h5py

    with h5py.File(tmp_path / "job.h5") as f:
        assert "parameter" not in f and "fit_gradient" not in f


def test_the_gradient_search_finds_the_worst_case_of_the_seeds_box():
    """L-BFGS-B with forward-mode gradients, from the lowest point of the committed 4^3
    reference grid at f* = 0.15, reaches the worst case that the compass search found on the
    32^3 paper grid: -174.47 % at (1.327, 0.6528, 1) (docs/findings.md §3)."""
    from cylsweep.analysis.evaluate import PointEvaluator
    from cylsweep.analysis.worst import refine_by_gradient
    from cylsweep.store.reader import load

    rf = load("results/reference/coarse.h5")
    got = refine_by_gradient(rf, PointEvaluator(rf.job), "min", FAST, starts=1)
    assert got["fit"] == pytest.approx(-174.47, abs=0.01)
    assert got["P"] == pytest.approx(1.0)  # on the P* = 1 face of the box
    assert (got["D"], got["A"]) == (pytest.approx(1.327, rel=0.01), pytest.approx(0.6528, rel=0.01))
    assert 0 < got["search"]["solves"] <= 150  # the compass search needs about 300 here


def test_fitmap_draws_the_derivatives_and_they_match_the_grids_differences(
    sensitivity_file, tmp_path, capsys
):
    """|∇FIT| per grid cell against the FIT's own change between neighbouring grid points
    along P*: the same size to first order (median ratio within a factor of 2)."""
    from cylsweep.analysis import gradientmap
    from cylsweep.store.reader import load

    out = tmp_path / "maps"
    ran = cli(capsys, "fitmap", sensitivity_file, "-o", out, "--gradients", "--sample", 0)
    assert ran.rc == 0, ran.err
    for what in ("gradient", "dominant"):
        figure = out / f"{what}_min_input0.png"
        assert figure.is_file() and figure.stat().st_size > 10_000
    rf = load(sensitivity_file)
    g = gradientmap.gradients(rf, 0, "s")
    step = np.diff(np.log10(rf.P))[0]
    predicted = 0.5 * np.abs(g[:, :, :-1, 2] + g[:, :, 1:, 2]) * step
    actual = np.abs(np.diff(rf.fit[0][..., 0], axis=2))
    ok = np.isfinite(predicted) & (actual > 1e-6)
    assert ok.sum() >= 4
    assert 0.5 < np.median(predicted[ok] / actual[ok]) < 2
    assert set(np.unique(gradientmap.dominant(rf, g))) <= {-1, 0, 1, 2}


def test_fitmap_refuses_gradients_of_a_file_without_them(capsys, tmp_path):
    ran = cli(capsys, "fitmap", "results/reference/coarse.h5", "-o", tmp_path, "--gradients")
    assert ran.rc != 0 and "sensitivities: true" in ran.err and len(ran.err.splitlines()) == 1
