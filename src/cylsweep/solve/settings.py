"""The numerical settings of a solve: the solvers offered, tolerances, budgets, step floor.

`SolverSettings` is what a person chooses (host values, checked); `Controls` is its traced
image, so that one compiled solve serves every tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import diffrax
import equinox as eqx
import numpy as np

from cylsweep.errors import ParameterError
from cylsweep.model.arrays import namespace
from cylsweep.model.arraytypes import Scalar
from cylsweep.names import SOLVER_NAMES

#: The solvers a job or `simulate` may name.
_SOLVER_CLASSES = (diffrax.Tsit5, diffrax.Dopri5, diffrax.Dopri8, diffrax.Kvaerno5)
SOLVERS = dict(zip(SOLVER_NAMES, _SOLVER_CLASSES, strict=True))

#: The explicit solvers: those that `cylsweep.solve.group` can step as groups of points.
EXPLICIT = ("tsit5", "dopri5", "dopri8")


@dataclass(frozen=True)
class SolverSettings:
    """Numerical settings of a solve.

    `rtol` and `atol` are diffrax's tolerances, with `atol` in units of the characteristic scale
    of each coordinate (L, L/T_s, b, A_cap L): the same meaning for a dimensional θ as for θ*.
    `stall_step` is the step-size floor as a fraction of the test period.

    The defaults are chosen to keep the error of a single solve below 1e-6 of each channel's
    peak against a DOP853 reference at rtol 1e-12, which tests/test_reference.py checks; the
    force's error is measured against the peak of its two pressure terms, since
    f = A_cap p_cap - A_rod p_rod can be far smaller than the pressures. The comparison of
    solvers and tolerances behind the choice is in docs/performance.md.
    """

    method: str = "dopri8"
    rtol: float = 1e-11
    atol: float = 1e-13
    max_steps: int = 1_000_000
    stall_step: float = 1e-12

    def __post_init__(self) -> None:
        if self.method not in SOLVERS:
            raise ParameterError(
                f"unknown solver {self.method!r}; choose one of {', '.join(SOLVERS)}"
            )
        for name in ("rtol", "atol", "stall_step"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"solver {name} must be positive, got {value!r}")
        if int(self.max_steps) != self.max_steps or self.max_steps < 1:
            raise ParameterError(
                f"solver max_steps must be a positive integer, got {self.max_steps!r}"
            )


class Controls(eqx.Module):
    """Traced numerical controls of a solve: tolerances and the step-size floor."""

    rtol: Scalar
    atol: Scalar
    dtmin: Scalar

    @classmethod
    def from_settings(cls, settings: SolverSettings, t_u: Scalar) -> Controls:
        xp = namespace(t_u)  # numpy on the host: an eager JAX product compiles (arrays.py)
        return cls(
            rtol=xp.asarray(settings.rtol, dtype=float),
            atol=xp.asarray(settings.atol, dtype=float),
            dtmin=xp.asarray(settings.stall_step, dtype=float) * xp.asarray(t_u, dtype=float),
        )
