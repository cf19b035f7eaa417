"""Solve a model on the sample times of an experiment, driven by a given input.

Validation, identification and the synthetic truth all need one solve from an initial state
x0 at the first sample time to the last, sampled at the experiment's own times (which are
near-uniform, not exactly `linspace`). This is `cylsweep.solve.single.solve_core` with those times;
nothing here re-states an equation.

A measured input is `inputs.Tabulated` (linear interpolation), with no jump times. Its slope
changes at every sample, and the controller steps across those kinks with some rejected steps
(counts in docs/performance.md, "Numbers kept out of the code"). Declaring every sample a
jump time (`ClipStepSizeController(jump_ts=...)`) was tried: it
stalled the solve after a few hundred samples (a step clipped to a sliver below the stall
floor next to a jump time), for Dopri5 and Tsit5 alike, so it is not used.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from cylsweep.model.equations import Formulation, State
from cylsweep.model.inputs import Signal, as_arrays
from cylsweep.model.params import Theta, scales
from cylsweep.solve.settings import SOLVERS, Controls, SolverSettings
from cylsweep.solve.single import Solution, solve_core

#: Experiment solves: data noise is far above these tolerances (atol in units of each
#: coordinate's scale, see `SolverSettings`).
EXPERIMENT_SETTINGS = SolverSettings(method="dopri5", rtol=1e-8, atol=1e-10)


def solve_on_times(
    form: Formulation,
    theta: Theta,
    signal: Signal,
    x0: State,
    ts: Any,
    settings: SolverSettings = EXPERIMENT_SETTINGS,
) -> Solution:
    """Solve `form` from x0 at ts[0] to ts[-1], sampling the five outputs at ts (unjitted)."""
    ts = jnp.asarray(ts, dtype=float)
    sc = scales(theta)
    return solve_core(
        form,
        SOLVERS[settings.method](),
        int(settings.max_steps),
        signal,
        theta,
        State(*(jnp.asarray(x, dtype=float) for x in x0)),
        ts[0],
        ts[-1],
        ts,
        Controls.from_settings(settings, ts[-1] - ts[0]),
        form.coordinate_scales(sc.length, sc.velocity, sc.pressure, sc.volume),
    )


_solve_jit = eqx.filter_jit(solve_on_times)


def simulate_on_times(
    form: Formulation,
    theta: Theta,
    signal: Signal,
    x0: State,
    ts: Any,
    settings: SolverSettings = EXPERIMENT_SETTINGS,
) -> Solution:
    """`solve_on_times`, jitted, with every number as a float64 array (traced, not baked)."""
    theta = jax.tree.map(lambda a: jnp.asarray(a, dtype=float), theta)
    x0 = State(*(jnp.asarray(x, dtype=float) for x in x0))
    return _solve_jit(form, theta, as_arrays(signal), x0, jnp.asarray(ts, dtype=float), settings)
