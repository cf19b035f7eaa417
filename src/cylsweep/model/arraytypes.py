"""Names for the arrays of `cylsweep.model` and `cylsweep.solve`, as jaxtyping annotations.

They document the dtype and the shape of a value; nothing checks them at run time (no
`jaxtyped` decorator), and mypy reads `Float[X, "..."]` as `X`. The equations run on numpy
on the host and on JAX inside a kernel (`cylsweep.model.arrays.namespace`), so the names
for their values accept both, and Python numbers too; the names built on
`Array` are what only a JAX computation returns.

Shapes: `*batch` is any shape shared by the values it goes with (none for one point, the
vmapped axes of a batch), `n` a count of points or samples, `S` the output samples,
`channel` the output channels (s, v, p_cap, p_rod, f). The fields of the group solve's
states have their shapes in comments (`cylsweep.solve.group`).

Importing this module costs nothing on top of the modules that use it: they import JAX and
equinox, which imports jaxtyping.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int, PyTree

#: The real values of the equations: JAX or numpy arrays, or numbers (numpy's float64 is a
#: float). Narrower than `ArrayLike`, whose bools and complex numbers have no order or no
#: negation, and what diffrax takes for a real scalar.
_Real = Array | np.ndarray | float

#: A real number: a Python float, a 0-d numpy or JAX array, or a tracer of one.
Scalar = Float[_Real, ""]
#: A real number or an array of them, numpy or JAX (a parameter, a state component, a time):
#: the values the equations take and return, batched or not.
Value = Float[_Real, "*batch"]
#: A real JAX array of any shape (what a `jax.numpy` computation returns).
RealArray = Float[Array, "..."]
#: A truth value or an array of them, numpy or JAX (a condition checked everywhere).
BoolLike = Bool[ArrayLike, "*batch"]
#: A JAX array of booleans, any shape (masks, flags).
BoolArray = Bool[Array, "..."]
#: A JAX array of integers, any shape (step counts, status codes).
IntArray = Int[Array, "..."]
#: An integer count or code, a Python int or an integer array of any shape (numpy or JAX).
IntLike = Int[Array | np.ndarray, "..."] | np.integer | int
#: A real array, numpy (built on the host) or JAX (in a kernel), any shape.
Reals = Float[Array | np.ndarray, "..."]
#: A boolean array, numpy or JAX, any shape.
Bools = Bool[Array | np.ndarray, "..."]
#: An integer array, numpy or JAX, any shape.
Ints = Int[Array | np.ndarray, "..."]
#: A real array on the host (numpy), any shape.
HostArray = Float[np.ndarray, "..."]
#: One value per point or per time: a 1-D array, numpy or JAX.
PointArray = Float[Array | np.ndarray, " n"]
#: Sample times: a 1-D array, numpy or JAX.
Times = Float[Array | np.ndarray, " S"]
#: Output samples with the channel as last axis, numpy or JAX.
Outputs = Float[Array | np.ndarray, "*batch channel"]

#: A state in some coordinates: four components of one shape, numpy or JAX (`State` is the
#: pressure state; a `Formulation` maps it to and from its own coordinates).
Coordinates = tuple[Value, Value, Value, Value]
#: The five output channels (s, v, p_cap, p_rod, f), each of one shape.
Channels = tuple[Value, Value, Value, Value, Value]
#: A pytree whose leaves are arrays (a solver state, a loop carry, diffrax's `y`); mypy
#: reads any `PyTree[...]` as `Any`.
ArrayTree = PyTree[ArrayLike]

__all__ = [
    "ArrayTree",
    "BoolArray",
    "BoolLike",
    "Bools",
    "Channels",
    "Coordinates",
    "HostArray",
    "IntArray",
    "IntLike",
    "Ints",
    "Outputs",
    "PointArray",
    "RealArray",
    "Reals",
    "Scalar",
    "Times",
    "Value",
]
