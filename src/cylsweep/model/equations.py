"""The two nominal models of the hydraulic cylinder (physics.md §1, §5).

Every equation lives here once. Both models share the mechanics and the valve; they differ only
in the bulk-modulus law inside the fluid equations:

    conventional   b~(p) = b                      eq. (1)
    proposed       b~(p) = b sqrt(1 + 2 p / b)    eq. (8)

    dp_cap/dt = b~(p_cap) / V_cap(s) * ( -A_cap (b~(p_cap)/b) v + Q_cap )
    dp_rod/dt = b~(p_rod) / V_rod(s) * ( +A_rod (b~(p_rod)/b) v - Q_rod )

With b~ = b the factor b~/b is 1 and the conventional equations (1) appear. All functions take
dimensional parameters `Theta`; the non-dimensional model is `ThetaStar.as_theta()`, which sets
M = L = A_cap = b = C = 1. States are tuples of scalars (or of equally shaped arrays), never
stacked arrays, so that a vmapped solve works on one array per state component.

Coordinates (`Formulation`): the pressure state (s, v, p_cap, p_rod) of the paper, and the
Casimir coordinates of §5, in which the fluid equations are plain flow balances.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp

from cylsweep.errors import ParameterError
from cylsweep.model.arraytypes import Channels, Coordinates, Value
from cylsweep.model.params import Theta
from cylsweep.names import CHANNELS, MODELS

N_CHANNELS = len(CHANNELS)


class State(NamedTuple):
    """Pressure state of the cylinder: displacement, velocity, cap and rod pressures."""

    s: Value
    v: Value
    p_cap: Value
    p_rod: Value


# --- shared pieces -------------------------------------------------------------------------


def chamber_volumes(s: Value, theta: Theta) -> tuple[Value, Value]:
    """V_cap(s) = A_cap (L/2 + s) and V_rod(s) = A_rod (L/2 - s)."""
    return theta.A_cap * (theta.L / 2 + s), theta.A_rod * (theta.L / 2 - s)


def driving_force(p_cap: Value, p_rod: Value, theta: Theta) -> Value:
    """f = A_cap p_cap - A_rod p_rod."""
    return theta.A_cap * p_cap - theta.A_rod * p_rod


def acceleration(v: Value, p_cap: Value, p_rod: Value, theta: Theta) -> Value:
    """dv/dt from M dv/dt = -D v + f, the same in both models."""
    return (-theta.D * v + driving_force(p_cap, p_rod, theta)) / theta.M


def _orifice_coefficient(r: Value, w: Value, theta: Theta) -> Value:
    """B(r, w) of eq. (2): C sqrt(P - r) if w > 0, C sqrt(r) if w < 0, 0 if w = 0.

    The square-root argument is floored at zero. Inside the domain p in [0, P] this changes
    nothing. It only gives the solver's trial stages a continuous vector field just outside the
    boundary, so that the domain event can be located; solves stop at the boundary (see
    `cylsweep.solve.single`), so no reported trajectory ever uses the floor.

    The floor is written so that its derivative is 0 below it: sqrt(max(head, 0)) would give
    sqrt'(0) * 0 = inf * 0 = NaN there, and a trial stage past the boundary would turn the
    tangents of the whole step, so the exit's derivatives, into NaN (`sensitivities: true`).
    """
    head = jnp.where(w > 0, theta.P - r, r)
    inside = head > 0
    root = jnp.where(inside, jnp.sqrt(jnp.where(inside, head, 1.0)), 0.0)
    return jnp.where(w == 0, 0.0, theta.C * root)


def valve_flows(p_cap: Value, p_rod: Value, u: Value, theta: Theta) -> tuple[Value, Value]:
    """Eq. (2) for a zero-lapped spool: Q_cap = B(p_cap, +u) u and Q_rod = B(p_rod, -u) u.

    For u > 0 the supply feeds the cap side (Q_cap > 0) and the rod side drains to the tank
    (Q_rod > 0 leaves the rod chamber); for u < 0 the roles swap.
    """
    return _orifice_coefficient(p_cap, u, theta) * u, _orifice_coefficient(p_rod, -u, theta) * u


def conventional_modulus(p: Value, theta: Theta) -> Value:
    """Constant bulk modulus b of eq. (1)."""
    return theta.b * jnp.ones_like(p)


def proposed_modulus(p: Value, theta: Theta) -> Value:
    """Pressure-dependent bulk modulus b~(p) = b sqrt(1 + 2 p / b) of eq. (8)."""
    return theta.b * jnp.sqrt(1 + 2 * p / theta.b)


_MODULUS = {"conventional": conventional_modulus, "proposed": proposed_modulus}


def bulk_modulus(model: str, p: Value, theta: Theta) -> Value:
    return _MODULUS[model](p, theta)


def pressure_rates(
    model: str, x: State, q_cap: Value, q_rod: Value, theta: Theta
) -> tuple[Value, Value]:
    """dp_cap/dt and dp_rod/dt of eq. (1) (conventional) or eq. (8) (proposed)."""
    v_cap, v_rod = chamber_volumes(x.s, theta)
    b_cap = bulk_modulus(model, x.p_cap, theta)
    b_rod = bulk_modulus(model, x.p_rod, theta)
    dp_cap = b_cap / v_cap * (-theta.A_cap * (b_cap / theta.b) * x.v + q_cap)
    dp_rod = b_rod / v_rod * (theta.A_rod * (b_rod / theta.b) * x.v - q_rod)
    return dp_cap, dp_rod


def state_rates(model: str, x: State, u: Value, theta: Theta) -> State:
    """dx/dt of the model in the pressure state x = (s, v, p_cap, p_rod)."""
    q_cap, q_rod = valve_flows(x.p_cap, x.p_rod, u, theta)
    dp_cap, dp_rod = pressure_rates(model, x, q_cap, q_rod, theta)
    return State(x.v, acceleration(x.v, x.p_cap, x.p_rod, theta), dp_cap, dp_rod)


def outputs(x: State, theta: Theta) -> Channels:
    """The five compared channels (s, v, p_cap, p_rod, f)."""
    return x.s, x.v, x.p_cap, x.p_rod, driving_force(x.p_cap, x.p_rod, theta)


# --- energy of the proposed model (physics.md §5) --------------------------------------------


def compressed_pressure(p: Value, theta: Theta) -> Value:
    """p~ = b~(p) - b = b (sqrt(1 + 2 p / b) - 1), the energy variable of the proposed model.

    Evaluated as 2 p / (sqrt(1 + 2 p / b) + 1), which is the same number without the
    cancellation of b~ - b when p << b.
    """
    return 2 * p / (jnp.sqrt(1 + 2 * p / theta.b) + 1)


def pressure_from_compressed(p_tilde: Value, theta: Theta) -> Value:
    """Inverse of `compressed_pressure`: p = p~ + p~^2 / (2 b)."""
    return p_tilde + p_tilde**2 / (2 * theta.b)


def proposed_energy(x: State, theta: Theta) -> Value:
    """H = M v^2 / 2 + V_cap p~_cap^2 / (2 b) + V_rod p~_rod^2 / (2 b)."""
    v_cap, v_rod = chamber_volumes(x.s, theta)
    pt_cap = compressed_pressure(x.p_cap, theta)
    pt_rod = compressed_pressure(x.p_rod, theta)
    return theta.M * x.v**2 / 2 + (v_cap * pt_cap**2 + v_rod * pt_rod**2) / (2 * theta.b)


def proposed_power(x: State, u: Value, theta: Theta) -> tuple[Value, Value]:
    """(dissipated power D v^2, supplied power p~_cap Q_cap - p~_rod Q_rod).

    Energy balance of the proposed model: dH/dt = -D v^2 + p~_cap Q_cap - p~_rod Q_rod.
    """
    q_cap, q_rod = valve_flows(x.p_cap, x.p_rod, u, theta)
    supplied = (
        compressed_pressure(x.p_cap, theta) * q_cap - compressed_pressure(x.p_rod, theta) * q_rod
    )
    return theta.D * x.v**2, supplied


# --- coordinates ---------------------------------------------------------------------------


class Formulation(eqx.Module):
    """A model written in one set of coordinates y.

    `encode` maps the pressure state to y, `decode` maps back, and `rates` is dy/dt. All
    formulations of one model give the same trajectory in the pressure state.
    """

    model: str = eqx.field(static=True)

    def encode(self, x: State, theta: Theta) -> Coordinates:
        raise NotImplementedError

    def decode(self, y: Coordinates, theta: Theta) -> State:
        raise NotImplementedError

    def rates(self, y: Coordinates, u: Value, theta: Theta) -> Coordinates:
        raise NotImplementedError

    def coordinate_scales(
        self, length: Value, velocity: Value, pressure: Value, volume: Value
    ) -> Coordinates:
        """Characteristic size of each coordinate, used to weigh the solver's error control."""
        raise NotImplementedError


class PressureForm(Formulation):
    """y = (s, v, p_cap, p_rod), eqs. (1) and (8) as printed."""

    def encode(self, x: State, theta: Theta) -> Coordinates:
        return (*x,)

    def decode(self, y: Coordinates, theta: Theta) -> State:
        return State(*y)

    def rates(self, y: Coordinates, u: Value, theta: Theta) -> Coordinates:
        return (*state_rates(self.model, State(*y), u, theta),)

    def coordinate_scales(
        self, length: Value, velocity: Value, pressure: Value, volume: Value
    ) -> Coordinates:
        return (length, velocity, pressure, pressure)


class VolumeForm(Formulation):
    """Proposed model, y = (s, v, V~_cap, V~_rod) with compressed volumes V~ = V(s) p~ / b.

    Proposition 6: dV~_cap/dt = -A_cap v + Q_cap and dV~_rod/dt = +A_rod v - Q_rod; the pressure
    is recovered as p = p~ + p~^2/(2b) with p~ = b V~ / V(s), without a square root of 1 + 2p/b.
    """

    def encode(self, x: State, theta: Theta) -> Coordinates:
        v_cap, v_rod = chamber_volumes(x.s, theta)
        vt_cap = v_cap * compressed_pressure(x.p_cap, theta) / theta.b
        vt_rod = v_rod * compressed_pressure(x.p_rod, theta) / theta.b
        return (x.s, x.v, vt_cap, vt_rod)

    def decode(self, y: Coordinates, theta: Theta) -> State:
        s, v, vt_cap, vt_rod = y
        v_cap, v_rod = chamber_volumes(s, theta)
        p_cap = pressure_from_compressed(theta.b * vt_cap / v_cap, theta)
        p_rod = pressure_from_compressed(theta.b * vt_rod / v_rod, theta)
        return State(s, v, p_cap, p_rod)

    def rates(self, y: Coordinates, u: Value, theta: Theta) -> Coordinates:
        x = self.decode(y, theta)
        q_cap, q_rod = valve_flows(x.p_cap, x.p_rod, u, theta)
        return (
            x.v,
            acceleration(x.v, x.p_cap, x.p_rod, theta),
            -theta.A_cap * x.v + q_cap,
            theta.A_rod * x.v - q_rod,
        )

    def coordinate_scales(
        self, length: Value, velocity: Value, pressure: Value, volume: Value
    ) -> Coordinates:
        return (length, velocity, volume, volume)


class ProposedCasimirForm(Formulation):
    """Proposed model, y = (s, v, C_cap, C_rod) with the Casimirs of Proposition 8.

    C_cap = A_cap s + V~_cap and C_rod = A_rod s - V~_rod, so dC_cap/dt = Q_cap and
    dC_rod/dt = Q_rod: both are constant at zero input.
    """

    def encode(self, x: State, theta: Theta) -> Coordinates:
        s, v, vt_cap, vt_rod = VolumeForm(self.model).encode(x, theta)
        return (s, v, theta.A_cap * s + vt_cap, theta.A_rod * s - vt_rod)

    def decode(self, y: Coordinates, theta: Theta) -> State:
        s, v, c_cap, c_rod = y
        return VolumeForm(self.model).decode(
            (s, v, c_cap - theta.A_cap * s, theta.A_rod * s - c_rod), theta
        )

    def rates(self, y: Coordinates, u: Value, theta: Theta) -> Coordinates:
        x = self.decode(y, theta)
        q_cap, q_rod = valve_flows(x.p_cap, x.p_rod, u, theta)
        return (x.v, acceleration(x.v, x.p_cap, x.p_rod, theta), q_cap, q_rod)

    def coordinate_scales(
        self, length: Value, velocity: Value, pressure: Value, volume: Value
    ) -> Coordinates:
        return (length, velocity, volume, volume)


class ConventionalCasimirForm(Formulation):
    """Conventional model, y = (s, v, c_cap, c_rod) with c = p + b ln(V(s) / (A_cap L)).

    dc_cap/dt = b Q_cap / V_cap and dc_rod/dt = -b Q_rod / V_rod: constant at zero input. These
    are the Casimirs behind the "exponential terms" of the seed's remark. The reference volume
    A_cap L makes the logarithm non-dimensional and reduces to ln V*(s*) in the special
    representation.
    """

    def _log_volumes(self, s: Value, theta: Theta) -> tuple[Value, Value]:
        v_cap, v_rod = chamber_volumes(s, theta)
        reference = theta.A_cap * theta.L
        return jnp.log(v_cap / reference), jnp.log(v_rod / reference)

    def encode(self, x: State, theta: Theta) -> Coordinates:
        l_cap, l_rod = self._log_volumes(x.s, theta)
        return (x.s, x.v, x.p_cap + theta.b * l_cap, x.p_rod + theta.b * l_rod)

    def decode(self, y: Coordinates, theta: Theta) -> State:
        s, v, c_cap, c_rod = y
        l_cap, l_rod = self._log_volumes(s, theta)
        return State(s, v, c_cap - theta.b * l_cap, c_rod - theta.b * l_rod)

    def rates(self, y: Coordinates, u: Value, theta: Theta) -> Coordinates:
        x = self.decode(y, theta)
        q_cap, q_rod = valve_flows(x.p_cap, x.p_rod, u, theta)
        v_cap, v_rod = chamber_volumes(x.s, theta)
        return (
            x.v,
            acceleration(x.v, x.p_cap, x.p_rod, theta),
            theta.b * q_cap / v_cap,
            -theta.b * q_rod / v_rod,
        )

    def coordinate_scales(
        self, length: Value, velocity: Value, pressure: Value, volume: Value
    ) -> Coordinates:
        return (length, velocity, pressure, pressure)


#: (model, coordinates) -> formulation class.
FORMULATIONS: dict[tuple[str, str], type[Formulation]] = {
    ("conventional", "pressure"): PressureForm,
    ("proposed", "pressure"): PressureForm,
    ("conventional", "casimir"): ConventionalCasimirForm,
    ("proposed", "volume"): VolumeForm,
    ("proposed", "casimir"): ProposedCasimirForm,
}


def formulation(model: str, coordinates: str = "pressure") -> Formulation:
    """The formulation of `model` in `coordinates` ("pressure", "casimir", or "volume")."""
    if model not in MODELS:
        raise ParameterError(f"unknown model {model!r}; choose one of {', '.join(MODELS)}")
    key = (model, coordinates)
    if key not in FORMULATIONS:
        known = sorted(c for m, c in FORMULATIONS if m == model)
        raise ParameterError(
            f"model {model!r} has no {coordinates!r} coordinates; choose one of {', '.join(known)}"
        )
    return FORMULATIONS[key](model)
