"""`cylsweep bench`: the point draw, the agreement of the solvers it times, the accuracy gate,
and the files it writes. Fast: two points, one compile per JAX kernel, no timing asserts.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import jax
import numpy as np
import pytest

from cylsweep.bench import accuracy, baselines, report
from cylsweep.bench.accuracy import channel_errors, gate
from cylsweep.bench.command import machine
from cylsweep.bench.measure import measure_steady
from cylsweep.bench.workloads import BOX, STEADY, STEADY_POINTS, draw_points, solve_steady
from cylsweep.cli.main import main
from cylsweep.engine.kernels import DeviceSplit, lane_steps
from cylsweep.errors import AccuracyError
from scipy_reference import reference_solve

# At the workload's own tolerances (rtol 1e-8, atol 1e-10) atol dominates (the states are
# about 1e-3) and the solvers sit near 1e-5 of the channel peaks, which is what the benchmark
# reports. Agreement to 1e-6 is checked at tolerances tight enough to resolve it.
TIGHT = {"rtol": 1e-11, "atol": 1e-13}


@pytest.fixture(scope="module")
def points():
    return draw_points(2)


@pytest.fixture(scope="module")
def reference(points):
    """tests/scipy_reference.py (independent of the bench package) at the two points."""
    ts = STEADY.times()
    out = []
    for d, a, p in zip(*points, strict=True):
        x0 = [0.0, 0.0, a * p / 2, p / 2]  # the balanced state, from physics.md §3
        t_e, ref, _, _ = reference_solve(
            STEADY.model, d, a, p, x0, STEADY.amplitude, STEADY.frequency, STEADY.duration, ts
        )
        assert t_e == pytest.approx(STEADY.duration)
        out.append(ref)
    return np.stack(out)


@pytest.fixture(scope="module")
def kernel_tight(points):
    return solve_steady(*points, **TIGHT)


def test_steady_draw_is_reproducible_inside_its_box_and_in_documented_order():
    D, A, P = draw_points()
    assert D.shape == A.shape == P.shape == (STEADY_POINTS,)
    again = draw_points()
    for x, y in zip((D, A, P), again, strict=True):
        np.testing.assert_array_equal(x, y)
    rng = np.random.default_rng(0)  # D, then A, then P, each a vector of 4096
    np.testing.assert_array_equal(D, 10 ** rng.uniform(-1, 0, 4096))
    np.testing.assert_array_equal(A, rng.uniform(0.7, 0.9, 4096))
    np.testing.assert_array_equal(P, 10 ** rng.uniform(-2.5, -2, 4096))
    box = {"log10_D": np.log10(D), "A": A, "log10_P": np.log10(P)}
    for key, values in box.items():
        lo, hi = BOX[key]
        assert lo <= values.min() and values.max() <= hi, key
    np.testing.assert_array_equal(draw_points(8)[2], P[:8])  # --quick is a prefix


def test_kernel_and_plain_vmap_agree_with_each_other_and_the_reference(
    points, reference, kernel_tight
):
    assert (kernel_tight.status == 0).all()  # completed
    plain, steps = baselines.plain_vmap_solve(points, **TIGHT)
    assert (steps > 0).all()
    for name, errors in {
        "kernel vs reference": channel_errors(kernel_tight.outputs, reference),
        "plain vs reference": channel_errors(plain, reference),
        "kernel vs plain": channel_errors(kernel_tight.outputs, plain),
    }.items():
        assert max(errors.values()) < 1e-6, (name, errors)


def test_scipy_baseline_agrees_with_the_reference(points, reference):
    for method in baselines.SCIPY_METHODS:
        out = np.stack(
            [
                baselines.scipy_solve(method, d, a, p, rtol=1e-10, atol=1e-12)[0]
                for d, a, p in zip(*points, strict=True)
            ]
        )
        errors = channel_errors(out, reference)
        assert max(errors.values()) < 1e-6, (method, errors)
    # The bench's own reference (its numpy right-hand side) against the test's.
    errors = channel_errors(accuracy.reference_outputs(points), reference)
    assert max(errors.values()) < 1e-9, errors


def test_accuracy_gate_can_fail(points, reference, kernel_tight):
    gate(channel_errors(kernel_tight.outputs, reference))  # passes when accurate
    loose = solve_steady(*points, rtol=1e-3, atol=1e-5)  # same compile: tolerances are traced
    errors = channel_errors(loose.outputs, reference)
    with pytest.raises(AccuracyError, match=r"channel (s|v|p_cap|p_rod|f) error \S+ \(non-dim"):
        gate(errors)
    summary = accuracy.summarise(errors, {}, 2)
    assert not summary["passed"] and "accuracy gate failed" in summary["failure"]
    ok = dict.fromkeys(accuracy.GATED, 1e-9)
    gate(ok)
    with pytest.raises(AccuracyError, match="channel f"):
        gate({**ok, "f": 1e-3})
    with pytest.raises(AccuracyError, match="channel v"):
        gate({**ok, "v": float("nan")})  # NaN cannot pass


def test_lockstep_counts_each_device_slice():
    useful, paid = lane_steps(np.array([1, 3, 2, 2]), slices=2)
    assert (useful, paid) == (8.0, 3 * 2 + 2 * 2)
    # The sweep's padding lanes (from `real` on) are paid for but do no useful work.
    assert lane_steps(np.array([1, 3, 2, 2]), slices=2, real=3) == (6.0, 3 * 2 + 2 * 2)
    mask = np.array([False, True, True, True])  # padding in front
    assert lane_steps(np.array([1, 3, 2, 2]), slices=2, real=mask) == (7.0, 3 * 2 + 2 * 2)


def test_measure_steady_fills_batches_cyclically(points):
    three = tuple(np.append(x, x[0]) for x in points)  # 3 points in batches of 2
    split = DeviceSplit(tuple(jax.local_devices()[:1]))
    entry, kept = measure_steady(split, three, batch=2, repeats=1, keep=2)
    assert entry["calls_per_pass"] == 2 and entry["trajectories"] == 4
    assert entry["status"] == {"completed": 3}
    assert 0 < entry["lockstep_efficiency"] <= 1 and entry["traj_per_s"] > 0
    assert kept.outputs.shape == (2, STEADY.samples, 5)


def _synthetic() -> dict:
    run = {
        "batch": 64,
        "devices": 1,
        "calls_per_pass": 1,
        "trajectories": 64,
        "wall_s": 0.1,
        "wall_s_repeats": [0.1],
        "traj_per_s": 640.0,
        "element_steps": 19200,
        "element_steps_per_s": 192000.0,
        "steps_mean": 300.0,
        "steps_max": 320,
        "lockstep_efficiency": 0.9,
        "first_call_s": 5.1,
        "compile_s": 5.0,
        "status": {"completed": 64},
    }
    errors = dict.fromkeys(("s", "v", "p_cap", "p_rod", "f"), 1e-7)
    base = {
        "scipy_lsoda": {"traj_per_s": 10.0},
        "scipy_dop853": {"traj_per_s": 5.0},
        "plain_vmap": {"traj_per_s": 400.0, "batch": 64},
        "points": 2,
    }
    target = {"op": ">=", "goal": 1.0, "measured": 2.0, "met": True, "applies": True}
    return {
        "schema": "cylsweep-bench/1",
        "mode": "quick",
        "created": "2026-01-01T00:00:00+00:00",
        "total_wall_s": 1.0,
        "machine": machine(),
        "steady": {
            "problem": {**asdict(STEADY), "duration": STEADY.duration},
            "points": {"count": 64, "seed": 0, "box": BOX, "draw": "synthetic"},
            "status": {"completed": 64},
            "all_completed": True,
            "runs": [run, {**run, "batch": 128, "devices": 2, "traj_per_s": 900.0}],
            "best": {"batch": 128, "devices": 2},
            "traj_per_s": 900.0,
            "element_steps_per_s": 2.7e5,
            "lockstep_efficiency": 0.9,
            "compile_s": 5.0,
            "baselines": base,
            "speedup_vs_scipy_lsoda": 90.0,
            "speedup_vs_scipy_dop853": 180.0,
            "speedup_vs_plain_vmap": 2.25,
            "peak_rss_mb": 100.0,
        },
        "accuracy": accuracy.summarise(
            errors, {k: errors for k in ("scipy_lsoda", "scipy_dop853", "plain_vmap")}, 2
        ),
        "sweep": {
            "config": "configs/smoke.yaml",
            "points": 54,
            "trajectories": 108,
            "first_wall_s": 20.0,
            "wall_s": 1.0,
            "compile_s": 19.0,
            "traj_per_s": 108.0,
            "element_steps_per_s": 2e4,
            "lockstep_efficiency": 0.5,
            "lockstep_efficiency_step_weighted": 0.4,
            "tiles": 18,
            "tiles_with_fallback": 0,
            "fallback_points": 0,
            "peak_rss_mb": 120.0,
        },
        "targets": {"steady_speedup_vs_scipy_lsoda": target},
    }


def test_writers_produce_the_documented_keys(tmp_path):
    paths = report.write(_synthetic(), tmp_path)
    assert sorted(p.name for p in paths) == ["bench.json", "bench.md", "bench.png", "bench.svg"]
    data = json.loads((tmp_path / "bench.json").read_text())
    for dotted in (
        "steady.traj_per_s",
        "steady.speedup_vs_scipy_lsoda",
        "steady.speedup_vs_plain_vmap",
        "sweep.traj_per_s",
        "sweep.lockstep_efficiency",
        "machine.cpu",
        "machine.cores",
        "machine.device_count",
        "machine.versions.jax",
        "accuracy.passed",
    ):
        value = data
        for key in dotted.split("."):
            value = value[key]
        assert value is not None, dotted
    md = (tmp_path / "bench.md").read_text()
    for heading in ("## Steady workload", "### Baselines", "## Accuracy", "## Sweep workload"):
        assert heading in md
    assert "| 128 | 2 slots (one per core) | 900 |" in md
    assert (tmp_path / "bench.png").stat().st_size > 0


def test_unwritable_output_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    for target in (blocker, blocker / "sub"):
        assert main(["bench", "--quick", "-o", str(target)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("cylsweep bench: error: -o ") and "\n" not in err
