"""`cylsweep.sweep` from Python, its progress, devices, figures and the command line's extras."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import cylsweep as cs
from cli_helpers import ENV, cli
from cylsweep.cli.main import main
from cylsweep.config.job import load_job
from cylsweep.engine import kernels
from cylsweep.engine.engine import Engine
from cylsweep.faces.notebook import NotebookLine
from cylsweep.plan.resolve import plan_job
from cylsweep.progress import Callbacks, ProgressMeter, Tracker
from sweep_helpers import BASE, POINT_KEYS, assert_same_results, read_arrays, write_job


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The same job run by `cylsweep run` and by `cylsweep.sweep`."""
    directory = tmp_path_factory.mktemp("api")
    path = write_job(directory, "cli")
    assert main(["run", str(path), "-q"]) == 0
    ds = cs.sweep({**BASE, "output": str(directory / "api.h5")}, progress=False)
    return path.with_suffix(".h5"), directory / "api.h5", ds


def test_a_sweep_from_python_writes_what_the_command_writes(pair):
    cli_file, api_file, ds = pair
    assert_same_results(read_arrays(api_file), read_arrays(cli_file))
    stored = read_arrays(cli_file, ("fit",))["fit"]
    np.testing.assert_array_equal(ds.fit.sel(channel=list(cs.CHANNELS)).values, stored)
    # and the "min" channel the CLI offers is the lowest defined FIT of the five
    np.testing.assert_array_equal(ds.fit.sel(channel="min").values, np.nanmin(stored, axis=-1))
    assert ds.encoding["source"].endswith("api.h5")


def test_keyword_arguments_replace_the_jobs_keys_and_bad_ones_are_one_line(pair, tmp_path):
    cli_file, _, _ = pair
    job = write_job(tmp_path, "from_file")
    ds = cs.sweep(job, output=str(tmp_path / "moved.h5"), progress=False, trajectories=False)
    assert (tmp_path / "moved.h5").is_file() and not (tmp_path / "from_file.h5").exists()
    assert "trajectories" not in ds
    assert_same_results(read_arrays(tmp_path / "moved.h5"), read_arrays(cli_file))
    config, _ = load_job(job)  # a JobConfig works as well
    cs.sweep(config, output=str(tmp_path / "config.h5"), progress=False, trajectories=False)
    assert_same_results(read_arrays(tmp_path / "config.h5"), read_arrays(cli_file))
    with pytest.raises(cs.CylsweepError) as bad:
        cs.sweep(job, samples="many", progress=False)
    assert "samples" in str(bad.value) and "\n" not in str(bad.value)
    with pytest.raises(cs.CylsweepError, match="exists"):
        cs.sweep(job, output=str(tmp_path / "moved.h5"), progress=False)


def test_the_tracker_counts_solved_or_written_points_whichever_is_further():
    now = [100.0]
    t = Tracker(clock=lambda: now[0])
    t.start(total=100, done=20, tiles_total=10, tiles_done=2)
    assert t.eta is None and t.rate == 0.0
    now[0] = 110.0
    t.solved(30)
    assert t.done == 50
    t.written(10)  # a tile of points already counted as solved
    assert t.done == 50 and t.tiles == 3
    assert t.rate == pytest.approx(2 * 30 / 10)
    assert t.eta == pytest.approx(50 * 10 / 30)
    t.written(40)
    assert t.done == 70  # written is further along now
    t.solved(1000)
    assert t.done == 100  # never past the total


def test_the_notebook_line_updates_in_place_and_ends_complete():
    shown = []

    class Handle:
        def update(self, obj):
            shown.append(repr(obj))

    def display(obj, display_id):
        assert display_id is True
        shown.append(repr(obj))
        return Handle()

    meter = NotebookLine(display)
    meter.start(10, 0, 2, 0)
    meter.solved(5)
    meter.written(5)
    meter.solved(5)
    meter.stop()
    assert shown[0].startswith("sweep: 0/10 points (0 %)")
    assert shown[-1].startswith("sweep: 10/10 points (100 %), tiles 1/2")
    assert "ETA 0:00:00" in shown[-1]


def test_the_engine_reports_points_as_batches_finish_not_per_window(tmp_path):
    job, _ = load_job(write_job(tmp_path, "progress", batch_size=2))
    plan = plan_job(job)
    calls = []
    engine = Engine(plan, progress=Callbacks(on_solved=calls.append))
    window = plan.windows[0]
    engine.solve_window(window)
    assert sum(calls) == sum(t.size for t in window)
    assert len(calls) >= 3  # 12 points in batches of 2: several reports in one window


class _Recorder(ProgressMeter):
    """A meter that records what it is told, from whichever thread tells it."""

    def __init__(self) -> None:
        self.events: list[tuple] = []

    def start(self, total, done, tiles_total=0, tiles_done=0):
        self.events.append(("start", total, done, tiles_total, tiles_done))

    def stage(self, text):
        self.events.append(("stage", text))

    def solved(self, points):
        self.events.append(("solved", points))

    def written(self, points):
        self.events.append(("written", points))

    def stop(self):
        self.events.append(("stop",))


def test_one_meter_is_told_start_stage_solved_written_and_stop_by_a_real_sweep(tmp_path):
    # Kernels made anew for this process: the kernel store tells the sweep's meter (through
    # the engine's calls, on the device threads) how it prepares them.
    for cached in (kernels.pair_kernel, kernels.group_kernel, kernels.pilot_kernel):
        cached.cache_clear()
    meter = _Recorder()
    cs.sweep({**BASE, "output": str(tmp_path / "p.h5"), "batch_size": 2}, progress=meter)
    events = meter.events
    kinds = [e[0] for e in events]
    assert events[0] == ("start", 12, 0, events[0][3], 0) and events[0][3] >= 1
    assert kinds[-1] == "stop" and kinds.count("stop") == 1
    assert sum(e[1] for e in events if e[0] == "solved") == 12
    assert sum(e[1] for e in events if e[0] == "written") == 12
    assert kinds.index("solved") < kinds.index("written")
    stages = [e[1] for e in events if e[0] == "stage"]
    assert stages and all(" kernel" in text for text in stages), stages
    assert kinds.index("start") < kinds.index("stage") < kinds.index("stop")


def _run_python(code: str, env: dict[str, str] = ENV) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def test_a_sweep_after_jax_started_still_runs_one_solve_per_core():
    """The slots share the host device, so JAX having started first costs no core."""
    ran = _run_python(
        """
        import os, warnings
        import jax
        jax.devices()  # JAX's backend starts here, with one CPU device
        import cylsweep
        from cylsweep.run.arguments import prepare_devices
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            n = prepare_devices()
        print(n, len(os.sched_getaffinity(0)), len(jax.local_devices()), len(caught))
        """
    )
    assert ran.returncode == 0, ran.stderr
    slots, cores, devices, warned = ran.stdout.split()
    assert slots == cores and devices == "1" and warned == "0"


def test_library_figures_leave_the_matplotlib_backend_alone(tmp_path):
    path = write_job(tmp_path, "fig")
    assert main(["run", str(path), "-q"]) == 0
    ran = _run_python(
        f"""
        import matplotlib
        matplotlib.use("svg")
        import cylsweep as cs
        fig = cs.fit_map({str(path.with_suffix(".h5"))!r}, "min")
        fig2 = cs.show({str(path.with_suffix(".h5"))!r}, D=0.1, A=0.6, P=0.01)
        import matplotlib.pyplot as plt
        print(matplotlib.get_backend(), type(fig).__name__, len(plt.get_fignums()),
              len(fig2._repr_png_()) > 1000)
        """
    )
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.split() == ["svg", "StyledFigure", "0", "True"]


def test_version_and_verbose_logging(capsys, tmp_path):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"cylsweep {cs.__version__}"
    path = write_job(tmp_path, "verbose")
    ran = subprocess.run(
        [sys.executable, "-m", "cylsweep", "run", str(path), "-q", "-v"],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=600,
    )
    assert ran.returncode == 0, ran.stderr
    assert "cylsweep.run:" in ran.stderr and "tiles to solve" in ran.stderr
    quiet = cli(capsys, "run", str(path), "-q", "--overwrite")
    assert quiet.rc == 0 and "cylsweep.run:" not in quiet.err


def test_the_first_run_says_it_compiles_and_a_later_run_that_it_loads(tmp_path):
    path = write_job(tmp_path, "notes")
    env = {**ENV, "CYLSWEEP_COMPILATION_CACHE": str(tmp_path / "cache")}
    command = [sys.executable, "-m", "cylsweep", "run", str(path)]
    first = subprocess.run(command, capture_output=True, text=True, env=env, timeout=900)
    assert first.returncode == 0, first.stderr
    # On CPU devices the sweep's primary kernel is the grouped pair kernel.
    assert "compiling the group kernel" in first.stderr and "kept for later runs" in first.stderr
    second = subprocess.run(
        [*command, "--overwrite"], capture_output=True, text=True, env=env, timeout=900
    )
    assert second.returncode == 0, second.stderr
    assert "loading the group kernel" in second.stderr
    assert "compiling the group kernel" not in second.stderr
    assert POINT_KEYS  # the result itself is compared in the test above


def test_import_cylsweep_loads_no_jax_and_jax_is_float64_when_it_comes():
    """`import cylsweep` is quick (its names load on first use), and JAX, whenever it is
    imported, after cylsweep or before it, computes in float64."""
    fresh = {k: v for k, v in ENV.items() if k != "JAX_ENABLE_X64"}  # this process set it
    ran = _run_python(
        """
        import sys
        import cylsweep
        loaded = "jax" in sys.modules
        import jax.numpy as jnp
        names = [name for name in cylsweep.__all__ if getattr(cylsweep, name, None) is None]
        print(loaded, jnp.ones(1).dtype, names, cylsweep.Theta.__module__)
        """,
        fresh,
    )
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.split() == ["False", "float64", "[]", "cylsweep.model.params"]
    before = _run_python(
        """
        import jax
        import cylsweep
        print(jax.numpy.ones(1).dtype)
        """,
        fresh,
    )
    assert before.returncode == 0, before.stderr
    assert before.stdout.split() == ["float64"]
