"""Regenerate the committed reference result results/reference/coarse.h5.

    python scripts/make_reference.py

It runs results/reference/coarse.yaml from scratch (FIT, status and existence, no
trajectories) and prints the summary. tests/test_reference_result.py recomputes the same job
and compares it with the committed file, so regenerate it only when a change of the results is
intended, and say why in the commit message.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "results" / "reference" / "coarse.yaml"


def main() -> int:
    from cylsweep.config.job import load_job
    from cylsweep.engine.devices import configure_cpu_devices

    configure_cpu_devices()
    from cylsweep.analysis.summary import format_summary, summarize
    from cylsweep.run.runner import apply_overrides, run

    job, _ = load_job(CONFIG)
    job = apply_overrides(job, str(ROOT / job.output), None)
    print(format_summary(summarize(run(job, resume=False, overwrite=True))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
