"""Settle the status disputes between two result files of the same sweep with scipy.

For every (model, input, D*, A*, P*) whose `status` differs between file A and file B, the
point is solved again by an independent reference: the non-dimensional model of physics.md §2 in
numpy (`tests/scipy_reference.py`, which shares no code with cylsweep's solver), integrated by
scipy's DOP853 at rtol 1e-12, atol 1e-14 over [0, T_u] with terminal events on the six domain
boundaries. scipy's end is classified (a boundary crossed at t, completed, or scipy failing, with
the time and state it reached), and the script says which file agrees with it: same status and
t_e within 1e-6 relative (--t-rel). `stalled` and `left_domain_s_max` with s at 1/2 are the same
physical end (the end of the stroke); such a pair is a tie when both t_e match scipy's end time.

Run from the repository root (at most --jobs worker processes, each solve cut at --time-limit s):

    python scripts/status_disputes.py A.h5 B.h5 [--json OUT]
        [--jobs 2] [--time-limit 300] [--t-rel 1e-6]

It prints one row per disputed point and a summary of how many disputes each file wins.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from collections import Counter
from multiprocessing import Pool
from pathlib import Path

import h5py
import numpy as np
import yaml
from scipy.integrate import solve_ivp

RTOL, ATOL = 1e-12, 1e-14
T_REL = 1e-6  # relative t_e tolerance for "agrees" (--t-rel)
STROKE_END = 1e-6  # 1/2 - s below this: scipy's end is at the end of the stroke
LABELS = [  # the file's codes, in order (cylsweep.solve.status.Status, its labels)
    "completed",
    "left_domain_s_min",
    "left_domain_s_max",
    "left_domain_p_cap_min",
    "left_domain_p_cap_max",
    "left_domain_p_rod_min",
    "left_domain_p_rod_max",
    "stalled",
    "max_steps",
    "solver_failure",
]
SHORT = {lab: lab.removeprefix("left_domain_") for lab in LABELS}
STALLED, S_MAX = "stalled", "left_domain_s_max"

_REF = Path(__file__).resolve().parents[1] / "tests" / "scipy_reference.py"
_spec = importlib.util.spec_from_file_location("scipy_reference", _REF)
scipy_reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scipy_reference)


class _TimeLimitError(Exception):
    def __init__(self, t, x):
        super().__init__("per-solve time limit")
        self.t, self.x = t, x


def _margins(x, P):
    """Distances to the six boundaries, in LABELS[1:7] order (negative: past it)."""
    s, _, pc, pr = x
    return [s + 0.5, 0.5 - s, pc, P - pc, pr, P - pr]


def _events(P):
    def make(i):
        def ev(t, x):
            return _margins(x, P)[i]

        ev.terminal, ev.direction = True, -1
        return ev

    return [make(i) for i in range(6)]


def reference_end(task):
    """Solve one point with scipy; returns a dict describing where and how the solve ended."""
    model, D, A, P, x0, amplitude, frequency, t_end, limit = (
        task[k] for k in ("model", "D", "A", "P", "x0", "amplitude", "frequency", "T_u", "limit")
    )
    f = scipy_reference.rhs(model, D, A, P, amplitude, frequency)
    start, calls = time.monotonic(), [0]

    def timed(t, x):
        calls[0] += 1
        if calls[0] % 2000 == 0 and time.monotonic() - start > limit:
            raise _TimeLimitError(t, x)
        return f(t, x)

    out = {"nfev": None}
    try:
        # Stages that land on s = 1/2 divide by V- = 0; DOP853 rejects those steps.
        with np.errstate(divide="ignore", invalid="ignore"):
            sol = solve_ivp(
                timed, (0, t_end), x0, "DOP853", rtol=RTOL, atol=ATOL, events=_events(P)
            )
    except _TimeLimitError as stop:
        t, x, end = float(stop.t), np.asarray(stop.x, float), "timeout"
        message = f"time limit {limit:g} s hit (last rhs call)"
    else:
        out["nfev"] = int(sol.nfev)
        message = sol.message
        hit = [i for i, te in enumerate(sol.t_events) if len(te)]
        if sol.status == 1 and hit:
            i = hit[0]
            t, x, end = float(sol.t_events[i][0]), sol.y_events[i][0], LABELS[1 + i]
        elif sol.status == 0:
            t, x, end = float(sol.t[-1]), sol.y[:, -1], "completed"
        else:
            t, x, end = float(sol.t[-1]), sol.y[:, -1], "scipy_failure"
    margins = _margins(x, P)
    out.update(
        end=end,
        t=t,
        state=[float(v) for v in x],
        half_minus_s=float(0.5 - x[0]),
        nearest=SHORT[LABELS[1 + int(np.argmin(margins))]],
        nearest_margin=float(min(margins)),
        message=message,
        wall_s=time.monotonic() - start,
    )
    return out


def _rel(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


def judge(status_a, t_a, status_b, t_b, ref, t_rel=T_REL):
    """Which file agrees with scipy: 'A', 'B', 'tie' or 'neither', with a reason."""
    end, t_ref = ref["end"], ref["t"]
    stroke = end == S_MAX or (end == "scipy_failure" and ref["half_minus_s"] < STROKE_END)

    def agrees(status, t_e):
        if not _rel(t_e, t_ref) <= t_rel:
            return False
        if status == end:
            return True
        if end == "scipy_failure" and status in (STALLED, "solver_failure"):
            return True  # both solvers could not go on at the same time
        return stroke and status in (STALLED, S_MAX)  # same physical end of the stroke

    ok_a, ok_b = agrees(status_a, t_a), agrees(status_b, t_b)
    if end == "timeout":
        return "neither", "scipy hit the time limit"
    if ok_a and ok_b:
        why = "same end of stroke" if stroke else "both match scipy"
        return "tie", why
    if ok_a or ok_b:
        return ("A" if ok_a else "B"), "only this file matches scipy's end"
    near = [f for f, st, te in (("A", status_a, t_a), ("B", status_b, t_b)) if st == end]
    if near:
        rel = {"A": _rel(t_a, t_ref), "B": _rel(t_b, t_ref)}
        return "neither", ", ".join(
            f"{f} has scipy's end but t_e off by {rel[f]:.1e}" for f in near
        )
    return "neither", "no file matches scipy's end"


def _load(path):
    with h5py.File(path, "r") as h5:
        models = [m.decode() if isinstance(m, bytes) else str(m) for m in h5["model"][:]]
        specs = [json.loads(s) for s in h5["input_spec"][:]]
        return dict(
            models=models,
            inputs=specs,
            T_u=h5["T_u"][:],
            D=h5["D"][:],
            A=h5["A"][:],
            P=h5["P"][:],
            status=h5["status"][:],
            t_e=h5["t_e"][:],
            config=yaml.safe_load(h5.attrs["config_yaml"]),
        )


def _initial(kind, A, P):
    if kind == "paper":
        return [0.0, 0.0, P / 2, A * P / 2]
    if kind == "balanced":
        return [0.0, 0.0, A * P / 2, P / 2]
    return [float(v) for v in kind]


def _check_same_job(a, b):
    for key in ("models", "inputs"):
        if a[key] != b[key]:
            raise SystemExit(f"the files differ in {key}: {a[key]} vs {b[key]}")
    for key in ("D", "A", "P", "T_u"):
        if a[key].shape != b[key].shape or not np.allclose(a[key], b[key], rtol=1e-12, atol=0):
            raise SystemExit(f"the files differ in the coordinate {key}")
    if a["config"].get("initial_state") != b["config"].get("initial_state"):
        raise SystemExit("the files differ in initial_state")
    for spec in a["inputs"]:
        if spec.get("kind") != "sine":
            raise SystemExit(f"only sine inputs are supported, got {spec}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", help="result file A (e.g. the old engine)")
    parser.add_argument("b", help="result file B (e.g. the new engine)")
    parser.add_argument("--json", help="write the disputes and the summary to this file")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--time-limit", type=float, default=300.0, help="seconds per scipy solve")
    parser.add_argument("--t-rel", type=float, default=T_REL, help="relative t_e tolerance")
    args = parser.parse_args(argv)

    a, b = _load(args.a), _load(args.b)
    _check_same_job(a, b)
    kind = a["config"].get("initial_state", "paper")
    tasks = []
    for idx in map(tuple, np.argwhere(a["status"] != b["status"])):
        m, k, i, j, p = (int(v) for v in idx)
        D, A, P = float(a["D"][i]), float(a["A"][j]), float(a["P"][p])
        spec = a["inputs"][k]
        tasks.append(
            dict(
                index=[m, k, i, j, p],
                model=a["models"][m],
                D=D,
                A=A,
                P=P,
                amplitude=float(spec["amplitude"]),
                frequency=float(spec["frequency"]),
                T_u=float(a["T_u"][k]),
                x0=_initial(kind, A, P),
                limit=args.time_limit,
                status_a=LABELS[a["status"][idx]],
                t_a=float(a["t_e"][idx]),
                status_b=LABELS[b["status"][idx]],
                t_b=float(b["t_e"][idx]),
            )
        )
    print(f"{len(tasks)} disputed points; solving with scipy DOP853 (rtol {RTOL:g}, atol {ATOL:g})")
    order = sorted(range(len(tasks)), key=lambda n: -max(tasks[n]["t_a"], tasks[n]["t_b"]))
    with Pool(max(1, min(args.jobs, len(tasks)))) as pool:
        refs = pool.map(reference_end, [tasks[n] for n in order], chunksize=1)
    for n, ref in zip(order, refs, strict=True):
        t = tasks[n]
        t["scipy"] = ref
        verdict = judge(t["status_a"], t["t_a"], t["status_b"], t["t_b"], ref, args.t_rel)
        t["winner"], t["reason"] = verdict
        t["rel_dt_a"], t["rel_dt_b"] = _rel(t["t_a"], ref["t"]), _rel(t["t_b"], ref["t"])

    head = (
        f"{'model':5} {'f*':>5} {'D*':>8} {'A*':>6} {'P*':>8} | {'A status':>12} {'B status':>12}"
        f" | {'scipy end':>13} {'t scipy':>11} {'1/2-s':>8} {'dt_A/t':>8} {'dt_B/t':>8} | win"
    )
    print(head)
    print("-" * len(head))
    for t in tasks:
        r = t["scipy"]
        end = SHORT.get(r["end"], r["end"])
        print(
            f"{t['model'][:5]:5} {t['frequency']:5g} {t['D']:8.2e} {t['A']:6.3f} {t['P']:8.2e} |"
            f" {SHORT[t['status_a']]:>12} {SHORT[t['status_b']]:>12} | {end:>13} {r['t']:11.5f}"
            f" {r['half_minus_s']:8.1e} {t['rel_dt_a']:8.1e} {t['rel_dt_b']:8.1e} | {t['winner']}"
        )

    wins = Counter(t["winner"] for t in tasks)
    kinds = Counter(
        (
            SHORT[t["status_a"]],
            SHORT[t["status_b"]],
            SHORT.get(t["scipy"]["end"], t["scipy"]["end"]),
            t["winner"],
        )
        for t in tasks
    )
    print(
        f"\nsummary: {len(tasks)} disputes; A ({args.a}) wins {wins['A']}, B ({args.b}) wins"
        f" {wins['B']}, ties {wins['tie']}, neither/ambiguous {wins['neither']}"
    )
    print("by kind (A status -> B status, scipy end: winner): count")
    for (sa, sb, end, win), count in sorted(kinds.items(), key=lambda kv: -kv[1]):
        print(f"  {sa} -> {sb}, scipy {end}: {win}: {count}")
    for t in tasks:
        if t["winner"] != "tie" or t["status_a"] not in (STALLED, S_MAX):
            r = t["scipy"]
            print(
                f"  note {t['model']} f*={t['frequency']:g} D*={t['D']:.3g} A*={t['A']:.3g}"
                f" P*={t['P']:.3g}: scipy {r['end']} at t={r['t']:.10g} ({r['message']});"
                f" state {np.array2string(np.asarray(r['state']), precision=6)}, nearest boundary"
                f" {r['nearest']} at {r['nearest_margin']:.2e}; A t_e {t['t_a']:.10g},"
                f" B t_e {t['t_b']:.10g}; {t['winner']}: {t['reason']}"
            )

    if args.json:
        summary = dict(
            disputes=len(tasks),
            A=args.a,
            B=args.b,
            wins_A=wins["A"],
            wins_B=wins["B"],
            ties=wins["tie"],
            neither=wins["neither"],
            rtol=RTOL,
            atol=ATOL,
            t_rel=args.t_rel,
        )
        clean = [{k: v for k, v in t.items() if k != "limit"} for t in tasks]
        text = json.dumps(dict(summary=summary, disputes=clean), indent=1, default=float)
        Path(args.json).write_text(text)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
