"""(f) One compile per (model, solver, shape): new parameter values reuse the compiled solve."""

import cylsweep as cs
from cylsweep.solve.single import TRACE_COUNTS


def _traces():
    return sum(TRACE_COUNTS.values())


def test_new_parameter_values_do_not_recompile():
    # A sample count no other test uses gives this test a shape of its own.
    shape = {"samples": 173}
    before = _traces()
    cs.simulate("proposed", cs.ThetaStar(0.5, 0.8, 0.01), cs.Sine(0.01, 0.15), **shape)
    assert _traces() == before + 1
    for theta, signal in [
        (cs.ThetaStar(0.02, 0.3, 0.2), cs.Sine(0.02, 0.15)),
        (cs.ThetaStar(3.0, 1.0, 0.001), cs.Sine(0.005, 0.002)),
    ]:
        cs.simulate("proposed", theta, signal, **shape, initial="balanced", duration=50.0)
    settings = cs.SolverSettings(rtol=1e-9, atol=1e-11, stall_step=1e-10)
    cs.simulate(
        "proposed", cs.ThetaStar(1.0, 0.5, 0.1), cs.Sine(0.01, 0.1), **shape, settings=settings
    )
    assert _traces() == before + 1


def test_other_model_or_solver_compiles_once_each():
    shape = {"samples": 174}
    theta, signal = cs.ThetaStar(0.5, 0.8, 0.01), cs.Sine(0.01, 0.15)
    before = _traces()
    for _ in range(2):
        cs.simulate("conventional", theta, signal, **shape)
        cs.simulate("proposed", theta, signal, **shape, settings=cs.SolverSettings(method="tsit5"))
    assert _traces() == before + 2
