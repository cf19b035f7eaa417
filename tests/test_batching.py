"""Batching per device kind, and the process settings it needs.

`map` (one trajectory per loop) and `vmap` (lanes) run the same point function, so a point
solved alone gives the same result either way up to floating-point rounding; under `map` the
whole diffrax loop is compiled as one function, which needs the XLA option and equinox setting
of `cylsweep.plumbing.xla_setup`.
"""

from __future__ import annotations

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cylsweep.bench.workloads import STEADY, draw_points, steady_kernel, steady_tail
from cylsweep.engine import batching
from cylsweep.plumbing import xla_setup

BOTH = ("map", "vmap")


class _Device:
    def __init__(self, platform: str):
        self.platform = platform


def test_auto_is_group_on_cpu_devices_and_vmap_elsewhere():
    assert batching.resolve("auto", [_Device("cpu"), _Device("cpu")]) == "group"
    assert batching.resolve("auto", [_Device("gpu")]) == "vmap"
    assert batching.resolve("auto", [_Device("cpu"), _Device("gpu")]) == "vmap"
    assert batching.resolve("vmap", [_Device("cpu")]) == "vmap"
    assert batching.resolve("map", [_Device("gpu")]) == "map"
    assert batching.resolve("group", [_Device("cpu")]) == "group"
    with pytest.raises(ValueError, match="auto, group, map, vmap"):
        batching.resolve("scan")


def test_map_and_vmap_batch_the_same_arguments():
    def point(shared, x, y):
        return {"sum": shared * x + y.sum(), "rows": y * x}

    args = (jnp.asarray(2.0), jnp.arange(3.0), jnp.arange(6.0).reshape(3, 2))
    outs = [batching.batch_kernel(point, (None, 0, 0), b)(*args) for b in ("map", "vmap")]
    for key in ("sum", "rows"):
        np.testing.assert_array_equal(outs[0][key], outs[1][key])
    with pytest.raises(ValueError, match="0 or None"):
        batching.batch_kernel(point, (None, 1, 0), "map")


@pytest.mark.parametrize(
    ("current", "expected"),
    [
        ("", f"--xla_backend_extra_options={xla_setup._THRESHOLD}={xla_setup.LOOP_BYTES}"),
        (
            "--xla_dump_to=/d --xla_backend_extra_options=a=1",
            f"--xla_dump_to=/d --xla_backend_extra_options=a=1,{xla_setup._THRESHOLD}="
            f"{xla_setup.LOOP_BYTES}",
        ),
        (
            f"--xla_backend_extra_options={xla_setup._THRESHOLD}=5",
            f"--xla_backend_extra_options={xla_setup._THRESHOLD}=5",
        ),
    ],
)
def test_the_loop_threshold_is_merged_into_xla_flags(current, expected):
    assert xla_setup.xla_flags(current) == expected


def test_configure_keeps_what_the_user_set():
    env = {"EQX_ON_ERROR": "raise", "XLA_FLAGS": "--xla_dump_to=/d"}
    xla_setup.configure(env)
    assert env["EQX_ON_ERROR"] == "raise"
    assert env["XLA_FLAGS"].startswith("--xla_dump_to=/d --xla_backend_extra_options=")
    fresh: dict[str, str] = {}
    xla_setup.configure(fresh)
    assert fresh["EQX_ON_ERROR"] == "nan"


def test_equinox_imported_first_still_returns_nan_instead_of_calling_back():
    code = (
        "import os; os.environ.pop('EQX_ON_ERROR', None)\n"
        "import equinox._errors as e\n"
        "import cylsweep\n"
        "print(e.EQX_ON_ERROR, os.environ['EQX_ON_ERROR'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["nan", "nan"]


@pytest.mark.parametrize(("batching", "group_size"), [("map", 64), ("group", 4)])
def test_the_solver_loop_compiles_to_one_function_without_host_callbacks(batching, group_size):
    """Under `map` and `group`, XLA:CPU hoists the whole solver loop (`xla_cpu_small_call`); a
    custom call (an equinox check as a host callback) or a scatter would prevent it."""
    kernel = steady_kernel(
        STEADY.model, STEADY.method, STEADY.max_steps, "pressure", batching, group_size
    )
    D, A, P = (jnp.asarray(x) for x in draw_points(4))
    lowered = kernel.jitted.lower(STEADY.signal(), D, A, P, *steady_tail())
    # Compiled here, not loaded from a persistent cache that another test may have filled: a
    # loaded executable need not carry its HLO text.
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        text = lowered.compile().as_text()
    finally:
        jax.config.update("jax_enable_compilation_cache", True)
    assert "xla_cpu_small_call" in text
    assert "custom-call" not in text and "scatter(" not in text


def test_map_and_vmap_solve_the_steady_points_alike():
    D, A, P = (jnp.asarray(x) for x in draw_points(4))
    args = (STEADY.signal(), D, A, P, *steady_tail())
    kernels = [steady_kernel(STEADY.model, STEADY.method, 20000, "pressure", b) for b in BOTH]
    outs = [jax.tree.map(np.asarray, kernel(*args)) for kernel in kernels]
    # Vectorised and scalar transcendental functions round differently, so the step sequences
    # part after a while; what agrees is the solution, to the solver's global error (Tsit5 at
    # rtol 1e-8: 2e-5 of each channel's peak against a tight reference, SolverSettings), so
    # two solves lie within twice that of each other.
    np.testing.assert_array_equal(outs[0].status, outs[1].status)
    np.testing.assert_allclose(outs[0].num_accepted, outs[1].num_accepted, rtol=0.05)
    peak = np.abs(outs[1].outputs).max(axis=1, keepdims=True)
    assert np.all(np.abs(outs[0].outputs - outs[1].outputs) <= 4e-5 * peak)


def test_grouped_steady_points_end_as_they_do_alone():
    """Six points in groups of 4 (the second padded with idle lanes) against one point per
    loop: the same statuses, the solution within the solver's global error, each point
    charged about its own steps, and every lane of a group paying at least its hardest
    point's steps."""
    D, A, P = (jnp.asarray(x) for x in draw_points(6))
    args = (STEADY.signal(), D, A, P, *steady_tail())
    alone = jax.tree.map(
        np.asarray, steady_kernel(STEADY.model, STEADY.method, 20000, "pressure", "map")(*args)
    )
    grouped = jax.tree.map(
        np.asarray,
        steady_kernel(STEADY.model, STEADY.method, 20000, "pressure", "group", 4)(*args),
    )
    np.testing.assert_array_equal(grouped.status, alone.status)
    assert grouped.outputs.shape == alone.outputs.shape
    peak = np.abs(alone.outputs).max(axis=1, keepdims=True)
    assert np.all(np.abs(grouped.outputs - alone.outputs) <= 4e-5 * peak)
    np.testing.assert_allclose(grouped.num_accepted, alone.num_accepted, rtol=0.1)
    for group in (slice(0, 4), slice(4, 6)):
        assert len(set(grouped.paid[group])) == 1
        assert grouped.paid[group][0] >= grouped.num_accepted[group].max()
