"""An independent reference: the non-dimensional models of physics.md §2, in numpy, solved by
scipy's DOP853 at tight tolerance with terminal domain events.

Written from physics.md, not from cylsweep's code, so that the two implementations check each
other.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def _orifice(head):
    # Same continuous extension outside the domain as cylsweep, so that the events can be located.
    return np.sqrt(max(head, 0.0))


def rhs(model, D, A, P, amplitude, frequency):
    def f(t, x):
        s, v, pc, pr = x
        u = amplitude * np.sin(2 * np.pi * frequency * t)
        if u > 0:
            qc, qr = _orifice(P - pc) * u, _orifice(pr) * u
        elif u < 0:
            qc, qr = _orifice(pc) * u, _orifice(P - pr) * u
        else:
            qc = qr = 0.0
        vc, vr = 0.5 + s, A * (0.5 - s)
        dv = -D * v + pc - A * pr
        if model == "conventional":
            dpc = (-v + qc) / vc
            dpr = (A * v - qr) / vr
        else:
            bc, br = np.sqrt(1 + 2 * pc), np.sqrt(1 + 2 * pr)
            dpc = bc * (-bc * v + qc) / vc
            dpr = br * (A * br * v - qr) / vr
        return [v, dv, dpc, dpr]

    return f


def _events(P):
    def make(fn):
        def ev(t, x):
            return fn(x)

        ev.terminal = True
        ev.direction = -1
        return ev

    return [
        make(lambda x: x[0] + 0.5),
        make(lambda x: 0.5 - x[0]),
        make(lambda x: x[2]),
        make(lambda x: P - x[2]),
        make(lambda x: x[3]),
        make(lambda x: P - x[3]),
    ]


def _dop853(model, D, A, P, x0, amplitude, frequency, t_end, rtol, atol, max_step=np.inf):
    """One model from x0 to its terminal domain event or t_end, with dense output."""
    return solve_ivp(
        rhs(model, D, A, P, amplitude, frequency),
        (0.0, t_end),
        np.asarray(x0, dtype=float),
        method="DOP853",
        rtol=rtol,
        atol=atol,
        dense_output=True,
        events=_events(P),
        max_step=max_step,
    )


def reference_solve(
    model, D, A, P, x0, amplitude, frequency, t_end, ts, rtol=1e-12, atol=1e-14, max_step=np.inf
):
    """Returns (t_e, outputs over ts[ts <= t_e] as (n, 5), outputs at t_e as (5,), message).

    scipy looks for an event's sign change only at the ends of its steps: a `max_step` short
    enough finds a dip through a boundary that one long step would step over."""
    sol = _dop853(model, D, A, P, x0, amplitude, frequency, t_end, rtol, atol, max_step)
    t_e = float(sol.t[-1])
    inside = ts[ts <= t_e]
    states = sol.sol(inside).T
    force = states[:, 2] - A * states[:, 3]
    s, v, pc, pr = sol.y[:, -1]
    final = np.array([s, v, pc, pr, pc - A * pr])
    return t_e, np.column_stack([states, force]), final, sol.message


def reference_fit(D, A, P, x0, amplitude, frequency, t_end, nodes=20001, rtol=1e-11, atol=1e-13):
    """FIT (%) of the proposed model against the conventional one per channel, in continuous
    time over [0, T_e] (T_e the earlier t_e), by Simpson's rule on the dense outputs: the
    definition of physics.md §4, FIT = 100 (1 - ||ŷ - y|| / ||y - mean(y)||), with 2-norms
    as time integrals. Returns (fit (5,), T_e)."""
    from scipy.integrate import simpson

    ends, sols = [], []
    for model in ("conventional", "proposed"):
        sol = _dop853(model, D, A, P, x0, amplitude, frequency, t_end, rtol, atol)
        ends.append(float(sol.t[-1]))
        sols.append(sol.sol)
    t_e = min(ends)
    t = np.linspace(0.0, t_e, nodes)
    y, y_hat = (np.column_stack([x := s(t).T, x[:, 2] - A * x[:, 3]]) for s in sols)
    mean = simpson(y, x=t, axis=0) / t_e
    spread = simpson((y - mean) ** 2, x=t, axis=0)
    error = simpson((y_hat - y) ** 2, x=t, axis=0)
    return 100.0 * (1.0 - np.sqrt(error / spread)), t_e
