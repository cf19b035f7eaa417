"""Pools of chunked solves: the host side of lane refill, for the pair solves and the pilot.

Under `vmap` a batch steps until its slowest lane is done (lockstep), so one long solve makes
every lane of its batch pay for it. The pool therefore runs each segment of the pair
(`cylsweep.solve.pair`) in *chunks* of at most `chunk_steps` steps. After each *round* of chunk
calls the lanes that finished leave the pool, and the unfinished ones are ranked again by their
expected remaining cost and batched anew (`run_rounds`). A batch then holds lanes of similar
remaining cost, and after its first rounds a long solve shares its batches with other long
solves only.

A chunk that stops at its step limit, or at the end of a survivor's probe (below), is continued
from its time and state, with its last accepted step as the first (the controller keeps no
other history), so the results depend on `chunk_steps` and `survivor_probe` at the level of
the tolerances, which is why they are part of the job's hash. The FIT integrals of a segment
are sums over its chunks, each chunk's samples are those of its time interval, and the step
budget of a segment counts the steps of all its chunks.

Each round's calls go whole to whichever device is free (`tile.DeviceQueue`), so a call is
padded only to its own size, and the results do not depend on the number of devices.

`PairPool` holds the pair solves of a sweep. When the first segment ends by an event or a
stall, the model that did not end continues alone as a second segment, in the same pool and
the same rounds. Most such survivors end within a few steps (the other model crossed its
boundary just before), but some run for the rest of the duration, and nothing known before
tells which; so a survivor's first chunk is a short *probe* whose lanes share their calls, and
what is left after it is ranked by the step rate the probe measured.

`PilotPool` holds the pilot's single-model solves, to a total step cap.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from cylsweep.engine.batching import cost_batches
from cylsweep.engine.kernels import PairLanes, PilotLanes
from cylsweep.model.equations import N_CHANNELS
from cylsweep.solve.status import Ending, Status, status_of

#: What a chunk returns per lane and how a segment's record combines its chunks.
_LAST = ("t_end", "ending", "margin", "boundary", "final")
_SUMMED = ("num_steps", "s1", "s2", "err")


def first_to_end(seg: dict[str, np.ndarray]) -> np.ndarray:
    """(B,) index of the model that ended the first segment (after an event or a stall).

    After an event it is the model that crossed its boundary; after a stall, the one nearer to
    its boundary, which is where the step size collapses (physics.md §7).
    """
    return np.argmin(seg["margin"], axis=1)


def survivors(seg: dict[str, np.ndarray]) -> np.ndarray:
    """(B, 2) bool: models to continue alone after the first segment."""
    ends_one = np.isin(seg["ending"], (Ending.EVENT, Ending.STALLED))
    out = np.zeros(seg["margin"].shape, dtype=bool)
    rows = np.flatnonzero(ends_one)
    out[rows, 1 - first_to_end(seg)[rows]] = True
    return out


def _record(n: int) -> dict[str, np.ndarray]:
    return {
        "t_end": np.full(n, np.nan),
        "ending": np.full(n, Ending.FAILURE, dtype=np.int64),
        "margin": np.full((n, 2), np.nan),
        "boundary": np.zeros((n, 2), dtype=np.int64),
        "final": np.full((n, 2, 4), np.nan),
        "num_steps": np.zeros(n, dtype=np.int64),
        "s1": np.zeros((n, N_CHANNELS)),
        "s2": np.zeros((n, N_CHANNELS)),
        "err": np.zeros((n, N_CHANNELS)),
    }


def _idle(t1: np.ndarray, t0: np.ndarray, idle: np.ndarray | None) -> np.ndarray:
    """`t1` with the `idle` lanes' end moved to their start: a padding lane of a call whose
    lanes are solved one after another (`batching` map) then takes no step; its results are
    discarded."""
    return t1 if idle is None else np.where(idle, t0, t1)


class _Pool:
    """What every pool has: where each point's task continues from (`t0`), with which first
    step (`dt0`), its steps so far, and where every task ends (`t1`)."""

    t1: float
    t0: np.ndarray
    dt0: np.ndarray
    steps: np.ndarray  # all chunks of the point, for its step rate

    def _next_step(self, rows: np.ndarray, chunk: dict[str, np.ndarray]) -> None:
        """The last accepted step of a chunk is the next chunk's first (kept if it has none)."""
        dt = chunk["last_dt"]
        ok = np.isfinite(dt) & (dt > 0)
        self.dt0[rows] = np.where(ok, dt, self.dt0[rows])

    def remaining(self, rows: np.ndarray, guess: np.ndarray) -> np.ndarray:
        """Expected steps left for `rows`: `guess` before a point's first chunk, then its step
        rate so far times the time it has left."""
        t1, t = self.t1, self.t0[rows]
        started = (self.steps[rows] > 0) & (t > 0)
        rate = np.divide(self.steps[rows], t, out=np.full(len(rows), np.inf), where=started)
        later = np.where(np.isfinite(rate), rate * (t1 - t), np.inf)
        return np.where(self.steps[rows] > 0, later, np.asarray(guess, dtype=float)[rows])


class PilotPool(_Pool):
    """Single-model solves of `m` points from t = 0, chunk by chunk, up to `cap` steps in all.

    `steps` and `status` hold each point's total steps and how its solve ended
    (`Status.MAX_STEPS` where it reached the cap).
    """

    def __init__(self, x0: np.ndarray, t1: float, cap: int, dt0: float):
        m = len(x0)
        self.t1 = float(t1)
        self.cap = int(cap)
        self.t0 = np.zeros(m)
        self.dt0 = np.full(m, float(dt0))
        self.x = np.array(x0, dtype=float)
        self.steps = np.zeros(m, dtype=np.int64)
        self.status = np.zeros(m, dtype=np.uint8)
        self.running = np.ones(m, dtype=bool)

    def pending(self) -> np.ndarray:
        return np.flatnonzero(self.running)

    def is_pending(self, rows: np.ndarray) -> np.ndarray:
        return self.running[rows]

    def lanes(self, rows: np.ndarray, idle: np.ndarray | None = None) -> PilotLanes:
        """The chunks that continue `rows`; lanes where `idle` is True end where they start
        (`_idle`)."""
        t0 = self.t0[rows]
        t1 = _idle(np.full(len(rows), self.t1), t0, idle)
        return PilotLanes(x0=self.x[rows], t0=t0, dt0=self.dt0[rows], t1=t1)

    def absorb(self, rows: np.ndarray, chunk: dict[str, np.ndarray]) -> None:
        self._next_step(rows, chunk)
        self.steps[rows] += chunk["num_steps"]
        self.status[rows] = chunk["status"]
        self.t0[rows] = chunk["t_e"]
        self.x[rows] = chunk["final"]
        self.running[rows] = (chunk["status"] == int(Status.MAX_STEPS)) & (
            self.steps[rows] < self.cap
        )


class PairPool(_Pool):
    """The pair solves of `m` points, each a task that runs chunk by chunk.

    A point's task is its current segment (1, then 2 for a survivor; 0 once done), with the
    time and pressure states it continues from. `lanes` gives a kernel's batched arguments for
    some points, `absorb` takes the chunk they returned, `result` assembles the per-model
    results once `pending` is empty.
    """

    def __init__(
        self,
        x0: np.ndarray,
        shift: np.ndarray,
        ts: np.ndarray,
        t1: float,
        budget: int,
        dt0: float,
        survivor_probe: int = 0,
    ):
        """`x0` (m, 2, 4) pressure states at t = 0, `shift` (m, 5) the reference's outputs
        there, `ts` the sample times, `t1` the end of every solve, `budget` the most steps of
        one segment, `dt0` the first step of every solve, `survivor_probe` the span of a
        survivor's first chunk in steps (`stops`; 0: none)."""
        m = len(x0)
        self.survivor_probe = int(survivor_probe)
        self.ts = np.asarray(ts)
        self.t1 = float(t1)
        self.budget = int(budget)
        self.shift = np.asarray(shift, dtype=float)
        self.segment = np.ones(m, dtype=np.int8)
        self.t0 = np.zeros(m)
        self.dt0 = np.full(m, float(dt0))
        self.x = np.array(x0, dtype=float)
        self.alive = np.ones((m, 2))
        self.segment_steps = np.zeros(m, dtype=np.int64)
        self.segment_t0 = np.zeros(m)  # where the current segment started
        self.steps = np.zeros(m, dtype=np.int64)  # all chunks of the point, for its step rate
        self.first = _record(m)
        self.second = _record(m)
        self.go_on = np.zeros((m, 2), dtype=bool)
        self.samples = np.full((m, 2, len(self.ts), N_CHANNELS), np.nan)

    def pending(self) -> np.ndarray:
        return np.flatnonzero(self.segment > 0)

    def is_pending(self, rows: np.ndarray) -> np.ndarray:
        return self.segment[rows] > 0

    def _starting_survivors(self, rows: np.ndarray) -> np.ndarray:
        """Mask of the `rows` whose second segment has not run a chunk yet."""
        return (self.segment[rows] == 2) & (self.segment_steps[rows] == 0)

    def remaining(self, rows: np.ndarray, guess: np.ndarray) -> np.ndarray:
        """As `_Pool.remaining`, with a survivor's step rate that of its own segment, and a
        survivor about to start expected to cost what its probe allows (`stops`), so that
        such lanes share their batches."""
        out = super().remaining(rows, guess)
        steps, t = self.segment_steps[rows], self.t0[rows]
        span = t - self.segment_t0[rows]
        going = (self.segment[rows] == 2) & (steps > 0) & (span > 0)
        rate = np.divide(steps, span, out=np.zeros(len(rows)), where=going)
        out = np.where(going, rate * np.maximum(self.t1 - t, 0.0), out)
        if self.survivor_probe > 0:
            out = np.where(self._starting_survivors(rows), float(self.survivor_probe), out)
        return out

    def stops(self, rows: np.ndarray) -> np.ndarray:
        """Where the next chunks of `rows` end at the latest: t1, except for a survivor's first,
        which spans `survivor_probe` times the last accepted step of the segment before. The
        last step, not the point's mean step rate, sets its scale: many first segments end
        within the initial transient, where the steps are short."""
        out = np.full(len(rows), self.t1)
        if self.survivor_probe > 0:
            fresh = self._starting_survivors(rows)
            ahead = self.t0[rows] + self.survivor_probe * self.dt0[rows]
            out[fresh] = np.minimum(ahead, self.t1)[fresh]
        return out

    def lanes(self, rows: np.ndarray, idle: np.ndarray | None = None) -> PairLanes:
        """The chunks that continue `rows`; lanes where `idle` is True end where they start
        (`_idle`)."""
        t0 = self.t0[rows]
        return PairLanes(
            x0=self.x[rows],
            alive=self.alive[rows],
            fit_weight=(self.segment[rows] == 1).astype(float),
            shift=self.shift[rows],
            t0=t0,
            dt0=self.dt0[rows],
            t1=_idle(self.stops(rows), t0, idle),
        )

    def absorb(self, rows: np.ndarray, chunk: dict[str, np.ndarray]) -> None:
        """Take the chunk (per-lane arrays, aligned with `rows`) and set up each row's next task."""
        # A chunk that ends without a finite time and state has failed, whatever diffrax
        # reported (an event's root find can return NaN): nothing can continue from it.
        broken = ~(np.isfinite(chunk["t_end"]) & np.isfinite(chunk["final"]).all(axis=(1, 2)))
        if broken.any():
            chunk = {**chunk, "ending": np.where(broken, Ending.FAILURE, chunk["ending"])}
        self._next_step(rows, chunk)
        segment = self.segment[rows]
        for number, record in ((1, self.first), (2, self.second)):
            mine = segment == number
            r = rows[mine]
            for key in _LAST:
                record[key][r] = chunk[key][mine]
            for key in _SUMMED if number == 1 else ("num_steps",):
                record[key][r] += chunk[key][mine]
            new = chunk["samples"][mine]
            take = np.isfinite(new)
            if number == 2:  # the frozen model keeps what it had
                take &= self.alive[r][:, :, None, None] > 0
            self.samples[r] = np.where(take, new, self.samples[r])
        self.segment_steps[rows] += chunk["num_steps"]
        self.steps[rows] += chunk["num_steps"]

        ending = chunk["ending"]
        stopped = (ending == Ending.MAX_STEPS) & (self.segment_steps[rows] < self.budget)
        stopped |= (ending == Ending.COMPLETED) & (chunk["t_end"] < self.t1)  # the probe's end
        self.t0[rows] = chunk["t_end"]
        self.x[rows] = chunk["final"]
        ended = rows[~stopped]
        self.segment[ended] = 0
        ended_first = ended[segment[~stopped] == 1]
        go_on = survivors({key: self.first[key][ended_first] for key in ("ending", "margin")})
        again = ended_first[go_on.any(axis=1)]
        self.go_on[ended_first] = go_on
        self.segment[again] = 2
        self.alive[again] = self.go_on[again]
        self.segment_steps[again] = 0
        self.segment_t0[again] = self.t0[again]

    def result(self) -> dict[str, np.ndarray]:
        """Per-model status, t_e, steps and samples (models in (reference, candidate) order),
        T_e of the FIT, and the first segment's integrals. Call it once, when no task is
        pending: the samples are blanked past t_e in place, not copied."""
        first, second, go_on = self.first, self.second, self.go_on
        ending = np.repeat(first["ending"][:, None], 2, axis=1)
        boundary = first["boundary"].copy()
        t_e = np.repeat(first["t_end"][:, None], 2, axis=1)
        steps = np.repeat(first["num_steps"][:, None], 2, axis=1)
        # The model that ended the first segment keeps that ending; a survivor takes the second's.
        for m in range(2):
            rows = go_on[:, m]
            ending[rows, m] = second["ending"][rows]
            boundary[rows, m] = second["boundary"][rows, m]
            t_e[rows, m] = second["t_end"][rows]
            steps[rows, m] += second["num_steps"][rows]
        samples = self.samples
        samples[self.ts[None, None, :] > t_e[:, :, None]] = np.nan
        return {
            "status": status_of(ending, boundary),
            "t_e": t_e,
            "num_steps": steps,
            "samples": samples,
            "t_fit": first["t_end"].copy(),
            "s1": first["s1"],
            "s2": first["s2"],
            "err": first["err"],
        }


def run_rounds(
    pool: PilotPool | PairPool,
    advance: Callable[[list[np.ndarray]], Iterable[dict[str, np.ndarray]]],
    size: int,
    guess: np.ndarray,
    finished: Callable[[int], None] | None = None,
) -> int:
    """Advance every task of `pool` to its end; returns the number of rounds.

    Each round ranks the pending points by their `remaining` cost and cuts them with
    `grid.cost_batches` into groups of `size` lanes; `advance(groups)` runs one chunk for the
    points of each group (one call per group, padded to `size`; the pool's `lanes` say where
    each chunk may stop at the latest) and returns per-lane arrays for each, in order (it may
    yield them as they come: each group is absorbed as soon as its chunk is back).
    `finished(n)`, if given, is told how many tasks each absorbed chunk ended.
    """
    rounds = 0
    while len(pending := pool.pending()):
        order = pending[np.argsort(pool.remaining(pending, guess), kind="stable")]
        groups = list(cost_batches(order, size))
        for group, chunk in zip(groups, advance(groups), strict=True):
            pool.absorb(group, chunk)
            if finished is not None:
                finished(int(np.count_nonzero(~pool.is_pending(group))))
        rounds += 1
    return rounds


def lane_arrays(chunk: Any) -> dict[str, np.ndarray]:
    """A kernel's output (an equinox module of arrays) as a dict of host arrays, one row per
    lane; a field that is a tuple of arrays (a `State`) is stacked along a last axis."""

    def host(value: Any) -> np.ndarray:
        if isinstance(value, tuple):
            return np.stack([np.asarray(c) for c in value], axis=-1)
        return np.asarray(value)

    return {k: host(v) for k, v in vars(chunk).items()}
