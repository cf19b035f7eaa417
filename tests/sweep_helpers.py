"""Small jobs for the sweep tests, written to a temporary directory."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import yaml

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
    job = {**BASE, **changes, "output": str(directory / f"{name}.h5")}
    path = directory / f"{name}.yaml"
    path.write_text(yaml.safe_dump(job, sort_keys=False))
    return path


def done_count(path: Path) -> int:
    """Points marked done in a result file that another process may be writing (-1: none)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["done"][...].sum())
    except (OSError, KeyError):
        return -1


def kill_when_partly_done(args: list[str], output: Path, low: int, total: int) -> int:
    """Run `cylsweep *args`, SIGKILL it once `low` <= done < `total`; the done count then."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "cylsweep", *map(str, args)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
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
