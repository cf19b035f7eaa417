"""The benchmark's files: bench.json (the result object), bench.md (tables), bench.png/.svg.

The JSON is the record; the markdown and the figure are views of it and are built from the
JSON object alone, so a stored bench.json can be re-rendered.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cylsweep.plumbing.figures import new_figure, save
from cylsweep.plumbing.json_cache import write_json

BASELINE_LABELS = {
    "scipy_lsoda": "scipy LSODA",
    "scipy_dop853": "scipy DOP853",
    "plain_vmap": "plain jit(vmap(diffeqsolve))",
    "numba": "numba DP5, prange over trajectories",
}

#: Shown where the numba baseline was skipped.
NUMBA_MISSING = 'numba baseline: not run, numba is not installed (pip install -e ".[bench]")'


def _speedup(steady: dict[str, Any], key: str) -> Any:
    """cylsweep's best steady throughput over a baseline's (`cylsweep_vs_numba` for numba)."""
    return steady.get("cylsweep_vs_numba" if key == "numba" else f"speedup_vs_{key}")


def _ran(base: dict[str, Any]) -> list[str]:
    """The baselines present in a result (the numba one is None where numba is missing)."""
    return [k for k in BASELINE_LABELS if base.get(k) is not None]


def write(result: dict[str, Any], out_dir: Path) -> list[Path]:
    """Write bench.json, bench.md, bench.png and bench.svg into `out_dir`; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "bench.json"
    write_json(json_path, result)
    md_path = out_dir / "bench.md"
    tmp = md_path.with_name(f".{md_path.name}.part")
    tmp.write_text(markdown(result))
    tmp.replace(md_path)
    return [json_path, md_path, *figure(result, out_dir / "bench")]


def _num(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        if value != value:  # NaN
            return "–"
        if abs(value) >= 1000:
            return f"{value:,.0f}"
        return f"{value:.{digits}g}"
    return str(value)


def _table(header: list[str], rows: list[list[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(_num(c) for c in row) + " |" for row in rows]
    return [*lines, ""]


def _split_label(devices: int) -> str:
    return "1 slot" if devices == 1 else f"{devices} slots (one per core)"


def markdown(result: dict[str, Any]) -> str:
    """bench.md: machine, steady runs, baselines and speedups, accuracy, sweep, targets."""
    m, st, acc, sw = result["machine"], result["steady"], result["accuracy"], result["sweep"]
    prob = st["problem"]
    out = [
        f"# cylsweep bench ({result['mode']})",
        "",
        f"{result['created']}, {_num(result['total_wall_s'])} s in all. {m['cpu']}, "
        f"{m['cores']} cores, {m['device_count']} solves at a time ({m['devices']}). "
        f"jax {m['versions'].get('jax')}, diffrax {m['versions'].get('diffrax')}, "
        f"scipy {m['versions'].get('scipy')}, commit {m['git_commit'] or 'unknown'}.",
        "",
        "Absolute timings depend on what else runs on the machine; ratios measured side by "
        "side in one run are the numbers to compare. Peak RSS is the process peak so far "
        "(getrusage), not the footprint of one workload.",
        "",
        "## Steady workload",
        "",
        f"{prob['model']} model, sine A_u* = {prob['amplitude']}, f* = {prob['frequency']}, "
        f"{_num(prob['periods'])} periods, {prob['initial']} initial state, {prob['samples']} "
        f"samples, {prob['method']} rtol {prob['rtol']:g} / atol {prob['atol']:g}. "
        f"{st['points']['count']} points ({st['points']['draw']}). Statuses: "
        + ", ".join(f"{k} {v}" for k, v in st["status"].items())
        + ".",
        "",
    ]
    out += _table(
        [
            "batch",
            "split",
            "traj/s",
            "element steps/s",
            "lockstep eff.",
            "steps mean / max",
            "compile s",
        ],
        [
            [
                r["batch"],
                _split_label(r["devices"]),
                r["traj_per_s"],
                r["element_steps_per_s"],
                r["lockstep_efficiency"],
                f"{r['steps_mean']:.0f} / {r['steps_max']}",
                r["compile_s"],
            ]
            for r in st["runs"]
        ],
    )
    best = st["best"]
    out += [
        f"Best: batch {best['batch']}, {_split_label(best['devices'])}: "
        f"{_num(st['traj_per_s'])} traj/s. Peak RSS after the steady workload "
        f"{_num(st['peak_rss_mb'])} MiB.",
        "",
        "### Baselines",
        "",
        f"On the first {st['baselines']['points']} points (plain vmap: all "
        f"{st['baselines']['plain_vmap']['batch']} points as one batch; numba: all points in "
        "one parallel call, errors on the first points), same tolerances.",
        "",
    ]
    base = st["baselines"]
    out += _table(
        ["baseline", "traj/s", "speedup of cylsweep's best", "max error (gated channels)"],
        [
            [
                BASELINE_LABELS[k],
                base[k]["traj_per_s"],
                _speedup(st, k),
                max(acc["baselines"][k][c] for c in acc["gated_channels"])
                if k in acc["baselines"]
                else None,
            ]
            for k in _ran(base)
        ],
    )
    if base.get("numba") is None:
        out += [NUMBA_MISSING + ".", ""]
    else:
        nb = base["numba"]
        out += [
            f"numba: {nb['threads']} thread(s), steps mean {_num(nb['steps_mean'])}, first call "
            f"{_num(nb['first_call_s'])} s (compiles on a fresh machine, else loads the cache); "
            f"cylsweep_vs_numba = {_num(st['cylsweep_vs_numba'])}.",
            "",
        ]
    if st.get("speedup_vs_plain_vmap_same_batch") is not None:
        out += [
            "Like for like (cylsweep on 1 device at the plain baseline's batch size): "
            f"{_num(st['speedup_vs_plain_vmap_same_batch'])}× plain vmap.",
            "",
        ]
    coords = st.get("coordinates")
    if coords:
        out += [
            "### State coordinates",
            "",
            "The best configuration again, integrating the "
            "Casimir (Prop. 8) or volume (Prop. 6) state instead of the pressures.",
            "",
        ]
        out += _table(
            ["coordinates", "traj/s", "× pressure", "steps mean", "max |Δ| vs pressure"],
            [["pressure", coords["pressure"]["traj_per_s"], 1.0, "", ""]]
            + [
                [
                    c,
                    e["traj_per_s"],
                    e["speedup_vs_pressure"],
                    e["steps_mean"],
                    e["max_abs_diff_vs_pressure"],
                ]
                for c, e in coords.items()
                if c != "pressure"
            ],
        )
    out += ["## Accuracy", "", f"{acc['reference']}; {acc['norm']}; {acc['points']} points.", ""]
    channels = list(acc["cylsweep"])
    out += _table(
        ["solver", *channels],
        [["cylsweep", *(acc["cylsweep"][c] for c in channels)]]
        + [[BASELINE_LABELS[k], *(v[c] for c in channels)] for k, v in acc["baselines"].items()]
        + (
            [
                [
                    "cylsweep, relative to peak",
                    *(acc["cylsweep_relative_to_peak"][c] for c in channels),
                ]
            ]
            if acc.get("cylsweep_relative_to_peak")
            else []
        ),
    )
    verdict = "passed" if acc["passed"] else f"**FAILED**: {acc['failure']}"
    out += [
        f"Gate (channels {', '.join(acc['gated_channels'])} ≤ {acc['bound']:g}): {verdict}.",
        "Errors relative to each channel's peak are reported, not gated (see "
        "`cylsweep.bench.accuracy`).",
        "",
        "## Sweep workload",
        "",
        f"`{sw['config']}` end to end through `cylsweep.run.runner.run`, twice in one process.",
        "",
    ]
    out += _table(
        ["quantity", "value"],
        [
            ["points × inputs (trajectories)", f"{sw['points']:,} ({sw['trajectories']:,})"],
            ["first run, wall s (compiles)", sw["first_wall_s"]],
            ["second run, wall s", sw["wall_s"]],
            ["compile s (difference)", sw["compile_s"]],
            ["traj/s (second run)", sw["traj_per_s"]],
            ["element steps/s", sw["element_steps_per_s"]],
            ["lockstep efficiency (tile-size weighted)", sw["lockstep_efficiency"]],
            ["lockstep efficiency (step weighted)", sw["lockstep_efficiency_step_weighted"]],
            ["tiles (with fallback points)", f"{sw['tiles']} ({sw['tiles_with_fallback']})"],
            ["fallback points", sw["fallback_points"]],
            ["peak RSS MiB (process, so far)", sw["peak_rss_mb"]],
        ],
    )
    nb = sw.get("numba")
    out += ["### numba baseline on the sweep job", ""]
    if nb is None:
        out += [NUMBA_MISSING + ".", ""]
    else:
        out += [
            f"`{nb['config']}` as bare numba solves: both models at every point and input, the "
            "job's initial state, samples and tolerances, the domain event and the stall floor, "
            "in one parallel call. The sweep also computes FIT, writes HDF5 and runs its "
            "fallback solver; the ratio compares the whole job with bare solves.",
            "",
        ]
        out += _table(
            ["quantity", "value"],
            [
                ["trajectories", nb["trajectories"]],
                ["threads", nb["threads"]],
                ["first call, wall s", nb["first_call_s"]],
                ["wall s (compiled, median)", nb["wall_s"]],
                ["element steps (mean / max)", f"{nb['steps_mean']:.0f} / {nb['steps_max']:,}"],
                ["element steps/s", nb["element_steps_per_s"]],
                ["cylsweep sweep wall s / numba wall s", sw["quick_cylsweep_vs_numba_wall"]],
            ],
        )
    out += ["## Targets (recorded, not asserted)", ""]
    out += _table(
        ["target", "goal", "measured", "met"],
        [
            [k, f"{t['op']} {_num(t['goal'])}", t["measured"], t["met"] if t["applies"] else "n/a"]
            for k, t in result["targets"].items()
        ],
    )
    return "\n".join(out)


def figure(result: dict[str, Any], stem: Path) -> list[Path]:
    """Steady throughput against batch size, a line per device split, baselines as levels."""
    st = result["steady"]
    fig = new_figure(6.0, 3.8)
    ax = fig.add_subplot()
    for devices in sorted({r["devices"] for r in st["runs"]}):
        runs = sorted((r for r in st["runs"] if r["devices"] == devices), key=lambda r: r["batch"])
        ax.plot(
            [r["batch"] for r in runs],
            [r["traj_per_s"] for r in runs],
            marker="o",
            label=f"cylsweep, {_split_label(devices)}",
        )
    styles = {"scipy_lsoda": ":", "scipy_dop853": "-.", "plain_vmap": "--", "numba": "-"}
    for key in _ran(st["baselines"]):
        label = BASELINE_LABELS[key]
        rate = st["baselines"][key]["traj_per_s"]
        ax.axhline(rate, linestyle=styles[key], color="0.35", linewidth=1.0)
        ax.annotate(
            f"{label} ({rate:,.0f}/s)",
            (0.99, rate),
            xycoords=("axes fraction", "data"),
            textcoords="offset points",
            xytext=(0, 3),
            ha="right",
            fontsize=7,
            color="0.25",
        )
    ax.set_xscale("log", base=2)
    batches = sorted({r["batch"] for r in st["runs"]})
    ax.set_xticks(batches, [str(b) for b in batches])
    ax.minorticks_off()
    ax.set_yscale("log")
    ax.set_xlabel("batch size (trajectories per call)")
    ax.set_ylabel("trajectories per second")
    ax.set_title(
        f"steady workload ({st['problem']['model']}, f* = {st['problem']['frequency']}), "
        f"{result['machine']['cpu']}"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="center left")
    return save(fig, stem)
