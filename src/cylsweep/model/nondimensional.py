"""The non-dimensional image of a dimensional set-up: θ*, the scales, and the input in T_s, U_s."""

from __future__ import annotations

import dataclasses
from typing import Any

from cylsweep.model.inputs import Signal, Sine
from cylsweep.model.params import Theta, scales, to_star


def describe(theta: Theta, signal: Signal | None = None) -> dict[str, Any]:
    """A flat summary: D_star, A_star, P_star, T_s, U_s and the other scales, and the input.

    For a sine input the keys `amplitude_star` and `frequency_star` are added; every input
    also appears field by field under `input_star`.
    """
    sc = scales(theta)
    star = to_star(theta)
    out: dict[str, Any] = {
        "D_star": float(star.D),
        "A_star": float(star.A),
        "P_star": float(star.P),
        "T_s": float(sc.time),
        "U_s": float(sc.input),
        "velocity_scale": float(sc.velocity),
        "force_scale": float(sc.force),
        "flow_scale": float(sc.flow),
    }
    if signal is not None:
        signal_star = signal.to_star(sc)
        fields = {f.name: getattr(signal_star, f.name) for f in dataclasses.fields(signal_star)}
        out["input_kind"] = type(signal).__name__.lower()
        out["input_star"] = {
            k: (float(v) if getattr(v, "ndim", 0) == 0 else [float(x) for x in v])
            for k, v in fields.items()
        }
        out["duration_star"] = float(signal_star.default_duration())
        if isinstance(signal_star, Sine):
            out["amplitude_star"] = float(signal_star.amplitude)
            out["frequency_star"] = float(signal_star.frequency)
    return out
