"""Port-Hamiltonian ("physical") forms of both models: dx/dt = F(x) ∇H(x) + g(x) Q.

The state is x = (s, p_m, p_cap, p_rod) with the momentum p_m = M v, except for the
energy-coordinate form of Proposition 6, whose state is (s, p_m, V~_cap, V~_rod). The input
port is the pair of valve flows Q = (Q_cap, Q_rod) of eq. (2), so g(x) is a 4 x 2 matrix and the
port output is y = g(x)^T ∇H(x). F = J - R with J skew-symmetric and R = diag(0, D, 0, 0) >= 0,
which gives passivity: dH/dt = -D v^2 + y^T Q.

These forms restate `cylsweep.model.equations` for the study of structure; the solver uses
`cylsweep.model.equations`. Tests check that both agree at random states. J23 and J24 of the
proposed model are the corrected ones of physics.md §6.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from cylsweep.model.arraytypes import Coordinates, RealArray, Value
from cylsweep.model.equations import (
    chamber_volumes,
    compressed_pressure,
    proposed_modulus,
    valve_flows,
)
from cylsweep.model.params import Theta


class PhysicalForm(NamedTuple):
    """F (4 x 4), ∇H (4,) and g (4 x 2) at one state."""

    F: RealArray  # 4 x 4
    grad_H: RealArray  # (4,)
    g: RealArray  # 4 x 2

    def rates(self, q: Value) -> RealArray:
        """dx/dt = F ∇H + g Q for the flow pair Q = (Q_cap, Q_rod)."""
        return self.F @ self.grad_H + self.g @ jnp.asarray(q)

    def port_output(self) -> RealArray:
        """y = g^T ∇H, the port variable conjugate to Q."""
        return self.g.T @ self.grad_H


def _structure(theta: Theta, j23: Value, j24: Value) -> RealArray:
    """F = J - R with the coupling entries J23, J24 and the damping R22 = D."""
    zero = jnp.zeros_like(j23)
    one = jnp.ones_like(j23)
    return jnp.array(
        [
            [zero, one, zero, zero],
            [-one, -theta.D * one, j23, j24],
            [zero, -j23, zero, zero],
            [zero, -j24, zero, zero],
        ]
    )


def _flow_ports(g3: Value, g4: Value) -> RealArray:
    zero = jnp.zeros_like(g3)
    return jnp.array([[zero, zero], [zero, zero], [g3, zero], [zero, g4]])


def conventional_energy(x: Coordinates, theta: Theta) -> Value:
    """H of eq. (3): p_m^2 / (2M) - V_cap (b + p_cap) - V_rod (b + p_rod)."""
    s, p_m, p_cap, p_rod = x
    v_cap, v_rod = chamber_volumes(s, theta)
    return p_m**2 / (2 * theta.M) - v_cap * (theta.b + p_cap) - v_rod * (theta.b + p_rod)


def conventional_form(x: Coordinates, theta: Theta) -> PhysicalForm:
    """Eq. (3) at x = (s, p_m, p_cap, p_rod)."""
    s, p_m, p_cap, p_rod = x
    v_cap, v_rod = chamber_volumes(s, theta)
    grad_h = jnp.array(
        [
            -theta.A_cap * (theta.b + p_cap) + theta.A_rod * (theta.b + p_rod),
            p_m / theta.M,
            -v_cap,
            -v_rod,
        ]
    )
    j23 = theta.b * theta.A_cap / v_cap
    j24 = -theta.b * theta.A_rod / v_rod
    return PhysicalForm(
        F=_structure(theta, j23, j24),
        grad_H=grad_h,
        g=_flow_ports(theta.b / v_cap, -theta.b / v_rod),
    )


def proposed_energy_momentum(x: Coordinates, theta: Theta) -> Value:
    """H of eq. (9) in x = (s, p_m, p_cap, p_rod): p_m^2/(2M) + sum V (b~ - b)^2 / (2b)."""
    s, p_m, p_cap, p_rod = x
    v_cap, v_rod = chamber_volumes(s, theta)
    pt_cap = compressed_pressure(p_cap, theta)
    pt_rod = compressed_pressure(p_rod, theta)
    return p_m**2 / (2 * theta.M) + (v_cap * pt_cap**2 + v_rod * pt_rod**2) / (2 * theta.b)


def proposed_form(x: Coordinates, theta: Theta) -> PhysicalForm:
    """Eq. (9)/(12) at x = (s, p_m, p_cap, p_rod).

    J23 and J24 are the corrected ones of physics.md §6.
    """
    s, p_m, p_cap, p_rod = x
    v_cap, v_rod = chamber_volumes(s, theta)
    b_cap = proposed_modulus(p_cap, theta)
    b_rod = proposed_modulus(p_rod, theta)
    pt_cap = compressed_pressure(p_cap, theta)
    pt_rod = compressed_pressure(p_rod, theta)
    grad_h = jnp.array(
        [
            (theta.A_cap * pt_cap**2 - theta.A_rod * pt_rod**2) / (2 * theta.b),
            p_m / theta.M,
            v_cap * pt_cap / b_cap,
            v_rod * pt_rod / b_rod,
        ]
    )
    j23 = +theta.b * (1 + 2 * p_cap / theta.b) * theta.A_cap / v_cap
    j24 = -theta.b * (1 + 2 * p_rod / theta.b) * theta.A_rod / v_rod
    return PhysicalForm(
        F=_structure(theta, j23, j24),
        grad_H=grad_h,
        g=_flow_ports(b_cap / v_cap, -b_rod / v_rod),
    )


def volume_energy(x: Coordinates, theta: Theta) -> Value:
    """H of eq. (10) in x = (s, p_m, V~_cap, V~_rod): p_m^2/(2M) + b V~^2 / (2 V(s)) per side."""
    s, p_m, vt_cap, vt_rod = x
    v_cap, v_rod = chamber_volumes(s, theta)
    return p_m**2 / (2 * theta.M) + theta.b * (vt_cap**2 / v_cap + vt_rod**2 / v_rod) / 2


def volume_form(x: Coordinates, theta: Theta) -> PhysicalForm:
    """Eq. (10) of Proposition 6: constant F_A, and g_A = the identity on the flow ports.

    The rod-side port enters with a minus sign (dV~_rod/dt = +A_rod v - Q_rod, physics.md §5).
    """
    s, p_m, vt_cap, vt_rod = x
    v_cap, v_rod = chamber_volumes(s, theta)
    pt_cap = theta.b * vt_cap / v_cap
    pt_rod = theta.b * vt_rod / v_rod
    grad_h = jnp.array(
        [
            (-theta.A_cap * pt_cap**2 + theta.A_rod * pt_rod**2) / (2 * theta.b),
            p_m / theta.M,
            pt_cap,
            pt_rod,
        ]
    )
    one = jnp.ones_like(pt_cap)
    return PhysicalForm(
        F=_structure(theta, theta.A_cap * one, -theta.A_rod * one),
        grad_H=grad_h,
        g=_flow_ports(one, -one),
    )


def flows(x: Coordinates, u: Value, theta: Theta) -> RealArray:
    """The flow pair Q = (Q_cap, Q_rod) of eq. (2) at x = (s, p_m, p_cap, p_rod)."""
    _, _, p_cap, p_rod = x
    return jnp.array(valve_flows(p_cap, p_rod, u, theta))
