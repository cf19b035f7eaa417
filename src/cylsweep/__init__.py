"""cylsweep: the conventional and the proposed hydraulic-cylinder models, side by side.

Importing cylsweep switches JAX to float64: the two models differ by terms of relative size P*,
which single precision cannot resolve. It first sets the XLA and equinox options its kernels
need (`cylsweep.runtime.xla_setup`): equinox's runtime checks return NaN instead of raising
through a host callback, and XLA:CPU hoists a solver's whole loop into one function.
"""

import os
import sys

from cylsweep.runtime import xla_setup

xla_setup.configure()  # before JAX starts and equinox is first imported

# float64 from JAX's first import on, without importing JAX here: `cylsweep --version`, `--help`
# and errors found before any solve answer without paying for it (docs/performance.md).
os.environ.setdefault("JAX_ENABLE_X64", "1")
if "jax" in sys.modules:  # imported before cylsweep: its configuration is already read
    sys.modules["jax"].config.update("jax_enable_x64", True)

from cylsweep.errors import CylsweepError, ParameterError  # noqa: E402

__version__ = "0.1.0"

#: Imported on first use, so that `import cylsweep` loads neither JAX nor xarray.
_LAZY = {
    "CHANNELS": ("cylsweep.names", "CHANNELS"),
    "MODELS": ("cylsweep.names", "MODELS"),
    "State": ("cylsweep.model.equations", "State"),
    "Chirp": ("cylsweep.model.inputs", "Chirp"),
    "Sine": ("cylsweep.model.inputs", "Sine"),
    "Step": ("cylsweep.model.inputs", "Step"),
    "Tabulated": ("cylsweep.model.inputs", "Tabulated"),
    "EXPERIMENT_THETA": ("cylsweep.model.params", "EXPERIMENT_THETA"),
    "Scales": ("cylsweep.model.params", "Scales"),
    "Theta": ("cylsweep.model.params", "Theta"),
    "ThetaStar": ("cylsweep.model.params", "ThetaStar"),
    "scales": ("cylsweep.model.params", "scales"),
    "to_star": ("cylsweep.model.params", "to_star"),
    "SolverSettings": ("cylsweep.solve.settings", "SolverSettings"),
    "Simulation": ("cylsweep.solve.single", "Simulation"),
    "simulate": ("cylsweep.solve.single", "simulate"),
    "Status": ("cylsweep.solve.status", "Status"),
    "open": ("cylsweep.store.dataset", "open_results"),
    "to_si": ("cylsweep.store.dataset", "to_si"),
    "sweep": ("cylsweep.run.api", "sweep"),
    "show": ("cylsweep.analysis.show", "show"),
    "fit_map": ("cylsweep.analysis.show", "fit_map"),
}


def __dir__() -> list[str]:
    return sorted(__all__)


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
