"""(c) Property 2: as P* -> 0 the proposed model tends to the conventional one."""

import numpy as np
import pytest

import cylsweep as cs
from cylsweep.solve.fit import fit_ratio


@pytest.mark.parametrize("initial", ["paper", "balanced"])
def test_fit_between_models_rises_to_100_as_p_star_falls(initial):
    deficits = []
    for p_star in (1e-2, 1e-4, 1e-6):
        theta = cs.ThetaStar(0.5, 0.8, p_star)
        signal = cs.Sine(0.01, 0.15)
        ref = cs.simulate("conventional", theta, signal, initial=initial)
        cand = cs.simulate("proposed", theta, signal, initial=initial)
        fit, reason = fit_ratio(ref.outputs, cand.outputs)  # over the common [0, T_e]
        assert np.all(np.asarray(reason) == 0)
        deficits.append(100.0 - np.asarray(fit))
    d2, d4, d6 = deficits
    # The models differ by terms of relative size P*, so the FIT deficit falls about as fast.
    assert np.all(d2 > 0.1), d2
    assert np.all(d4 < 0.1 * d2), (d2, d4)
    assert np.all(d6 < 0.1 * d4), (d4, d6)
    assert np.all(100.0 - d6 > 99.99), d6
