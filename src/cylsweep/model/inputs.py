"""Spool input signals u(t).

Each signal is an `equinox.Module` whose numeric fields are arrays, so that a jitted solve takes
them as traced arguments: a new amplitude or frequency never forces a recompile. Units are those
of the model being driven: metres and seconds for a dimensional θ, U_s and T_s for θ*.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from cylsweep.errors import ParameterError
from cylsweep.model.arraytypes import PointArray, RealArray, Value
from cylsweep.model.params import Scales


def _positive(name: str, value: Value) -> None:
    array = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(array) & (array > 0)):
        raise ParameterError(f"{name} must be positive and finite, got {value!r}")


def _finite(name: str, value: Value) -> None:
    if not np.all(np.isfinite(np.asarray(value, dtype=float))):
        raise ParameterError(f"{name} must be finite, got {value!r}")


class Signal(eqx.Module):
    """A spool displacement u(t)."""

    field_kinds: ClassVar[dict[str, str]] = {}

    def __call__(self, t: Value) -> Value:
        raise NotImplementedError

    def default_duration(self) -> float:
        """Length of the test period when none is given."""
        raise NotImplementedError

    def jump_times(self) -> RealArray | None:
        """Times where u jumps, for the step-size controller to step onto; None if continuous."""
        return None

    def to_star(self, scales: Scales) -> Signal:
        """The same signal in non-dimensional units, given the scales of a dimensional θ."""
        return self._rescaled(scales, to_star=True)

    def from_star(self, scales: Scales) -> Signal:
        """The dimensional signal whose non-dimensional image under `scales` is this one."""
        return self._rescaled(scales, to_star=False)

    def _rescaled(self, scales: Scales, to_star: bool) -> Signal:
        # Each field is a spool displacement, a frequency or a time (`field_kinds`).
        factor = {
            "input": 1 / scales.input,
            "frequency": scales.time,
            "time": 1 / scales.time,
            "angle": 1.0,
        }
        values = []
        for name in _fields(self):
            f = factor[self.field_kinds[name]]
            values.append(jnp.asarray(getattr(self, name), dtype=float) * (f if to_star else 1 / f))
        return type(self)(*values)


class Sine(Signal):
    """u(t) = amplitude * sin(2π frequency t): the seed's test signal."""

    field_kinds: ClassVar[dict[str, str]] = {"amplitude": "input", "frequency": "frequency"}

    amplitude: Value
    frequency: Value

    def __check_init__(self) -> None:
        _finite("sine amplitude", self.amplitude)
        _positive("sine frequency", self.frequency)

    def __call__(self, t: Value) -> Value:
        return self.amplitude * jnp.sin(2 * jnp.pi * self.frequency * t)

    def default_duration(self) -> float:
        return 5.0 / float(self.frequency)


class Chirp(Signal):
    """Linear chirp u(t) = amplitude * sin(2π (f0 t + (f1 - f0) t^2 / (2 duration)))."""

    field_kinds: ClassVar[dict[str, str]] = {
        "amplitude": "input",
        "f0": "frequency",
        "f1": "frequency",
        "duration": "time",
    }

    amplitude: Value
    f0: Value
    f1: Value
    duration: Value

    def __check_init__(self) -> None:
        _finite("chirp amplitude", self.amplitude)
        _positive("chirp f0", self.f0)
        _positive("chirp f1", self.f1)
        _positive("chirp duration", self.duration)

    def __call__(self, t: Value) -> Value:
        phase = self.f0 * t + (self.f1 - self.f0) * t**2 / (2 * self.duration)
        return self.amplitude * jnp.sin(2 * jnp.pi * phase)

    def default_duration(self) -> float:
        return float(self.duration)


class Step(Signal):
    """u(t) = amplitude for t >= time, 0 before."""

    field_kinds: ClassVar[dict[str, str]] = {
        "amplitude": "input",
        "time": "time",
        "duration": "time",
    }

    amplitude: Value
    time: Value
    duration: Value

    def __check_init__(self) -> None:
        _finite("step amplitude", self.amplitude)
        _finite("step time", self.time)
        _positive("step duration", self.duration)

    def __call__(self, t: Value) -> Value:
        return jnp.where(t >= self.time, self.amplitude, 0.0 * self.amplitude)

    def default_duration(self) -> float:
        return float(self.duration)

    def jump_times(self) -> RealArray:
        return jnp.reshape(jnp.asarray(self.time), (1,))


class Tabulated(Signal):
    """Samples (times, values), linearly interpolated and held constant outside."""

    field_kinds: ClassVar[dict[str, str]] = {"times": "time", "values": "input"}

    times: PointArray
    values: PointArray

    def __check_init__(self) -> None:
        times = np.asarray(self.times, dtype=float)
        values = np.asarray(self.values, dtype=float)
        if times.ndim != 1 or times.shape != values.shape or times.size < 2:
            raise ParameterError(
                "tabulated input needs 1-D times and values of one length >= 2, got shapes "
                f"{times.shape} and {values.shape}"
            )
        _finite("tabulated times", times)
        _finite("tabulated values", values)
        if not np.all(np.diff(times) > 0):
            raise ParameterError("tabulated input times must be strictly increasing")

    def __call__(self, t: Value) -> Value:
        return jnp.interp(t, jnp.asarray(self.times), jnp.asarray(self.values))

    def default_duration(self) -> float:
        return float(self.times[-1])


class MultiSine(Signal):
    """u(t) = sum_k amplitudes[k] * sin(2π frequencies[k] t + phases[k]) over `duration`."""

    field_kinds: ClassVar[dict[str, str]] = {
        "amplitudes": "input",
        "frequencies": "frequency",
        "phases": "angle",
        "duration": "time",
    }

    amplitudes: PointArray
    frequencies: PointArray
    phases: PointArray
    duration: Value

    def __check_init__(self) -> None:
        shapes = {np.shape(self.amplitudes), np.shape(self.frequencies), np.shape(self.phases)}
        if len(shapes) != 1 or len(next(iter(shapes))) != 1:
            raise ParameterError("multi-sine amplitudes, frequencies and phases must be 1-D alike")
        _finite("multi-sine amplitudes", self.amplitudes)
        _positive("multi-sine frequencies", self.frequencies)
        _finite("multi-sine phases", self.phases)
        _positive("multi-sine duration", self.duration)

    def __call__(self, t: Value) -> Value:
        t = jnp.asarray(t)[..., None]
        angle = 2 * jnp.pi * jnp.asarray(self.frequencies) * t + jnp.asarray(self.phases)
        return jnp.sum(jnp.asarray(self.amplitudes) * jnp.sin(angle), axis=-1)

    def default_duration(self) -> float:
        return float(self.duration)


def schroeder_phases(count: int) -> np.ndarray:
    """Schroeder's phases -π k (k - 1) / count, which keep the crest factor of a flat
    multi-sine low."""
    k = np.arange(1, count + 1)
    return -np.pi * k * (k - 1) / count


SIGNALS: dict[str, type[Signal]] = {
    "sine": Sine,
    "chirp": Chirp,
    "step": Step,
    "tabulated": Tabulated,
    "multisine": MultiSine,
}


def as_arrays(signal: Signal) -> Signal:
    """The same signal with every numeric field a float64 array (so jit traces, not bakes, it)."""
    return type(signal)(*(np.asarray(getattr(signal, f), dtype=float) for f in _fields(signal)))


def _fields(signal: Signal) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(signal))
