"""The sweep engine end to end: file layout, agreement with single solves, FIT convergence,
compile counts, and the summary."""

import warnings

import h5py
import numpy as np
import pytest
import xarray as xr

import cylsweep as cs
from cylsweep.analysis.summary import summarize
from cylsweep.config.job import load_job
from cylsweep.engine import kernel_store
from cylsweep.engine.kernels import pair_kernel
from cylsweep.run.runner import run
from cylsweep.solve.fit import fit_ratio
from cylsweep.solve.single import TRACE_COUNTS
from sweep_helpers import read_arrays, write_job


def _run(path, **kw):
    job, _ = load_job(path)
    return job, summarize(run(job, resume=False, overwrite=True, **kw))


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    directory = tmp_path_factory.mktemp("sweep")
    path = write_job(
        directory,
        inputs=[
            {"kind": "sine", "amplitude": 0.01, "frequency": 0.15},
            {"kind": "sine", "amplitude": 0.01, "frequency": 0.05},
        ],
        initial_state="paper",
    )
    pair_kernel.cache_clear()  # other tests of this process may have built the same kernel
    stored = kernel_store.directory()
    kernel_store.set_directory(None)  # trace here, not load what another test traced
    try:
        pair_traces = sum(v for k, v in TRACE_COUNTS.items() if k[0] in ("pair", "group"))
        job, summary = _run(path)
        pair_traces = (
            sum(v for k, v in TRACE_COUNTS.items() if k[0] in ("pair", "group")) - pair_traces
        )
    finally:
        kernel_store.set_directory(stored)
    return job, summary, pair_traces


def test_file_opens_in_xarray_with_named_dimensions(small_sweep):
    job, _, _ = small_sweep
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_dataset(job.output, engine="h5netcdf")
    with ds:
        assert ds["fit"].dims == ("input", "D", "A", "P", "channel")
        assert ds["t_e"].dims == ("model", "input", "D", "A", "P")
        assert ds["trajectories"].dims == ("model", "input", "D", "A", "P", "sample", "channel")
        assert list(ds["model"].values) == ["conventional", "proposed"]
        assert list(ds["channel"].values) == ["s", "v", "p_cap", "p_rod", "f"]
        np.testing.assert_allclose(ds["D"].values, np.logspace(-2, 0, 2))
        assert ds["time"].dims == ("input", "sample")
        assert ds["time"].values[1, -1] == pytest.approx(2 / 0.05)
        assert ds["fit"].attrs["units"] == "percent"
        assert "long_name" in ds["status"].attrs
        assert ds["done"].dtype == np.uint8 and int(ds["done"].min()) == 1
        for key in (
            "config_yaml",
            "config_hash",
            "versions",
            "git_commit",
            "cpu",
            "devices",
            "executor",
            "cluster",
            "failed_tiles",
            "wall_time_s",
            "trajectories_per_s",
            "fit_method",
        ):
            assert key in ds.attrs
        assert "continuous" in ds.attrs["fit_method"]
        assert ds.attrs["executor"] == "local" and ds.attrs["failed_tiles"] == "[]"
        assert np.all(np.isfinite(ds["tile_lockstep_efficiency"].values))
        assert np.all(
            (ds["tile_lockstep_efficiency"].values > 0)
            & (ds["tile_lockstep_efficiency"].values <= 1)
        )


def test_chunks_follow_tiles(small_sweep):
    job, _, _ = small_sweep
    with h5py.File(job.output, "r") as f:
        assert f["fit"].chunks == (1, 1, 1, 3, 5)  # a tile is one whole P* row here
        assert f["status"].chunks == (1, 1, 1, 1, 3)
        assert f["trajectories"].compression == "gzip"


def test_one_compile_for_all_tiles(small_sweep):
    _, _, pair_traces = small_sweep
    # 8 tiles and 2 inputs of one kind: one trace, one compile (the grouped pair kernel on CPUs)
    assert pair_traces == 1


def test_sweep_points_equal_single_solves(small_sweep):
    job, _, _ = small_sweep
    settings = cs.SolverSettings(method="tsit5", rtol=1e-8, atol=1e-10, max_steps=100000)
    with h5py.File(job.output, "r") as f:
        for i, freq in enumerate((0.15, 0.05)):
            for d, a, p in [(0, 0, 0), (1, 1, 2), (0, 1, 1)]:
                theta = cs.ThetaStar(f["D"][d], f["A"][a], f["P"][p])
                for m, model in enumerate(cs.MODELS):
                    sim = cs.simulate(
                        model,
                        theta,
                        cs.Sine(0.01, freq),
                        duration=2 / freq,
                        samples=120,
                        settings=settings,
                    )
                    assert f["status"][m, i, d, a, p] == sim.status
                    assert f["t_e"][m, i, d, a, p] == pytest.approx(sim.t_e, rel=1e-6)
                    stored = f["trajectories"][m, i, d, a, p]
                    ok = np.isfinite(sim.outputs[:, 0])
                    assert np.all(np.isnan(stored[~ok]))
                    peak = np.max(np.abs(sim.outputs[ok]), axis=0)
                    assert np.all(
                        np.max(np.abs(stored[ok] - sim.outputs[ok]), axis=0) <= 1e-4 * peak
                    )


def test_fit_is_the_limit_of_the_sampled_fit(small_sweep):
    """The stored (continuous-time) FIT equals the sampled FIT of physics.md §4 once the
    sampling is fine, and coarse sampling would have moved it."""
    job, _, _ = small_sweep
    settings = cs.SolverSettings(method="tsit5", rtol=1e-8, atol=1e-10)
    with h5py.File(job.output, "r") as f:
        i, d, a, p = 1, 0, 1, 2
        stored = f["fit"][i, d, a, p]
        theta = cs.ThetaStar(f["D"][d], f["A"][a], f["P"][p])
        t_fit = f["t_fit"][i, d, a, p]
    gaps = []
    for n in (60, 600, 24000):
        sims = [
            cs.simulate(m, theta, cs.Sine(0.01, 0.05), duration=t_fit, samples=n, settings=settings)
            for m in cs.MODELS
        ]
        sampled, _ = fit_ratio(sims[0].outputs, sims[1].outputs)
        gaps.append(np.max(np.abs(np.asarray(sampled) - stored)))
    assert gaps[2] < 0.02, gaps
    assert gaps[0] > 5 * gaps[2], gaps


def test_fit_does_not_depend_on_the_stored_sample_count(tmp_path):
    base = _run(write_job(tmp_path, "coarse", samples=40))[0]
    fine = _run(write_job(tmp_path, "fine", samples=400))[0]
    a, b = (read_arrays(job.output, ("fit", "status")) for job in (base, fine))
    np.testing.assert_allclose(a["fit"], b["fit"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a["status"], b["status"])


def test_summary_reports_existence_and_worst_fit(small_sweep):
    job, summary, _ = small_sweep
    assert summary["points"] == summary["points_done"] == 2 * 2 * 2 * 3
    for model in cs.MODELS:
        assert sum(summary["status"][model].values()) == summary["points"]
    fit = read_arrays(job.output, ("fit",))["fit"]
    worst = summary["fit"]["p_cap"]
    assert worst["min"] == pytest.approx(np.nanmin(fit[..., 2]))
    assert worst["fraction_above_90"] == pytest.approx(
        np.mean(fit[..., 2][np.isfinite(fit[..., 2])] > 90)
    )
    assert summary["fit"]["min"]["min"] == pytest.approx(np.nanmin(fit))
