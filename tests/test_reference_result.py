"""The committed reference result (results/reference/coarse.h5) is recomputed and compared.

A change of the physics, the FIT or the existence logic moves these numbers far more than the
tolerances below, which only absorb floating-point differences between machines. After an
intended change, regenerate the file with scripts/make_reference.py.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from cylsweep.config.job import load_job
from cylsweep.run.runner import apply_overrides, run
from cylsweep.solve.status import Status
from sweep_helpers import read_arrays

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "results" / "reference" / "coarse.yaml"
REFERENCE = ROOT / "results" / "reference" / "coarse.h5"

#: Tolerances from the solver's, not from one compiler's rounding. A recomputation differs from
#: the stored file by rounding only (another jaxlib, CPU, batching), but rounding changes the
#: step sequence, so the two solutions differ by up to the solver's global error, twice.
#: Tsit5 at rtol 1e-8 keeps that below 2e-5 of each channel's peak (measured against DOP853 at
#: rtol 1e-12, `SolverSettings`; tests/test_reference.py), i.e. 2000 rtol. A FIT is
#: 100 (1 - |e| / |y - mean y|), so a relative error ε of the trajectories moves it by about
#: 100 ε points where the spread is of the order of the peak.
RTOL = 1e-8  # coarse.yaml's solver.rtol
GLOBAL_ERROR = 2000 * RTOL
T_E_RTOL = 2 * GLOBAL_ERROR
FIT_ATOL = 100 * 2 * GLOBAL_ERROR  # percentage points


@pytest.fixture(scope="module")
def recomputed(tmp_path_factory) -> Path:
    job, _ = load_job(CONFIG)
    out = tmp_path_factory.mktemp("reference") / "coarse.h5"
    run(apply_overrides(job, str(out), None), resume=False, overwrite=False)
    return out


#: What the recomputation is compared in.
KEYS = ("fit", "fit_reason", "status", "t_e", "t_fit", "done")


def test_the_tolerances_follow_the_config():
    job, _ = load_job(CONFIG)
    assert job.solver.rtol == RTOL and job.solver.method == "tsit5"


def test_reference_file_is_complete_and_from_this_config():
    with h5py.File(REFERENCE, "r") as f:
        assert f["done"][...].all()
        assert "trajectories" not in f
        stored = f.attrs["config_hash"]
    from cylsweep.plan.resolve import plan_job

    job, _ = load_job(CONFIG)
    assert stored == plan_job(job).hash, "coarse.yaml changed; rerun scripts/make_reference.py"


#: Ends of existence whose label may flip at the same t_e: a point that reaches a boundary
#: within the last steps can end by the event or by the stall floor, and which one comes first
#: depends on floating-point details of the batch layout (docs/performance.md).
EARLY_END = {int(s) for s in Status if s.is_left_domain} | {int(Status.STALLED)}


def test_status_and_existence_match(recomputed):
    new, ref = read_arrays(recomputed, KEYS), read_arrays(REFERENCE, KEYS)
    np.testing.assert_allclose(new["t_e"], ref["t_e"], rtol=T_E_RTOL)
    same = new["status"] == ref["status"]
    flip = np.isin(new["status"], list(EARLY_END)) & np.isin(ref["status"], list(EARLY_END))
    assert (same | flip).all(), "a solve ended differently (completed, max_steps or failure)"
    assert same.mean() > 0.95, "too many end-of-existence labels changed"
    np.testing.assert_allclose(new["t_fit"], ref["t_fit"], rtol=T_E_RTOL)


def test_fit_matches(recomputed):
    new, ref = read_arrays(recomputed, KEYS), read_arrays(REFERENCE, KEYS)
    np.testing.assert_array_equal(new["fit_reason"], ref["fit_reason"])
    np.testing.assert_array_equal(np.isnan(new["fit"]), np.isnan(ref["fit"]))
    np.testing.assert_allclose(new["fit"], ref["fit"], atol=FIT_ATOL, equal_nan=True)
