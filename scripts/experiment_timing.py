"""Cost of the experiment solves on the shipped example data (numbers in docs/performance.md).

    python scripts/experiment_timing.py

Prints, for results/experiment/identification.csv.gz (2001 samples, 2 s at 1 ms): steps and
median wall time of one solve of the proposed model at the validate settings and at the
identify settings, of one residual + forward-mode Jacobian evaluation (3 parameters + 3 initial
offsets), and one full identification of D, b, C from the config's θ (compile included and
excluded).
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cylsweep.config.info import load_info_config
from cylsweep.experiment import identify as ident
from cylsweep.experiment.data import load
from cylsweep.experiment.drive import EXPERIMENT_SETTINGS, simulate_on_times
from cylsweep.experiment.validate import measured_initial_state, measured_input
from cylsweep.model.equations import formulation

ROOT = Path(__file__).resolve().parent.parent


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    theta = load_info_config(ROOT / "configs" / "synth.yaml").theta.to_theta()
    m = load(ROOT / "results" / "experiment" / "identification.csv.gz")
    x0 = measured_initial_state(m, theta)
    out: dict = {"samples": len(m.time)}
    for label, settings in (
        ("validate", EXPERIMENT_SETTINGS),
        ("identify", ident.IDENTIFY_SETTINGS),
    ):
        raw = simulate_on_times(
            formulation("proposed"), theta, measured_input(m), x0, m.time, settings
        )
        out[f"solve_{label}"] = {
            "method": settings.method,
            "rtol": settings.rtol,
            "steps": int(raw.num_steps),
            "rejected": int(raw.num_rejected),
            "median_s": median_time(
                lambda s=settings: (
                    simulate_on_times(
                        formulation("proposed"), theta, measured_input(m), x0, m.time, s
                    ).outputs
                ),
                5,
            ),
        }
    t0 = time.perf_counter()
    result = ident.identify(theta, m)
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = ident.identify(theta, m)
    warm = time.perf_counter() - t0
    out["identify"] = {
        "iterations": result.iterations,
        "cold_s_with_compile": cold,
        "warm_s": warm,
        "estimate": result.estimate,
    }
    residuals = ident.Residuals(
        "proposed",
        ("D", "b", "C"),
        jax.tree.map(lambda a: jnp.asarray(a, dtype=float), theta),
        measured_input(m),
        tuple(jnp.asarray(x) for x in x0),
        jnp.asarray(m.time),
        jnp.asarray(np.column_stack([m.s, m.p_cap, m.p_rod])),
        jnp.asarray(np.std(np.column_stack([m.s, m.p_cap, m.p_rod]), axis=0)),
        ident.IDENTIFY_SETTINGS,
    )
    y = jnp.concatenate([jnp.log(jnp.asarray([theta.D, theta.b, theta.C])), jnp.zeros(3)])
    ident._jacobian(residuals, y)
    out["residual_median_s"] = median_time(lambda: ident._residual(residuals, y), 3)
    out["jacobian_median_s"] = median_time(lambda: ident._jacobian(residuals, y), 3)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
