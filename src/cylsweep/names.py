"""The names a user types or reads, in one place that imports nothing: the models, the output
channels, the solvers, the executors, the fields of θ and the figure formats.

The command line offers them as choices and the config files accept them, so `cylsweep --help`
and an error in a config file answer without importing JAX (docs/performance.md). The modules
that compute with them (`cylsweep.model.equations`, `cylsweep.solve.settings`,
`cylsweep.run.executors`) take them from here.
"""

from __future__ import annotations

#: The two models, in the order of every per-model array.
MODELS = ("conventional", "proposed")

#: The output channels, in the order of every per-channel array.
CHANNELS = ("s", "v", "p_cap", "p_rod", "f")

#: The channel names an analysis accepts: the five outputs, and their minimum.
CHANNEL_CHOICES = (*CHANNELS, "min")

#: The solvers a job or `simulate` may name (`cylsweep.solve.settings.SOLVERS`).
SOLVER_NAMES = ("tsit5", "dopri5", "dopri8", "kvaerno5")

#: Where a sweep's tiles are solved (`cylsweep.run.executors`).
EXECUTOR_KINDS = ("local", "dask", "slurm")

#: The fields of dimensional θ, in the order of `cylsweep.model.params.Theta` (`--free`).
THETA_FIELDS = ("M", "D", "L", "A_cap", "A_rod", "b", "C", "P")
#: Their SI units.
THETA_UNITS = {
    "M": "kg",
    "D": "N s/m",
    "L": "m",
    "A_cap": "m^2",
    "A_rod": "m^2",
    "b": "Pa",
    "C": "m^(5/2)/kg^(1/2)",
    "P": "Pa",
}

#: The vector format written beside every PNG (`cylsweep.plumbing.figures`).
VECTOR_FORMAT = "svg"
#: The formats a figure can be saved in (`--format`).
FIGURE_FORMATS = ("png", VECTOR_FORMAT)
