"""(d) Energy balance of the proposed model, dH/dt = -D v^2 + p~_cap Q_cap - p~_rod Q_rod."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

import cylsweep as cs
from cylsweep.model import equations as models


def _balance_error(model, point, initial):
    """max |H(t) - H(0) - ∫ power dt| / max |H(t) - H(0)|, H and power of the proposed model."""
    theta = cs.ThetaStar(*point)
    signal = cs.Sine(0.01, 0.15)
    sim = cs.simulate(model, theta, signal, initial=initial, samples=20001)
    ok = np.isfinite(sim.outputs[:, 0])
    t, y = sim.t[ok], sim.outputs[ok]
    assert len(t) > 500
    x = models.State(*(jnp.asarray(y[:, i]) for i in range(4)))
    params = theta.as_theta()
    energy = np.asarray(models.proposed_energy(x, params))
    dissipated, supplied = models.proposed_power(x, signal(jnp.asarray(t)), params)
    work = cumulative_simpson(np.asarray(supplied - dissipated), x=t, initial=0.0)
    change = energy - energy[0]
    return np.max(np.abs(change - work)) / np.max(np.abs(change))


@pytest.mark.parametrize("initial", ["paper", "balanced"])
@pytest.mark.parametrize("point", [(0.5, 0.8, 0.01), (0.01, 0.3, 0.3), (3.0, 1.0, 0.001)])
def test_proposed_energy_balance(point, initial):
    assert _balance_error("proposed", point, initial) <= 1e-6


def test_energy_balance_tells_the_models_apart():
    # The conventional trajectory does not satisfy the proposed model's balance: the check
    # above is sensitive to the model, not only to the quadrature.
    assert _balance_error("conventional", (0.5, 0.8, 0.01), "balanced") > 1e-3
