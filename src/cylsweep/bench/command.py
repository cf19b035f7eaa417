"""`cylsweep bench` as a library call: run the workloads and baselines, write the files.

Everything is measured in one process, one after the other, so that ratios compare like with
like on a machine that other work shares: steady kernel runs, then the baselines (the numba
one where numba is installed), then the accuracy check, then the sweep, then the numba
baseline on the sweep's job. Without numba the run says so in one line and skips only that
baseline; its entries are null. Call `cylsweep.engine.process.prepare(cache=False)` before JAX
starts (the command line does), or only one host device exists to split over.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import jax
import numpy as np

from cylsweep.bench import accuracy, baselines, numba_baseline, report
from cylsweep.bench.measure import measure_steady, peak_rss_mb
from cylsweep.bench.sweep_workload import measure_sweep
from cylsweep.bench.workloads import BOX, STEADY, STEADY_GROUP_SIZE, STEADY_SEED, draw_points
from cylsweep.engine import batching
from cylsweep.engine.devices import describe, sweep_devices
from cylsweep.engine.kernels import DeviceSplit
from cylsweep.errors import BenchError
from cylsweep.store import provenance

#: Where the files go without -o.
DEFAULT_OUTPUT = Path("results/bench")


@dataclass(frozen=True)
class Sizes:
    """How much the benchmark does; `FULL` is the record, `QUICK` a check in about a minute."""

    points: int
    batches: tuple[int, ...]
    repeats: int
    subsample: int
    scipy_repeats: int
    sweep_config: str
    numba_repeats: int
    numba_grid_repeats: int


FULL = Sizes(
    points=4096,
    batches=(64, 256, 1024, 4096, 16384),
    repeats=3,
    subsample=16,
    scipy_repeats=5,
    sweep_config="configs/quick.yaml",
    numba_repeats=5,
    numba_grid_repeats=3,
)
QUICK = Sizes(
    points=256,
    batches=(64, 256),
    repeats=2,
    subsample=4,
    scipy_repeats=3,
    sweep_config="configs/smoke.yaml",
    numba_repeats=3,
    numba_grid_repeats=2,
)

#: The issue's goals, recorded beside the measurements (never asserted).
TARGETS = {
    "steady_speedup_vs_scipy_lsoda": (">=", 200.0),
    "steady_speedup_vs_plain_vmap": (">=", 2.5),
    "steady_vs_numba": (">=", 1.0),
    "sweep_wall_s_without_compile": ("<", 30.0),
    "sweep_wall_vs_numba": ("<", 2.0),
}


def check_output_dir(out_dir: Path) -> None:
    """Refuse, before any work, a directory that cannot be created or written."""
    if out_dir.exists() and not out_dir.is_dir():
        raise BenchError(f"-o {out_dir}: exists and is not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".bench-write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise BenchError(f"-o {out_dir}: cannot write there ({exc.strerror or exc})") from None


def _config_path(name: str) -> Path:
    """A shipped job: relative to the working directory, else to the source checkout."""
    for base in (Path.cwd(), Path(__file__).resolve().parents[3]):
        if (base / name).is_file():
            return base / name
    raise BenchError(f"{name} not found; run cylsweep bench from the repository root")


def machine() -> dict[str, Any]:
    """CPU, cores, JAX devices and package versions of this run."""
    devices = sweep_devices()
    versions = provenance.versions()
    for name in ("scipy", "matplotlib", "numba"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpu": provenance.cpu(),
        "cores": cores,
        "platform": platform.platform(),
        "devices": describe(devices),
        "device_count": len(devices),
        "versions": versions,
        "git_commit": provenance.git_commit(),
    }


def _targets(steady: dict[str, Any], sweep: dict[str, Any], quick: bool) -> dict[str, Any]:
    measured = {
        "steady_speedup_vs_scipy_lsoda": steady["speedup_vs_scipy_lsoda"],
        "steady_speedup_vs_plain_vmap": steady["speedup_vs_plain_vmap"],
        "steady_vs_numba": steady.get("cylsweep_vs_numba"),
        "sweep_wall_s_without_compile": sweep["wall_s"],
        "sweep_wall_vs_numba": sweep.get("quick_cylsweep_vs_numba_wall"),
    }
    out = {}
    for key, (op, goal) in TARGETS.items():
        value = measured[key]
        # The sweep goals are for configs/quick.yaml; --quick runs the smoke job instead.
        applies = not (quick and key.startswith("sweep_")) and value is not None
        met = None if value is None else bool(value >= goal if op == ">=" else value < goal)
        out[key] = {"op": op, "goal": goal, "measured": value, "met": met, "applies": applies}
    return out


def _steady(
    sizes: Sizes, log: Callable[[str], None]
) -> tuple[dict[str, Any], tuple[np.ndarray, ...], np.ndarray]:
    """The steady runs; returns the section, the points and cylsweep's subsample outputs."""
    points = draw_points(sizes.points)
    devices = tuple(sweep_devices())
    splits = [devices[:1]] + ([devices] if len(devices) > 1 else [])
    runs, kept = [], None
    for split_devices in splits:
        split = DeviceSplit(split_devices)
        for batch in sizes.batches:
            if batch % len(split_devices):
                log(f"steady: batch {batch} skipped on {len(split_devices)} devices")
                continue
            entry, out = measure_steady(split, points, batch, sizes.repeats, keep=sizes.subsample)
            runs.append(entry)
            kept = out.outputs if kept is None else kept
            log(
                f"steady: batch {batch:6d} on {len(split_devices)} slot(s): "
                f"{entry['traj_per_s']:9.0f} traj/s ({entry['batching']}), "
                f"lockstep {entry['lockstep_efficiency']:.3f},"
                f" compile {entry['compile_s']:.1f} s"
            )
    best = max(runs, key=lambda r: r["traj_per_s"])
    status = runs[0]["status"]
    if set(status) != {"completed"}:
        log(f"steady: WARNING, not every point completed the test period: {status}")
    section = {
        "problem": {**asdict(STEADY), "duration": STEADY.duration},
        "points": {
            "count": sizes.points,
            "seed": STEADY_SEED,
            "box": {k: list(v) for k, v in BOX.items()},
            "draw": "numpy default_rng(0): log10 D* ~ U[-1, 0], then A* ~ U[0.7, 0.9], then "
            "log10 P* ~ U[-2.5, -2], each a vector of 4096; the first `count` are used",
        },
        "status": status,
        "all_completed": set(status) == {"completed"},
        "runs": runs,
        "best": {"batch": best["batch"], "devices": best["devices"]},
        "traj_per_s": best["traj_per_s"],
        "element_steps_per_s": best["element_steps_per_s"],
        "lockstep_efficiency": best["lockstep_efficiency"],
        "compile_s": best["compile_s"],
        "peak_rss_mb": peak_rss_mb(),
    }
    assert kept is not None
    return section, points, kept


#: Group sizes tried on the steady workload under `group` batching (CPU devices).
GROUP_SIZES = (8, 16, 32, 64)


def _group_sizes(
    steady: dict[str, Any],
    points: tuple[np.ndarray, ...],
    sizes: Sizes,
    log: Callable[[str], None],
) -> dict[str, Any] | None:
    """The best steady configuration again at each of `GROUP_SIZES` (None off `group`)."""
    best = steady["best"]
    devices = tuple(sweep_devices())[: best["devices"]]
    if batching.resolve("auto", devices) != "group":
        return None
    split = DeviceSplit(devices)
    out: dict[str, Any] = {"default": STEADY_GROUP_SIZE, "runs": []}
    for size in GROUP_SIZES:
        entry, _ = measure_steady(split, points, best["batch"], sizes.repeats, group_size=size)
        out["runs"].append(entry)
        log(
            f"steady, groups of {size:2d}: {entry['traj_per_s']:.0f} traj/s, "
            f"lockstep {entry['lockstep_efficiency']:.3f}"
        )
    return out


#: The seed claims the Casimir coordinates (Prop. 8) make the computation faster; the volume
#: coordinates (Prop. 6) are the other square-root-free state of the proposed model.
OTHER_COORDINATES = ("casimir", "volume")


def _coordinates(
    steady: dict[str, Any],
    points: tuple[np.ndarray, ...],
    kept: np.ndarray,
    sizes: Any,
    log: Callable[[str], None],
) -> dict[str, Any]:
    """The best steady configuration again in the other state coordinates of the model."""
    best = steady["best"]
    devices = tuple(sweep_devices())[: best["devices"]]
    split = DeviceSplit(devices)
    out: dict[str, Any] = {"pressure": {"traj_per_s": steady["traj_per_s"]}}
    for coords in OTHER_COORDINATES:
        entry, other = measure_steady(
            split, points, best["batch"], sizes.repeats, keep=len(kept), coordinates=coords
        )
        entry["speedup_vs_pressure"] = entry["traj_per_s"] / steady["traj_per_s"]
        entry["max_abs_diff_vs_pressure"] = float(np.nanmax(np.abs(other.outputs - kept)))
        out[coords] = entry
        log(
            f"steady in {coords} coordinates: {entry['traj_per_s']:.0f} traj/s "
            f"({entry['speedup_vs_pressure']:.2f}x pressure), steps mean {entry['steps_mean']:.0f}"
        )
    return out


def run_bench(
    quick: bool = False,
    out_dir: Path = DEFAULT_OUTPUT,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the benchmark: `cylsweep bench`.

    Measures, in this order: steady kernel throughput over several batch sizes and device
    counts (and per coordinate system), the baselines (SciPy, a plain `vmap`, numba where
    installed) and their ratios to cylsweep, the accuracy of cylsweep and the baselines
    against reference solves, and a whole sweep (and numba on the sweep's job). Then writes
    `bench.json`, `bench.md`, `bench.png` and `bench.svg` into `out_dir`. A failed
    accuracy gate does not raise here: it is recorded (`accuracy.passed`,
    `accuracy.failure`) in files that are written anyway, for the caller to act on.

    **Arguments:**

    - `quick`: the small workloads (`QUICK`) instead of the full ones (`FULL`).
    - `out_dir`: the directory to write into, created if need be; by default `results/bench`.
    - `log`: called with each progress line (time since the start, then the step); by
      default nothing is said.

    **Returns:** the object written to `bench.json` (`schema` "cylsweep-bench/1": machine,
    steady, accuracy, sweep, targets, total wall time in seconds).

    **Raises:** `BenchError`, before any work, if `out_dir` cannot be created or written,
    scipy is missing, or the shipped sweep job is not found.
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    check_output_dir(out_dir)
    try:
        import scipy  # noqa: F401
    except ImportError:
        raise BenchError('the baselines need scipy: pip install "cylsweep[bench]"') from None
    sizes = QUICK if quick else FULL
    sweep_config = _config_path(sizes.sweep_config)

    def say(message: str) -> None:
        if log is not None:
            log(f"[bench {time.perf_counter() - started:6.1f} s] {message}")

    info = machine()
    say(f"{info['cpu']}, {info['devices']}, {'quick' if quick else 'full'} run")
    steady, points, kept = _steady(sizes, say)

    steady["coordinates"] = _coordinates(steady, points, kept, sizes, say)
    steady["group_sizes"] = _group_sizes(steady, points, sizes, say)

    sub = tuple(x[: sizes.subsample] for x in points)
    base: dict[str, Any] = {"points": sizes.subsample}
    outputs: dict[str, np.ndarray] = {}
    for method in baselines.SCIPY_METHODS:
        key = f"scipy_{method.lower()}"
        base[key], outputs[key] = baselines.scipy_baseline(method, sub, sizes.scipy_repeats)
        say(f"baseline {key}: {base[key]['traj_per_s']:.1f} traj/s")
    base["plain_vmap"], plain_out = baselines.plain_vmap_baseline(
        points, sizes.repeats, device=jax.local_devices()[0]
    )
    outputs["plain_vmap"] = plain_out[: sizes.subsample]
    say(f"baseline plain_vmap: {base['plain_vmap']['traj_per_s']:.0f} traj/s")
    use_numba = numba_baseline.available()
    if use_numba:
        base["numba"], numba_out = numba_baseline.steady_baseline(points, sizes.numba_repeats)
        outputs["numba"] = numba_out[: sizes.subsample]
        nb = base["numba"]
        say(
            f"baseline numba: {nb['traj_per_s']:.0f} traj/s on {nb['threads']} thread(s), "
            f"first call {nb['first_call_s']:.1f} s"
        )
    else:
        say(numba_baseline.missing_message())
        base["numba"] = None
    steady["baselines"] = base
    for key in ("scipy_lsoda", "scipy_dop853", "plain_vmap"):
        steady[f"speedup_vs_{key}"] = steady["traj_per_s"] / base[key]["traj_per_s"]
    # Like for like: cylsweep on one device at the plain baseline's batch size, so that the
    # ratio isolates the kernel (scalar-tuple state, event, stall floor) from the device split.
    same = [r for r in steady["runs"] if r["devices"] == 1 and r["batch"] == sizes.points]
    steady["speedup_vs_plain_vmap_same_batch"] = (
        same[0]["traj_per_s"] / base["plain_vmap"]["traj_per_s"] if same else None
    )
    steady["cylsweep_vs_numba"] = (
        steady["traj_per_s"] / base["numba"]["traj_per_s"] if use_numba else None
    )
    steady["peak_rss_mb_after_baselines"] = peak_rss_mb()

    say("accuracy: reference solves")
    reference = accuracy.reference_outputs(sub)
    acc = accuracy.summarise(
        accuracy.channel_errors(kept, reference),
        {k: accuracy.channel_errors(v, reference) for k, v in outputs.items()},
        sizes.subsample,
        relative=accuracy.channel_errors(kept, reference, relative=True),
    )
    worst_rel = max(acc["cylsweep_relative_to_peak"].values())
    say(f"accuracy: max error {acc['max_gated']:.3g} (non-dimensional), {worst_rel:.3g} of peak")

    sweep = {**measure_sweep(sweep_config, say), "config": sizes.sweep_config}
    sweep["numba"] = None
    sweep["quick_cylsweep_vs_numba_wall"] = None
    if use_numba:
        grid = numba_baseline.grid_baseline(sweep_config, sizes.numba_grid_repeats, say)
        sweep["numba"] = {**grid, "config": sizes.sweep_config}
        sweep["quick_cylsweep_vs_numba_wall"] = sweep["wall_s"] / grid["wall_s"]
        say(
            f"numba grid {sizes.sweep_config}: {grid['wall_s']:.2f} s compiled; cylsweep's sweep "
            f"{sweep['wall_s']:.1f} s is {sweep['quick_cylsweep_vs_numba_wall']:.2f}x that"
        )
    result = {
        "schema": "cylsweep-bench/1",
        "mode": "quick" if quick else "full",
        "created": provenance.now(),
        "machine": info,
        "steady": steady,
        "accuracy": acc,
        "sweep": sweep,
        "targets": _targets(steady, sweep, quick),
        "total_wall_s": time.perf_counter() - started,
    }
    paths = report.write(result, out_dir)
    say(f"wrote {', '.join(str(p) for p in paths)}")
    return result


def stderr_log(message: str) -> None:
    """Progress to stderr, so that --json keeps stdout for the result."""
    print(message, file=sys.stderr, flush=True)
