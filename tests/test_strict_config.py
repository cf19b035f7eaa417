"""Issue 15, the config side: a file that is not UTF-8, a key given twice, a number that is a
string, a boolean or not finite, and unsorted axis values are each refused on one line that
names the file and the key (or line), with exit code 2 and nothing written. Issue 23, item 7:
so is a file too long, nested too deep or with too long a list, before it can take the memory,
the stack or minutes to parse."""

from pathlib import Path

import pytest

from cylsweep.cli.main import main
from cylsweep.config import loading
from cylsweep.config.info import load_info_config
from cylsweep.config.job import load_job
from cylsweep.experiment.config import load_synth_config

ROOT = Path(__file__).resolve().parent.parent

# A tiny job: were a bad value let through, the run it starts is short.
JOB = """\
name: strict
grid:
  D: {values: [0.1]}
  A: {values: [0.5, 1.0]}
  P: {values: [0.01]}
inputs:
  - {kind: sine, amplitude: 0.01, frequency: 0.15}
  - {kind: sine, amplitude: 0.01, frequency: 0.05}
duration: {periods: 1}
samples: 20
initial_state: balanced
solver: {method: tsit5, rtol: 1.0e-8, atol: 1.0e-10, max_steps: 100000, fallback: null}
output: OUTPUT
"""

THETA = (
    "theta: {M: 14, D: 3200, L: 0.075, A_cap: 7.0e-4, A_rod: 5.4e-4, b: 5.3e8, C: 1.6e-4, "
    "P: 7.0e6}\n"
)


def _changed(old: str, new: str, text: str = JOB) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


def refused(tmp_path, capsys, text: str | bytes, command: str = "run") -> str:
    """The one line `cylsweep <command>` prints for the file `text`, after the file's path.

    Asserts exit code 2, a single stderr line without a traceback, nothing on stdout and no
    file written beside the config.
    """
    path = tmp_path / "bad.yaml"
    output = tmp_path / "out.h5"
    if isinstance(text, str):
        text = text.replace("OUTPUT", str(output)).encode()
    path.write_bytes(text)
    argv = [command, str(path), *(["-q"] if command == "run" else [])]
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert captured.out == ""
    assert [p.name for p in tmp_path.iterdir()] == ["bad.yaml"]
    prefix = f"cylsweep {command}: error: {path}: "
    assert lines[0].startswith(prefix), lines[0]
    return lines[0].removeprefix(prefix)


@pytest.mark.parametrize("command, text", [("run", JOB), ("info", THETA)])
def test_a_file_that_is_not_utf8_names_the_byte_and_its_line(tmp_path, capsys, command, text):
    latin1 = ("# first line\n# Café\n" + text).encode("latin-1")
    offset = latin1.index(b"\xe9")
    message = refused(tmp_path, capsys, latin1, command)
    assert message.startswith("not UTF-8 text"), message
    assert f"offset {offset}" in message and "line 2" in message and "UTF-8" in message


@pytest.mark.parametrize(
    "old, new, key, line",
    [
        ("samples: 20\n", "samples: 20\nsamples: 30\n", "samples", 11),
        ("P: {values: [0.01]}", "P: {values: [0.01], values: [0.02]}", "values", 5),
    ],
    ids=["block", "flow"],
)
def test_a_key_given_twice_is_refused_with_its_line(tmp_path, capsys, old, new, key, line):
    message = refused(tmp_path, capsys, _changed(old, new))
    assert message.startswith(f"line {line}: key '{key}' is given twice"), message
    assert "keep one" in message


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("samples: 20", 'samples: "20"', "samples"),
        ("samples: 20", "samples: true", "samples"),
        ("samples: 20", "samples: 20.0", "samples"),
        ("rtol: 1.0e-8", 'rtol: "1e-8"', "solver.rtol"),
        (
            "amplitude: 0.01, frequency: 0.05",
            "amplitude: '0.01', frequency: 0.05",
            "inputs.1.amplitude",
        ),
        ("periods: 1", "periods: yes", "duration.periods"),
        ("A: {values: [0.5, 1.0]}", "A: {values: [0.5, '1.0']}", "grid.A.values.1"),
    ],
    ids=["string", "boolean", "float-for-int", "solver", "input", "yes", "list-item"],
)
def test_a_number_given_as_a_string_or_boolean_is_refused(tmp_path, capsys, old, new, key):
    message = refused(tmp_path, capsys, _changed(old, new))
    assert message.startswith(f"{key}: "), message
    assert "Input should be a valid" in message


def test_a_number_is_an_int_or_a_float_in_any_yaml_spelling(tmp_path):
    text = _changed("periods: 1", "time: 20").replace("rtol: 1.0e-8", "rtol: 1e-9")
    path = tmp_path / "job.yaml"
    path.write_text(text.replace("OUTPUT", str(tmp_path / "out.h5")))
    job, _ = load_job(path)
    assert job.duration.time == 20.0 and job.solver.rtol == 1e-9


def test_every_shipped_config_still_loads():
    for name in ("quick", "paper", "smoke"):
        load_job(ROOT / "configs" / f"{name}.yaml")
    load_info_config(ROOT / "configs" / "experiment.yaml")
    load_synth_config(ROOT / "configs" / "synth.yaml")


@pytest.mark.parametrize(
    "values",
    ["[1.0, 0.5]", "[0.5, 0.5, 1.0]"],
    ids=["unsorted", "repeated"],
)
def test_axis_values_out_of_order_are_refused(tmp_path, capsys, values):
    message = refused(
        tmp_path, capsys, _changed("A: {values: [0.5, 1.0]}", f"A: {{values: {values}}}")
    )
    assert message.startswith("grid.A.values: values must increase"), message
    assert "sort them" in message


def test_a_decreasing_linspace_is_refused(tmp_path, capsys):
    text = _changed("A: {values: [0.5, 1.0]}", "A: {linspace: [1.0, 0.5], num: 2}")
    message = refused(tmp_path, capsys, text)
    assert message.startswith("grid.A: linspace must increase"), message


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("periods: 1", "time: .inf", "duration.time"),
        ("periods: 1", "time: .nan", "duration.time"),
        ("rtol: 1.0e-8", "rtol: .inf", "solver.rtol"),
        (
            "amplitude: 0.01, frequency: 0.05",
            "amplitude: -.inf, frequency: 0.05",
            "inputs.1.amplitude",
        ),
        ("D: {values: [0.1]}", "D: {values: [0.1, .inf]}", "grid.D.values.1"),
        ("initial_state: balanced", "initial_state: [0, .nan, 0.001, 0.0001]", "initial_state.1"),
    ],
    ids=["time-inf", "time-nan", "solver", "input", "axis", "initial-state"],
)
def test_a_number_that_is_not_finite_is_refused(tmp_path, capsys, old, new, key):
    message = refused(tmp_path, capsys, _changed(old, new))
    assert message.startswith(f"{key}: "), message
    assert "finite" in message


@pytest.mark.parametrize(
    "command, old, new, key",
    [
        ("run", "amplitude: 0.01, frequency: 0.05", "amplitude: 0.01", "inputs.1.frequency"),
        ("run", "frequency: 0.05}", "frequency: 0.05, phase: 1}", "inputs.1.phase"),
        ("run", "max_steps: 100000", "max_steps: 0", "solver.max_steps"),
        ("run", "fallback: null", "fallback: {after_steps: 0}", "solver.fallback.after_steps"),
        ("run", "initial_state: balanced", "initial_state: resting", "initial_state"),
        (
            "run",
            "initial_state: balanced",
            "initial_state: [0, x, 0.001, 0.0001]",
            "initial_state.1",
        ),
        ("info", "M: 14", "M: .inf", "theta.M"),
        (
            "info",
            "}\n",
            "}\ninput: {kind: sine, amplitude: .nan, frequency: 1}\n",
            "input.amplitude",
        ),
    ],
    ids=["missing", "unknown", "solver", "fallback", "state-name", "state-list", "theta", "input"],
)
def test_every_validation_error_starts_with_the_file_and_the_key(
    tmp_path, capsys, command, old, new, key
):
    text = _changed(old, new, JOB if command == "run" else THETA)
    message = refused(tmp_path, capsys, text, command)
    assert message.startswith(f"{key}: "), message


@pytest.mark.parametrize("command, text", [("run", JOB), ("info", THETA)], ids=["run", "info"])
def test_a_file_nested_too_deep_is_refused_before_it_is_built(tmp_path, capsys, command, text):
    """500 brackets in 1 kB: PyYAML builds nodes by recursion and ended in a RecursionError."""
    deep = text + "notes: " + "[" * 500 + "]" * 500 + "\n"
    message = refused(tmp_path, capsys, deep, command)
    depth, line = loading.MAX_CONFIG_DEPTH, text.count("\n") + 1
    assert message.startswith(f"line {line}: nested more than {depth} levels deep"), message


def _axis(n: int) -> str:
    return f"D: {{values: [{', '.join(f'{(k + 1) * 1e-5:.5g}' for k in range(n))}]}}"


def test_a_list_too_long_is_refused_as_it_is_parsed(tmp_path, capsys):
    most = loading.MAX_LIST_ITEMS
    message = refused(tmp_path, capsys, _changed("D: {values: [0.1]}", _axis(most + 1)))
    assert message.startswith(f"line 3: a list of more than {most:,} items;"), message
    assert "linspace or logspace with num" in message


def test_a_list_at_the_limit_loads(tmp_path):
    path = tmp_path / "job.yaml"
    path.write_text(_changed("D: {values: [0.1]}", _axis(loading.MAX_LIST_ITEMS)))
    job, _ = load_job(path)
    assert len(job.grid.D.values) == loading.MAX_LIST_ITEMS


def test_a_file_too_long_is_refused_before_it_is_parsed(tmp_path, capsys):
    """The probe's 10 MB `values` list, which took a minute to parse before any check."""
    most = loading.MAX_CONFIG_BYTES
    huge = _changed("D: {values: [0.1]}", f"D: {{values: [{', '.join(['0.1'] * 2_500_000)}]}}")
    assert len(huge) > 40 * most
    message = refused(tmp_path, capsys, huge)
    assert message.startswith(f"longer than {most // 1024} KiB, the most"), message


def test_a_result_file_whose_stored_config_is_a_bomb_is_one_line(tmp_path):
    """The job stored in a result file is read with the job file's bounds: 500 brackets there
    are one line, not a RecursionError."""
    import shutil

    import h5py

    from cli_helpers import COARSE
    from cylsweep.errors import AnalysisError
    from cylsweep.store.reader import load

    path = tmp_path / "bomb.h5"
    shutil.copyfile(COARSE, path)
    with h5py.File(path, "r+") as f:
        f.attrs["config_yaml"] = "grid: " + "[" * 500 + "]" * 500
    with pytest.raises(AnalysisError) as caught:
        load(path)
    message = str(caught.value)
    assert "\n" not in message and "stored config cannot be read" in message
    assert "nested more than 32 levels deep" in message


def test_a_copy_of_a_job_refuses_a_key_that_is_not_a_field():
    job, _ = load_job("configs/smoke.yaml")
    assert job.model_copy(update={"tile_size": 7}).tile_size == 7
    with pytest.raises(TypeError, match="JobConfig has no field tile_sise"):
        job.model_copy(update={"tile_sise": 7})
    with pytest.raises(TypeError, match="SolverSpec has no field tol"):
        job.solver.model_copy(update={"tol": 1e-6})
