"""Fault injection on the result file: a full disk at each moment of a run, an interrupted
`--overwrite`, a second writer, damaged files. Each test asserts the one-line error, the exit
code, and that no finished point was lost: the file resumed afterwards equals an uninterrupted
run, bit for bit.

The full disk is a small tmpfs (the tests run as root in CI). Where no tmpfs can be mounted,
the free-space check is fed a full disk instead, and the tests of a write that meets a really
full disk are skipped with that reason.
"""

import errno
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from cli_helpers import ENV, cli_process
from cylsweep.cli import main as cli
from cylsweep.config.job import load_job
from cylsweep.run import sizing
from cylsweep.store import disk as store_disk
from cylsweep.store import writer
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
    """A 40 MB tmpfs, or None where none can be mounted."""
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


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """The bytes of a finished run of `KILL_JOB` (a file resumes wherever it lies)."""
    directory = tmp_path_factory.mktemp("finished")
    job = write_job(directory, "kill", **KILL_JOB)
    assert cli.main(["run", str(job), "-q"]) == 0
    return (directory / "kill.h5").read_bytes()


def _replace(f, name, data):
    del f[name]
    f.create_dataset(name, data=data)


#: Damaged metadata, as h5py can make it, and what the refusal says is damaged.
METADATA = {
    "done_reshaped": (
        lambda f: _replace(f, "done", np.ones((1, 1, 1, 1), np.uint8)),
        "dataset done has shape (1, 1, 1, 1), the job's is (1, 3, 3, 2)",
    ),
    "done_retyped": (
        lambda f: _replace(f, "done", f["done"][...].astype(np.float32)),
        "dataset done has dtype float32, the job's is uint8",
    ),
    "tile_stats_reshaped": (
        lambda f: _replace(f, "tile_wall_s", np.zeros(3)),
        "dataset tile_wall_s has shape (3,), the job's is (18,)",
    ),
    "coordinate_deleted": (lambda f: f.__delitem__("P"), "no dataset P"),
    "run_history": (
        lambda f: f.attrs.__setitem__("run_history", "{garbage"),
        "attribute run_history is not a list of runs",
    ),
    "config_hash": (
        lambda f: f.attrs.__setitem__("config_hash", np.arange(3)),
        "attribute config_hash is not text",
    ),
    "code_id": (
        lambda f: f.attrs.__setitem__("code_id", np.arange(3)),
        "attribute code_id is not text",
    ),
    "format_version": (
        lambda f: f.attrs.__delitem__("format_version"),
        "no attribute format_version",
    ),
}


@pytest.mark.parametrize("how", [*METADATA, "superblock"])
def test_resume_of_a_file_with_damaged_metadata_is_one_line_and_changes_no_byte(
    how, finished, tmp_path, capsys
):
    """A resume trusts nothing it has not checked: a `done` mask of another shape once made it
    report every point done, then fail reading the file."""
    job = write_job(tmp_path, "kill", **KILL_JOB)
    output = job.with_suffix(".h5")
    output.write_bytes(finished)
    if how == "superblock":  # the driver-information address, used only when the file is written
        data = bytearray(finished)
        data[55] ^= 0xFF
        output.write_bytes(bytes(data))
        detail = "superblock: base, free-space or driver address damaged"
    else:
        damage, detail = METADATA[how]
        with h5py.File(output, "r+") as f:
            damage(f)
    before = output.read_bytes()
    capsys.readouterr()
    assert cli.main(["run", str(job), "-q", "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert f"{output} is damaged ({detail}); it cannot be resumed" in err[0], err[0]
    assert "--overwrite" in err[0]
    assert output.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kill.h5", "kill.yaml"]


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
from cylsweep.store import resume_check
from cylsweep.store import reader as results
results._read = resume_check.check_whole = lambda *args: time.sleep(600)  # a loop inside HDF5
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


def _plant(where: Path, kind: str, target: Path) -> None:
    """Something that is not a file at `where`: a symlink to `target` ("symlink", or
    "dangling_symlink" when `target` does not exist), a FIFO or a directory."""
    if kind in ("symlink", "dangling_symlink"):
        where.symlink_to(target)
    elif kind == "fifo":
        os.mkfifo(where)
    else:
        where.mkdir()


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
    _plant(reserve, planted, victim)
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


# --- names and files beside the result ---------------------------------------------------------


def _name_max(directory):
    return os.pathconf(directory, "PC_NAME_MAX")


#: Result names, by how far they overshoot: the reserve of `NAME.partial` (17 bytes more than
#: the name), `NAME.partial` itself (8 more), the name itself; two bytes a character in the last.
LONG_NAMES = {
    "partial_reserve": lambda limit: "x" * (limit - 18) + ".h5",
    "partial": lambda limit: "x" * (limit - 10) + ".h5",
    "result": lambda limit: "x" * (limit + 2) + ".h5",
    "utf8": lambda limit: "é" * (limit // 2 + 1) + ".h5",  # fewer characters than the limit
}


@pytest.mark.parametrize("given", ["output_key", "-o"])
@pytest.mark.parametrize("case", list(LONG_NAMES))
def test_a_name_too_long_for_a_file_of_the_run_is_one_line_and_nothing_is_made(
    case, given, tmp_path, capsys
):
    """Every name a run may create (`NAME`, `NAME.partial`, `.NAME.reserve`,
    `.NAME.partial.reserve`) is checked before it starts: a first run does not succeed with a
    name whose `--overwrite` would fail half way."""
    limit = _name_max(tmp_path)
    name = LONG_NAMES[case](limit)
    output = tmp_path / name
    job = write_job(tmp_path, "job", **KILL_JOB)
    if given == "output_key":
        job.write_text(job.read_text().replace(str(tmp_path / "job.h5"), str(output)))
        extra = []
    else:
        extra = ["-o", str(output)]
    for flag in ([], ["--overwrite"], ["--resume"]):
        assert cli.main(["run", str(job), "-q", *extra, *flag]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0], err
        assert f"and {tmp_path} takes names of up to {limit} bytes" in err[0], err[0]
        assert f"give a shorter name, of at most {limit - 17} bytes for the result file" in err[0]
        assert "(output: in the job file, or -o)" in err[0]
        assert sorted(p.name for p in tmp_path.iterdir()) == ["job.yaml"]
    too_long = {"partial_reserve": f".{name}.partial.reserve", "partial": f"{name}.partial"}
    if case in too_long:
        size = len(too_long[case].encode())
        assert f"{too_long[case]}, which a run writes beside it, is {size} bytes" in err[0]
    else:
        assert f"its name is {len(name.encode())} bytes" in err[0]


PLANTED = ["symlink", "dangling_symlink", "fifo", "directory"]


@pytest.mark.parametrize(
    "planted, flag", [*((p, "--overwrite") for p in PLANTED), ("fifo", "--resume")]
)
def test_something_planted_at_the_partial_name_is_refused_and_never_opened(planted, flag, tmp_path):
    """`NAME.partial` is never opened through what stands at its name: a link there would
    have had its target replaced (or created), a FIFO would have hung the run."""
    job = write_job(tmp_path, "planted", **KILL_JOB)
    partial = tmp_path / "planted.h5.partial"
    victim = tmp_path / "victim.txt"
    if planted == "symlink":
        victim.write_text("precious")
    _plant(partial, planted, victim)
    before = sorted(p.name for p in tmp_path.iterdir())
    ran = cli_process("run", job, "-q", flag, timeout=300)
    assert ran.rc == 2, ran.err
    err = ran.err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in ran.err, err
    assert f"{partial} is a" in err[0] and "where a run keeps the new file of --overwrite" in err[0]
    assert "remove it" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no result, no reserve
    assert os.path.lexists(partial)  # what was planted is left for its owner to look at
    if planted == "symlink":
        assert victim.read_text() == "precious"
    if planted == "dangling_symlink":
        assert not victim.exists()


# --- a reserve sized to the job ----------------------------------------------------------------


def test_the_room_kept_is_sized_to_the_file_up_to_the_fixed_reserve():
    assert store_disk.Room.for_file(10 << 30) == store_disk.Room(
        store_disk.RESERVE, store_disk.MARGIN
    )
    small = store_disk.Room.for_file(72 << 10)
    assert small.reserve == small.margin == store_disk.FLOOR + (72 << 10)
    assert store_disk.Room.for_file(0).reserve == store_disk.FLOOR  # the final metadata writes


#: The free space of the small disk the next tests fake.
SMALL_DISK = 4 << 20


@pytest.fixture
def small_disk(tmp_path, monkeypatch):
    """`tmp_path` as a 4 MB disk: the free-space query sees 4 MB less what its files hold, and
    `posix_fallocate` refuses what does not fit. Returns the sizes of the reserves made."""
    held = []

    def free(path):
        return SMALL_DISK - sum(p.lstat().st_size for p in tmp_path.iterdir())

    def fallocate(fd, offset, size):
        if offset + size > free(tmp_path):
            raise OSError(errno.ENOSPC, "No space left on device")
        os.ftruncate(fd, offset + size)
        held.append(size)

    monkeypatch.setattr(writer, "free_bytes", free)
    monkeypatch.setattr(sizing, "free_bytes", free)
    monkeypatch.setattr(store_disk.os, "posix_fallocate", fallocate)
    return held


def test_a_tiny_job_runs_on_a_disk_with_4_mb_free(small_disk, tmp_path):
    job = write_job(tmp_path, "tiny")
    estimate = sizing.footprint(load_job(job)[0]).file_bytes
    assert estimate < 100 << 10
    assert cli.main(["run", str(job), "-q"]) == 0
    assert small_disk == [store_disk.Room.for_file(estimate).reserve]  # not the fixed 32 MB
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.h5", "tiny.yaml"]
    assert read_arrays(tmp_path / "tiny.h5", ["done"])["done"].all()


@pytest.mark.parametrize(
    "samples, why",
    [
        (20000, "the file itself is larger than the free space"),
        (3500, "the file fits, but not with the room a run keeps beside it"),
    ],
)
def test_a_job_too_big_for_a_disk_with_4_mb_free_is_refused_before_any_file(
    samples, why, small_disk, tmp_path, capsys
):
    job = write_job(tmp_path, "big", **{**KILL_JOB, "samples": samples})
    need = sizing.footprint(load_job(job)[0]).file_bytes
    assert (need > SMALL_DISK) == (samples == 20000), why
    capsys.readouterr()
    assert cli.main(["run", str(job), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tmp_path} has 4.0 MB free" in err[0], err
    assert "more kept free while it is written" in err[0] and "--max-disk" in err[0]
    assert small_disk == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.yaml"]
