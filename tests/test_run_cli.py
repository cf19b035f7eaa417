"""`cylsweep run` as a user runs it: crash and resume, refusals, bad input, dry run."""

import json

import pytest

from cli_helpers import cli_process
from sweep_helpers import (
    KILL_JOB,
    assert_same_results,
    kill_when_partly_done,
    read_arrays,
    run_history,
    write_job,
)

#: What the resumed file must share with the uninterrupted run's, bit for bit.
KEYS = ("fit", "fit_reason", "status", "t_e", "num_steps")


def test_sigkill_mid_sweep_then_resume_equals_uninterrupted_run(tmp_path):
    changes = {
        **KILL_JOB,
        # Three windows of six one-point tiles: a kill can fall inside a window, whose resume
        # must re-solve the window whole to give the same batches and the same bits.
        "window_size": 6,
    }
    whole = write_job(tmp_path, "whole", **changes)
    assert cli_process("run", whole, "-q").rc == 0
    expected = read_arrays(tmp_path / "whole.h5", (*KEYS, "done"))

    job = write_job(tmp_path, "killed", **changes)
    out = tmp_path / "killed.h5"
    total = 18
    at_kill = kill_when_partly_done(["run", job, "-q"], out, low=3, total=total)

    refused = cli_process("run", job, "-q")
    assert refused.rc == 2 and "--resume" in refused.err

    resumed = cli_process("run", job, "--resume", "-q", "--json")
    assert resumed.rc == 0, resumed.err
    got = read_arrays(out, (*KEYS, "done"))
    assert_same_results(got, expected, keys=KEYS)
    assert got["done"].all()
    history = run_history(out)
    # Only the resumed run finished; it solved exactly the points that were not yet done.
    assert len(history) == 1 and history[0]["points"] == total - at_kill


def test_resume_refuses_a_file_from_another_config(tmp_path):
    job = write_job(tmp_path, "a")
    assert cli_process("run", job, "-q").rc == 0
    before = (tmp_path / "a.h5").read_bytes()
    other = write_job(tmp_path, "b", samples=77)
    for extra in ([], ["--resume"]):
        proc = cli_process("run", other, "-o", tmp_path / "a.h5", "-q", *extra)
        assert proc.rc == 2
        assert len(proc.err.strip().splitlines()) == 1
        assert ("different config" in proc.err) if extra else ("exists" in proc.err)
    assert (tmp_path / "a.h5").read_bytes() == before
    assert cli_process("run", other, "-o", tmp_path / "a.h5", "-q", "--overwrite").rc == 0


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
    proc = cli_process("run", path)
    assert proc.rc == 2
    lines = proc.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.err, proc.err
    assert message in lines[0]
    assert not list(tmp_path.glob("*.h5"))


def test_unwritable_output_is_refused_before_any_work(tmp_path):
    job = write_job(tmp_path, "job")
    proc = cli_process("run", job, "-o", tmp_path / "missing" / "out.h5")
    assert proc.rc == 2
    assert "does not exist" in proc.err and len(proc.err.strip().splitlines()) == 1
    assert not (tmp_path / "missing").exists()


def test_dry_run_estimates_without_writing(tmp_path):
    job = write_job(tmp_path, "job")
    proc = cli_process("run", job, "--dry-run", "--json")
    assert proc.rc == 0, proc.err
    estimate = json.loads(proc.out)
    assert estimate["points"] == 12 and estimate["tiles"] == 4
    assert estimate["estimated_run_s"] > 0 and estimate["file_bytes_uncompressed"] > 0
    assert not (tmp_path / "job.h5").exists()


def test_ctrl_c_keeps_the_finished_tiles_and_says_how_to_continue(tmp_path):
    """SIGINT mid-sweep: exit 130, one line with the points kept and the exact command that
    continues; the file holds them, and that command finishes the job."""
    import signal
    import subprocess
    import time

    from cli_helpers import CYLSWEEP, ENV
    from sweep_helpers import done_count

    # 18 one-point tiles, each its own window: the tiles are written one solve apart, so the
    # run is still going when the third is on disk (in one window the 18 writes follow each
    # other within milliseconds, and a loaded machine saw the run end before the signal).
    job = write_job(tmp_path, "ctrlc", **KILL_JOB, window_size=1)
    out = tmp_path / "ctrlc.h5"
    proc = subprocess.Popen(
        [*CYLSWEEP, "run", str(job), "-q"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        # as a shell starts it: a test runner's worker may ignore SIGINT, and a child that
        # inherits that has no KeyboardInterrupt to raise
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not 3 <= done_count(out) < 18:
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=300)[1]
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    kept = done_count(out)
    assert 3 <= kept < 18
    assert f"interrupted; {kept} of 18 points are safe in {out}" in lines[0]
    command = lines[0].split("continue with: ", 1)[1]
    assert command == f"cylsweep run {job} --resume"
    resumed = cli_process(*command.split()[1:], "-q")
    assert resumed.rc == 0, resumed.err
    assert done_count(out) == 18


def test_resume_refuses_a_file_of_other_code_unless_asked_and_the_file_then_says_so(tmp_path):
    import h5py

    job = write_job(tmp_path, "code", **KILL_JOB)
    out = tmp_path / "code.h5"
    assert cli_process("run", job, "-q").rc == 0
    with h5py.File(out, "r") as f:
        ours = f.attrs["code_id"]
    assert run_history(out)[-1]["code_id"] == ours
    with h5py.File(out, "r+") as f:  # as if an older or patched cylsweep had written it
        f.attrs["code_id"] = "11.0+0123456789ab"
    before = out.read_bytes()
    refused = cli_process("run", job, "-q", "--resume")
    assert refused.rc == 2
    lines = refused.err.strip().splitlines()
    assert len(lines) == 1 and "other code" in lines[0] and "--allow-other-version" in lines[0]
    assert out.read_bytes() == before
    lone = cli_process("run", job, "-q", "--allow-other-version")
    assert lone.rc == 2 and "goes with --resume" in lone.err
    allowed = cli_process("run", job, "-q", "--resume", "--allow-other-version")
    assert allowed.rc == 0, allowed.err
    with h5py.File(out, "r") as f:
        assert f.attrs["mixed_versions"] == 1
        assert f.attrs["code_id"] == "11.0+0123456789ab"  # the file's first code stays named
    assert run_history(out)[-1]["code_id"] == ours
