"""Bad data and result files: one line naming the file and what is wrong, exit code 2, nothing
written; and text from files in figure titles is shown as written.

Measured-data HDF5 files are built here; result files are copies of the committed reference
result (results/reference/coarse.h5), damaged or edited. Nothing here solves a model: the
refusals come before any solve, and where a command would solve (validate, the certificate)
the solve is replaced by a stub.
"""

from __future__ import annotations

import errno
import gzip
import re
import shutil
import tracemalloc
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import matplotlib.figure
import numpy as np
import pytest

from cli_helpers import COARSE, CROSSVAL, SYNTH, cli
from cylsweep.analysis import certificate, fitmap
from cylsweep.errors import ExperimentError
from cylsweep.experiment import data
from cylsweep.experiment import validate as validation
from cylsweep.plumbing.figures import save
from cylsweep.solve.status import Status
from cylsweep.store.reader import load


def one_line_refusal(capsys, directory: Path, *args) -> str:
    """Exit 2, one stderr line, and `directory` holds exactly what it held before."""
    before = sorted(str(p) for p in directory.rglob("*"))
    rc, out, err = cli(capsys, *args)
    lines = err.strip().splitlines()
    assert rc == 2, (out, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith(f"cylsweep {args[0]}: error: ")
    assert sorted(str(p) for p in directory.rglob("*")) == before
    return lines[0]


# --- measured data in HDF5 -------------------------------------------------------------------


def measured_h5(path: Path, replace_u=None) -> Path:
    """A valid measured-data file, with its `u` dataset replaced by `replace_u(file)`."""
    m = data.load(Path(__file__).resolve().parent.parent / CROSSVAL)
    data.write(m, path)
    if replace_u is not None:
        with h5py.File(path, "r+") as f:
            del f["u"]
            replace_u(f)
    return path


def _strings(f):
    f["u"] = np.array([b"1.0e-6"] * 2001)
    f["u"].attrs["units"] = "m"


def _records(f):
    f["u"] = np.zeros(2001, dtype=[("a", float), ("b", float)])
    f["u"].attrs["units"] = "m"


def _dangling(f):
    f["u"] = h5py.SoftLink("/spool/u")


def _group(f):
    f.create_group("u")


def _huge(f):
    """10^11 samples declared, none written: the file stays small."""
    f.create_dataset("u", shape=(10**11,), dtype=float, chunks=(1 << 16,))
    f["u"].attrs["units"] = "m"


def _huge_2d(f):
    f.create_dataset("u", shape=(10**6, 10**6), dtype=float, chunks=(256, 256))
    f["u"].attrs["units"] = "m"


BAD_DATASETS = {
    "huge": (_huge, "dataset u declares 100,000,000,000 samples, more than the 100,000,000"),
    "huge 2-D": (_huge_2d, "dataset u must be 1-D, has (1000000, 1000000)"),
    "string column": (_strings, "dataset u holds strings, not real numbers"),
    "records": (_records, "dataset u holds records, not real numbers"),
    "dangling soft link": (_dangling, "dataset u is a soft link to /spool/u, which does not exist"),
    "group": (_group, "u is a group, not a dataset"),
}


@pytest.mark.parametrize("kind", list(BAD_DATASETS))
def test_bad_dataset_in_measured_data_is_refused_in_one_line(capsys, tmp_path, repo_root, kind):
    make, message = BAD_DATASETS[kind]
    path = measured_h5(tmp_path / "rig.h5", make)
    out = tmp_path / "out"
    line = one_line_refusal(
        capsys, tmp_path, "validate", repo_root / SYNTH, "--data", path, "-o", out
    )
    assert f"{path}: {message}" in line


@pytest.mark.parametrize("command", ["validate", "identify"])
def test_an_external_link_is_refused_not_followed(capsys, tmp_path, repo_root, command):
    """The link's target is a valid dataset: the file would load if the link were followed."""
    good = measured_h5(tmp_path / "elsewhere.h5")
    path = measured_h5(
        tmp_path / "rig.h5", lambda f: f.__setitem__("u", h5py.ExternalLink(good.name, "/u"))
    )
    line = one_line_refusal(
        capsys, tmp_path, command, repo_root / SYNTH, "--data", path, "-o", tmp_path / "out"
    )
    assert f"{path}: dataset u is an external link to /u in elsewhere.h5" in line
    assert "not followed" in line


# --- bounds of measured data, and byte-order marks ---------------------------------------------


def measured_csv(path: Path, prefix: bytes = b"") -> Path:
    """The committed cross-validation data as a CSV file (gzipped for a .gz name) that starts
    with `prefix` and then the header row, as a spreadsheet writes it."""
    text = gzip.decompress((Path(__file__).resolve().parent.parent / CROSSVAL).read_bytes())
    payload = prefix + text.partition(b"\n")[2]  # without the comment line
    path.write_bytes(gzip.compress(payload, mtime=0) if path.suffix == ".gz" else payload)
    return path


def gzip_bomb(path: Path, mebibytes: int) -> Path:
    """A .csv.gz of a header and `mebibytes` MiB of `0,0,0,0,0` rows, 2 kB per MiB: one
    compressed MiB repeated (a gzip file may be a sequence of members)."""
    block = gzip.compress(b"0,0,0,0,0\n" * 104_858)
    path.write_bytes(gzip.compress(b"time,u,s,p_cap,p_rod\ns,m,m,Pa,Pa\n") + block * mebibytes)
    return path


def test_a_gzip_bomb_is_refused_in_one_line(capsys, tmp_path, repo_root):
    path = gzip_bomb(tmp_path / "rig.csv.gz", 32)
    assert path.stat().st_size < 100_000
    line = one_line_refusal(
        capsys, tmp_path, "validate", repo_root / SYNTH, "--data", path, "-o", tmp_path / "out"
    )
    assert f"{path}: expands more than {data.MAX_GZIP_RATIO}-fold" in line
    assert "check the file" in line


def test_a_gzip_bomb_is_refused_before_it_takes_memory(tmp_path):
    """Read through the decompressor, the first MiB of text gives the bomb away: the reader
    never holds more than a few MiB (the old one held every row of a 1.2 GB bomb, as strings)."""
    path = gzip_bomb(tmp_path / "rig.csv.gz", 32)
    tracemalloc.start()
    try:
        with pytest.raises(ExperimentError, match="expands more than"):
            data.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, peak


@pytest.mark.parametrize(
    "limit, value, message",
    [
        ("MAX_SAMPLES", 1000, "line 1003: more than 1,000 samples, the most a file may hold"),
        ("MAX_CSV_BYTES", 100_000, "a CSV file may hold; write the data as HDF5"),
    ],
)
@pytest.mark.parametrize("name", ["rig.csv", "rig.csv.gz"])
def test_a_csv_file_is_bounded_as_it_is_read(tmp_path, monkeypatch, name, limit, value, message):
    path = measured_csv(tmp_path / name)
    data.load(path)
    monkeypatch.setattr(data, limit, value)
    with pytest.raises(ExperimentError, match=re.escape(message)):
        data.load(path)


def test_an_hdf5_file_is_bounded_before_it_is_read(tmp_path, monkeypatch):
    path = measured_h5(tmp_path / "rig.h5")
    monkeypatch.setattr(data, "MAX_SAMPLES", 1000)
    with pytest.raises(ExperimentError, match="dataset time declares 2,001 samples, more than"):
        data.load(path)


def test_a_line_too_long_is_refused_without_reading_it_whole(tmp_path):
    path = measured_csv(tmp_path / "rig.csv", prefix=b"# " + b"x" * data.MAX_LINE_CHARS + b"\n")
    with pytest.raises(ExperimentError, match=f"line 1 is longer than {data.MAX_LINE_CHARS} "):
        data.load(path)


@pytest.mark.parametrize("name", ["rig.csv", "rig.csv.gz"])
def test_a_csv_file_with_a_byte_order_mark_reads_as_without(tmp_path, name):
    """What a spreadsheet's "CSV UTF-8" writes: the same data as the file without the mark."""
    plain = data.load(measured_csv(tmp_path / f"plain_{name}"))
    marked = data.load(measured_csv(tmp_path / name, prefix="\ufeff".encode()))
    for column, values in plain.columns.items():
        np.testing.assert_array_equal(marked.columns[column], values)
    assert marked.columns.keys() == plain.columns.keys()


@pytest.mark.parametrize(
    "prefix, shown",
    [("\ufeff\ufeff", "'\\ufefftime'"), ("\u200b", "'\\u200btime'")],
    ids=["two byte-order marks", "zero-width space"],
)
def test_a_character_that_does_not_show_is_shown_in_the_refusal(tmp_path, prefix, shown):
    path = measured_csv(tmp_path / "rig.csv", prefix=prefix.encode())
    with pytest.raises(ExperimentError, match="missing column time ") as caught:
        data.load(path)
    assert f"found: {shown}, u, s, p_cap" in str(caught.value)


# --- damaged result files --------------------------------------------------------------------


def zeroed(source: Path, target: Path, start: float, stop: float) -> Path:
    """A copy of `source`, its bytes from `start` to `stop` (fractions of its size) zeroed."""
    raw = bytearray(source.read_bytes())
    a, b = int(len(raw) * start), int(len(raw) * stop)
    raw[a:b] = bytes(b - a)
    target.write_bytes(raw)
    return target


COMMANDS = ("fitmap", "worst", "certify", "report")
#: Windows that hit different structures of the reference file (symbol table, B-trees, heaps).
WINDOWS = ((0.3, 0.7), (0.45, 0.55), (0.1, 0.2), (0.2, 0.3))


@pytest.mark.parametrize("window", WINDOWS, ids=lambda w: f"{w[0]}-{w[1]}")
@pytest.mark.parametrize("command", COMMANDS)
def test_a_zeroed_result_file_is_refused_in_one_line(
    capsys, tmp_path, repo_root, monkeypatch, command, window
):
    results = zeroed(repo_root / COARSE, tmp_path / "sweep.h5", *window)
    assert results.stat().st_size == (repo_root / COARSE).stat().st_size
    monkeypatch.chdir(tmp_path)  # the default output directory would be here
    out = tmp_path / "out"
    args = ["-o", out / "report.html"] if command == "report" else ["-o", out, "--sample", 1]
    line = one_line_refusal(capsys, tmp_path, command, results, *args)
    assert f"{results} is damaged or not a cylsweep result: " in line
    assert line.endswith("; rerun the sweep")


def _copy(repo_root: Path, target: Path, edit) -> Path:
    shutil.copy(repo_root / COARSE, target)
    with h5py.File(target, "r+") as f:
        edit(f)
    return target


def _bad_status(f):
    status = f["status"][...]
    status[0, 0, 0, 0, 0] = 77
    f["status"][...] = status


def _fit_of_another_shape(f):
    del f["fit"]
    f["fit"] = np.zeros((2, 4, 4, 4, 3))


@pytest.mark.parametrize(
    "edit, message",
    [
        (_bad_status, "status holds codes no solve ends with"),
        (_fit_of_another_shape, "fit has shape"),
    ],
)
def test_inconsistent_result_file_is_refused_as_damaged(capsys, tmp_path, repo_root, edit, message):
    results = _copy(repo_root, tmp_path / "sweep.h5", edit)
    line = one_line_refusal(capsys, tmp_path, "certify", results, "-o", tmp_path / "out")
    assert f"{results} is damaged or not a cylsweep result: {message}" in line


# --- a partial result file -------------------------------------------------------------------


def _partial(f):
    done = f["done"][...]
    done[1] = 0  # the second input not started
    done[0, 0] = 0  # and the first 16 points of the first
    f["done"][...] = done


def test_fitmap_of_a_partial_file_says_how_many_points_are_done(
    capsys, tmp_path, repo_root, monkeypatch
):
    results = _copy(repo_root, tmp_path / "partial.h5", _partial)
    done, total = 64 - 16, 2 * 4**3
    text = fitmap.format_summary(fitmap.summary(load(results)))
    assert f"{done} of {total} points done: a partial sweep" in text
    complete = fitmap.format_summary(fitmap.summary(load(repo_root / COARSE)))
    assert f"{total} of {total} points done" in complete and "partial" not in complete

    # Through the command, with the certificate's solves and the drawing left out (slow, and
    # covered by test_analysis_cli.py).
    monkeypatch.setattr(certificate, "certify", lambda *a, **k: {"uncertainty": 0.01})
    monkeypatch.setattr(fitmap, "write_maps", lambda *a, **k: [])
    rc, out, err = cli(capsys, "fitmap", results, "-o", tmp_path / "out", "--sample", 1)
    assert rc == 0, err
    assert f"{done} of {total} points done: a partial sweep" in out
    stored = (tmp_path / "out" / "fitmap_summary.txt").read_text()
    assert f"{done} of {total} points done" in stored


# --- text of files in figures ----------------------------------------------------------------

NAME = "run_$^$ 50%.csv.gz"  # an invalid mathtext expression between the dollars


def _svg_text(path: Path) -> str:
    return " ".join("".join(e.itertext()) for e in ET.parse(path).getroot().iter())


@pytest.fixture
def no_solves(monkeypatch):
    """validate's two model runs replaced by the measurement itself (a perfect model)."""

    def run_model(model, theta, m, x0):
        outputs = validation.measured_outputs(m, theta)
        return validation.ModelRun(model, outputs, float(m.time[-1]), Status.COMPLETED, 1)

    monkeypatch.setattr(validation, "run_model", run_model)


def test_a_dollar_in_the_data_file_name_is_shown_as_written(capsys, tmp_path, repo_root, no_solves):
    path = tmp_path / NAME
    shutil.copy(repo_root / CROSSVAL, path)
    out = tmp_path / "out"
    rc, _, err = cli(capsys, "validate", repo_root / SYNTH, "--data", path, "-o", out)
    assert rc == 0, err
    assert f"{NAME}: experiment (red) vs. models (black)" in _svg_text(out / "validation.svg")


def test_a_failed_figure_write_leaves_no_directory_and_no_temporary_file(
    capsys, tmp_path, repo_root, monkeypatch, no_solves
):
    def full(self, fname, **kwargs):
        Path(fname).write_bytes(b"half a figure")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    out = tmp_path / "new" / "out"
    line = one_line_refusal(
        capsys, tmp_path, "validate", repo_root / SYNTH, "--data", repo_root / CROSSVAL, "-o", out
    )
    assert f"{out / 'validation.png'}: cannot write (No space left on device)" in line
    assert list(tmp_path.iterdir()) == []


def test_text_from_the_result_file_in_fitmap_titles_is_shown_as_written(tmp_path, repo_root):
    rf = load(repo_root / COARSE)
    rf.attrs["fit_candidate"] = "proposed $^$"
    fig = fitmap.draw(rf, 0, "min", fitmap.colour_norm(rf), "uncertainty")
    svg = save(fig, tmp_path / "map")[1]
    assert "FIT of proposed $^$ vs" in _svg_text(svg)
