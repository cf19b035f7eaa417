"""How accurate `cylsweep boundary` is against the boundary interpolated from a full grid.

    python scripts/boundary_accuracy.py [--job configs/quick.yaml] [--grid 48]
        [--lattice 3,3] [--lattice 3,2] [--truth 200] [--work DIR]

1. The job's box on a full grid of N^3 points per input (`cylsweep run`, no trajectories),
   unless DIR already holds it; its boundary: linear crossings of FIT = 90 along grid lines.
2. `cylsweep boundary` on the job for each lattice (BASE,LEVELS).
3. Per input: the solves of each search against the grid's N^3; the distance between the two
   boundaries in cells of the grid (`cylsweep.analysis.boundary.distances`); and the error of
   each boundary against the truth: at `--truth` of its points, re-solved with gradients,
   |FIT - 90| / |grad FIT| in cells of the grid (first-order distance to the true level set).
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


def truth_error(evaluator, input_index, unit, space, n, count, rng) -> dict[str, float]:
    """First-order distance (grid cells) of `count` of the points `unit` to the true level."""
    pick = unit[rng.choice(len(unit), min(count, len(unit)), replace=False)]
    dap = space.from_unit(pick)
    got = evaluator.with_gradient(input_index, dap[:, 0], dap[:, 1], dap[:, 2])
    value, grad = got.channel("min")
    from cylsweep.solve.tangent import gradient_along

    lower, upper, log = space.box
    per_cell = gradient_along(grad, dap, log) * (upper - lower) / (n - 1)
    d = np.abs(value - 90.0) / np.linalg.norm(per_cell, axis=1)
    d = d[np.isfinite(d)]
    return {
        "median": float(np.median(d)),
        "p90": float(np.percentile(d, 90)),
        "max": float(np.max(d)),
        "count": len(d),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", type=Path, default=Path("configs/quick.yaml"))
    parser.add_argument("--grid", type=int, default=48)
    parser.add_argument(
        "--lattice", action="append", default=None, metavar="BASE,LEVELS[,TOLERANCE]"
    )
    parser.add_argument("--truth", type=int, default=200)
    parser.add_argument("--work", type=Path, default=Path("results/boundary_accuracy"))
    args = parser.parse_args()
    lattices = [s.split(",") for s in (args.lattice or ["3,3"])]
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
        tolerance = rest[0] if rest else "1e-3"
        path = args.work / f"boundary_{base}_{levels}_{tolerance}.h5"
        t0 = time.perf_counter()
        _cylsweep(
            "boundary", str(args.job), "--base", base, "--levels", levels,
            "--tolerance", tolerance, "-o", str(path), "--overwrite",
        )  # fmt: skip
        wall = time.perf_counter() - t0
        bf = BoundaryFile.open(path)
        for entry in bf.record["inputs"]:
            i = entry["input"]
            values = min_over_channels(grid_rf.fit[i])
            grid = grid_boundary(grid_rf, i, 90.0, "min")
            adaptive = bf.crossings(i).points
            row = {
                "lattice": [int(base), int(levels)],
                "tolerance": float(tolerance),
                "input": i,
                "solves": entry["points"],
                "grid_solves": n**3,
                "share_of_grid": entry["points"] / n**3,
                "wall_s": wall,
                "distance": distances(adaptive, grid, values, 90.0),
                "truth_adaptive": truth_error(evaluator, i, adaptive, bf.space, n, args.truth, rng),
                "truth_grid": truth_error(evaluator, i, grid, grid_space, n, args.truth, rng),
            }
            out.append(row)
            d = row["distance"]
            print(
                f"lattice {base},{levels} tolerance {tolerance} input {i}: {row['solves']} solves "
                f"({100 * row['share_of_grid']:.1f} % of {n}^3); distance to the grid's "
                f"boundary median {d['adaptive_to_grid_cells']['median']:.3f} / p90 "
                f"{d['adaptive_to_grid_cells']['p90']:.3f} cells, grid to it median "
                f"{d['grid_to_adaptive_cells']['median']:.3f} / p90 "
                f"{d['grid_to_adaptive_cells']['p90']:.3f} cells, "
                f"{100 * d['grid_points_farther_than_2_cells']:.2f} % farther than 2; "
                f"true error median/p90: adaptive {row['truth_adaptive']['median']:.3g}/"
                f"{row['truth_adaptive']['p90']:.3g}, grid {row['truth_grid']['median']:.3g}/"
                f"{row['truth_grid']['p90']:.3g} cells",
                flush=True,
            )
    (args.work / "accuracy.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
