"""Solve the seed's reported worst case, (D*, A*, P*) = (0.00056, 0.79, 0.0049), as the sweep did.

    python scripts/seed_point.py RESULTS.h5 [-o DIR]

For each input of the result file's job: the FIT per channel at the sweep's tolerances, at 100x
tighter ones and at MATLAB-default-like ones; each model's status and t_e; the largest
displacement difference in the experiment's units (mm); and the sampled FIT over the job's
sample times, the way a user with a simulator's logged outputs would compute it. Writes
DIR/seed_point.json and the time-response figure DIR/seed_point_input<i>.png/.svg (default
DIR: results/<file stem>/).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

SEED_WORST = {"D": 0.00056, "A": 0.79, "P": 0.0049, "fit": 65.1, "displacement_error_mm": 0.002}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results")
    parser.add_argument("-o", "--output", default=None)
    args = parser.parse_args(argv)

    from cylsweep.engine.devices import configure_cpu_devices

    configure_cpu_devices()
    from cylsweep.analysis import responses
    from cylsweep.analysis.evaluate import MATLAB_DEFAULTS, PointEvaluator, tighter
    from cylsweep.errors import AnalysisError
    from cylsweep.model.equations import CHANNELS, MODELS
    from cylsweep.model.params import EXPERIMENT_THETA
    from cylsweep.plumbing.figures import save
    from cylsweep.plumbing.json_cache import write_json
    from cylsweep.plumbing.outputs import default_output_dir
    from cylsweep.solve.fit import fit_ratio
    from cylsweep.solve.status import Status
    from cylsweep.store.reader import load

    try:
        rf = load(args.results)
    except AnalysisError as exc:
        print(f"seed_point: error: {exc}", file=sys.stderr)
        return 2
    out_dir = Path(args.output) if args.output else default_output_dir(Path(args.results))
    ev = PointEvaluator(rf.job)
    point = ([SEED_WORST["D"]], [SEED_WORST["A"]], [SEED_WORST["P"]])
    report = {"seed_claim": SEED_WORST, "inputs": []}
    for i in range(rf.n_inputs):
        entry = {"input": i, "label": rf.input_label(i), "fit": {}}
        for key, tol in (
            ("sweep", None),
            ("tighter", tighter(rf.job)),
            ("matlab", MATLAB_DEFAULTS),
        ):
            e = ev(i, *point, tolerances=tol)
            entry["fit"][key] = dict(zip(CHANNELS, e.fit[0].tolist(), strict=True))
            entry.setdefault("status", {})[key] = {
                m: Status(int(c)).label for m, c in zip(MODELS, e.status[0], strict=True)
            }
            entry.setdefault("t_e", {})[key] = dict(zip(MODELS, e.t_e[0].tolist(), strict=True))
        dense = ev(i, *point, samples=responses.DENSE_SAMPLES)
        r = responses.in_display_units(dense, 0, EXPERIMENT_THETA)
        err, t_err = r.max_error("s")
        entry["max_displacement_error_mm"] = err
        entry["max_displacement_error_time_s"] = t_err
        sampled = ev(i, *point)
        conv = sampled.samples[0, MODELS.index("conventional")]
        prop = sampled.samples[0, MODELS.index("proposed")]
        window = sampled.times <= sampled.t_fit[0] * (1 + 1e-12)
        fit, _ = fit_ratio(conv[None], prop[None], window[None])
        entry["sampled_fit"] = dict(zip(CHANNELS, np.asarray(fit)[0].tolist(), strict=True))
        entry["sampled_fit_samples"] = int(window.sum())
        title = (
            f"the seed's worst case (D*, A*, P*) = (0.00056, 0.79, 0.0049), {rf.input_label(i)}: "
            f"FIT min {min(entry['fit']['sweep'].values()):.2f} %\n"
            f"max displacement error {err:.3g} mm (seed: 65.1 %, < 0.002 mm)"
        )
        fig = responses.draw(r, title, "conventional: dots, proposed: circles")
        entry["figures"] = [str(p) for p in save(fig, out_dir / f"seed_point_input{i}")]
        report["inputs"].append(entry)
    write_json(out_dir / "seed_point.json", report)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
