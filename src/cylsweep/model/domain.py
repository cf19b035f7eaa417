"""The domain of both models: where the state may be, and how far it is from leaving.

The stroke is s in (-L/2, L/2) and both pressures lie in [0, P] (physics.md §7). A solve ends
where the smallest margin below crosses zero.
"""

from __future__ import annotations

from cylsweep.model.equations import State
from cylsweep.model.params import Theta

#: The boundaries of the domain, in the order of `domain_margins`.
BOUNDARIES = ("s_min", "s_max", "p_cap_min", "p_cap_max", "p_rod_min", "p_rod_max")


def domain_margins(x: State, theta: Theta) -> tuple:
    """Distance of x to each boundary, relative to L or P; all positive inside the domain."""
    return (
        (x.s + theta.L / 2) / theta.L,
        (theta.L / 2 - x.s) / theta.L,
        x.p_cap / theta.P,
        (theta.P - x.p_cap) / theta.P,
        x.p_rod / theta.P,
        (theta.P - x.p_rod) / theta.P,
    )
