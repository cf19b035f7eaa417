"""Small jobs for the sweep tests, written to a temporary directory."""

from pathlib import Path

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


def write_job(directory: Path, name: str = "job", **changes) -> Path:
    job = {**BASE, **changes, "output": str(directory / f"{name}.h5")}
    path = directory / f"{name}.yaml"
    path.write_text(yaml.safe_dump(job, sort_keys=False))
    return path
