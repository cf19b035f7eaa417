"""Size guards and output paths: a job too big for the disk or the memory is refused from its
config's numbers before anything is allocated; tiles are made when asked for; output paths
that cannot be created are one line, exit 2, nothing left behind."""

import os
import time

import numpy as np
import pytest
import yaml

from cylsweep.cli import main as cli
from cylsweep.config.job import load_job
from cylsweep.plan.grid import Grid, Tiles, block_shape
from cylsweep.run import sizing
from sweep_helpers import write_job

HUGE = {
    "axis": {"D": {"logspace": [-2, 0], "num": 10**9}},
    "cube": {
        "D": {"logspace": [-2, 0], "num": 2000},
        "A": {"linspace": [0.6, 1.0], "num": 2000},
        "P": {"logspace": [-2.5, -1.5], "num": 2000},
    },
}


def _grid(**axes):
    base = {
        "D": {"logspace": [-2, 0], "num": 2},
        "A": {"linspace": [0.6, 1.0], "num": 2},
        "P": {"logspace": [-2.5, -1.5], "num": 3},
    }
    return {**base, **axes}


@pytest.mark.parametrize("case", ["axis", "cube", "samples"])
@pytest.mark.parametrize("dry", [True, False], ids=["dry_run", "run"])
def test_a_job_too_big_is_refused_at_once_in_one_line(case, dry, tmp_path, capsys):
    if case == "samples":
        job = write_job(tmp_path, "big", samples=10**9)
    else:
        job = write_job(tmp_path, "big", grid=_grid(**HUGE[case]))
    t0 = time.perf_counter()
    code = cli.main(["run", str(job), "-q", *(["--dry-run"] if dry else [])])
    elapsed = time.perf_counter() - t0
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert ("--max-memory" if case == "samples" else "--max-disk") in err[0]
    assert elapsed < 20, "the guard must not build the grid"  # 86 s before MemoryError on v8
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.yaml"]


def test_the_limits_are_raised_deliberately_and_refuse_below_the_need(tmp_path, capsys):
    job, _ = load_job(write_job(tmp_path, "job"))
    need = sizing.footprint(job)
    out = tmp_path / "job.h5"
    sizing.guard(job, out, max_disk=need.file_bytes, max_memory=need.memory_bytes)
    with pytest.raises(sizing.StoreError, match="--max-disk allows"):
        sizing.guard(job, out, max_disk=need.file_bytes - 1)
    with pytest.raises(sizing.StoreError, match="allowed by --max-memory"):
        sizing.guard(job, out, max_memory=need.memory_bytes - 1)
    assert cli.main(["run", str(tmp_path / "job.yaml"), "--max-disk", "12 parsecs"]) == 2
    assert "--max-disk: expected a size" in capsys.readouterr().err


def test_the_file_estimate_bounds_a_real_uncompressed_file(tmp_path):
    path = write_job(tmp_path, "job", store={"compression": "none"})
    job, _ = load_job(path)
    assert cli.main(["run", str(path), "-q"]) == 0
    size = (tmp_path / "job.h5").stat().st_size
    estimate = sizing.footprint(job).file_bytes
    # An upper bound of the data, within HDF5's metadata (tens of kB) of the file's size.
    assert estimate <= size <= estimate + 200_000


@pytest.mark.parametrize(
    "text, expected",
    [("500M", 500 << 20), ("2g", 2 << 30), ("1.5T", int(1.5 * (1 << 40))), ("4096", 4096)],
)
def test_sizes_parse(text, expected):
    assert sizing.parse_size(text, "--max-disk") == expected


def _eager(grid, tile_size):
    """Every tile, by nested loops over the block starts (the reference enumeration)."""
    b = block_shape(grid, tile_size)
    n = grid.shape
    out = []
    for i in range(n[0]):
        for d in range(0, n[1], b[0]):
            for a in range(0, n[2], b[1]):
                for p in range(0, n[3], b[2]):
                    out.append(
                        (i, d, min(d + b[0], n[1]), a, min(a + b[1], n[2]), p, min(p + b[2], n[3]))
                    )
    return out


@pytest.mark.parametrize("shape", [(2, 3, 4, 5), (1, 7, 1, 9), (3, 5, 5, 5), (1, 1, 1, 1)])
@pytest.mark.parametrize("tile_size", [1, 3, 7, 20, 1000])
def test_lazy_tiles_are_the_eager_enumeration_and_cover_the_grid(shape, tile_size):
    grid = Grid(*(np.arange(k, dtype=float) for k in shape[1:]), n_inputs=shape[0])
    tiles = Tiles(grid, tile_size)
    got = [(t.input, t.d.start, t.d.stop, t.a.start, t.a.stop, t.p.start, t.p.stop) for t in tiles]
    assert got == _eager(grid, tile_size)
    assert [t.index for t in tiles] == list(range(len(tiles)))
    assert tiles[-1] == tiles[len(tiles) - 1] and tiles[1:3] == list(tiles)[1:3]
    covered = np.zeros(grid.shape, dtype=int)
    for t in tiles:
        covered[t.region] += 1
    assert (covered == 1).all()
    with pytest.raises(IndexError):
        tiles[len(tiles)]


def test_tiles_of_a_huge_grid_cost_nothing_until_used():
    grid = Grid(np.arange(2000.0), np.arange(2000.0), np.arange(2000.0), n_inputs=2)
    t0 = time.perf_counter()
    tiles = Tiles(grid, 256)
    last = tiles[len(tiles) - 1]
    assert time.perf_counter() - t0 < 1.0
    assert last.d.stop == last.a.stop == last.p.stop == 2000 and last.input == 1


def _bad_output(tmp_path, name):
    job = yaml.safe_load((write_job(tmp_path, "job")).read_text())
    job["output"] = name
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(job))
    return path


@pytest.mark.parametrize(
    "kind, message",
    [("long", "give a shorter name"), ("under_a_file", "is not a directory")],
)
def test_output_paths_that_cannot_be_created_are_one_line(kind, message, tmp_path, capsys):
    (tmp_path / "existing_file.h5").write_bytes(b"not a directory")
    name = {
        "long": str(tmp_path / ("x" * 250 + ".h5")),
        "under_a_file": str(tmp_path / "existing_file.h5" / "x.h5"),
    }[kind]
    path = _bad_output(tmp_path, name)
    before = sorted(os.listdir(tmp_path))
    assert cli.main(["run", str(path), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert sorted(os.listdir(tmp_path)) == before
    assert (tmp_path / "existing_file.h5").read_bytes() == b"not a directory"


def test_a_dry_run_into_a_missing_directory_is_one_line(tmp_path, capsys):
    path = _bad_output(tmp_path, str(tmp_path / "missing" / "x.h5"))
    assert cli.main(["run", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0], err
