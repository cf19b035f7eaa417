"""The non-dimensional image of a dimensional set-up: θ*, the scales, and the input in T_s, U_s."""

from __future__ import annotations

import dataclasses
from typing import Any

from cylsweep.model.inputs import Signal, Sine
from cylsweep.model.params import Theta, scales, to_star


def describe(theta: Theta, signal: Signal | None = None) -> dict[str, Any]:
    """The non-dimensional image of a dimensional set-up, as `cylsweep info` prints it.

    **Arguments:**

    - `theta`: dimensional `Theta`, SI units (scalars).
    - `signal`: a dimensional test input (time in s, u in m), or None.

    **Returns:** a flat JSON-ready dict: `D_star`, `A_star`, `P_star`; the scales `T_s`
    (s), `U_s` (m), `velocity_scale` (m/s), `force_scale` (N), `flow_scale` (m^3/s); and,
    with a `signal`, its `input_kind`, its fields in T_s and U_s under `input_star`, and
    its default test period `duration_star` (in T_s). For a sine input `amplitude_star`
    and `frequency_star` are added at the top level.
    """
    sc = scales(theta)
    star = to_star(theta)
    out: dict[str, Any] = {  # JSON values: numbers, a name, a dict of numbers or lists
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
