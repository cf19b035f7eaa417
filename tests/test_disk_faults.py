"""Fault injection on the result file: a full disk at each moment of a run, an interrupted
`--overwrite`, a second writer, damaged files. Each test asserts the one-line error, the exit
code, and that no finished point was lost: the file resumed afterwards equals an uninterrupted
run, bit for bit.

The full disk is a small tmpfs (the tests run as root in CI). Where no tmpfs can be mounted,
the free-space check is fed a full disk instead, and the tests of a write that meets a really
full disk are skipped with that reason.
"""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from cli_helpers import ENV, cli_process
from cylsweep.cli import main as cli
from sweep_helpers import (
    KILL_JOB,
    RESULT_ARRAYS,
    assert_same_results,
    done_count,
    read_arrays,
    write_job,
)

HERE = Path(__file__).parent
#: Every point's results, its `done` mark and its trajectories: a resumed file equals an
#: uninterrupted run in all of them.
KEYS = (*RESULT_ARRAYS, "trajectories")
#: Tiles (one point each) written before the disk fills.
BEFORE = 5


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    directory = tmp_path_factory.mktemp("uninterrupted")
    job = write_job(directory, "kill", **KILL_JOB)
    assert cli.main(["run", str(job), "-q"]) == 0
    return read_arrays(directory / "kill.h5", KEYS)


@pytest.fixture
def disk(tmp_path):
    """A 40 MB tmpfs (the run's reserve is 32 MB of it), or None where none can be mounted."""
    mount = tmp_path / "disk"
    mount.mkdir()
    tool = shutil.which("mount")
    if os.geteuid() != 0 or tool is None:
        yield None
        return
    made = subprocess.run(
        [tool, "-t", "tmpfs", "-o", "size=40m", "tmpfs", str(mount)], capture_output=True
    )
    if made.returncode != 0:
        yield None
        return
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def _faulted(job, when, n, *, check=True, fake=False, extra=()):
    """`cylsweep run job` in a subprocess with the disk filled at (`when`, `n`)."""
    ballast = job.parent / "ballast"
    args = [sys.executable, str(HERE / "fault_run.py"), str(ballast), when, str(n)]
    if fake:
        args.append("--fake-full")
    if not check:
        args.append("--no-check")
    command = [*args, "--", "run", str(job), "-q", *extra]
    out = subprocess.run(command, capture_output=True, text=True, env=ENV)
    ballast.unlink(missing_ok=True)  # the space is freed
    return out


def _one_line(out, *words):
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr[-3000:]
    for word in words:
        assert word in lines[0], lines[0]
    assert "Traceback" not in out.stderr
    return lines[0]


CASES = {
    # The check before a tile sees the full disk: nothing is written after it.
    "before_a_tile": ("tile", BEFORE, True, BEFORE),
    # The check passes (disabled) and the tile's data writes meet the full disk.
    "during_a_tile": ("tile", BEFORE, False, BEFORE),
    # The disk fills just before the flush of a tile's data: HDF5's caches hold it.
    "data_flush": ("flush", 2 * BEFORE + 2, False, BEFORE),
    # ... and just before the flush of its `done` mark.
    "done_flush": ("flush", 2 * BEFORE + 3, False, BEFORE),
}


@pytest.mark.parametrize("case", list(CASES))
def test_full_disk_stops_in_one_line_and_resume_equals_an_uninterrupted_run(
    case, disk, reference, tmp_path
):
    when, n, check, at_least = CASES[case]
    if disk is None and not check:
        pytest.skip("no tmpfs can be mounted here, so no write can meet a really full disk")
    job = write_job(disk or tmp_path, "kill", **KILL_JOB)
    out = _faulted(job, when, n, check=check, fake=disk is None)
    assert out.returncode == 2, out.stderr[-3000:]
    line = _one_line(out, str(job.with_suffix(".h5")), "--resume", "of 18 points done are safe")
    assert "disk" in line
    output = job.with_suffix(".h5")
    done = done_count(output)
    assert at_least <= done < 18
    partly = read_arrays(output, KEYS)
    mask = partly["done"].astype(bool)
    # the done points are already final
    assert_same_results(partly, reference, keys=("fit", "t_fit", "solver_pass"), where=mask)
    assert not (output.parent / ".kill.h5.reserve").exists()
    assert cli.main(["run", str(job), "-q", "--resume"]) == 0
    assert_same_results(read_arrays(output, KEYS), reference, keys=KEYS)


def test_a_disk_too_small_for_the_job_is_refused_before_any_file(disk, tmp_path, capsys):
    if disk is None:
        pytest.skip("no tmpfs can be mounted here")
    job = write_job(disk, "big", **{**KILL_JOB, "samples": 200000})
    assert cli.main(["run", str(job), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--max-disk" in err[0] and "free" in err[0]
    assert sorted(p.name for p in disk.iterdir()) == ["big.yaml"]


def test_interrupted_overwrite_leaves_the_old_file_and_resume_finishes_the_new_one(
    reference, tmp_path
):
    job = write_job(tmp_path, "kill", **KILL_JOB)
    output = job.with_suffix(".h5")
    assert cli.main(["run", str(job), "-q"]) == 0
    before = output.read_bytes()
    partial = output.with_name("kill.h5.partial")
    out = _faulted(job, "kill", BEFORE, extra=["--overwrite"])
    assert out.returncode == -signal.SIGKILL, out.stderr[-3000:]
    assert output.read_bytes() == before
    assert done_count(partial) == BEFORE
    assert partial.exists()
    assert cli.main(["run", str(job), "-q"]) == 2  # neither --resume nor --overwrite: refused
    assert cli.main(["run", str(job), "-q", "--resume"]) == 0
    assert not partial.exists()
    assert_same_results(read_arrays(output, KEYS), reference, keys=KEYS)


def _hold(path, mode):
    """Another process with `path` open in `mode` (h5py), until it is killed."""
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time, h5py; f = h5py.File(sys.argv[1], sys.argv[2]);"
            " print('open', flush=True); time.sleep(600)",
            str(path),
            mode,
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "open"
    return holder


@pytest.mark.parametrize("flag", ["--overwrite", "--resume"])
def test_a_file_held_by_another_writer_is_refused_and_left_alone(flag, tmp_path, capsys):
    job = write_job(tmp_path, "kill", **KILL_JOB)
    output = job.with_suffix(".h5")
    assert cli.main(["run", str(job), "-q"]) == 0
    capsys.readouterr()
    holder = _hold(output, "r+")
    try:
        before = output.read_bytes()  # as the other writer holds it
        assert cli.main(["run", str(job), "-q", flag]) == 2
        after = output.read_bytes()
    finally:
        holder.kill()
        holder.wait()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "open in another process" in err[0], err
    assert "--overwrite" not in err[0]
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kill.h5", "kill.yaml"]


def _damage(path, how):
    if how == "zeroed_middle":  # the bytes of a chunk of `fit`, in the middle of the file
        with h5py.File(path, "r") as f:
            chunk = f["fit"].id.get_chunk_info(f["fit"].id.get_num_chunks() // 2)
        start, size = chunk.byte_offset, chunk.size
    data = bytearray(path.read_bytes())
    if how == "zeroed_middle":
        data[start : start + size] = bytes(size)
    elif how == "truncated":
        data = data[: len(data) // 2]
    elif how == "zeroed_start":
        data[:4096] = bytes(4096)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("how", ["zeroed_middle", "truncated", "zeroed_start"])
def test_resume_of_a_damaged_file_is_one_line_and_changes_no_byte(how, tmp_path, capsys):
    job = write_job(tmp_path, "kill", **KILL_JOB)
    output = job.with_suffix(".h5")
    assert cli.main(["run", str(job), "-q"]) == 0
    _damage(output, how)
    before = output.read_bytes()
    capsys.readouterr()
    assert cli.main(["run", str(job), "-q", "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(output) in err[0] and "--overwrite" in err[0], err
    assert output.read_bytes() == before


def test_a_refused_resume_changes_no_byte(tmp_path, capsys):
    job = write_job(tmp_path, "kill", **KILL_JOB)
    output = job.with_suffix(".h5")
    assert cli.main(["run", str(job), "-q"]) == 0
    before = output.read_bytes()
    other = write_job(tmp_path, "kill", **{**KILL_JOB, "samples": 121})
    capsys.readouterr()
    assert cli.main(["run", str(other), "-q", "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different config" in err[0]
    assert output.read_bytes() == before


HANG = """
import sys, time
from cylsweep.cli import main as cli
from cylsweep.store import writer as store
from cylsweep.analysis import results
results._read = store._check_whole = lambda *args: time.sleep(600)  # a loop inside HDF5
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("command", ["fitmap", "resume"])
def test_a_reader_that_never_returns_ends_in_one_line(command, tmp_path, repo_root):
    if command == "resume":
        job = write_job(tmp_path, "kill", **KILL_JOB)
        assert cli.main(["run", str(job), "-q"]) == 0
        args = ["run", str(job), "-q", "--resume"]
    else:
        args = ["fitmap", str(repo_root / "results/reference/coarse.h5"), "-o", str(tmp_path)]
    out = subprocess.run(
        [sys.executable, "-c", HANG, *args],
        capture_output=True,
        text=True,
        env={**ENV, "CYLSWEEP_OPEN_TIMEOUT": "3"},
        timeout=300,
    )
    assert out.returncode == 2, out.stderr[-2000:]
    line = _one_line(out, "did not finish in 3 s", "damaged")
    assert line.startswith(f"cylsweep {args[0]}: error:")


@pytest.mark.parametrize("planted", ["symlink", "fifo", "directory"])
def test_something_planted_at_the_reserve_name_is_refused_and_its_target_untouched(
    planted, tmp_path
):
    """The reserve `.NAME.reserve` is never opened through what stands at its name: a link
    there would have had its target overwritten with zeros, a FIFO would have hung the run."""
    job = write_job(tmp_path, "planted", **KILL_JOB)
    output = job.with_suffix(".h5")
    reserve = tmp_path / f".{output.name}.reserve"
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    if planted == "symlink":
        reserve.symlink_to(victim)
    elif planted == "fifo":
        os.mkfifo(reserve)
    else:
        reserve.mkdir()
    ran = cli_process("run", job, "-q", timeout=300)
    assert ran.rc == 2, ran.err
    err = ran.err.strip().splitlines()
    assert len(err) == 1 and str(reserve) in err[0] and "remove it" in err[0], err
    assert victim.read_text() == "precious"
    assert not output.exists()  # no half-made result either
    assert os.path.lexists(reserve)  # what was planted is left for its owner to look at


def test_a_killed_runs_reserve_is_replaced(tmp_path, capsys):
    job = write_job(tmp_path, "stale", **KILL_JOB)
    output = job.with_suffix(".h5")
    reserve = tmp_path / f".{output.name}.reserve"
    reserve.write_bytes(b"left by a killed run")
    assert cli.main(["run", str(job), "-q"]) == 0
    assert output.exists() and not reserve.exists()
