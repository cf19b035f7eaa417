"""Several devices or slots in one process: a sweep split over three simulated host devices, or
three slots of one host device, writes the same results as one slot on one device, bit for bit.

The devices are simulated (`jax_num_cpu_devices`), which must be set before JAX starts, so the
sweeps run in a subprocess. Equality is exact by construction of `tile.DeviceQueue`: the calls
of a round, each of batch_size lanes, are the same whatever the number of devices; the devices
only share them out, so every compiled kernel sees the same lanes in the same shape. A change
of `batch_size` itself changes the compiled shape; that can flip the end-of-existence label of
a marginal point (docs/performance.md).
"""

import os
import subprocess
import sys

import pytest

from sweep_helpers import (
    BASE,
    RESULT_ARRAYS,
    assert_same_results,
    read_arrays,
    read_attrs,
    write_job,
)

DEVICES = 3

#: 54 points in tiles of 3 x 3 P* rows (9 points), two points per call, so that each round
#: has more calls than devices and the devices take them in varying order.
JOB = {
    "grid": {
        "D": {"logspace": [-2, 0], "num": 3},
        "A": {"linspace": [0.6, 1.0], "num": 3},
        "P": {"logspace": [-2.5, -1.5], "num": 3},
    },
    "inputs": [
        {"kind": "sine", "amplitude": 0.01, "frequency": 0.15},
        {"kind": "sine", "amplitude": 0.01, "frequency": 0.05},
    ],
    "tile_size": 9,
    "batch_size": 2,
}

# The N-device sweep first: the one-device sweep then reuses device 0's compiled kernels.
SCRIPT = """
import sys
import jax
jax.config.update("jax_num_cpu_devices", {devices})
from cylsweep.config.job import load_job
from cylsweep.run.executors.local import LocalExecutor
from cylsweep.run.runner import run
assert len(jax.local_devices()) == {devices}
many = jax.local_devices() if {devices} > 1 else jax.local_devices() * 3
for path, slots in ((sys.argv[1], many), (sys.argv[2], jax.local_devices()[:1])):
    job, _ = load_job(path)
    run(job, resume=False, overwrite=False, executor=LocalExecutor(slots))
"""

#: Every point's results and trajectories, and the lockstep efficiency of each tile's calls.
KEYS = (*RESULT_ARRAYS, "trajectories", "tile_lockstep_efficiency")


@pytest.mark.parametrize(
    "batching, devices",
    [("group", DEVICES), ("group", 1), ("map", DEVICES), ("vmap", DEVICES)],
)
def test_three_devices_or_slots_give_the_one_slot_results_bit_for_bit(tmp_path, batching, devices):
    job = {**JOB, "solver": {**BASE["solver"], "batching": batching}}
    many = write_job(tmp_path, "many", **job)
    one = write_job(tmp_path, "one", **job)
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(devices=devices), str(many), str(one)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert proc.returncode == 0, proc.stderr
    got, ref = read_arrays(tmp_path / "many.h5", KEYS), read_arrays(tmp_path / "one.h5", KEYS)
    got_devices = read_attrs(tmp_path / "many.h5", "devices")["devices"]
    ref_devices = read_attrs(tmp_path / "one.h5", "devices")["devices"]
    shared = "" if devices > 1 else " on 1 device"
    assert got_devices == f"3 x cpu{shared} (cpu)" and ref_devices == "1 x cpu (cpu)"
    assert got["done"].all()
    # the lockstep efficiency too: the same calls, shared out
    assert_same_results(got, ref, keys=KEYS)
