"""The host side of the grouped pair solve: which points share a group, chunk by chunk.

A group of G points shares one step (`cylsweep.solve.group`), so it costs what its hardest
point costs while that point lives: a group should gather points of similar cost. Nothing
cheap predicts a point's cost before it is solved (neither grid neighbours nor the
linearised stiffness at t = 0 do, docs/performance.md), but its cost so far does. So the
test period is cut into chunks at the fractions `CHUNK_ENDS`, and at every chunk boundary,
where all points of a group stand at the same time, the live points are ranked by the effort
rate of their last chunk and grouped anew (`batching.cost_batches`: consecutive groups of
rising cost, the partial group first).

A point's result depends on its group-mates within the tolerances. So that a result belongs
to the job, not to the execution, groups are formed within a *unit* that the job fixes (a
tile of the grid, or the whole set of points of `Engine.solve_points`), from the unit's own
points only, never from the batch size, the window, the device count or the executor.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from cylsweep.engine.batching import cost_batches
from cylsweep.model.equations import N_CHANNELS
from cylsweep.solve.group import GroupState
from cylsweep.solve.group_tangent import DIFFERENTIABLE
from cylsweep.solve.status import status_of

#: Where the chunks of a grouped solve end, as fractions of the test period: a short first
#: chunk to measure each point's cost, then longer ones.
CHUNK_ENDS = (1 / 32, 1 / 8, 1 / 2, 1.0)

_STATE_FIELDS = tuple(f.name for f in fields(GroupState))


class GroupPool:
    """The grouped pair solves of `n` points, chunk by chunk.

    **Arguments:**

    - `x0`: (n, 2, 4) pressure states of (reference, candidate) at t = 0.
    - `units`: index arrays that partition range(n); groups never cross a unit.
    - `samples`: the number of sample times.
    - `dt0`: the first step of every point.
    - `d_x0`: (n, 2, 4, 3) the tangents of `x0` along `solve.tangent.PARAMETERS`, to carry
      the state's tangents (`DIFFERENTIABLE`) from chunk to chunk; None for none.
    """

    def __init__(
        self,
        x0: np.ndarray,
        units: list[np.ndarray],
        samples: int,
        dt0: float,
        d_x0: np.ndarray | None = None,
    ):
        n = len(x0)
        start = GroupState.start(np.asarray(x0, dtype=float), np.ones(n), dt0)
        self.state = {k: np.array(getattr(start, k)) for k in _STATE_FIELDS}
        #: The tangents of the state's differentiable leaves, each (..., 3); empty without.
        self.tangents: dict[str, np.ndarray] = {}
        if d_x0 is not None:
            self.tangents = {
                k: np.zeros((*self.state[k].shape, 3)) for k in DIFFERENTIABLE if k != "x"
            }
            self.tangents["x"] = np.array(d_x0, dtype=float)
        self.units = [np.asarray(u, dtype=np.int64) for u in units]
        self.samples = np.full((n, 2, samples, N_CHANNELS), np.nan)
        self.rate = np.zeros(n)  # effort per unit time in the point's last chunk
        self.lane_steps = 0  # accepted group steps, each paid by every lane of its group

    def groups(self, size: int) -> list[np.ndarray]:
        """The live points in groups of at most `size`, unit by unit, ranked by cost."""
        out: list[np.ndarray] = []
        alive = self.state["alive"].any(axis=1)
        for unit in self.units:
            live = unit[alive[unit]]
            out += cost_batches(live[np.argsort(self.rate[live], kind="stable")], size)
        return out

    def lanes(self, group: np.ndarray, size: int) -> tuple[np.ndarray, GroupState]:
        """(index, state) of a group padded to `size` lanes: the padding repeats the group's
        first point (point 0 for an empty group, an idle one), ended before it starts."""
        pad = size - len(group)
        idx = np.concatenate([group, np.repeat(group[:1] if len(group) else [0], pad)])
        state = {k: v[idx] for k, v in self.state.items()}
        state["alive"] = state["alive"].copy()
        state["alive"][len(group) :] = False
        state["fit_on"] = state["fit_on"].copy()
        state["fit_on"][len(group) :] = False
        return idx, GroupState(**state)

    def lane_tangents(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """The state's tangents at the lanes `idx` (from `lanes`), in `DIFFERENTIABLE` order."""
        return tuple(self.tangents[k][idx] for k in DIFFERENTIABLE)

    def absorb(
        self, group: np.ndarray, chunk: dict[str, np.ndarray], span: float, reached: slice
    ) -> int:
        """Take a group's chunk (per-lane arrays, padding last) that spanned `span` of time
        and the sample times `reached` (the chunk writes those, NaN past a model's end);
        returns how many of its points the chunk ended."""
        n = len(group)
        was = self.state["alive"][group].any(axis=1)
        before = self.state["effort"][group].copy()
        for k in _STATE_FIELDS:
            self.state[k][group] = chunk[k][:n]
        for k, v in self.tangents.items():
            v[group] = chunk[f"d_{k}"][:n]
        self.samples[group, :, reached] = chunk["samples"][:n, :, reached]
        self.rate[group] = (self.state["effort"][group] - before) / span
        self.lane_steps += int(chunk["group_steps"]) * len(chunk["effort"])
        return int(np.count_nonzero(was & ~self.state["alive"][group].any(axis=1)))

    def pending(self) -> bool:
        return bool(self.state["alive"].any())

    def result(self) -> dict[str, np.ndarray]:
        """Per-model status, t_e, steps and samples, T_e of the FIT and its integrals, as
        `pools.PairPool.result` gives them."""
        s = self.state
        return {
            "status": status_of(s["ending"].astype(np.int64), s["boundary"].astype(np.int64)),
            "t_e": s["t_end"],
            "num_steps": np.ceil(s["steps_at_end"]).astype(np.int64),
            "samples": self.samples,
            "t_fit": s["t_fit"],
            "s1": s["s1"],
            "s2": s["s2"],
            "err": s["err"],
        }

    def d_result(self) -> dict[str, np.ndarray]:
        """The derivatives of `result`'s t_e, t_fit and FIT integrals (last axis 3), as
        `d_t_e`, `d_t_fit`, `d_s1`, `d_s2`, `d_err`; empty without tangents."""
        key = {"t_end": "t_e"}
        return {f"d_{key.get(k, k)}": v for k, v in self.tangents.items() if k != "x"}
