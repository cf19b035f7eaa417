"""`cylsweep run` as a user runs it: crash and resume, refusals, bad input, dry run."""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from sweep_helpers import KILL_JOB, kill_when_partly_done, write_job

ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def cylsweep(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "cylsweep", *map(str, args)],
        capture_output=True,
        text=True,
        env=ENV,
        **kw,
    )


def _snapshot(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][...] for k in ("fit", "fit_reason", "status", "t_e", "done", "num_steps")}


def test_sigkill_mid_sweep_then_resume_equals_uninterrupted_run(tmp_path):
    changes = {
        **KILL_JOB,
        # Three windows of six one-point tiles: a kill can fall inside a window, whose resume
        # must re-solve the window whole to give the same batches and the same bits.
        "window_size": 6,
    }
    whole = write_job(tmp_path, "whole", **changes)
    assert cylsweep("run", whole, "-q").returncode == 0
    expected = _snapshot(tmp_path / "whole.h5")

    job = write_job(tmp_path, "killed", **changes)
    out = tmp_path / "killed.h5"
    total = 18
    at_kill = kill_when_partly_done(["run", job, "-q"], out, low=3, total=total)

    refused = cylsweep("run", job, "-q")
    assert refused.returncode == 2 and "--resume" in refused.stderr

    resumed = cylsweep("run", job, "--resume", "-q", "--json")
    assert resumed.returncode == 0, resumed.stderr
    got = _snapshot(out)
    for key in ("fit", "fit_reason", "status", "t_e", "num_steps"):
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)
    assert got["done"].all()
    with h5py.File(out, "r") as f:
        import json

        history = json.loads(f.attrs["run_history"])
    # Only the resumed run finished; it solved exactly the points that were not yet done.
    assert len(history) == 1 and history[0]["points"] == total - at_kill


def test_resume_refuses_a_file_from_another_config(tmp_path):
    job = write_job(tmp_path, "a")
    assert cylsweep("run", job, "-q").returncode == 0
    before = (tmp_path / "a.h5").read_bytes()
    other = write_job(tmp_path, "b", samples=77)
    for extra in ([], ["--resume"]):
        proc = cylsweep("run", other, "-o", tmp_path / "a.h5", "-q", *extra)
        assert proc.returncode == 2
        assert len(proc.stderr.strip().splitlines()) == 1
        assert ("different config" in proc.stderr) if extra else ("exists" in proc.stderr)
    assert (tmp_path / "a.h5").read_bytes() == before
    assert cylsweep("run", other, "-o", tmp_path / "a.h5", "-q", "--overwrite").returncode == 0


BAD = [
    ("malformed", "name: [x\n", "malformed YAML"),
    ("unknown", {"colour": "red"}, "colour: unknown key"),
    ("type", {"samples": "many"}, "samples: Input should be a valid integer"),
    (
        "empty",
        {"grid": {**{"D": {"values": []}}, "A": {"values": [1.0]}, "P": {"values": [0.1]}}},
        "grid.D: the axis is empty",
    ),
    (
        "num",
        {
            "grid": {
                "D": {"linspace": [0.1, 1], "num": 0},
                "A": {"values": [1.0]},
                "P": {"values": [0.1]},
            }
        },
        "grid.D: num must be an integer >= 1",
    ),
    (
        "A",
        {
            "grid": {
                "D": {"values": [0.1]},
                "A": {"linspace": [0.5, 1.5], "num": 3},
                "P": {"values": [0.1]},
            }
        },
        "grid.A.linspace: A* must lie in (0, 1]",
    ),
    (
        "D",
        {"grid": {"D": {"values": [0.0, 1.0]}, "A": {"values": [1.0]}, "P": {"values": [0.1]}}},
        "grid.D.values: D* must be positive",
    ),
    (
        "P",
        {
            "grid": {
                "D": {"values": [0.1]},
                "A": {"values": [1.0]},
                "P": {"linspace": [-1, 1], "num": 2},
            }
        },
        "grid.P.linspace: P* must be positive",
    ),
    (
        "freq",
        {"inputs": [{"kind": "sine", "amplitude": 0.01, "frequency": -0.1}]},
        "inputs.0.frequency: Input should be greater than 0",
    ),
    ("samples", {"samples": 0}, "samples: Input should be greater than or equal to 2"),
]


@pytest.mark.parametrize("name, change, message", BAD, ids=[b[0] for b in BAD])
def test_bad_job_is_one_line_exit_2_and_no_file(tmp_path, name, change, message):
    if isinstance(change, str):
        path = tmp_path / "bad.yaml"
        path.write_text(change)
    else:
        path = write_job(tmp_path, "bad", **change)
    proc = cylsweep("run", path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert message in lines[0]
    assert not list(tmp_path.glob("*.h5"))


def test_unwritable_output_is_refused_before_any_work(tmp_path):
    job = write_job(tmp_path, "job")
    proc = cylsweep("run", job, "-o", tmp_path / "missing" / "out.h5")
    assert proc.returncode == 2
    assert "does not exist" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "missing").exists()


def test_dry_run_estimates_without_writing(tmp_path):
    job = write_job(tmp_path, "job")
    proc = cylsweep("run", job, "--dry-run", "--json")
    assert proc.returncode == 0, proc.stderr
    import json

    estimate = json.loads(proc.stdout)
    assert estimate["points"] == 12 and estimate["tiles"] == 4
    assert estimate["estimated_run_s"] > 0 and estimate["file_bytes_uncompressed"] > 0
    assert not (tmp_path / "job.h5").exists()
