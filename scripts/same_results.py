"""Whether two result files hold the same results, bit for bit.

    python scripts/same_results.py A.h5 B.h5

Every dataset is compared byte for byte (so NaN equals NaN of the same bits), but the
tiles' wall times, which are measurements; every file attribute is compared but those that
record when, how fast, and by which code (created, run_history, wall_time_s,
trajectories_per_s, code_id, git_commit), and the stored config is compared without its
`output` (the same job written to two files). Exit status 0 when the files agree, 1 with one line
per difference when they do not. Used to check that a change of the code's structure leaves
every result as it was (docs/performance.md).
"""

from __future__ import annotations

import sys

import h5py
import numpy as np
import yaml

MEASURED = {"tile_wall_s"}
PROVENANCE = {
    "created",
    "run_history",
    "wall_time_s",
    "trajectories_per_s",
    "code_id",
    "git_commit",
}


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    """Byte for byte; strings (object arrays hold pointers) by value."""
    if x.dtype.kind == "O":
        return x.tolist() == y.tolist()
    return np.ascontiguousarray(x).tobytes() == np.ascontiguousarray(y).tobytes()


def _job_without_output(text: object) -> str:
    job = yaml.safe_load(text.decode() if isinstance(text, bytes) else str(text))
    job.pop("output", None)
    return yaml.safe_dump(job, sort_keys=True)


def differences(a: str, b: str) -> list[str]:
    out = []
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        names_a, names_b = set(fa), set(fb)
        out += [f"dataset {n} only in {a}" for n in sorted(names_a - names_b)]
        out += [f"dataset {n} only in {b}" for n in sorted(names_b - names_a)]
        for name in sorted((names_a & names_b) - MEASURED):
            x, y = fa[name][...], fb[name][...]
            if x.dtype != y.dtype or x.shape != y.shape:
                out.append(f"dataset {name}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}")
            elif not _same(x, y):
                out.append(f"dataset {name}: values differ")
            elif dict(fa[name].attrs.items()).keys() != dict(fb[name].attrs.items()).keys():
                out.append(f"dataset {name}: attributes differ")
        keys = (set(fa.attrs) | set(fb.attrs)) - PROVENANCE
        for key in sorted(keys):
            va, vb = fa.attrs.get(key), fb.attrs.get(key)
            if key == "config_yaml":  # the same job, whatever file each was written to
                va, vb = (_job_without_output(v) for v in (va, vb))
            if not np.array_equal(np.asarray(va), np.asarray(vb)):
                out.append(f"attribute {key}: {va!r:.60} vs {vb!r:.60}")
    return out


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    found = differences(sys.argv[1], sys.argv[2])
    for line in found:
        print(line)
    if not found:
        print(f"{sys.argv[1]} and {sys.argv[2]} hold the same results")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
