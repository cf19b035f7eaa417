"""cylsweep: the conventional and the proposed hydraulic-cylinder models, side by side.

Importing cylsweep switches JAX to float64: the two models differ by terms of relative size P*,
which single precision cannot resolve. When the persistent compilation cache is asked for
(`CYLSWEEP_COMPILATION_CACHE`, see `cylsweep.compilation_cache`), it also makes equinox's
runtime checks return NaN instead of raising through a host callback, which JAX cannot cache.
"""

import os

if os.environ.get("CYLSWEEP_COMPILATION_CACHE", "off").lower() != "off":
    os.environ.setdefault("EQX_ON_ERROR", "nan")  # before equinox is first imported

import jax

jax.config.update("jax_enable_x64", True)

from cylsweep.inputs import Chirp, Sine, Step, Tabulated  # noqa: E402
from cylsweep.models import CHANNELS, MODELS, State  # noqa: E402
from cylsweep.params import (  # noqa: E402
    EXPERIMENT_THETA,
    ParameterError,
    Scales,
    Theta,
    ThetaStar,
    scales,
    to_star,
)
from cylsweep.solve import Simulation, SolverSettings, Status, simulate  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "CHANNELS",
    "EXPERIMENT_THETA",
    "MODELS",
    "Chirp",
    "ParameterError",
    "Scales",
    "Simulation",
    "Sine",
    "SolverSettings",
    "State",
    "Status",
    "Step",
    "Tabulated",
    "Theta",
    "ThetaStar",
    "__version__",
    "scales",
    "simulate",
    "to_star",
]
