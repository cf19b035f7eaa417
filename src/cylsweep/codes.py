"""The codes and names that result files store: how a solve ended (`Status`), why a FIT is
what it is (`FitReason`), why a point's derivatives are what they are (`GradientReason`), the
parameters they are taken along, and the CF flag attributes of a code table.

Here, at the bottom of the package and free of JAX, so that reading a file (`cylsweep.open`,
`cylsweep.store`) loads neither JAX nor the solvers; `cylsweep.solve.status`, `.fit` and
`.tangent` use them and offer them too.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Status(IntEnum):
    """How a model's solve ended. Stored as uint8 in result files."""

    COMPLETED = 0
    LEFT_DOMAIN_S_MIN = 1
    LEFT_DOMAIN_S_MAX = 2
    LEFT_DOMAIN_P_CAP_MIN = 3
    LEFT_DOMAIN_P_CAP_MAX = 4
    LEFT_DOMAIN_P_ROD_MIN = 5
    LEFT_DOMAIN_P_ROD_MAX = 6
    STALLED = 7
    MAX_STEPS = 8
    SOLVER_FAILURE = 9

    @property
    def label(self) -> str:
        """The one spelling of the status everywhere: printed, in JSON and in result files'
        CF `flag_meanings` (one word each), e.g. `completed`, `left_domain_p_cap_min`."""
        return self.name.lower()

    @property
    def flag_meaning(self) -> str:
        """The label as a CF flag meaning; the same word as `label`."""
        return self.label

    @property
    def is_left_domain(self) -> bool:
        return self.name.startswith("LEFT_DOMAIN_")


class FitReason(IntEnum):
    """Why a FIT value is what it is. Stored beside the FIT in result files."""

    OK = 0
    CONSTANT_REFERENCE = 1
    EMPTY_WINDOW = 2  # fewer than two samples, or T_e = 0
    # The error integral is negative or not finite: an explicit Runge-Kutta quadrature with a
    # negative weight (Dopri5 has one) over steps far too long for the integrand (seen at loose
    # tolerances), or a solve that failed. The FIT is then unresolved, not 100.
    UNRESOLVED_INTEGRAL = 3


#: The coordinates the derivatives are taken in, in order.
PARAMETERS = ("log10_D", "A", "log10_P")
PARAMETER_LONG_NAMES = ("log10 D*", "A*", "log10 P*")


class GradientReason(IntEnum):
    """Why a point's derivatives are what they are. Stored beside them in result files.

    The FIT and t_e are piecewise smooth in θ*: their derivatives jump where the kind of an
    exit changes (which boundary a model meets, which model ends the window first, an exit
    or none), and they do not exist where a model stalls (its t_e is where the step size
    reaches the floor, not a crossing). A point whose derivatives are not given says why.
    """

    OK = 0
    STALLED = 1  # a model stalled: its end is the step floor's, not a function of θ*
    EXIT_KIND_TIE = 2  # a second boundary, the other model's end or t_u within solve.tangent.TIE
    NOT_SOLVED = 3  # a model ran out of steps or its solver failed
    STIFF_FALLBACK = 4  # solved by the implicit fallback, whose solve is not differentiated
    DIFFERS_FROM_SWEEP = 5  # the differentiated solve ended otherwise than the sweep's
    NOT_FINITE = 6  # a derivative came out infinite or NaN


def flag_attributes(enum: type[IntEnum]) -> dict[str, np.ndarray | str]:
    """CF flag attributes (`flag_values`, `flag_meanings`) of a code table: one word per code,
    in the order of the values."""
    members = list(enum)
    return {
        "flag_values": np.array([int(m) for m in members], dtype=np.uint8),
        "flag_meanings": " ".join(getattr(m, "flag_meaning", m.name.lower()) for m in members),
    }
