"""Which array library evaluates an expression: JAX inside a kernel, numpy on the host.

The model's equations are written once, with operators and the few functions both libraries
share (`sqrt`, `ones_like`, `zeros`, ...). Inside a traced kernel they must be JAX; on the
host (the initial states, the FIT's shift, the scales of a figure) numpy gives the same
IEEE results and compiles nothing, where an eager JAX operation compiles a small program for
every new array shape (docs/performance.md, "Analysis").
"""

from __future__ import annotations

from types import ModuleType

import jax
import jax.numpy as jnp
import numpy as np


def namespace(*values: object) -> ModuleType:
    """`jax.numpy` if any of `values` is a JAX array or a tracer, else `numpy`."""
    return jnp if any(isinstance(v, jax.Array) for v in values) else np
