"""(h) Bad input: a clear error naming what is wrong, from the API and from the command line."""

import os
import subprocess

import pytest

import cylsweep as cs
from cli_helpers import CYLSWEEP, cli_process
from cylsweep.errors import ParameterError

THETA = cs.ThetaStar(0.5, 0.8, 0.01)
SIGNAL = cs.Sine(0.01, 0.15)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"model": "hybrid"}, "model='hybrid' is unknown; choose one of conventional, proposed"),
        (
            {"coordinates": "volume", "model": "conventional"},
            "coordinates='volume' is unknown for the conventional model; choose one of casimir",
        ),
        ({"samples": 1}, "samples must be an integer >= 2"),
        ({"duration": -1.0}, "duration must be a positive number"),
        ({"initial": "resting"}, "unknown initial state 'resting'"),
        (
            {"initial": [0.0, 0.0, 0.02, 0.001]},
            r"not strictly inside the domain \(at or past p_cap_max\)",
        ),
        ({"initial": [0.6, 0.0, 0.005, 0.001]}, "s_max"),
        ({"initial": [0.0, 0.0, 0.005]}, "needs 4 finite numbers"),
    ],
)
def test_simulate_refuses_bad_arguments(kwargs, message):
    args = {"model": "proposed", "theta": THETA, "signal": SIGNAL} | kwargs
    with pytest.raises(ParameterError, match=message):
        cs.simulate(args.pop("model"), args.pop("theta"), args.pop("signal"), **args)


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"method": "euler"}, "unknown solver 'euler'"),
        ({"rtol": 0.0}, "rtol must be positive"),
        ({"atol": -1.0}, "atol must be positive"),
        ({"max_steps": 0}, "max_steps must be a positive integer"),
    ],
)
def test_solver_settings_are_validated(settings, message):
    with pytest.raises(ParameterError, match=message):
        cs.SolverSettings(**settings)


GOOD_THETA = (
    "theta: {M: 14, D: 3200, L: 0.075, A_cap: 7.0e-4, A_rod: 5.4e-4, b: 5.3e8, C: 1.6e-4, "
    "P: 7.0e6}\n"
)


@pytest.mark.parametrize(
    "text, message",
    [
        ("theta: [1, 2\n", "malformed YAML"),
        ("- just a list\n", "expected a mapping"),
        ("input: {kind: sine, amplitude: 1e-4, frequency: 1}\n", "theta: required key is missing"),
        (GOOD_THETA.replace("A_rod: 5.4e-4", "A_rod: 9e-4"), "theta: A_rod must not exceed A_cap"),
        (GOOD_THETA.replace("M: 14", "M: -14"), "theta.M: Input should be greater than 0"),
        (GOOD_THETA.replace("M: 14", "Mass: 14"), "theta.Mass: unknown key"),
        (GOOD_THETA.replace("b: 5.3e8", "b: lots"), "theta.b: Input should be a valid number"),
        (
            GOOD_THETA + "input: {kind: sine, amplitude: 1e-4, frequency: 0}\n",
            "input.frequency: Input should be greater than 0",
        ),
        (GOOD_THETA + "input: {kind: square, amplitude: 1e-4}\n", "input: Input tag 'square'"),
        ("theta: " + "[" * 500 + "]" * 500 + "\n", "line 1: nested more than 32 levels deep"),
    ],
)
def test_info_reports_bad_config_on_one_line(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    proc = cli_process("info", path, env=None)  # Python's warnings as this process has them
    assert proc.rc == 2
    assert proc.out == ""
    lines = proc.err.strip().splitlines()
    assert len(lines) == 1, proc.err
    assert "Traceback" not in proc.err
    assert message in lines[0]


def test_info_missing_file(tmp_path):
    proc = cli_process("info", tmp_path / "nope.yaml", env=None)
    assert proc.rc == 2
    assert "no such file" in proc.err


def test_a_reader_that_stops_early_ends_the_command_without_a_traceback(repo_root):
    read, write = os.pipe()
    os.close(read)  # like `| head` that has already exited
    try:
        proc = subprocess.run(
            [*CYLSWEEP, "run", "configs/quick.yaml", "--dry-run"],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            cwd=repo_root,
        )
    finally:
        os.close(write)
    assert proc.returncode == 141
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr
