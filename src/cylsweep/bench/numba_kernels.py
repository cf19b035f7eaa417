"""The compiled part of the numba baseline: a scalar Dormand–Prince 5(4) solver, in numba.

Importing this module imports numba; `cylsweep.bench.numba_baseline` imports it only when it
is called, so that cylsweep works without numba. Everything here works on float64 scalars and
4-tuples: one trajectory is one iteration of a `prange` loop, so each thread steps its own
trajectory with its own step size, and nothing waits for the slowest lane of a batch.

The right-hand side is physics.md §2 in pressure coordinates (M = L = A_cap = b = C = 1),
written from that page with the continuous extension max(argument, 0) of the valve's square
roots that cylsweep and the other baselines use, so that trial stages just outside the domain
stay finite and the domain event can be located.

The solver, per trajectory:

- the DP5 tableau with FSAL (six new evaluations per step, the seventh stage is the next
  step's first), 5th-order propagation, the embedded 4th-order error estimate;
- the error norm of diffrax's `PIDController`: the RMS over the four states of
  err / (atol + rtol max(|y0|, |y1|)); a step is kept if the norm is below 1. The next step is
  h * clip(0.9 norm^(-1/5), 1, 10) after a kept step and h * clip(0.9 norm^(-1/5), 0.2, 0.9)
  after a rejected one (diffrax's factor limits; its PI terms are off by default too). A
  non-finite norm rejects with the factor 0.2;
- the first step from diffrax's heuristic (Hairer's, with error order 5);
- the last step clipped to end exactly at T_u;
- samples at the given times from the DP5 4th-order continuous extension of each step;
- the domain event (optional): after each kept step, the smallest of the six margins of
  `cylsweep.model.domain.domain_margins` (s + 1/2, 1/2 - s, p/P*, (P* - p)/P* for both pressures) is
  checked; where it is no longer positive, the crossing is located by bisection on the
  continuous extension (to 1e-12 in t, relative, like cylsweep's root finder), t_e is the
  crossing and the status is 1 + the index of the smallest margin there;
- the stall rule: a proposed step below `stall_step * T_u` ends the solve as stalled at the
  last kept step (diffrax's `dtmin` with `force_dtmin=False`);
- a step budget: `max_steps` steps, kept and rejected, then status max_steps.

Status codes are those of `cylsweep.solve.status.Status` (0 completed, 1-6 left_domain, 7 stalled,
8 max_steps), repeated here as integers because numba compiles no IntEnum lookups.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from cylsweep.solve.status import FIRST_LEFT_DOMAIN, Status

# Plain ints: numba reads module globals as compile-time constants.
COMPLETED = int(Status.COMPLETED)
STALLED = int(Status.STALLED)
MAX_STEPS = int(Status.MAX_STEPS)

# Dormand–Prince 5(4): nodes, stage weights, the 5th-order weights (= the last stage row, FSAL),
# and the error weights (5th minus embedded 4th order).
C2, C3, C4, C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
A21 = 1.0 / 5.0
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0
A64, A65 = 49.0 / 176.0, -5103.0 / 18656.0
B1, B3, B4, B5, B6 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
E1, E3, E4 = 71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0
E5, E6, E7 = -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0
# Continuous extension (Hairer, Nørsett & Wanner, the dense output of DOPRI5).
D1, D3 = -12715105075.0 / 11282082432.0, 87487479700.0 / 32700410799.0
D4, D5 = -10690763975.0 / 1880347072.0, 701980252875.0 / 199316789632.0
D6, D7 = -1453857185.0 / 822651844.0, 69997945.0 / 29380423.0

SAFETY, FACTOR_MIN, FACTOR_MAX, EXPONENT = 0.9, 0.2, 10.0, 1.0 / 5.0
EVENT_RTOL = EVENT_ATOL = 1e-12


@njit(cache=True, error_model="numpy", inline="always")
def _root(x: float) -> float:
    return math.sqrt(x) if x > 0.0 else 0.0


@njit(cache=True, error_model="numpy", inline="always")
def rhs(t, y, proposed, prm):
    """dx*/dt* of physics.md §2 at (t, y): conventional (proposed = False) or proposed.

    `prm` is (D*, A*, P*, sine amplitude, 2π f*).
    """
    D, A, P, amplitude, omega = prm
    s, v, pc, pr = y
    u = amplitude * math.sin(omega * t)
    if u > 0.0:
        qc = _root(P - pc) * u
        qr = _root(pr) * u
    elif u < 0.0:
        qc = _root(pc) * u
        qr = _root(P - pr) * u
    else:
        qc = 0.0
        qr = 0.0
    vc = 0.5 + s
    vr = A * (0.5 - s)
    if proposed:
        bc = math.sqrt(1.0 + 2.0 * pc)
        br = math.sqrt(1.0 + 2.0 * pr)
        dpc = bc * (-bc * v + qc) / vc
        dpr = br * (A * br * v - qr) / vr
    else:
        dpc = (-v + qc) / vc
        dpr = (A * v - qr) / vr
    return (v, -D * v + pc - A * pr, dpc, dpr)


@njit(cache=True, error_model="numpy", inline="always")
def _comb(y, h, k1, a1, k2, a2, k3, a3, k4, a4, k5, a5, k6, a6):
    """y + h (a1 k1 + ... + a6 k6), on 4-tuples."""
    return (
        y[0] + h * (a1 * k1[0] + a2 * k2[0] + a3 * k3[0] + a4 * k4[0] + a5 * k5[0] + a6 * k6[0]),
        y[1] + h * (a1 * k1[1] + a2 * k2[1] + a3 * k3[1] + a4 * k4[1] + a5 * k5[1] + a6 * k6[1]),
        y[2] + h * (a1 * k1[2] + a2 * k2[2] + a3 * k3[2] + a4 * k4[2] + a5 * k5[2] + a6 * k6[2]),
        y[3] + h * (a1 * k1[3] + a2 * k2[3] + a3 * k3[3] + a4 * k4[3] + a5 * k5[3] + a6 * k6[3]),
    )


@njit(cache=True, error_model="numpy", inline="always")
def _rms(a, b, c, d):
    return math.sqrt(0.25 * (a * a + b * b + c * c + d * d))


@njit(cache=True, error_model="numpy", inline="always")
def _dense_1(theta, y0, y1, h, k1, k3, k4, k5, k6, k7):
    """One component of the DP5 continuous extension (Hairer's `contd5`)."""
    diff = y1 - y0
    bspl = h * k1 - diff
    r4 = diff - h * k7 - bspl
    r5 = h * (D1 * k1 + D3 * k3 + D4 * k4 + D5 * k5 + D6 * k6 + D7 * k7)
    return y0 + theta * (diff + (1.0 - theta) * (bspl + theta * (r4 + (1.0 - theta) * r5)))


@njit(cache=True, error_model="numpy", inline="always")
def _dense(theta, y0, y1, h, k1, k3, k4, k5, k6, k7):
    """The DP5 continuous extension at t0 + theta h, 0 <= theta <= 1, as a 4-tuple."""
    return (
        _dense_1(theta, y0[0], y1[0], h, k1[0], k3[0], k4[0], k5[0], k6[0], k7[0]),
        _dense_1(theta, y0[1], y1[1], h, k1[1], k3[1], k4[1], k5[1], k6[1], k7[1]),
        _dense_1(theta, y0[2], y1[2], h, k1[2], k3[2], k4[2], k5[2], k6[2], k7[2]),
        _dense_1(theta, y0[3], y1[3], h, k1[3], k3[3], k4[3], k5[3], k6[3], k7[3]),
    )


@njit(cache=True, error_model="numpy", inline="always")
def _margins_min(y, P):
    """(smallest margin, its index) over the six margins of `model.domain.domain_margins`."""
    m = (y[0] + 0.5, 0.5 - y[0], y[2] / P, (P - y[2]) / P, y[3] / P, (P - y[3]) / P)
    best, where = m[0], 0
    for i in range(1, 6):
        if m[i] < best:
            best, where = m[i], i
    return best, where


@njit(cache=True, error_model="numpy")
def solve_one(
    proposed, D, A, P, amplitude, omega, x0, ts, rtol, atol, dtmin, max_steps, events, out
):
    """One trajectory from x0 at t = 0 to ts[-1]; samples into out (len(ts), 4), NaN after t_e.

    Returns (status, t_e, kept steps, rejected steps, last kept step size).
    """
    prm = (D, A, P, amplitude, omega)
    t1 = ts[-1]
    n_ts = ts.shape[0]
    for j in range(n_ts):
        for i in range(4):
            out[j, i] = np.nan
    y = (x0[0], x0[1], x0[2], x0[3])
    t = 0.0
    j = 0
    while j < n_ts and ts[j] <= t:
        for i in range(4):
            out[j, i] = y[i]
        j += 1
    k1 = rhs(t, y, proposed, prm)

    # First step: diffrax's `_select_initial_step`, error order 5.
    sc = (atol + abs(y[0]) * rtol, atol + abs(y[1]) * rtol)
    sc = (*sc, atol + abs(y[2]) * rtol, atol + abs(y[3]) * rtol)
    d0 = _rms(y[0] / sc[0], y[1] / sc[1], y[2] / sc[2], y[3] / sc[3])
    d1 = _rms(k1[0] / sc[0], k1[1] / sc[1], k1[2] / sc[2], k1[3] / sc[3])
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    yy = (y[0] + h0 * k1[0], y[1] + h0 * k1[1], y[2] + h0 * k1[2], y[3] + h0 * k1[3])
    f1 = rhs(t + h0, yy, proposed, prm)
    d2 = (
        _rms(
            (f1[0] - k1[0]) / sc[0],
            (f1[1] - k1[1]) / sc[1],
            (f1[2] - k1[2]) / sc[2],
            (f1[3] - k1[3]) / sc[3],
        )
        / h0
    )
    dmax = max(d1, d2)
    h1 = max(1e-6, h0 * 1e-3) if dmax <= 1e-15 else (0.01 / dmax) ** (1.0 / 5.0)
    h = min(100.0 * h0, h1)
    if h < dtmin:
        h = dtmin

    kept = 0
    rejected = 0
    last_h = np.nan
    status = COMPLETED
    t_e = t1
    while t < t1:
        if kept + rejected >= max_steps:
            status = MAX_STEPS
            t_e = t
            break
        step = h
        if t + step >= t1:
            step = t1 - t
        z = _comb(y, step, k1, A21, k1, 0.0, k1, 0.0, k1, 0.0, k1, 0.0, k1, 0.0)
        k2 = rhs(t + C2 * step, z, proposed, prm)
        z = _comb(y, step, k1, A31, k2, A32, k1, 0.0, k1, 0.0, k1, 0.0, k1, 0.0)
        k3 = rhs(t + C3 * step, z, proposed, prm)
        z = _comb(y, step, k1, A41, k2, A42, k3, A43, k1, 0.0, k1, 0.0, k1, 0.0)
        k4 = rhs(t + C4 * step, z, proposed, prm)
        z = _comb(y, step, k1, A51, k2, A52, k3, A53, k4, A54, k1, 0.0, k1, 0.0)
        k5 = rhs(t + C5 * step, z, proposed, prm)
        z = _comb(y, step, k1, A61, k2, A62, k3, A63, k4, A64, k5, A65, k1, 0.0)
        k6 = rhs(t + step, z, proposed, prm)
        y1 = _comb(y, step, k1, B1, k3, B3, k4, B4, k5, B5, k6, B6, k1, 0.0)
        t_new = t1 if step == t1 - t else t + step
        k7 = rhs(t_new, y1, proposed, prm)
        acc = 0.0
        for i in range(4):
            err = step * (
                E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]
            )
            scale = atol + rtol * max(abs(y[i]), abs(y1[i]))
            acc += (err / scale) ** 2
        norm = math.sqrt(0.25 * acc)
        if norm < 1.0:
            factor = FACTOR_MAX if norm == 0.0 else SAFETY * norm ** (-EXPONENT)
            factor = min(max(factor, 1.0), FACTOR_MAX)
            kept += 1
            last_h = step
            crossed = False
            if events:
                m1, _ = _margins_min(y1, P)
                crossed = not (m1 > 0.0)
            if crossed:
                # Bisect the smallest margin on the continuous extension of this step.
                lo, hi = 0.0, 1.0
                for _ in range(200):
                    if (hi - lo) * step <= EVENT_ATOL + EVENT_RTOL * abs(t + hi * step):
                        break
                    mid = 0.5 * (lo + hi)
                    ym = _dense(mid, y, y1, step, k1, k3, k4, k5, k6, k7)
                    mm, _ = _margins_min(ym, P)
                    if mm > 0.0:
                        lo = mid
                    else:
                        hi = mid
                theta_e = 0.5 * (lo + hi)
                t_e = t + theta_e * step
                ye = _dense(theta_e, y, y1, step, k1, k3, k4, k5, k6, k7)
                _, where = _margins_min(ye, P)
                status = FIRST_LEFT_DOMAIN + where
                while j < n_ts and ts[j] <= t_e:
                    yj = _dense((ts[j] - t) / step, y, y1, step, k1, k3, k4, k5, k6, k7)
                    for i in range(4):
                        out[j, i] = yj[i]
                    j += 1
                break
            while j < n_ts and ts[j] <= t_new:
                if ts[j] == t_new:
                    yj = y1
                else:
                    yj = _dense((ts[j] - t) / step, y, y1, step, k1, k3, k4, k5, k6, k7)
                for i in range(4):
                    out[j, i] = yj[i]
                j += 1
            t = t_new
            y = y1
            k1 = k7
        else:
            rejected += 1
            if math.isfinite(norm):
                factor = min(max(SAFETY * norm ** (-EXPONENT), FACTOR_MIN), SAFETY)
            else:
                factor = FACTOR_MIN
        h = step * factor
        if t < t1 and h < dtmin:
            status = STALLED
            t_e = t
            break
    return status, t_e, kept, rejected, last_h


@njit(cache=True, error_model="numpy", parallel=True)
def solve_batch(
    proposed,
    D,
    A,
    P,
    amplitude,
    omega,
    x0,
    ts_table,
    ts_index,
    rtol,
    atol,
    stall_step,
    max_steps,
    events,
    samples,
    status,
    t_e,
    kept,
    rejected,
    last_h,
):
    """Every trajectory k of the batch, in parallel: `solve_one` with its own row of inputs.

    Trajectory k uses model `proposed[k]`, point (D[k], A[k], P[k]), the sine
    amplitude[k] sin(omega[k] t), initial state x0[k], sample times ts_table[ts_index[k]] (the
    last of which is its T_u) and the floor stall_step * T_u. Results go into the row k of the
    output arrays.
    """
    n = D.shape[0]
    for k in prange(n):
        ts = ts_table[ts_index[k]]
        st, te, nk, nr, lh = solve_one(
            proposed[k],
            D[k],
            A[k],
            P[k],
            amplitude[k],
            omega[k],
            x0[k],
            ts,
            rtol,
            atol,
            stall_step * ts[-1],
            max_steps,
            events,
            samples[k],
        )
        status[k] = st
        t_e[k] = te
        kept[k] = nk
        rejected[k] = nr
        last_h[k] = lh
