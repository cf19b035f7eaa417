"""Every command's --help renders (argparse formats help strings with %, so a bare % breaks it)."""

from __future__ import annotations

import pytest

from cli_helpers import COMMANDS
from cylsweep.cli.main import main
from cylsweep.cli.parser import build_parser


def test_the_parser_knows_every_command():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert sorted(sub.choices) == sorted(COMMANDS)


@pytest.mark.parametrize("argv", [[], *([c] for c in COMMANDS)])
def test_help_renders(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: cylsweep")
