"""How the commands print their results: plain text for a terminal, one function per result."""

from __future__ import annotations

from typing import Any

from cylsweep.names import CHANNELS


def info(summary: dict[str, Any], with_input: bool) -> str:
    """The image of a dimensional set-up (`cylsweep info`)."""
    lines = [
        f"θ* = (D*, A*, P*) = ({summary['D_star']:.6g}, {summary['A_star']:.6g}, "
        f"{summary['P_star']:.6g})",
        f"T_s = {summary['T_s']:.6g} s    U_s = {summary['U_s']:.6g} m",
        f"velocity scale {summary['velocity_scale']:.6g} m/s, force scale "
        f"{summary['force_scale']:.6g} N, flow scale {summary['flow_scale']:.6g} m^3/s",
    ]
    if with_input:
        fields = ", ".join(
            f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = [...]"
            for k, v in summary["input_star"].items()
        )
        lines.append(f"input ({summary['input_kind']}, non-dimensional): {fields}")
        lines.append(f"test period T_u* = {summary['duration_star']:.6g}")
    return "\n".join(lines)


def dry_run(estimate: dict[str, Any]) -> str:
    """The estimate of `run --dry-run` for a person: sizes in KB/MB/GB, times in s or min
    (`--json` keeps the plain numbers)."""
    from cylsweep.store.disk import human

    def shown(key: str, value: Any) -> str:
        if key.endswith("_bytes") or key.startswith("file_bytes"):
            return human(value)
        if key.endswith("_s"):
            return duration(value)
        if isinstance(value, list):
            return " x ".join(str(v) for v in value)
        return str(value)

    names = {
        "file_bytes_uncompressed": "file size at most",
        "memory_bytes": "memory",
        "estimated_run_s": "estimated run",
        "estimated_compile_s": "loading kernels",
    }
    rows = {key: shown(key, value) for key, value in estimate.items()}
    if "estimated_run_s" in rows and "estimated_run_error_s" in rows:
        del rows["estimated_run_error_s"]
        rows["estimated_run_s"] += f" ± {duration(estimate['estimated_run_error_s'])}"
    return "\n".join(
        f"{names.get(key, key.replace('_', ' ')):26s} {text}" for key, text in rows.items()
    )


def duration(seconds: float) -> str:
    """`4.2 s`, `3 min 05 s`, `2 h 04 min` (rounded for a person)."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, sec = divmod(round(seconds), 60)
    if minutes < 60:
        return f"{minutes} min {sec:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def sobol(path: Any, out: dict[str, Any]) -> str:
    """The Sobol indices (`cylsweep sobol`): per input, S1 and ST of each coordinate ± the
    half-width of its 95 % interval, the dominant coordinate first."""
    names = out["coordinates"]
    lines = [f"{path}: Sobol indices of the FIT ({out['channel']}) over the box"]
    for entry in out["inputs"]:
        ind = entry["indices"]
        lines.append(
            f"  {entry['input_label']}: {ind['blocks_used']} of {ind['base']} blocks "
            f"({ind['points']} solves; {ind['blocks_undefined']} with an undefined FIT left out)"
        )
        for name in sorted(names, key=lambda n: -ind[n]["ST"]):
            v = ind[name]
            lines.append(
                f"    {name:10s} first order {v['S1']:6.3f} ± {v['S1_conf']:.3f}   "
                f"total {v['ST']:6.3f} ± {v['ST_conf']:.3f}"
            )
    return "\n".join(lines)


def worst(path: Any, channel: str, out: dict[str, Any]) -> str:
    """The worst case (`cylsweep worst`)."""
    lines = [f"{path}: worst FIT ({channel}), {out['numerical_uncertainty_statement']}"]
    for label, w in (("grid", out["grid_worst"]), ("refined", out["refined_worst"])):
        lines.append(
            f"  {label:8s} FIT {w['fit']:9.4f} %  at D* = {w['D']:.5g}, A* = {w['A']:.5g}, "
            f"P* = {w['P']:.5g}  ({w['input_label']})"
        )
    for e in out["per_input"]:
        g, r = e["grid_worst"], e["refined_worst"]
        lines.append(
            f"  input {g['input']} ({g['input_label']}): grid {g['fit']:.4f} %, compass "
            f"{r['fit']:.4f} % in {r['search']['evaluations']} solves "
            f"({r['search']['batched_calls']} batched calls)"
        )
        if "comparison" in e:
            c = e["comparison"]
            lines.append(
                f"    gradient (L-BFGS-B) {c['gradient_fit']:.4f} % in {c['gradient_solves']} "
                f"solves with tangents; {'agrees' if c['agree'] else 'differs'} "
                f"(ΔFIT {c['fit_difference']:+.2g} %, {c['distance_in_grid_cells']:.2g} cells)"
            )
    lines += [
        f"  refined worst at 100x tighter tolerances: {out['refined_fit_tighter']:.4f} %, "
        f"at MATLAB-default-like tolerances: {out['refined_fit_matlab']:.4f} %",
        f"  max displacement error {out['max_displacement_error_mm']:.4g} mm "
        f"at t = {out['max_displacement_error_time_s']:.4g} s (experiment scale)",
        f"  figures: {', '.join(out['figures'])}",
    ]
    return "\n".join(lines)


def bench(result: dict[str, Any], output: str) -> str:
    """The benchmark's headline numbers (`cylsweep bench`)."""
    st, sw = result["steady"], result["sweep"]
    return "\n".join(
        [
            f"steady: {st['traj_per_s']:.0f} traj/s (batch {st['best']['batch']}, "
            f"{st['best']['devices']} slot(s)); {st['speedup_vs_scipy_lsoda']:.1f}x scipy "
            f"LSODA, {st['speedup_vs_scipy_dop853']:.1f}x DOP853, "
            f"{st['speedup_vs_plain_vmap']:.2f}x plain vmap",
            f"sweep:  {sw['traj_per_s']:.1f} traj/s, {sw['wall_s']:.1f} s compiled, "
            f"{sw['compile_s']:.1f} s compile, lockstep {sw['lockstep_efficiency']:.3f}",
            f"files in {output}/",
        ]
    )


def fit_table(fit: dict, indent: str = "  ") -> str:
    """A FIT table: one row per model, one column per channel."""

    def cell(value):
        return "     n/a" if value is None else f"{value:8.2f}"

    lines = [indent + f"{'FIT [%]':14s}" + "".join(f"{c:>9s}" for c in CHANNELS)]
    for model, table in fit.items():
        lines.append(indent + f"{model:14s}" + "".join(f" {cell(table[c])}" for c in CHANNELS))
    return "\n".join(lines)


def validate(out: dict[str, Any]) -> str:
    """Both models against a measurement (`cylsweep validate`)."""
    return "\n".join(
        [
            f"{out['data']}: {out['samples']} samples, T_e = {out['T_e_s']:.4g} s of "
            f"{out['duration_s']:.4g} s ({out['samples_in_fit']} samples in the FIT)",
            fit_table(out["fit"]),
            f"  figures: {', '.join(out['figures'])}",
        ]
    )


def identify(out: dict[str, Any]) -> str:
    """An identification (`cylsweep identify`)."""
    state = "converged" if out["converged"] else "did NOT converge"
    lines = [
        f"{out['data']}: {state} in {out['iterations']} iterations, {out['wall_s']:.1f} s; "
        f"cost {out['cost_initial']:.4g} -> {out['cost_final']:.4g}"
    ]
    for name in out["free"]:
        est, se = out["estimate"][name], out["standard_error"][name]
        lines.append(f"  {name:6s} {est:.6g} ± {se:.3g}  (start {out['initial'][name]:.6g})")
    corr = out["correlation"]
    pairs = [
        f"{a}-{b} {corr[i][j]:+.2f}"
        for i, a in enumerate(out["free"])
        for j, b in enumerate(out["free"])
        if j > i
    ]
    if pairs:
        lines.append(f"  correlations: {', '.join(pairs)}")
    lines += ["  on the identification data:", fit_table(out["fit"], "    ")]
    if "crossval_fit" in out:
        lines += [f"  cross-validation on {out['crossval_data']}:"]
        lines.append(fit_table(out["crossval_fit"], "    "))
    lines.append(f"  identified θ written to {out['identified_config']}")
    return "\n".join(lines)


def synth(out: dict[str, Any]) -> str:
    """A synthetic experiment written (`cylsweep synth`)."""
    return (
        f"{out['output']}: experiment {out['experiment']!r}, {out['samples']} samples over "
        f"{out['duration_s']:.4g} s at {1e3 * out['sample_interval_s']:.4g} ms"
    )


def point(out: dict[str, Any]) -> str:
    """One point's responses (`cylsweep show`)."""
    where = "stored grid point" if out["source"] == "stored" else "solved afresh"
    fits = ", ".join(f"{c} {v:.3f}" for c, v in out["fit"].items())
    status = ", ".join(f"{m}: {s} at t_e* = {out['t_e'][m]:.6g}" for m, s in out["status"].items())
    return "\n".join(
        [
            f"(D*, A*, P*) = ({out['D']:.6g}, {out['A']:.6g}, {out['P']:.6g}), input "
            f"{out['input']} ({where})",
            f"  FIT [%]: {fits}",
            f"  {status}",
            f"  files: {', '.join(out['files'])}",
        ]
    )


def boundary(record: dict[str, Any]) -> str:
    """The boundary search (`cylsweep boundary`)."""
    from cylsweep.plan.octree import Lattice  # here: it imports the solver, so JAX

    finest = Lattice.of_search(record["base"], record["levels"], record.get("splits", 0))
    lines = [
        f"{record['output']}: FIT {record['channel']} = {record['level']:g} %, lattice "
        f"{2 ** record['base'] + 1} -> "
        f"{finest.n + 1} per axis, "
        f"{record['wall_s']:.1f} s"
    ]
    for entry in record["inputs"]:
        last = entry["rounds"][-1]
        estimate = last["estimated_error"]
        lines.append(
            f"  input {entry['input']}: {entry['points']} points in {len(entry['rounds'])} "
            f"rounds, {last['crossings']} crossings, estimated error "
            + ("n/a" if estimate is None else f"{estimate:.2g} of the box")
        )
    lines.append(f"  figures: {', '.join(record['figures'])}")
    return "\n".join(lines)
