"""No writer replaces what it should not, and a failed write leaves nothing behind.

`synth` refuses any existing file at -o without --overwrite, `identify` an earlier
identified.yaml or identify.json; `validate` and the analysis commands replace their own
earlier outputs and refuse other files at those names. Every refusal is one line naming the
file, exit code 2, before any work: the existing file is unchanged and nothing is added.
The commands run in this process on the committed reference result (results/reference/
coarse.h5) and the shipped example data; where a command would solve, the solve is replaced
by a stub, since these tests are about files, not about numbers.
"""

from __future__ import annotations

import errno
import gzip
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from cli_helpers import COARSE, CROSSVAL, SYNTH, cli
from cylsweep.analysis.html import Page
from cylsweep.analysis.report import REPORT_MARKERS
from cylsweep.errors import ExperimentError
from cylsweep.experiment import data, synth
from cylsweep.plumbing.outputs import foreign_reason, replacing, writing_into


def snapshot(directory: Path) -> dict[str, bytes | None]:
    """Every path under `directory` with its bytes (None for a directory)."""
    return {
        str(p.relative_to(directory)): None if p.is_dir() else p.read_bytes()
        for p in sorted(directory.rglob("*"))
    }


def refused(capsys, directory: Path, *args) -> str:
    """Run a command that must refuse: exit 2, one line, `directory` exactly as before."""
    before = snapshot(directory)
    rc, out, err = cli(capsys, *args)
    lines = err.strip().splitlines()
    assert rc == 2, (out, err)
    assert len(lines) == 1, err
    assert lines[0].startswith(f"cylsweep {args[0]}: error: ")
    assert snapshot(directory) == before
    return lines[0]


def small_measurement(n: int = 40) -> data.Measurement:
    t = np.arange(n) * 1e-3
    return data.Measurement(
        time=t,
        u=1e-5 * np.sin(t),
        s=1e-3 * t,
        p_cap=np.full(n, 3e6),
        p_rod=np.full(n, 4e6),
        p_supply=np.full(n, 7e6),
        source="test",
    )


# --- synth -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["result.h5", "data.csv.gz", "data.csv"])
def test_synth_refuses_to_replace_an_existing_file(capsys, tmp_path, repo_root, name):
    target = tmp_path / name
    shutil.copy(repo_root / COARSE, target)  # e.g. a sweep result under the data file's name
    line = refused(capsys, tmp_path, "synth", repo_root / SYNTH, "-o", target)
    assert str(target) in line and "--overwrite" in line


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_synth_refuses_a_directory(capsys, tmp_path, repo_root, overwrite):
    target = tmp_path / "taken"
    target.mkdir()
    line = refused(capsys, tmp_path, "synth", repo_root / SYNTH, "-o", target, *overwrite)
    assert f"{target} is a directory" in line


def test_synth_with_overwrite_replaces_the_file(capsys, tmp_path, repo_root, monkeypatch):
    measurement = small_measurement()
    monkeypatch.setattr(synth, "generate", lambda cfg, name: measurement)
    target = tmp_path / "data.csv.gz"
    target.write_bytes(b"old contents\n")
    rc, _, err = cli(capsys, "synth", repo_root / SYNTH, "-o", target, "--overwrite")
    assert rc == 0, err
    assert [p.name for p in tmp_path.iterdir()] == ["data.csv.gz"]  # no temporary file left
    assert gzip.decompress(target.read_bytes()).startswith(b"# synthetic experiment")
    np.testing.assert_allclose(data.load(target).s, measurement.s, rtol=1e-11)


@pytest.mark.parametrize("name", ["data.h5", "data.csv.gz"])
def test_a_failing_synth_write_leaves_neither_a_file_nor_a_directory(
    capsys, tmp_path, repo_root, monkeypatch, name
):
    monkeypatch.setattr(synth, "generate", lambda cfg, name: small_measurement())

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(h5py.Group, "create_dataset", full)
    monkeypatch.setattr(gzip.GzipFile, "write", full)
    target = tmp_path / "new" / "sub" / name
    line = refused(capsys, tmp_path, "synth", repo_root / SYNTH, "-o", target)
    assert str(target) in line and "No space left on device" in line
    assert list(tmp_path.iterdir()) == []


def test_data_write_keeps_the_old_file_when_it_fails(tmp_path, monkeypatch):
    target = tmp_path / "data.h5"
    data.write(small_measurement(), target)
    before = target.read_bytes()

    def fail(*args, **kwargs):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(h5py.Group, "create_dataset", fail)
    with pytest.raises(RuntimeError):
        data.write(small_measurement(50), target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["data.h5"]


# --- identify and validate -------------------------------------------------------------------


@pytest.mark.parametrize("existing", ["identified.yaml", "identify.json"])
def test_identify_refuses_to_replace_an_earlier_identification(
    capsys, tmp_path, repo_root, existing
):
    (tmp_path / existing).write_text("theta: {M: 1}  # edited by hand\n")
    line = refused(
        capsys,
        tmp_path,
        "identify",
        repo_root / SYNTH,
        "--data",
        repo_root / CROSSVAL,
        "-o",
        tmp_path,
    )
    assert str(tmp_path / existing) in line and "--overwrite" in line


@pytest.mark.parametrize(
    "name, contents",
    [
        ("validation.json", b'{"my": "notes"}\n'),
        ("validation.png", b"not a picture\n"),
        ("validation.svg", b"plain text\n"),
    ],
)
def test_validate_refuses_to_replace_a_file_it_did_not_write(
    capsys, tmp_path, repo_root, name, contents
):
    (tmp_path / name).write_bytes(contents)
    args = ["validate", repo_root / SYNTH, "--data", repo_root / CROSSVAL, "-o", tmp_path]
    line = refused(capsys, tmp_path, *args)
    assert str(tmp_path / name) in line and "--overwrite" in line


# --- the analysis commands -------------------------------------------------------------------


ANALYSIS = {
    "fitmap": "fitmap_min_input1.png",
    "worst": "worst_min_responses.svg",
    "certify": "certificate.json",
    "report": "fitmap_summary.txt",
}


@pytest.mark.parametrize("command", list(ANALYSIS))
@pytest.mark.parametrize("foreign", ["output name", "certificate.json"])
def test_analysis_refuses_to_replace_a_file_it_did_not_write(
    capsys, tmp_path, repo_root, command, foreign
):
    out = tmp_path / "out"
    out.mkdir()
    name = ANALYSIS[command] if foreign == "output name" else foreign
    (out / name).write_text("a file of the user's\n")
    args = ["-o", out / "report.html"] if command == "report" else ["-o", out, "--sample", 1]
    line = refused(capsys, tmp_path, command, repo_root / COARSE, *args)
    assert str(out / name) in line and "--overwrite" in line
    assert f"not an output of `cylsweep {command}`" in line


def test_report_refuses_to_replace_a_page_that_is_not_a_report(capsys, tmp_path, repo_root):
    page = tmp_path / "index.html"
    page.write_text("<!DOCTYPE html><title>my notes</title>\n")
    line = refused(capsys, tmp_path, "report", repo_root / COARSE, "-o", page)
    assert str(page) in line and "--overwrite" in line


def test_own_outputs_are_told_from_other_files(tmp_path):
    def reason(name: str, contents: bytes, markers=()) -> str | None:
        path = tmp_path / name
        path.write_bytes(contents)
        return foreign_reason(path, markers)

    assert foreign_reason(tmp_path / "absent.json", ("key",)) is None
    assert reason("a.png", b"\x89PNG\r\n\x1a\n....") is None
    assert reason("a.png", b"GIF89a") == "not a PNG image"
    assert reason("a.svg", b'<?xml version="1.0"?>\n<svg xmlns="x">') is None
    assert reason("a.svg", b"<html>") == "not an SVG drawing"
    assert reason("c.json", json.dumps({"key": 1, "value": 2}).encode(), ("key", "value")) is None
    assert reason("c.json", b'{"key": 1}', ("key", "value")) is not None
    assert reason("c.json", b"[1, 2]", ("key",)) is not None
    assert reason("c.json", b"{broken", ("key",)).startswith("unreadable")
    report = Page("cylsweep report: <job>").render().encode()
    assert reason("r.html", report, REPORT_MARKERS) is None
    assert reason("r.html", b"<title>notes</title>", REPORT_MARKERS) is not None
    (tmp_path / "d.png").mkdir()
    assert foreign_reason(tmp_path / "d.png") == "a directory"


# --- the building blocks ---------------------------------------------------------------------


def test_replacing_removes_its_temporary_file_on_failure(tmp_path):
    target = tmp_path / "kept.txt"
    target.write_text("old\n")
    with pytest.raises(KeyboardInterrupt), replacing(target) as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["kept.txt"]
    with replacing(target) as tmp:
        tmp.write_text("new\n")
    assert target.read_text() == "new\n" and len(list(tmp_path.iterdir())) == 1


def test_writing_into_removes_only_the_empty_directories_it_created(tmp_path):
    (tmp_path / "a").mkdir()
    new = tmp_path / "a" / "b" / "c"
    with (
        pytest.raises(ExperimentError, match=r"c/f: cannot write \(Permission denied\)"),
        writing_into(new, ExperimentError),
    ):
        new.mkdir(parents=True)
        raise OSError(errno.EACCES, "Permission denied", str(new / "f"))
    assert [p.name for p in tmp_path.iterdir()] == ["a"]
    assert list((tmp_path / "a").iterdir()) == []
    with pytest.raises(ValueError), writing_into(tmp_path / "x" / "y", ExperimentError):
        (tmp_path / "x" / "y").mkdir(parents=True)
        (tmp_path / "x" / "keep.txt").write_text("written\n")
        raise ValueError("boom")
    assert (tmp_path / "x" / "keep.txt").exists() and not (tmp_path / "x" / "y").exists()
