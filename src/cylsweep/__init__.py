"""cylsweep: the conventional and the proposed hydraulic-cylinder models, side by side.

Importing cylsweep switches JAX to float64: the two models differ by terms of relative size P*,
which single precision cannot resolve. It first sets the XLA and equinox options its kernels
need (`cylsweep.runtime.xla_setup`): equinox's runtime checks return NaN instead of raising
through a host callback, and XLA:CPU hoists a solver's whole loop into one function.
"""

from cylsweep.runtime import xla_setup

xla_setup.configure()  # before JAX starts and equinox is first imported

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from cylsweep.errors import CylsweepError, ParameterError  # noqa: E402
from cylsweep.model.equations import CHANNELS, MODELS, State  # noqa: E402
from cylsweep.model.inputs import Chirp, Sine, Step, Tabulated  # noqa: E402
from cylsweep.model.params import (  # noqa: E402
    EXPERIMENT_THETA,
    Scales,
    Theta,
    ThetaStar,
    scales,
    to_star,
)
from cylsweep.solve.settings import SolverSettings  # noqa: E402
from cylsweep.solve.single import Simulation, simulate  # noqa: E402
from cylsweep.solve.status import Status  # noqa: E402

__version__ = "0.1.0"

#: Imported on first use, so that `import cylsweep` does not load xarray.
_LAZY = {
    "open": ("cylsweep.store.dataset", "open_results"),
    "to_si": ("cylsweep.store.dataset", "to_si"),
    "sweep": ("cylsweep.run.api", "sweep"),
    "show": ("cylsweep.analysis.show", "show"),
    "fit_map": ("cylsweep.analysis.show", "fit_map"),
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'cylsweep' has no attribute {name!r}")


__all__ = [
    "CHANNELS",
    "EXPERIMENT_THETA",
    "MODELS",
    "Chirp",
    "CylsweepError",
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
    "fit_map",
    "open",
    "scales",
    "show",
    "simulate",
    "sweep",
    "to_si",
    "to_star",
]
