"""The richer synthetic truth: the proposed model plus friction and internal leakage.

This module is the only place where terms outside the paper's nominal models live; it calls the
pieces of `cylsweep.model.equations` and adds to them, so that module stays exactly eqs. (1)
and (8).
Dimensional SI units, pressure coordinates (s, v, p_cap, p_rod):

    M dv/dt = -D v + f - F_fr(v)
    F_fr(v) = (F_c + (F_s - F_c) exp(-(v / v_s)^2)) tanh(v / v_eps)    Coulomb + Stribeck
    Q_leak  = C_L (p_cap - p_rod)                                        laminar, cap -> rod
    dp_cap/dt, dp_rod/dt: eq. (8) with Q_cap - Q_leak and Q_rod - Q_leak

Viscous friction is the model's own D. tanh(v / v_eps) is a smooth sign, so the vector field
stays continuous for the explicit adaptive solver; v_eps is a small velocity (stated in the
config). With F_c = F_s = 0 and C_L = 0 this is the proposed model itself (a test checks it).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp

from cylsweep.model.equations import (
    Formulation,
    State,
    acceleration,
    pressure_rates,
    valve_flows,
)
from cylsweep.model.params import Theta


class Friction(eqx.Module):
    """Coulomb + Stribeck friction [N], with the velocities that shape it [m/s]."""

    coulomb: Any
    stribeck: Any
    stribeck_velocity: Any
    smoothing_velocity: Any

    def force(self, v: Any) -> Any:
        """F_fr(v), opposing the motion."""
        peak = self.coulomb + (self.stribeck - self.coulomb) * jnp.exp(
            -((v / self.stribeck_velocity) ** 2)
        )
        return peak * jnp.tanh(v / self.smoothing_velocity)


def leakage_flow(p_cap: Any, p_rod: Any, coefficient: Any) -> Any:
    """Laminar internal leakage across the piston, Q_leak = C_L (p_cap - p_rod) [m^3/s]."""
    return coefficient * (p_cap - p_rod)


class TruthForm(Formulation):
    """The proposed model with friction and leakage, y = (s, v, p_cap, p_rod) in SI units.

    A `Formulation`, so `cylsweep.solve.single.solve_core` solves it with the same domain event,
    stall rule and error control as the nominal models.
    """

    friction: Friction
    leakage: Any  # C_L [m^3/(s Pa)]

    def encode(self, x: State, theta: Theta) -> tuple:
        return tuple(x)

    def decode(self, y: tuple, theta: Theta) -> State:
        return State(*y)

    def rates(self, y: tuple, u: Any, theta: Theta) -> tuple:
        x = State(*y)
        q_cap, q_rod = valve_flows(x.p_cap, x.p_rod, u, theta)
        q_leak = leakage_flow(x.p_cap, x.p_rod, self.leakage)
        dp_cap, dp_rod = pressure_rates(self.model, x, q_cap - q_leak, q_rod - q_leak, theta)
        dv = acceleration(x.v, x.p_cap, x.p_rod, theta) - self.friction.force(x.v) / theta.M
        return (x.v, dv, dp_cap, dp_rod)

    def coordinate_scales(self, length, velocity, pressure, volume):
        return (length, velocity, pressure, pressure)


def truth_form(friction: Friction, leakage: float) -> TruthForm:
    """The richer truth on top of the proposed model."""
    return TruthForm("proposed", friction, jnp.asarray(leakage, dtype=float))
