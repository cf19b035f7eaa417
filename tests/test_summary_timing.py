"""Honest figures for partial and resumed runs, estimates in human units, and lines that fit
logs (issue 25)."""

import json
import math
import shutil

import h5py
import pytest

from cli_helpers import COARSE
from cylsweep.analysis.summary import format_summary, summarize
from cylsweep.cli import format

POINTS = 128  # the reference file: 2 inputs x 4 x 4 x 4, all done


@pytest.fixture
def coarse(tmp_path, repo_root):
    path = tmp_path / "coarse.h5"
    shutil.copy(repo_root / COARSE, path)
    return path


def _history(path, runs):
    with h5py.File(path, "r+") as f:
        if runs is None:
            del f.attrs["run_history"]
        else:
            f.attrs["run_history"] = json.dumps(runs)


def test_a_file_whose_runs_never_finished_has_no_time_and_no_rate(coarse):
    _history(coarse, None)  # an interrupted run records nothing
    s = summarize(coarse)
    assert s["runs"] == 0 and math.isnan(s["wall_time_s"]) and math.isnan(s["trajectories_per_s"])
    assert s["points_untimed"] == POINTS
    text = format_summary(s)
    assert "nan" not in text
    assert "time not recorded: no run on this file has finished" in text
    assert f"{POINTS} points solved by an interrupted run" in text


def test_a_resumed_run_is_rated_on_what_it_solved(coarse):
    # the first run was interrupted after 100 points; the resume solved 28 in 2 s
    _history(coarse, [{"points": 28, "wall_s": 2.0, "resumed": True}])
    s = summarize(coarse)
    assert s["trajectories_per_s"] == pytest.approx(2 * 28 / 2.0)  # not 2 x 128 / 2 s
    assert (s["runs"], s["wall_time_s"], s["points_untimed"]) == (1, 2.0, 100)
    line = format_summary(s).splitlines()[1]
    assert line == (
        "  2.0 s in 1 run, 28 trajectories/s; "
        "100 points solved by an interrupted run, whose time is not recorded"
    )
    _history(coarse, [{"points": 100, "wall_s": 6.0}, {"points": 28, "wall_s": 2.0}])
    s = summarize(coarse)
    assert s["trajectories_per_s"] == pytest.approx(2 * 128 / 8.0) and s["points_untimed"] == 0
    assert format_summary(s).splitlines()[1] == "  8.0 s in 2 runs, 32 trajectories/s"


def test_the_fit_table_is_aligned(coarse):
    s = summarize(coarse)
    lines = format_summary(s).splitlines()
    table = lines[next(k for k, x in enumerate(lines) if x.lstrip().startswith("FIT [%]")) :]
    assert len(table) == 7  # the header, five channels and min
    header = table[0]
    end = header.index("median") + len("median")  # right-aligned under its header
    for name, line in zip(["s", "v", "p_cap", "p_rod", "f", "min"], table[1:], strict=True):
        median = f"{s['fit'][name]['median']:.3f}"
        assert line[end - len(median) : end] == median and line[end] == " ", line
        assert line[header.index("where") :].startswith(str(s["fit"][name]["where"]["input"]))


def test_the_dry_run_speaks_in_human_units():
    text = format.dry_run(
        {
            "grid": [2, 12, 12, 12],
            "file_bytes_uncompressed": 138548352,
            "memory_bytes": 1565285024,
            "estimated_run_s": 9.8621055600006,
            "estimated_run_error_s": 74.2,
            "estimated_compile_s": 185.4,
        }
    )
    assert text.splitlines() == [
        "grid                       2 x 12 x 12 x 12",
        "file size at most          132.1 MB",
        "memory                     1.5 GB",
        "estimated run              9.9 s ± 1 min 14 s",
        "loading kernels            3 min 05 s",
    ]


def test_a_long_note_stays_one_line_in_a_log(capfd):
    from cylsweep.cli.progress import TerminalBar

    note = "loading the pair kernel (dopri8, group) from the kernel store; " * 3
    progress = TerminalBar()  # stderr is a pipe here, as in a log
    progress.stage(note.strip())
    progress.stop()
    err = capfd.readouterr().err
    assert note.strip() in err.splitlines()
