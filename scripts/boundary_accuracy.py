"""How accurate `cylsweep boundary` is against the boundary interpolated from a full grid.

    python scripts/boundary_accuracy.py [--job configs/quick.yaml] [--grid 48]
        [--lattice 3,2,2] [--lattice 3,2,0] [--truth 200] [--work DIR]

1. The job's box on a full grid of N^3 points per input (`cylsweep run`, no trajectories),
   unless DIR already holds it; its boundary: linear crossings of FIT = 90 along grid lines.
2. `cylsweep boundary` on the job for each lattice (BASE,LEVELS[,SPLITS[,TOLERANCE]];
   SPLITS 2 and TOLERANCE 1e-3 unless given, the command's defaults).
3. Per input: the solves of each search against the grid's N^3; the distance between the two
   boundaries in cells of the grid (`cylsweep.analysis.boundary.distances`); and the error of
   each boundary against the truth: at `--truth` of its points, re-solved with gradients,
   the first-order distance |FIT - 90| / |grad FIT| to the true level set, in cells of the
   grid, but at most the distance to the farther end of the point's edge (its ends straddle
   the level, so the level set meets the edge: where the FIT jumps, the first-order distance
   means nothing and this bound holds). Both are also given apart.
4. Per input and search: what the gradient of the FIT says at the boundary, at its crossings
   located by Hermite interpolation (the gradient there interpolated between the edge's
   ends), in unit-cube coordinates (% per width of the box along each axis): the share of
   the crossings where each coordinate dominates, the median share of log10 P* in the
   gradient's length, the median length, and the median fall of the FIT per decade of P*;
   and how low in P* the boundary reaches (the smallest P* of its crossings, the 5 % and
   50 % quantiles).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml


def _cylsweep(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "cylsweep", *args], check=True, stdout=subprocess.DEVNULL)


def grid_file(job: dict, n: int, work: Path) -> Path:
    out = work / f"grid{n}.h5"
    if out.exists():
        return out
    grid = {**job, "name": f"{job['name']}-{n}", "samples": 2, "tile_size": 512}
    for axis in "DAP":
        grid["grid"] = {**grid["grid"], axis: {**job["grid"][axis], "num": n}}
    grid["store"] = {"trajectories": False, "compression": "gzip"}
    grid["output"] = str(out)
    path = work / f"grid{n}.yaml"
    path.write_text(yaml.safe_dump(grid, sort_keys=False))
    t0 = time.perf_counter()
    _cylsweep("run", str(path), "-q")
    print(f"grid {n}^3: {time.perf_counter() - t0:.0f} s")
    return out


def truth_error(
    evaluator, input_index, unit, bound, space, n, count, rng
) -> dict[str, dict[str, float]]:
    """Distance (grid cells) of `count` of the points `unit` to the true level set: the
    first-order one, the `bound` (cells) of each point, and the smaller (module docstring)."""
    pick = rng.choice(len(unit), min(count, len(unit)), replace=False)
    dap = space.from_unit(unit[pick])
    got = evaluator.with_gradient(input_index, dap[:, 0], dap[:, 1], dap[:, 2])
    value, grad = got.channel("min")
    from cylsweep.solve.tangent import gradient_along

    lower, upper, log = space.box
    per_cell = gradient_along(grad, dap, log) * (upper - lower) / (n - 1)
    first_order = np.abs(value - 90.0) / np.linalg.norm(per_cell, axis=1)
    first_order = np.where(np.isfinite(first_order), first_order, np.inf)

    def stats(d):
        d = d[np.isfinite(d)]
        return {
            "median": float(np.median(d)),
            "p90": float(np.percentile(d, 90)),
            "max": float(np.max(d)),
            "count": len(d),
        }

    return {
        "error": stats(np.minimum(first_order, bound[pick])),
        "first_order": stats(first_order),
        "bound": stats(bound[pick]),
    }


def edge_bound(points: np.ndarray, ends: np.ndarray, n: int) -> np.ndarray:
    """Cells of the N^3 grid from each point to the farther of its edge's ends (k, 2, 3),
    all in unit-cube coordinates."""
    return np.max(np.linalg.norm(ends - points[:, None, :], axis=2), axis=1) * (n - 1)


def grid_ends(points: np.ndarray, n: int) -> np.ndarray:
    """The grid edge of each of a grid's crossings: the grid points either side of it
    along its one coordinate between grid points."""
    x = points * (n - 1)
    return np.stack([np.floor(x + 1e-9), np.ceil(x - 1e-9)], axis=1) / (n - 1)


def boundary_gradient(found, box) -> dict[str, object]:
    """What the FIT's gradient at the Hermite crossings `found` says (module docstring, 4.)."""
    from cylsweep.analysis.gradientmap import PARAMETER_LABELS

    g = found.gradient[found.hermite]
    g = g[np.isfinite(g).all(axis=1)]
    lower, upper, log = box
    length = np.linalg.norm(g, axis=1)
    dominant = np.argmax(np.abs(g), axis=1)
    out: dict[str, object] = {
        "crossings": len(g),
        "dominant_share": {
            name: float(np.mean(dominant == k)) for k, name in enumerate(PARAMETER_LABELS)
        },
        "median_P_share_of_length": float(np.median(np.abs(g[:, 2]) / length)),
        "median_length_per_box": float(np.median(length)),
    }
    if log[2]:
        out["median_fall_per_decade_of_P"] = float(np.median(-g[:, 2]) / (upper[2] - lower[2]))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", type=Path, default=Path("configs/quick.yaml"))
    parser.add_argument("--grid", type=int, default=48)
    parser.add_argument(
        "--lattice", action="append", default=None, metavar="BASE,LEVELS[,SPLITS[,TOLERANCE]]"
    )
    parser.add_argument("--truth", type=int, default=200)
    parser.add_argument("--work", type=Path, default=Path("results/boundary_accuracy"))
    args = parser.parse_args()
    lattices = [s.split(",") for s in (args.lattice or ["3,2"])]
    args.work.mkdir(parents=True, exist_ok=True)
    job = yaml.safe_load(args.job.read_text())

    from cylsweep.analysis.boundary import BoundaryFile, distances, grid_boundary
    from cylsweep.analysis.evaluate import PointEvaluator
    from cylsweep.analysis.worst import SearchSpace
    from cylsweep.solve.fit import min_over_channels
    from cylsweep.store.reader import load

    grid_rf = load(grid_file(job, args.grid, args.work))
    n = args.grid
    grid_space = SearchSpace.of(grid_rf)
    evaluator = PointEvaluator(grid_rf.job)
    rng = np.random.default_rng(0)
    out = []
    for base, levels, *rest in lattices:
        splits, tolerance = (rest + ["2", "1e-3"][len(rest) :])[:2]
        path = args.work / f"boundary_{base}_{levels}_{splits}_{tolerance}.h5"
        t0 = time.perf_counter()
        _cylsweep(
            "boundary", str(args.job), "--base", base, "--levels", levels, "--splits", splits,
            "--tolerance", tolerance, "-o", str(path), "--overwrite",
        )  # fmt: skip
        wall = time.perf_counter() - t0
        bf = BoundaryFile.open(path)
        for entry in bf.record["inputs"]:
            i = entry["input"]
            values = min_over_channels(grid_rf.fit[i])
            grid = grid_boundary(grid_rf, i, 90.0, "min")
            found = bf.crossings(i)
            adaptive = found.points
            row = {
                "lattice": [int(base), int(levels), int(splits)],
                "tolerance": float(tolerance),
                "input": i,
                "solves": entry["points"],
                "grid_solves": n**3,
                "share_of_grid": entry["points"] / n**3,
                "wall_s": wall,
                "distance": distances(adaptive, grid, values, 90.0),
                "truth_adaptive": truth_error(
                    evaluator,
                    i,
                    adaptive,
                    edge_bound(adaptive, bf.lattice.unit(found.edges), n),
                    bf.space,
                    n,
                    args.truth,
                    rng,
                ),
                "truth_grid": truth_error(
                    evaluator,
                    i,
                    grid,
                    edge_bound(grid, grid_ends(grid, n), n),
                    grid_space,
                    n,
                    args.truth,
                    rng,
                ),
                "gradient_at_boundary": boundary_gradient(found, bf.box),
                "P_of_boundary": {
                    name: float(q)
                    for name, q in zip(
                        ("min", "p5", "median"),
                        np.quantile(bf.space.from_unit(adaptive)[:, 2], [0, 0.05, 0.5]),
                        strict=True,
                    )
                },
            }
            out.append(row)
            d = row["distance"]
            print(
                f"lattice {base},{levels},{splits} tolerance {tolerance} input {i}: "
                f"{row['solves']} solves "
                f"({100 * row['share_of_grid']:.1f} % of {n}^3); distance to the grid's "
                f"boundary median {d['adaptive_to_grid_cells']['median']:.3f} / p90 "
                f"{d['adaptive_to_grid_cells']['p90']:.3f} cells, grid to it median "
                f"{d['grid_to_adaptive_cells']['median']:.3f} / p90 "
                f"{d['grid_to_adaptive_cells']['p90']:.3f} cells, "
                f"{100 * d['grid_points_farther_than_2_cells']:.2f} % farther than 2; "
                + "; ".join(
                    f"{kind} median/p90: adaptive {row['truth_adaptive'][kind]['median']:.3g}/"
                    f"{row['truth_adaptive'][kind]['p90']:.3g}, grid "
                    f"{row['truth_grid'][kind]['median']:.3g}/{row['truth_grid'][kind]['p90']:.3g}"
                    for kind in ("error", "first_order", "bound")
                )
                + " cells; gradient at the boundary: "
                + json.dumps(row["gradient_at_boundary"])
                + "; P* of the boundary: "
                + json.dumps(row["P_of_boundary"]),
                flush=True,
            )
    (args.work / "accuracy.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
