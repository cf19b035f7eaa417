"""The command line's habits (issue 25): an unknown option answered with the usage of the
command it was given to, shell completion, and `-` for stdout."""

import csv
import io
import shutil
import subprocess
import sys

import pytest

from cli_helpers import COARSE, COMMANDS, cli, cli_process
from cylsweep.cli.main import main


@pytest.mark.parametrize("command", COMMANDS)
def test_an_unknown_option_gets_the_usage_of_its_command(command, capsys):
    with pytest.raises(SystemExit) as stop:
        main([command, "--no-such-option"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: cylsweep {command} ")
    assert f"cylsweep {command}: error: " in err


def test_an_unknown_option_after_complete_arguments_names_it(capsys):
    with pytest.raises(SystemExit):
        main(["fitmap", COARSE, "--colour", "red"])
    err = capsys.readouterr().err
    assert err.startswith("usage: cylsweep fitmap ")
    assert err.rstrip().endswith("cylsweep fitmap: error: unrecognized arguments: --colour red")


@pytest.mark.parametrize("shell", ["bash", "zsh"])
def test_shell_completion_offers_every_command_and_its_options(shell):
    ran = cli_process("--print-completion", shell)
    assert ran.rc == 0, ran.err
    for command in COMMANDS:
        assert command in ran.out
    for option in ("--channel", "--format", "--resume", "--print-completion"):
        assert option in ran.out
    if shell == "bash":
        syntax = subprocess.run(["bash", "-n"], input=ran.out, text=True, capture_output=True)
        assert syntax.returncode == 0, syntax.stderr


def test_completion_imports_nothing_heavy():
    code = (
        "import sys; from cylsweep.cli.main import main\n"
        "try:\n    main(['--print-completion', 'bash'])\nexcept SystemExit:\n    pass\n"
        "print([m for m in ('jax', 'matplotlib', 'h5py') if m in sys.modules], file=sys.stderr)"
    )
    ran = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert ran.stderr.strip().splitlines()[-1] == "[]"


def test_show_prints_its_csv_to_stdout_with_a_dash(tmp_path, capsys, repo_root):
    results = tmp_path / "coarse.h5"
    shutil.copy(repo_root / COARSE, results)
    point = ["--D", "0.01", "--A", "0.6", "--P", "0.01"]
    piped = cli(capsys, "show", results, *point, "-o", tmp_path / "a", "--csv", "-")
    assert piped.rc == 0, piped.err
    written = cli(capsys, "show", results, *point, "-o", tmp_path / "b", "--csv")
    assert written.rc == 0, written.err
    files = sorted((tmp_path / "b").glob("*.csv"))
    assert len(files) == 1
    # stdout holds the CSV alone, the same as the file; the summary went to stderr
    assert piped.out == files[0].read_text()
    rows = list(csv.reader(io.StringIO(piped.out)))
    assert rows[0][0] == "t_s" and len(rows[0]) == 11 and len(rows) > 2
    assert "FIT [%]" in piped.err and "FIT [%]" in written.out
    assert not list((tmp_path / "a").glob("*.csv"))  # and no CSV file
    assert sorted(p.suffix for p in (tmp_path / "a").iterdir()) == [".png"]  # PNG by default
