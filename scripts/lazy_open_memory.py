"""Peak memory of `cylsweep.open` on a result file larger than this machine's memory.

    python scripts/lazy_open_memory.py [--n 32] [--samples 20000] [--dir DIR]

Builds, as `tests/test_lazy_open.py` does, a result file of an n^3 grid with `samples`
samples (float32; 2 x 32^3 x 20000 x 5 x 4 B = 24.4 GiB of trajectories by default), of
which one 4^3 block is written and the rest left unwritten, so that it takes tens of MB of
disk. A fresh process warms up on a small file, then opens the big one and reads one
point's trajectories, the whole FIT at `min`, the status labels and `to_si(...).p_cap` at
that point; how far that raised the resident memory (its high-water mark, reset first) is
printed (docs/performance.md). Linux only. The files are removed at the end.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import h5py

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import test_lazy_open as lazy  # the file builder and the measurement


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=32, help="grid points per axis")
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--dir", default=None, help="where the files go (default: a temp dir)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(dir=args.dir) as scratch:
        big = lazy.result_file(Path(scratch) / "big.h5", args.n, args.samples)
        small = lazy.result_file(Path(scratch) / "small.h5", 4, 50)
        with h5py.File(big) as f:
            gib = f["trajectories"].nbytes / 2**30
        measure = lazy.MEASURE.split("def whole_channel")[0] + (
            "print(json.dumps({'selected_mb': selected, 'rss_mb': status_mb('VmRSS')}))\n"
        )
        ran = subprocess.run(
            [sys.executable, "-c", measure, str(big), str(small), json.dumps(lazy.POINT)],
            capture_output=True,
            text=True,
            check=True,
        )
        out = json.loads(ran.stdout)
        print(
            f"trajectories {gib:.1f} GiB ({big.stat().st_size / 2**20:.0f} MiB on disk); "
            f"the selection raised the resident memory by {out['selected_mb']:.1f} MB at most "
            f"(the process holds {out['rss_mb']:.0f} MB)"
        )


if __name__ == "__main__":
    main()
