"""`cylsweep.open` is lazy, as xarray is: a selection reads its part of the file only, which
a memory measurement shows on a file whose trajectories are larger than the process may grow
by; `chunks=` gives dask arrays where dask is installed, and one line saying how to install
it where it is not (issue 25)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import cylsweep as cs
from cylsweep.solve.fit import min_over_channels
from cylsweep.solve.status import Status
from sweep_helpers import BASE

#: The point read in the measurement, done, and one in the same tile left undone.
POINT = {"model": 1, "input": 0, "D": 2, "A": 3, "P": 1}
UNDONE = (0, 3, 3, 3)


def result_file(path: Path, n: int, samples: int) -> Path:
    """A result file, as `cylsweep run` creates it, of an n^3 grid (float32, gzip), whose
    points (input 0, D < 4, A < 4, P < 4) are written with random data and marked done, but
    `UNDONE`; the rest is unwritten (HDF5 fills it on reading, and stores nothing)."""
    from cylsweep.config.job import job_from_mapping
    from cylsweep.plan.resolve import plan_job, resolved_yaml
    from cylsweep.store.disk import Room
    from cylsweep.store.layout import Layout
    from cylsweep.store.writer import ResultStore

    axis = {"linspace": [0.1, 1.0], "num": n}
    job = {
        **BASE,
        "grid": {"D": axis, "A": axis, "P": axis},
        "samples": samples,
        "tile_size": 64,
        "store": {"dtype": "float32", "compression": "gzip"},
        "output": str(path),
    }
    plan = plan_job(job_from_mapping(job, "test"))
    attrs = {"config_yaml": resolved_yaml(plan), "config_hash": plan.hash}  # as a run's
    ResultStore.create(path, Layout.of(plan), attrs, room=Room(reserve=0, margin=0)).close()
    rng = np.random.default_rng(0)
    block = (0, slice(0, 4), slice(0, 4), slice(0, 4))
    with h5py.File(path, "r+") as f:
        f["trajectories"][(slice(None), *block)] = rng.normal(size=(2, 4, 4, 4, samples, 5))
        f["fit"][block] = rng.uniform(0, 100, size=(4, 4, 4, 5))
        f["fit"][0, 1, 2, 3, 4] = np.nan  # one channel's FIT undefined
        f["fit_reason"][block] = 0
        f["status"][(slice(None), *block)] = int(Status.COMPLETED)
        f["done"][block] = 1
        f["done"][UNDONE] = 0
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    directory = tmp_path_factory.mktemp("lazy")
    # 2 models x 4096 points x 8000 samples x 5 channels x 4 B: 1.3 GB of trajectories,
    # about 20 MB on the disk.
    big = result_file(directory / "big.h5", 16, 8000)
    small = result_file(directory / "small.h5", 4, 50)
    yield big, small
    big.unlink()
    small.unlink()


#: Run in a fresh process: how far the resident memory rises above where it stood (Linux's
#: VmHWM, reset to the current RSS through /proc/self/clear_refs before each measurement, so
#: that an earlier peak, e.g. while importing, cannot hide a rise), for a selection of the
#: big file, after the same selection of the small one has imported and warmed up everything.
MEASURE = """
import json, sys
import cylsweep as cs

def status_mb(field):
    with open("/proc/self/status") as f:
        line = next(x for x in f if x.startswith(field + ":"))
    return int(line.split()[1]) / 1024

def rise_mb(work):
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # the high-water mark back to the current RSS
    base = status_mb("VmRSS")
    kept = work()
    return status_mb("VmHWM") - base, kept

def select(path):
    with cs.open(path) as ds:
        point = json.loads(sys.argv[3])
        trajectory = ds.trajectories.isel(point).values
        lowest = ds.fit.sel(channel="min").values
        labels = ds.status_label.isel(input=0).values
        p_cap = cs.to_si(ds, cs.EXPERIMENT_THETA).p_cap.isel(point).values
        return trajectory, lowest, labels, p_cap

select(sys.argv[2])
selected, (trajectory, lowest, labels, p_cap) = rise_mb(lambda: select(sys.argv[1]))

def whole_channel():  # the instrument's check: one channel of one model, read whole, shows
    with cs.open(sys.argv[1]) as ds:
        return ds.trajectories.isel(model=0, channel=0).values

whole, _ = rise_mb(whole_channel)
print(json.dumps({
    "selected_mb": selected,
    "whole_channel_mb": whole,
    "trajectory": trajectory.tolist(),
    "p_cap": p_cap.tolist(),
}))
"""


@pytest.mark.skipif(
    not Path("/proc/self/clear_refs").exists(), reason="measures memory through Linux's /proc"
)
def test_a_selection_reads_its_part_of_the_file_only(files):
    big, small = files
    with h5py.File(big, "r") as f:
        size_mb = f["trajectories"].nbytes / 2**20
        point = tuple(POINT.values())
        stored = f["trajectories"][point]
    assert big.stat().st_size < size_mb * 2**20 / 20  # the fill is not stored
    ran = subprocess.run(
        [sys.executable, "-c", MEASURE, str(big), str(small), json.dumps(POINT)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ran.returncode == 0, ran.stderr
    out = json.loads(ran.stdout)
    limit = size_mb / 10
    # Reading one point, the FIT minimum and the labels grows the process by a chunk or
    # two (about 20 MB), not by the 1.3 GB of trajectories; reading a twentieth of them
    # (one model's channel) grows it by more than the limit, so the limit can be failed.
    assert out["selected_mb"] < limit, (out["selected_mb"], size_mb)
    assert out["whole_channel_mb"] > limit, (out["whole_channel_mb"], size_mb)
    trajectory = np.array(out["trajectory"], dtype=float)
    np.testing.assert_array_equal(trajectory[:, :5], stored)
    assert np.isnan(trajectory[:, 5]).all()  # "min": no trajectory
    b = float(cs.EXPERIMENT_THETA.b)
    np.testing.assert_allclose(out["p_cap"], stored[:, 2] * b, rtol=1e-6)


#: Run in a fresh process: open a file, read every variable and the derived ones, and say
#: which of JAX and the solvers were imported.
READ_ONLY = """
import json, sys
import cylsweep as cs

with cs.open(sys.argv[1]) as ds:
    values = {name: ds[name].values for name in ds.data_vars}
    lowest = ds.fit.sel(channel="min").values
    completed = int((ds.status == cs.Status.COMPLETED).sum())
print(json.dumps({
    "loaded": sorted(m for m in ("jax", "equinox", "diffrax") if m in sys.modules),
    "variables": len(values),
    "lowest_finite": int((lowest == lowest).sum()),
    "completed": completed,
}))
"""


def test_reading_a_file_loads_neither_jax_nor_the_solvers(files):
    _, small = files
    ran = subprocess.run(
        [sys.executable, "-c", READ_ONLY, str(small)], capture_output=True, text=True, timeout=120
    )
    assert ran.returncode == 0, ran.stderr
    out = json.loads(ran.stdout)
    assert out["variables"] >= 10 and out["lowest_finite"] > 0  # it did read the file
    assert out["completed"] > 0  # and compared its statuses with the public `cs.Status`
    assert out["loaded"] == []


def test_lazy_values_are_the_files_masked_by_done(files):
    big, _ = files
    with h5py.File(big, "r") as f:
        fit, done = f["fit"][...], f["done"][...].astype(bool)
        stored = f["trajectories"][:, 0, 3, 3, 3]
    assert np.isfinite(stored).all()  # written, but the point is not done
    with cs.open(big) as ds:
        np.testing.assert_array_equal(
            ds.fit.values[..., :5], np.where(done[..., None], fit, np.nan)
        )
        lowest = ds.fit.sel(channel="min").values
        np.testing.assert_array_equal(lowest, np.where(done, min_over_channels(fit), np.nan))
        assert lowest[0, 1, 2, 3] == np.nanmin(fit[0, 1, 2, 3]) == fit[0, 1, 2, 3, :4].min()
        assert np.isnan(ds.trajectories.isel(input=0, D=3, A=3, P=3).values).all()
        assert (ds.status_label.isel(input=0, D=slice(0, 2), A=0, P=0).values == "completed").all()
        assert (ds.status_label.isel(input=0, D=3, A=3, P=3).values == "").all()


def test_chunks_give_dask_arrays_of_the_same_values(files):
    import dask.array as da

    _, small = files
    with cs.open(small) as lazy, cs.open(small, chunks={}) as chunked:
        for name in ("trajectories", "fit", "status", "status_label", "fit_reason_label"):
            assert isinstance(chunked[name].data, da.Array), name
            np.testing.assert_array_equal(chunked[name].values, lazy[name].values)
        with h5py.File(small, "r") as f:
            on_disk = f["trajectories"].chunks
        assert chunked.trajectories.data.chunksize[:-1] == on_disk[:-1]  # the file's chunks
        si = cs.to_si(chunked, cs.EXPERIMENT_THETA)
        assert isinstance(si.p_cap.data, da.Array)
        expected = cs.to_si(lazy, cs.EXPERIMENT_THETA).p_cap.values
        np.testing.assert_array_equal(si.p_cap.values, expected)
    with cs.open(small, chunks={"sample": 10}) as chunked:
        assert chunked.trajectories.data.chunksize[5] == 10
    with pytest.raises(cs.CylsweepError, match="no dimension") as bad:
        cs.open(small, chunks={"time_step": 10})
    assert "\n" not in str(bad.value)


#: Run in a fresh process where dask is hidden, as where it is not installed: the path finder
#: finds no `dask`, so `import dask` fails and `importlib.util.find_spec("dask")` is None.
#: (Not `sys.modules["dask"] = None`: xarray takes a name in sys.modules for dask imported.)
WITHOUT_DASK = """
import importlib.machinery, importlib.util, json, sys

class WithoutDask(importlib.machinery.PathFinder):
    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name == "dask" or name.startswith("dask."):
            return None
        return super().find_spec(name, path, target)

sys.meta_path[:] = [
    WithoutDask if f is importlib.machinery.PathFinder else f for f in sys.meta_path
]
import cylsweep as cs
try:
    cs.open(sys.argv[1], chunks={})
except cs.CylsweepError as exc:
    error = [type(exc).__name__, str(exc), isinstance(exc, ImportError | ValueError)]
with cs.open(sys.argv[1]) as ds:  # without chunks, dask is not needed
    lowest = ds.fit.sel(channel="min").isel(input=0, D=0, A=0, P=0).item()
    trajectory = ds.trajectories.isel(model=0, input=0, D=0, A=0, P=0, channel=2).values
hidden = "dask" not in sys.modules and importlib.util.find_spec("dask") is None
print(json.dumps({"error": error, "min": lowest, "p_cap": trajectory.tolist(), "hidden": hidden}))
"""


def test_chunks_without_dask_say_how_to_install_it_in_one_line(files):
    _, small = files
    ran = subprocess.run(
        [sys.executable, "-c", WITHOUT_DASK, str(small)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ran.returncode == 0, ran.stderr
    out = json.loads(ran.stdout)
    assert out["hidden"]  # the stand-in for a machine without dask holds
    base, message, builtin = out["error"]
    assert base == "StoreError" and not builtin
    assert (
        "\n" not in message and "chunks=" in message and "pip install 'cylsweep[dask]'" in message
    )
    with h5py.File(small, "r") as f:
        fit = f["fit"][0, 0, 0, 0]
        stored = f["trajectories"][0, 0, 0, 0, 0, :, 2]
    assert out["min"] == min_over_channels(fit)
    np.testing.assert_array_equal(out["p_cap"], stored)
