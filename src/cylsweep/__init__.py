"""cylsweep: the conventional and the proposed hydraulic-cylinder models, side by side.

Importing cylsweep switches JAX to float64: the two models differ by terms of relative size P*,
which single precision cannot resolve. It first sets the XLA and equinox options its kernels
need (`cylsweep.plumbing.xla_setup`): equinox's runtime checks return NaN instead of raising
through a host callback, and XLA:CPU hoists a solver's whole loop into one function.
"""

import os
import sys
from typing import TYPE_CHECKING

from cylsweep.plumbing import xla_setup

xla_setup.configure()  # before JAX starts and equinox is first imported

# float64 from JAX's first import on, without importing JAX here: `cylsweep --version`, `--help`
# and errors found before any solve answer without paying for it (docs/performance.md).
os.environ.setdefault("JAX_ENABLE_X64", "1")
if "jax" in sys.modules:  # imported before cylsweep: its configuration is already read
    sys.modules["jax"].config.update("jax_enable_x64", True)

from cylsweep.errors import CylsweepError, ParameterError  # noqa: E402

if TYPE_CHECKING:  # the lazy names below, with their real signatures, for type checkers and IDEs
    from cylsweep.analysis.show import fit_map, show
    from cylsweep.codes import Status
    from cylsweep.faces.api import sweep
    from cylsweep.model.equations import State
    from cylsweep.model.inputs import Chirp, Sine, Step, Tabulated
    from cylsweep.model.params import EXPERIMENT_THETA, Scales, Theta, ThetaStar, scales, to_star
    from cylsweep.names import CHANNELS, MODELS
    from cylsweep.solve.settings import SolverSettings
    from cylsweep.solve.single import Simulation, simulate
    from cylsweep.store.dataset import open_results as open  # noqa: F401  (not in __all__)
    from cylsweep.store.dataset import to_si

__version__ = "0.1.0"

#: Imported on first use, so that `import cylsweep` loads neither JAX nor xarray. Keep it and
#: the `TYPE_CHECKING` imports above alike (tests/test_api_surface.py checks).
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
    "Status": ("cylsweep.codes", "Status"),
    "open": ("cylsweep.store.dataset", "open_results"),
    "to_si": ("cylsweep.store.dataset", "to_si"),
    "sweep": ("cylsweep.faces.api", "sweep"),
    "show": ("cylsweep.analysis.show", "show"),
    "fit_map": ("cylsweep.analysis.show", "fit_map"),
}


def __dir__() -> list[str]:
    """The whole API, lazy names included, for tab completion: `__all__` and `open`, which
    `from cylsweep import *` leaves out so as not to replace the builtin `open`."""
    return sorted({*__all__, *_LAZY})


def __getattr__(name: str) -> object:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'cylsweep' has no attribute {name!r}")


#: What `from cylsweep import *` gives: the API but `open` (use `cylsweep.open`).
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
    "scales",
    "show",
    "simulate",
    "sweep",
    "to_si",
    "to_star",
]
