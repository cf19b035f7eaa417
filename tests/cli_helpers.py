"""Shipped inputs and a call of `cylsweep` in this process, for the refusal tests."""

from cylsweep.cli import main

SYNTH = "configs/synth.yaml"
COARSE = "results/reference/coarse.h5"
CROSSVAL = "results/experiment/crossval.csv.gz"


def cli(capsys, *args):
    """`cylsweep *args` here: (exit code, stdout, stderr) of this call alone."""
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err
