"""Adaptive sampling of a level set, FIT = level, on a dyadic lattice over a job's box.

The box is the unit cube in the job's own axis coordinates (log10 for a logspace axis),
carrying a lattice of 2^(base + levels) intervals per axis. Round 0 solves the 2^base + 1
points per axis of the coarsest level; each round of cells solves, inside every cell of the
level before that the level set may cross, the points of the next level (the cell's 27
points at half its side). A cell is crossed when its corners do not all lie on one side of
the level (undefined values count as a side of their own), or when the gradients find a
fold of the level set between corners that agree: in the first round a corner's
first-order model reaching the level at another corner, later the cubic Hermite
interpolant of an edge's ends reaching it along the edge (`crossed`). A round of edges
then halves each crossed edge whose crossing is not located well enough yet
(`split_points`), one point per edge.

The level set is located on each *leaf edge* (an edge of a solved cell whose midpoint was
not solved) where the values straddle the level: by cubic Hermite interpolation where both
ends have a gradient, linearly otherwise. `crossings` gives those points; the difference of
the two interpolations is the estimate of their error.

Everything here is numpy on the lattice's index space; what a value is and how it is
solved is the caller's (`cylsweep.run.boundary`)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from cylsweep.solve.fit import channel_and_gradient
from cylsweep.solve.tangent import gradient_along

#: The eight corners of a cell, as 0/1 offsets.
CORNERS = np.array(list(itertools.product((0, 1), repeat=3)))
#: The 27 points of a cell at half its side, as 0/1/2 offsets.
HALVES = np.array(list(itertools.product((0, 1, 2), repeat=3)))


@dataclass(frozen=True)
class Lattice:
    """2^(base + levels) intervals per axis of the unit cube; round k samples at stride
    2^(levels - k)."""

    base: int = 3
    levels: int = 3

    @classmethod
    def of_search(cls, base: int, levels: int, splits: int = 0) -> Lattice:
        """The lattice of a boundary search: `levels` rounds of cells, then `splits` rounds of
        halved edges, each a level finer than the one before."""
        return cls(base, levels + splits)

    @property
    def n(self) -> int:
        """Intervals per axis at the finest level (points: n + 1)."""
        return 2 ** (self.base + self.levels)

    def stride(self, level: int) -> int:
        return 2 ** (self.levels - level)

    def unit(self, index: np.ndarray) -> np.ndarray:
        """Unit-cube coordinates of lattice indices (k, 3)."""
        return np.asarray(index, dtype=float) / self.n


@dataclass
class Samples:
    """What is known at the lattice's points: solved or not, the value, its gradient in
    unit-cube coordinates (NaN where undefined)."""

    lattice: Lattice
    solved: np.ndarray = field(init=False)
    value: np.ndarray = field(init=False)
    gradient: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        m = self.lattice.n + 1
        self.solved = np.zeros((m, m, m), dtype=bool)
        self.value = np.full((m, m, m), np.nan)
        self.gradient = np.full((m, m, m, 3), np.nan)

    def put(self, index: np.ndarray, value: np.ndarray, gradient: np.ndarray) -> None:
        i = tuple(np.asarray(index).T)
        self.solved[i] = True
        self.value[i] = value
        self.gradient[i] = gradient

    @property
    def count(self) -> int:
        return int(self.solved.sum())


def first_points(lattice: Lattice) -> np.ndarray:
    """(k, 3) lattice indices of round 0: every point at the coarsest stride."""
    axis = np.arange(0, lattice.n + 1, lattice.stride(0))
    return np.array(list(itertools.product(axis, axis, axis)))


def first_cells(lattice: Lattice) -> np.ndarray:
    """(m, 3) lower corners of the cells of level 0."""
    s = lattice.stride(0)
    axis = np.arange(0, lattice.n, s)
    return np.array(list(itertools.product(axis, axis, axis)))


def _side(values: np.ndarray, level: float) -> np.ndarray:
    """0 below, 1 at or above, 2 undefined."""
    return np.where(np.isnan(values), 2, (values >= level).astype(int))


def crossed(
    samples: Samples, cells: np.ndarray, side: int, level: float, *, reach: str = "edges"
) -> np.ndarray:
    """(m,) whether the level set may cross each cell (lower corners `cells`, `side` lattice
    intervals): corners on different sides, or a fold between corners on one side. With
    `reach` "edges", a fold is the cubic Hermite interpolant of an edge's ends (values and
    gradients) reaching the level along it; with "corners", also a corner's first-order
    model (its value and gradient) reaching it at any other corner, which finds pockets
    inside a large cell that no edge meets, and flags many cells where none is (the search
    uses it in its first round only, docs/performance.md)."""
    corners = cells[:, None, :] + side * CORNERS[None]  # (m, 8, 3)
    i = tuple(np.moveaxis(corners, -1, 0))
    f = samples.value[i]  # (m, 8)
    g = samples.gradient[i]  # (m, 8, 3)
    sides = _side(f, level)
    mixed = (sides != sides[:, :1]).any(axis=1)
    d0, d1 = _edge_slopes(g, side / samples.lattice.n)
    low, high = _hermite_range(f[:, EDGES[:, 0]], f[:, EDGES[:, 1]], d0, d1)
    with np.errstate(invalid="ignore"):
        folded = ((low < level) & (high >= level)).any(axis=1)  # NaN (no gradient): no fold
    if reach == "corners":
        # The model of corner c at corner o: f_c + g_c . (x_o - x_c), in unit coordinates.
        step = (CORNERS[None, :, :] - CORNERS[:, None, :]) * (side / samples.lattice.n)
        model = f[:, :, None] + np.einsum("mcj,coj->mco", g, step)  # (m, c, o)
        finite = np.isfinite(model)
        low = np.min(np.where(finite, model, np.inf), axis=(1, 2))
        high = np.max(np.where(finite, model, -np.inf), axis=(1, 2))
        folded |= (low < level) & (high >= level)
    elif reach != "edges":
        raise ValueError(f"reach {reach!r}: use 'edges' or 'corners'")
    return mixed | folded


def _edge_slopes(g: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """(m, 12) each cell edge's derivative at its two ends, per edge length, from the
    corners' gradients `g` (m, 8, 3) in unit-cube coordinates."""
    a, b = EDGES[:, 0], EDGES[:, 1]
    axis = np.argmax(CORNERS[b] - CORNERS[a], axis=1)  # (12,) the edge's direction
    d0 = np.take_along_axis(g[:, a], axis[None, :, None], axis=2)[..., 0] * length
    d1 = np.take_along_axis(g[:, b], axis[None, :, None], axis=2)[..., 0] * length
    return d0, d1


def _hermite_range(f0, f1, d0, d1) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the cubic Hermite p on [0, 1] (`_hermite`): its values at the ends
    and where p' = 0 inside."""
    # p'(t) = qa t^2 + qb t + d0
    qa = 6 * f0 + 3 * d0 - 6 * f1 + 3 * d1
    qb = -6 * f0 - 4 * d0 + 6 * f1 - 2 * d1
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = np.sqrt(qb**2 - 4 * qa * d0)
        linear = np.abs(qa) < 1e-12 * (np.abs(qb) + np.abs(d0) + 1e-300)
        roots = [
            np.where(linear, -d0 / qb, (-qb - disc) / (2 * qa)),
            np.where(linear, np.nan, (-qb + disc) / (2 * qa)),
        ]
    low, high = np.minimum(f0, f1), np.maximum(f0, f1)
    for t in roots:
        inside = (t > 0) & (t < 1)
        p = _hermite(np.where(inside, t, 0.0), f0, f1, d0, d1)
        low = np.where(inside, np.minimum(low, p), low)
        high = np.where(inside, np.maximum(high, p), high)
    # an end without a gradient gives no fold
    unknown = ~(np.isfinite(d0) & np.isfinite(d1))
    return np.where(unknown, np.nan, low), np.where(unknown, np.nan, high)


#: The twelve edges of a cell, as pairs of indices into `CORNERS`.
EDGES = np.array(
    [
        (a, b)
        for a in range(8)
        for b in range(a + 1, 8)
        if np.abs(CORNERS[a] - CORNERS[b]).sum() == 1
    ]
)


def resolved(
    samples: Samples, cells: np.ndarray, side: int, level: float, tolerance: float
) -> np.ndarray:
    """(m,) whether each cell's crossings are located well enough not to refine it: every
    edge where the corners straddle the level has gradients at both ends, and there the
    Hermite and the linear crossing agree within `tolerance` (unit-cube length). Where they
    agree, both are that accurate; the Hermite one is the one kept."""
    lat = samples.lattice
    corners = cells[:, None, :] + side * CORNERS[None]  # (m, 8, 3)
    i = tuple(np.moveaxis(corners, -1, 0))
    f, g = samples.value[i], samples.gradient[i]  # (m, 8), (m, 8, 3)
    f0, f1 = f[:, EDGES[:, 0]], f[:, EDGES[:, 1]]  # (m, 12)
    length = side / lat.n
    d0, d1 = _edge_slopes(g, length)
    with np.errstate(invalid="ignore", divide="ignore"):
        straddle = ((f0 < level) & (f1 >= level)) | ((f0 >= level) & (f1 < level))
        t_linear = (level - f0) / (f1 - f0)
    both = np.isfinite(d0) & np.isfinite(d1)
    t_hermite = _hermite_roots(
        np.where(straddle, f0, level - 1),
        np.where(straddle, f1, level + 1),
        np.nan_to_num(d0),
        np.nan_to_num(d1),
        level,
    )
    good = both & (np.abs(t_hermite - t_linear) * length <= tolerance)
    undefined = np.isnan(f).any(axis=1)
    # a cell with no straddling edge is crossed only through its corners' models (a fold):
    # nothing located there yet, so never resolved
    return ~undefined & straddle.any(axis=1) & np.all(~straddle | good, axis=1)


def refine(cells: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """(points (k, 3), subcells (8m, 3)) of refining the cells of `side` (even) intervals:
    their 27 points at half the side (unique) and their eight subcells."""
    half = side // 2
    points = (cells[:, None, :] + half * HALVES[None]).reshape(-1, 3)
    subcells = (cells[:, None, :] + half * CORNERS[None]).reshape(-1, 3)
    return np.unique(points, axis=0), subcells


def _hermite(t, f0, f1, d0, d1):
    """The cubic Hermite p on [0, 1] with p(0) = f0, p(1) = f1, p'(0) = d0, p'(1) = d1, at t."""
    h00 = 2 * t**3 - 3 * t**2 + 1
    h10 = t**3 - 2 * t**2 + t
    h01 = -2 * t**3 + 3 * t**2
    h11 = t**3 - t**2
    return h00 * f0 + h10 * d0 + h01 * f1 + h11 * d1


def _hermite_roots(f0, f1, d0, d1, level, iterations: int = 60) -> np.ndarray:
    """t in [0, 1] where the cubic Hermite p (`_hermite`) equals `level`, by bisection:
    p - level changes sign over [0, 1] by assumption."""

    def p(t):
        return _hermite(t, f0, f1, d0, d1) - level

    lo, hi = np.zeros_like(f0, dtype=float), np.ones_like(f0, dtype=float)
    below = p(lo) < 0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        go_up = (p(mid) < 0) == below
        lo, hi = np.where(go_up, mid, lo), np.where(go_up, hi, mid)
    return 0.5 * (lo + hi)


@dataclass
class Crossings:
    """Where the level set crosses leaf edges: unit-cube points (k, 3), located by Hermite
    interpolation where both ends have a gradient (`hermite`), else linearly; `spread` is
    |Hermite - linear| along the edge, in unit-cube length (NaN where linear only); `edges`
    (k, 2, 3) the lattice indices of each crossed edge's ends; `gradient` (k, 3) the
    gradient at the crossing in unit-cube coordinates, interpolated linearly between the
    ends' (NaN where linear only)."""

    points: np.ndarray
    hermite: np.ndarray
    spread: np.ndarray
    edges: np.ndarray
    gradient: np.ndarray


def crossings(samples: Samples, level: float) -> Crossings:
    """The level set's crossings of every leaf edge of the samples: an edge of a solved
    cell whose midpoint is not solved."""
    lat = samples.lattice
    solved, f, g = samples.solved, samples.value, samples.gradient
    m = lat.n + 1
    found: list[tuple[np.ndarray, ...]] = []
    for axis in range(3):
        for level_k in range(lat.levels + 1):
            s = lat.stride(level_k)
            start = np.arange(0, m - s, s)
            if len(start) == 0:
                continue
            a = np.take(solved, start, axis=axis)
            b = np.take(solved, start + s, axis=axis)
            leaf = a & b
            if s > 1:
                leaf &= ~np.take(solved, start + s // 2, axis=axis)
            f0, f1 = np.take(f, start, axis=axis), np.take(f, start + s, axis=axis)
            with np.errstate(invalid="ignore"):
                straddle = leaf & (((f0 < level) & (f1 >= level)) | ((f0 >= level) & (f1 < level)))
            where = np.argwhere(straddle)  # indices with `axis` counting edges
            # an edge of a cell of side s lies on the lattice's lines at stride s; two solved
            # points s apart elsewhere belong to no common cell
            others = [k for k in range(3) if k != axis]
            where = where[np.all(where[:, others] % s == 0, axis=1)]
            if len(where) == 0:
                continue
            lower = where.copy()
            lower[:, axis] = start[where[:, axis]]
            upper = lower.copy()
            upper[:, axis] += s
            i0, i1 = tuple(lower.T), tuple(upper.T)
            v0, v1 = f[i0], f[i1]
            length = s / lat.n
            d0, d1 = g[i0][:, axis] * length, g[i1][:, axis] * length
            t_linear = (level - v0) / (v1 - v0)
            both = np.isfinite(d0) & np.isfinite(d1)
            t_hermite = np.where(
                both,
                _hermite_roots(v0, v1, np.nan_to_num(d0), np.nan_to_num(d1), level),
                t_linear,
            )
            point = lat.unit(lower)
            point[:, axis] += t_hermite * length
            spread = np.where(both, np.abs(t_hermite - t_linear) * length, np.nan)
            gradient = g[i0] + t_hermite[:, None] * (g[i1] - g[i0])
            found.append((point, both, spread, np.stack([lower, upper], 1), gradient))
    if not found:
        return Crossings(
            np.zeros((0, 3)), np.zeros(0, dtype=bool), np.zeros(0), np.zeros((0, 2, 3), int),
            np.zeros((0, 3)),
        )  # fmt: skip
    return Crossings(*(np.concatenate(column) for column in zip(*found, strict=True)))


def split_points(found: Crossings, tolerance: float) -> np.ndarray:
    """(k, 3) lattice indices of the midpoints of the crossed edges whose crossing is not
    located within `tolerance` (unit-cube length): linear only (an end has no gradient), or
    Hermite and linear further apart than that (a jump of the FIT, or a strong curvature).
    Solving them halves those edges; an edge of one lattice interval cannot be split and is
    left out."""
    rough = ~(found.hermite & (found.spread <= tolerance))
    lower, upper = found.edges[rough, 0], found.edges[rough, 1]
    splittable = (upper - lower).sum(axis=1) > 1
    mid = (lower + upper)[splittable] // 2
    return np.unique(mid, axis=0) if len(mid) else np.zeros((0, 3), int)


def grid_crossings(values: np.ndarray, level: float) -> np.ndarray:
    """Unit-cube points (k, 3) where a full grid's values (nD, nA, nP) cross the level
    along grid lines, by linear interpolation: the boundary a contour of gridded data
    draws."""
    shape = np.array(values.shape)
    out = []
    for axis in range(3):
        f0 = np.take(values, np.arange(shape[axis] - 1), axis=axis)
        f1 = np.take(values, np.arange(1, shape[axis]), axis=axis)
        with np.errstate(invalid="ignore"):
            straddle = ((f0 < level) & (f1 >= level)) | ((f0 >= level) & (f1 < level))
        where = np.argwhere(straddle)
        v0, v1 = f0[tuple(where.T)], f1[tuple(where.T)]
        point = where.astype(float)
        point[:, axis] += (level - v0) / (v1 - v0)
        out.append(point / (shape - 1))
    return np.concatenate(out) if out else np.zeros((0, 3))


def channel_samples(
    fit: np.ndarray,
    fit_gradient: np.ndarray,
    channel: str,
    dap: np.ndarray,
    box: tuple[np.ndarray, np.ndarray, tuple[bool, ...]],
) -> tuple[np.ndarray, np.ndarray]:
    """(value (k,), gradient in unit-cube coordinates (k, 3)) of one channel (or "min", the
    lowest FIT, with the gradient of its channel) at points `dap` (k, 3) of (D*, A*, P*),
    from a result file's `fit` (k, 5) and `fit_gradient` (k, 5, 3); `box` is (lower, upper,
    log) of the box in each axis's coordinate."""
    value, g = channel_and_gradient(fit, fit_gradient, channel)
    lower, upper, log = box
    g = gradient_along(g, dap, log) * (upper - lower)
    return value, np.where(np.isfinite(value)[:, None], g, np.nan)
