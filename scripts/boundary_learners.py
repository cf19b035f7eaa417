"""The boundary search's learner against python-adaptive's, on fields whose level sets are known.

    pip install adaptive   # not a dependency of cylsweep: only this comparison uses it
    python scripts/boundary_learners.py [--points 2000 5000 10000]

For each field (smooth; with a kink) and each budget of points, three learners locate the
level set f = 90 in the unit cube:

- `adaptive.LearnerND` (python-adaptive's learner over a triangulation), with a loss that
  refines the simplices whose values straddle the level (their size, 1 % of it elsewhere),
  its level set located linearly on the straddling simplex edges;
- cylsweep's lattice search (`cylsweep.plan.octree`) without gradients: corner sides only,
  linear crossings;
- cylsweep's lattice search with gradients (as `cylsweep boundary` runs it): folds found by
  the corners' first-order models, Hermite crossings.

Printed: points used, the error of the located points (|f - 90| / |grad f|, in units of the
box; median, 90th percentile, max), and each learner's own time (the fields cost nothing).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cylsweep.plan import octree

LEVEL = 90.0
CENTRE = np.array([0.3, 0.5, 0.6])


def smooth(x):
    return 100 - 150 * np.sum((x - CENTRE) ** 2, -1) + 20 * np.sin(7 * x[..., 0])


def smooth_gradient(x):
    g = -300 * (x - CENTRE)
    g[..., 0] += 140 * np.cos(7 * x[..., 0])
    return g


def kinked(x):
    return smooth(x) - 15 * np.abs(x[..., 1] - 0.45)


def kinked_gradient(x):
    g = smooth_gradient(x)
    g[..., 1] -= 15 * np.sign(x[..., 1] - 0.45)
    return g


FIELDS = {"smooth": (smooth, smooth_gradient), "kinked": (kinked, kinked_gradient)}


def error(points, f, g):
    if len(points) == 0:
        return {"median": np.nan, "p90": np.nan, "max": np.nan}
    e = np.abs(f(points) - LEVEL) / np.linalg.norm(g(points), axis=-1)
    return {"median": np.median(e), "p90": np.percentile(e, 90), "max": np.max(e)}


def with_adaptive(f, budget):
    import adaptive
    from adaptive.learner.learnerND import volume

    def loss(simplex, values, value_scale):
        v = np.asarray(values, dtype=float).ravel()
        size = volume(simplex) ** (1 / 3)
        return size if (v.min() - LEVEL) * (v.max() - LEVEL) <= 0 else 0.01 * size

    learner = adaptive.LearnerND(
        lambda x: float(f(np.asarray(x))), bounds=[(0, 1)] * 3, loss_per_simplex=loss
    )
    adaptive.runner.simple(learner, npoints_goal=budget)
    points = np.array(list(learner.data.keys()))
    values = np.array(list(learner.data.values()))
    index = {tuple(p): k for k, p in enumerate(points)}
    found = set()
    for simplex in learner.tri.simplices:
        for a in range(4):
            for b in range(a + 1, 4):
                i, j = sorted((simplex[a], simplex[b]))
                found.add((i, j))
    tri_points = np.array(learner.tri.vertices)
    tri_values = np.array([values[index[tuple(p)]] for p in tri_points])
    edges = np.array(sorted(found))
    v0, v1 = tri_values[edges[:, 0]], tri_values[edges[:, 1]]
    straddle = ((v0 < LEVEL) & (v1 >= LEVEL)) | ((v0 >= LEVEL) & (v1 < LEVEL))
    e = edges[straddle]
    t = (LEVEL - tri_values[e[:, 0]]) / (tri_values[e[:, 1]] - tri_values[e[:, 0]])
    crossing = tri_points[e[:, 0]] + t[:, None] * (tri_points[e[:, 1]] - tri_points[e[:, 0]])
    return len(points), crossing


def with_lattice(f, g, base, levels, gradients: bool):
    lattice = octree.Lattice(base, levels)
    samples = octree.Samples(lattice)
    todo, cells = octree.first_points(lattice), octree.first_cells(lattice)
    for k in range(levels + 1):
        todo = todo[~samples.solved[tuple(todo.T)]]
        x = lattice.unit(todo)
        grad = g(x) if gradients else np.full((len(x), 3), np.nan)
        samples.put(todo, f(x), grad)
        if k < levels:
            flagged = octree.crossed(samples, cells, lattice.stride(k), LEVEL)
            todo, cells = octree.refine(cells[flagged], lattice.stride(k))
    return samples.count, octree.crossings(samples, LEVEL).points


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, nargs="*", default=[2000, 5000, 10000])
    args = parser.parse_args()
    print("field | learner | points | error median / p90 / max (box) | learner s")
    for name, (f, g) in FIELDS.items():
        for levels in (1, 2, 3):
            for gradients in (False, True):
                t0 = time.perf_counter()
                n, found = with_lattice(f, g, 3, levels, gradients)
                e = error(found, f, g)
                label = f"lattice 3,{levels} {'Hermite' if gradients else 'linear'}"
                print(
                    f"{name} | {label} | {n} | {e['median']:.2g} / {e['p90']:.2g} / "
                    f"{e['max']:.2g} | {time.perf_counter() - t0:.1f}",
                    flush=True,
                )
        for budget in args.points:
            t0 = time.perf_counter()
            n, found = with_adaptive(f, budget)
            e = error(found, f, g)
            print(
                f"{name} | adaptive.LearnerND | {n} | {e['median']:.2g} / {e['p90']:.2g} / "
                f"{e['max']:.2g} | {time.perf_counter() - t0:.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
