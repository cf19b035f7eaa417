"""Parameters of the cylinder, and the scales of the special non-dimensional representation.

The dimensional parameters are θ = (M, D, L, A_cap, A_rod, b, C, P) in SI units. The special
non-dimensional representation (Proposition 7 of the seed) keeps three of them, θ* = (D*, A*,
P*), and sets M = L = A_cap = b = C = 1. Every model in `cylsweep.model.equations` takes a
`Theta`; the non-dimensional model is the same equations evaluated at `ThetaStar.as_theta()`.

Scales (physics.md §2):

    T_s = sqrt(M L / (b A_cap))          time
    L                                    displacement
    L / T_s                              velocity
    b                                    pressure
    b A_cap                              force
    A_cap L                              volume
    A_cap L / T_s                        flow
    U_s = A_cap L / (C sqrt(b) T_s)      spool displacement (input)

"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from types import ModuleType

import equinox as eqx
import jax
import numpy as np

from cylsweep.errors import ParameterError
from cylsweep.model.arrays import namespace
from cylsweep.model.arraytypes import BoolLike, Channels, Coordinates, HostArray, Outputs, Value
from cylsweep.names import THETA_FIELDS, THETA_UNITS  # noqa: F401 (offered here too)


def _is_concrete(value: object) -> bool:
    return not isinstance(value, jax.core.Tracer)


def _require(condition: BoolLike, message: Callable[[], str]) -> None:
    """Raise `ParameterError(message())` unless `condition` holds everywhere; the message is
    built only then (formatting a large array on every check would cost more than it)."""
    if not bool(np.all(np.asarray(condition))):
        raise ParameterError(message())


def _check_positive(name: str, value: Value) -> None:
    if _is_concrete(value):
        array = np.asarray(value, dtype=float)
        _require(np.isfinite(array), lambda: f"{name} must be finite, got {value!r}")
        _require(array > 0, lambda: f"{name} must be positive, got {value!r}")


THETA_LONG_NAMES = {
    "M": "moving mass",
    "D": "viscous damping coefficient",
    "L": "stroke",
    "A_cap": "cap-side piston area",
    "A_rod": "rod-side piston area",
    "b": "bulk modulus",
    "C": "valve flow gain",
    "P": "supply pressure",
}


class Theta(eqx.Module):
    """Dimensional parameters θ of the cylinder, SI units.

    Fields may be scalars or arrays of one shape (a batch of parameter points). Concrete
    values are validated on construction: all positive and finite, and A_rod <= A_cap.
    """

    M: Value
    D: Value
    L: Value
    A_cap: Value
    A_rod: Value
    b: Value
    C: Value
    P: Value

    def __check_init__(self) -> None:
        for name in THETA_FIELDS:
            _check_positive(name, getattr(self, name))
        if _is_concrete(self.A_rod) and _is_concrete(self.A_cap):
            _require(
                np.asarray(self.A_rod, dtype=float) <= np.asarray(self.A_cap, dtype=float),
                lambda: (
                    f"A_rod must not exceed A_cap (A_rod={self.A_rod!r}, "
                    f"A_cap={self.A_cap!r}); the cap side is the larger side"
                ),
            )

    @classmethod
    def from_mapping(cls, values: Mapping[str, float]) -> Theta:
        """Build θ from a mapping with exactly the keys M, D, L, A_cap, A_rod, b, C, P."""
        missing = [k for k in THETA_FIELDS if k not in values]
        unknown = [k for k in values if k not in THETA_FIELDS]
        if missing:
            raise ParameterError(f"theta is missing {', '.join(missing)}")
        if unknown:
            raise ParameterError(
                f"theta has unknown keys {', '.join(unknown)}; expected {', '.join(THETA_FIELDS)}"
            )
        return cls(**{k: float(values[k]) for k in THETA_FIELDS})

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in THETA_FIELDS}


class ThetaStar(eqx.Module):
    """Non-dimensional parameters θ* = (D*, A*, P*) of the special representation.

    D* = D sqrt(L / (M b A_cap)) > 0, A* = A_rod / A_cap in (0, 1], P* = P / b > 0.
    """

    D: Value
    A: Value
    P: Value

    def __check_init__(self) -> None:
        _check_positive("D*", self.D)
        _check_positive("P*", self.P)
        if _is_concrete(self.A):
            array = np.asarray(self.A, dtype=float)
            _require(
                np.isfinite(array) & (array > 0) & (array <= 1),
                lambda: f"A* must lie in (0, 1], got {self.A!r}",
            )

    def as_theta(self) -> Theta:
        """θ of the special representation.

        (M, D, L, A_cap, A_rod, b, C, P) = (1, D*, 1, 1, A*, 1, 1, P*).
        """
        xp = namespace(self.D)
        one = xp.ones_like(xp.asarray(self.D, dtype=float))
        return Theta(M=one, D=self.D, L=one, A_cap=one, A_rod=self.A, b=one, C=one, P=self.P)

    def as_dict(self) -> dict[str, float]:
        return {"D_star": float(self.D), "A_star": float(self.A), "P_star": float(self.P)}


class Scales(eqx.Module):
    """Characteristic scales that turn dimensional quantities into non-dimensional ones.

    A dimensional quantity equals its non-dimensional value times its scale.
    """

    time: Value
    length: Value
    velocity: Value
    pressure: Value
    force: Value
    volume: Value
    flow: Value
    input: Value

    def state_to_star(self, state: Coordinates) -> Coordinates:
        """(s, v, p_cap, p_rod) in SI units to non-dimensional units."""
        s, v, p_cap, p_rod = state
        return (s / self.length, v / self.velocity, p_cap / self.pressure, p_rod / self.pressure)

    def state_from_star(self, state: Coordinates) -> Coordinates:
        """(s*, v*, p_cap*, p_rod*) to SI units."""
        s, v, p_cap, p_rod = state
        return (s * self.length, v * self.velocity, p_cap * self.pressure, p_rod * self.pressure)

    def output_scales(self) -> Channels:
        """Scales of the output channels (s, v, p_cap, p_rod, f)."""
        return (self.length, self.velocity, self.pressure, self.pressure, self.force)

    def outputs_to_star(self, outputs: Outputs) -> HostArray:
        """Outputs with the channel as last axis, SI units to non-dimensional units."""
        return np.asarray(outputs) / np.asarray([float(x) for x in self.output_scales()])

    def outputs_from_star(self, outputs: Outputs) -> HostArray:
        """Outputs with the channel as last axis, non-dimensional units to SI units."""
        return np.asarray(outputs) * np.asarray([float(x) for x in self.output_scales()])

    def time_to_star(self, t: Value) -> Value:
        return t / self.time

    def time_from_star(self, t_star: Value) -> Value:
        return t_star * self.time

    def frequency_to_star(self, f: Value) -> Value:
        return f * self.time

    def frequency_from_star(self, f_star: Value) -> Value:
        return f_star / self.time

    def input_to_star(self, u: Value) -> Value:
        return u / self.input

    def input_from_star(self, u_star: Value) -> Value:
        return u_star * self.input


def _namespace(theta: Theta) -> ModuleType:
    return namespace(*(getattr(theta, name) for name in THETA_FIELDS))


def scales(theta: Theta) -> Scales:
    """The characteristic scales of Proposition 7 for dimensional parameters θ.

    A dimensional quantity is its non-dimensional value times its scale; with these the
    models depend on θ only through θ* (`to_star`).

    **Arguments:**

    - `theta`: dimensional `Theta`, SI units (arrays give arrays of scales).

    **Returns:** a `Scales`: time T_s = sqrt(M L / (b A_cap)) in s, length L in m, velocity
    L / T_s, pressure b in Pa, force b A_cap in N, volume A_cap L in m^3, flow A_cap L / T_s
    and the input scale U_s = A_cap L / (C sqrt(b) T_s), in m (the units of the spool
    input u).
    """
    xp = _namespace(theta)
    time = xp.sqrt(theta.M * theta.L / (theta.b * theta.A_cap))
    return Scales(
        time=time,
        length=theta.L,
        velocity=theta.L / time,
        pressure=theta.b,
        force=theta.b * theta.A_cap,
        volume=theta.A_cap * theta.L,
        flow=theta.A_cap * theta.L / time,
        input=theta.A_cap * theta.L / (theta.C * xp.sqrt(theta.b) * time),
    )


def to_star(theta: Theta) -> ThetaStar:
    """The non-dimensional parameters θ* = (D*, A*, P*) of dimensional θ.

    **Arguments:**

    - `theta`: dimensional `Theta`, SI units.

    **Returns:** a `ThetaStar` with D* = D sqrt(L / (M b A_cap)), A* = A_rod / A_cap and
    P* = P / b.
    """
    return ThetaStar(
        D=theta.D * _namespace(theta).sqrt(theta.L / (theta.M * theta.b * theta.A_cap)),
        A=theta.A_rod / theta.A_cap,
        P=theta.P / theta.b,
    )


def from_star(
    theta_star: ThetaStar, *, M: float, L: float, A_cap: float, b: float, C: float
) -> Theta:
    """Dimensional θ with the given M, L, A_cap, b, C whose non-dimensional image is θ*.

    θ* fixes only three combinations of the eight parameters; the other five are chosen
    here, and D, A_rod and P follow (the inverse of `to_star`).

    **Arguments:**

    - `theta_star`: the non-dimensional parameters; its fields may be arrays.
    - `M`: moving mass, kg (a plain number, as are `L`, `A_cap` and `b`).
    - `L`: stroke, m.
    - `A_cap`: cap-side piston area, m^2.
    - `b`: bulk modulus, Pa.
    - `C`: valve flow gain, m^(5/2)/kg^(1/2).

    **Returns:** a `Theta`, SI units, with `to_star` of it equal to θ*.

    **Raises:** `ParameterError` if a given value is not positive and finite.
    """
    D = theta_star.D * math.sqrt(M * b * A_cap / L)
    return Theta(
        M=M, D=D, L=L, A_cap=A_cap, A_rod=theta_star.A * A_cap, b=b, C=C, P=theta_star.P * b
    )


#: θ identified on the seed's experimental set-up (physics.md §2), SI units.
EXPERIMENT_THETA = Theta(
    M=14.0, D=3200.0, L=0.075, A_cap=7.0e-4, A_rod=5.4e-4, b=5.3e8, C=1.6e-4, P=7.0e6
)
