"""(a) cylsweep against an independent scipy DOP853 solve at rtol 1e-12, with domain events.

20 seeded random points over D* in [1e-4, 10] (log-uniform), A* in (0.05, 1], P* in [1e-3, 1]
(log-uniform); both models, both initial states, the seed's two test frequencies. At the default
tolerances every channel's error, max|x - x_ref| / max|x_ref| over the common existence
interval, is at most 1e-6 (for the force, relative to max(|p_cap| + A*|p_rod|), the size of
the terms it is the difference of), and t_e agrees to 1e-6 (relative).
"""

import warnings

import numpy as np
import pytest

import cylsweep as cs
from scipy_reference import reference_solve

RNG = np.random.default_rng(20261213)
POINTS = [
    (
        float(10 ** RNG.uniform(-4, 1)),
        float(RNG.uniform(0.05, 1.0)),
        float(10 ** RNG.uniform(-3, 0)),
        (0.15, 0.002)[i % 2],
    )
    for i in range(20)
]


def _initial(kind, A, P):
    return [0.0, 0.0, P / 2, A * P / 2] if kind == "paper" else [0.0, 0.0, A * P / 2, P / 2]


@pytest.mark.parametrize("initial", ["paper", "balanced"])
@pytest.mark.parametrize("model", cs.MODELS)
@pytest.mark.parametrize(
    "point", POINTS, ids=[f"D{p[0]:.2g}-A{p[1]:.2g}-P{p[2]:.2g}-f{p[3]}" for p in POINTS]
)
def test_matches_scipy_dop853(point, model, initial):
    D, A, P, f = point
    t_u = 5 / f
    sim = cs.simulate(model, cs.ThetaStar(D, A, P), cs.Sine(0.01, f), initial=initial)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # scipy probing the singular end
        t_e, ref, ref_final, message = reference_solve(
            model, D, A, P, _initial(initial, A, P), 0.01, f, t_u, sim.t
        )

    assert sim.t_e == pytest.approx(t_e, rel=1e-6), (sim.status.label, message)
    reached_end = t_e == t_u
    assert sim.exists_over_test_period == reached_end, (sim.status.label, message)

    n = min(len(ref), int(np.sum(np.isfinite(sim.outputs[:, 0]))))
    assert n >= 1
    final = np.array([*sim.final_state, sim.final_state.p_cap - A * sim.final_state.p_rod])
    ours = np.vstack([sim.outputs[:n], final])
    theirs = np.vstack([ref[:n], ref_final])
    # The force f = p_cap - A* p_rod is a difference of two pressure terms and can be a
    # thousand times smaller than either (the balanced state starts at f = 0): its error is
    # measured against the size of those terms, the scale its rounding and truncation live on.
    scale = np.max(np.abs(theirs), axis=0)
    scale[4] = np.max(np.abs(theirs[:, 2]) + A * np.abs(theirs[:, 3]))
    error = np.max(np.abs(ours - theirs), axis=0) / scale
    assert np.all(error <= 1e-6), dict(zip(cs.CHANNELS, error, strict=True))
    assert np.all(np.isnan(sim.outputs[sim.t > sim.t_e]))
