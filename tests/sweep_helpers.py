"""Small jobs for the sweep tests, written to a temporary directory, and their result files
read back and compared."""

import json
import signal
import subprocess
import time
from collections.abc import Iterable
from pathlib import Path

import h5py
import numpy as np
import yaml

from cli_helpers import CYLSWEEP, ENV

BASE = {
    "name": "test",
    "models": ["conventional", "proposed"],
    "grid": {
        "D": {"logspace": [-2, 0], "num": 2},
        "A": {"linspace": [0.6, 1.0], "num": 2},
        "P": {"logspace": [-2.5, -1.5], "num": 3},
    },
    "inputs": [{"kind": "sine", "amplitude": 0.01, "frequency": 0.15}],
    "duration": {"periods": 2},
    "samples": 120,
    "initial_state": "balanced",
    "solver": {"method": "tsit5", "rtol": 1.0e-8, "atol": 1.0e-10, "max_steps": 100000},
    "tile_size": 3,
}

#: 18 one-point tiles of one input: the kill-and-resume tests (local and Dask) kill a run of it.
KILL_JOB = {
    "grid": {
        "D": {"logspace": [-2, 0], "num": 3},
        "A": {"linspace": [0.6, 1.0], "num": 3},
        "P": {"logspace": [-2.5, -1.5], "num": 2},
    },
    "inputs": [{"kind": "sine", "amplitude": 0.01, "frequency": 0.05}],
    "tile_size": 1,
}


def write_job(directory: Path, name: str = "job", **changes) -> Path:
    """`BASE` with `changes`, as `directory`/`name`.yaml whose output is `name`.h5 beside it."""
    job = {**BASE, **changes, "output": str(directory / f"{name}.h5")}
    path = directory / f"{name}.yaml"
    path.write_text(yaml.safe_dump(job, sort_keys=False))
    return path


#: The per-point results of a sweep: a rerun of its job, resumed or elsewhere, reproduces them
#: bit for bit.
POINT_KEYS = ("fit", "fit_reason", "t_fit", "status", "t_e", "num_steps", "solver_pass")
#: Those and the `done` marks: what `read_arrays` reads unless told otherwise.
RESULT_ARRAYS = (*POINT_KEYS, "done")
#: The datasets with a leading model axis, ahead of (input, D, A, P).
PER_MODEL = ("status", "t_e", "num_steps", "trajectories")


def read_arrays(path: Path, keys: Iterable[str] = RESULT_ARRAYS) -> dict[str, np.ndarray]:
    """The datasets `keys` of a result file, each read whole, by name."""
    with h5py.File(path, "r") as f:
        return {k: f[k][...] for k in keys}


def read_attrs(path: Path, *names: str) -> dict:
    """The file attributes `names` of a result file, by name."""
    with h5py.File(path, "r") as f:
        return {k: f.attrs[k] for k in names}


def run_history(path: Path) -> list[dict]:
    """The `run_history` attribute of a result file: one dict a finished run."""
    return json.loads(read_attrs(path, "run_history")["run_history"])


def assert_same_results(got: dict, expected: dict, keys=POINT_KEYS, where=None) -> None:
    """Bit-for-bit equality of the arrays `keys` of two `read_arrays` dicts, at the points of
    the boolean (input, D, A, P) mask `where` when given; a failure names the key."""
    for key in keys:
        a, b = got[key], expected[key]
        if where is not None:
            a, b = (a[:, where], b[:, where]) if key in PER_MODEL else (a[where], b[where])
        np.testing.assert_array_equal(a, b, err_msg=key)


def done_count(path: Path) -> int:
    """Points marked done in a result file that another process may be writing (-1: none)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["done"][...].sum())
    except (OSError, KeyError):
        return -1


def kill_when_partly_done(args: list[str], output: Path, low: int, total: int) -> int:
    """Run `cylsweep *args`, SIGKILL it once `low` <= done < `total`; the done count then."""
    proc = subprocess.Popen(
        [*CYLSWEEP, *map(str, args)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=ENV,
    )
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if low <= done_count(output) < total:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    at_kill = done_count(output)
    assert low <= at_kill < total
    return at_kill
