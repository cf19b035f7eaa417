"""The SLURM executor against a real one-node SLURM on localhost (`slurm_cluster.LocalSlurm`,
started once per session, installed with apt-get where missing; skipped only where the machine
cannot run it: not root, no apt-get, packages not installable).

One `SlurmExecutor` of two worker jobs serves the fault tests: a worker's job cancelled while it
solves a window, a job that hits its walltime, the node drained and a job cancelled, a window
that always fails. Each sweep is compared bit for bit with the local executor on one device.
The command line is tested as the README gives it, in a process of its own, and runs before
the walltime test: SLURM's time limits are whole minutes, checked every 30 s, so that test
needs a job that has run for a minute, and the command-line sweep fills the wait.
"""

import os
import threading
import time
from pathlib import Path

import jax
import pytest
import yaml

import worker_faults
from cli_helpers import cli, cli_json, cli_process
from cylsweep.analysis.summary import summarize
from cylsweep.config.job import load_job
from cylsweep.run.executors.local import LocalExecutor
from cylsweep.run.executors.slurm import SlurmExecutor, cluster_options, walltime_s
from cylsweep.run.runner import run
from slurm_cluster import LocalSlurm, SlurmUnavailableError
from sweep_helpers import (
    KILL_JOB,
    assert_same_results,
    read_arrays,
    read_attrs,
    run_history,
    write_job,
)

#: 18 one-point tiles in 6 windows of 3, as in the Dask executor's tests.
JOB = {**KILL_JOB, "window_size": 3}
#: The environment of the command-line sweep; the `slurm` fixture adds this SLURM's config.
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _slurm_block(**changes):
    # 3 GB per one-process job: a JAX worker with less is restarted by its nanny's memory limit.
    block = {"jobs": 2, "cores": 1, "memory": "3GB", "walltime": "00:10:00", "interface": "lo"}
    return block | changes


@pytest.fixture(scope="session")
def slurm():
    try:
        cluster = LocalSlurm.start()
    except SlurmUnavailableError as exc:
        pytest.skip(f"no local SLURM on this machine: {exc}")
    saved = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = cluster.env["SLURM_CONF"]
    ENV["SLURM_CONF"] = cluster.env["SLURM_CONF"]
    yield cluster
    if saved is None:
        os.environ.pop("SLURM_CONF", None)
    else:
        os.environ["SLURM_CONF"] = saved
    cluster.stop()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    directory = tmp_path_factory.mktemp("reference")
    path = write_job(directory, "local", **JOB)
    job, _ = load_job(path)
    run(job, resume=False, overwrite=False, executor=LocalExecutor(jax.local_devices()[:1]))
    return read_arrays(directory / "local.h5")


def _hook(control: Path):
    """Runs in the workers before each tile: `fail-T` makes tile T raise (and logs the
    attempt); while `hold` exists, a tile waits after writing `started-JOB` (its SLURM job)."""

    def hook(tile_index):
        if (control / f"fail-{tile_index}").exists():
            with open(control / "attempts", "a") as log:
                log.write(f"{tile_index}\n")
            raise RuntimeError(f"injected failure of tile {tile_index}")
        hold = control / "hold"
        if hold.exists():
            (control / f"started-{os.environ.get('SLURM_JOB_ID', '')}").write_text("")
            deadline = time.time() + 120
            while hold.exists() and time.time() < deadline:
                time.sleep(0.05)

    return hook


@pytest.fixture(scope="module")
def control(tmp_path_factory):
    return tmp_path_factory.mktemp("control")


@pytest.fixture(scope="module")
def executor(slurm, control, tmp_path_factory, reference):
    directory = tmp_path_factory.mktemp("slurm")
    block = {**_slurm_block(), "log_directory": str(directory / "logs")}
    path = write_job(directory, "spec", **JOB, executor={"kind": "slurm", "slurm": block})
    job, _ = load_job(path)
    ex = SlurmExecutor(job.executor)
    worker_faults.inject(ex.client, _hook(control))
    yield ex
    ex.close()
    _no_jobs_left(slurm)  # none at all: the executor cancels its jobs


def _workers(ex):
    return {w["name"]: w for w in ex.client.scheduler_info()["workers"].values()}


def _wait_for_workers(ex, n, timeout=90):
    deadline = time.time() + timeout
    while len(_workers(ex)) < n:
        assert time.time() < deadline, f"only {len(_workers(ex))} of {n} workers"
        time.sleep(0.2)


def _job_ids(ex):
    return [j.job_id for j in ex.slurm_cluster.workers.values() if j.job_id]


def _sweep_in_background(ex, directory, name):
    path = write_job(directory, name, **JOB)
    job, _ = load_job(path)
    out: dict = {}

    def target():
        try:
            out["summary"] = summarize(run(job, resume=False, overwrite=False, executor=ex))
        except BaseException as exc:  # re-raised by the test
            out["error"] = exc

    thread = threading.Thread(target=target)
    thread.start()
    return thread, out, directory / f"{name}.h5"


def _wait_for(path, timeout=60):
    deadline = time.time() + timeout
    while not path.exists():
        assert time.time() < deadline, f"{path.name} never appeared"
        time.sleep(0.05)


def _finish(thread, out, timeout=240):
    thread.join(timeout)
    assert not thread.is_alive(), "the sweep did not finish"
    if "error" in out:
        raise out["error"]
    return out["summary"]


def _hold_and_lose(ex, control, tmp_path, name, lose, oldest=False):
    """A sweep whose windows are held as they start until `lose(J)` has ended job J: the
    newest job once both have started a window (the oldest with `oldest`, kept for the
    walltime test); returns J, the sweep's summary and its file."""
    _wait_for_workers(ex, 2)
    hold = control / "hold"
    hold.touch()
    thread, out, output = _sweep_in_background(ex, tmp_path, name)
    try:
        deadline = time.time() + 60
        while True:
            started = {p.name.removeprefix("started-") for p in control.glob("started-*")}
            ids = sorted(_job_ids(ex), key=int)
            if started >= set(ids):
                break
            assert time.time() < deadline, f"held windows started in {started} of {ids}"
            time.sleep(0.05)
        job_id = ids[0] if oldest else ids[-1]
        lose(job_id)
    finally:
        hold.unlink()
        for path in control.glob("started-*"):
            path.unlink()
    return job_id, _finish(thread, out), output


def _replacement(ex, lost, timeout=30):
    """The job submitted in place of `lost`, once there (two jobs again, `lost` not one)."""
    deadline = time.time() + timeout
    while True:
        ids = _job_ids(ex)
        if lost not in ids and len(ids) == 2:
            return max(ids, key=int)
        assert time.time() < deadline, f"job {lost} not replaced: {ids}"
        time.sleep(0.1)


def test_a_sweep_on_slurm_matches_the_local_executor(executor, reference, tmp_path):
    path = write_job(tmp_path, "plain", **JOB)
    job, _ = load_job(path)
    summary = summarize(run(job, resume=False, overwrite=False, executor=executor))
    assert summary["failed_tiles"] == []
    assert_same_results(read_arrays(tmp_path / "plain.h5"), reference)
    attrs = read_attrs(tmp_path / "plain.h5", "executor", "cluster")
    assert attrs["executor"] == "slurm"
    assert attrs["cluster"].startswith("SLURMCluster, 2 jobs x 1 worker processes")
    assert run_history(tmp_path / "plain.h5")[0]["executor"] == "slurm"


def test_a_job_cancelled_mid_window_is_replaced_and_the_file_matches(
    executor, reference, control, slurm, tmp_path
):
    before = len(executor.replaced)
    job_id, summary, output = _hold_and_lose(
        executor, control, tmp_path, "cancelled", lambda j: slurm.command("scancel", j)
    )
    assert summary["failed_tiles"] == []
    assert_same_results(read_arrays(output), reference)
    assert _replacement(executor, job_id)
    assert [r["job_id"] for r in executor.replaced[before:]] == [job_id]
    _wait_for_workers(executor, 2)  # the replacement joins


def test_a_drained_node_the_replacement_waits_and_the_sweep_finishes(
    executor, reference, control, slurm, tmp_path
):
    def drain_and_cancel(job_id):
        slurm.command("scontrol", "update", f"NodeName={slurm.node}", "State=DRAIN", "Reason=t")
        slurm.command("scancel", job_id)

    drained = []
    try:
        job_id, summary, output = _hold_and_lose(
            executor, control, tmp_path, "drained", lambda j: drained.append(drain_and_cancel(j))
        )
        assert summary["failed_tiles"] == []
        assert_same_results(read_arrays(output), reference)
        replacement = _replacement(executor, job_id)
        assert slurm.jobs()[replacement] == "PD"  # no node to run on: pending, not lost
        assert executor.replace_lost_jobs() == []
    finally:
        if drained:
            slurm.command("scontrol", "update", f"NodeName={slurm.node}", "State=RESUME")
    _wait_for_workers(executor, 2)


def test_a_failing_window_is_retried_then_recorded(executor, reference, control, tmp_path):
    (control / "fail-5").touch()
    try:
        path = write_job(tmp_path, "failing", **JOB)
        job, _ = load_job(path)
        summary = summarize(run(job, resume=False, overwrite=False, executor=executor))
    finally:
        (control / "fail-5").unlink()
    failed = summary["failed_tiles"]
    assert [(f["tile"], f["attempts"]) for f in failed] == [(3, 3), (4, 3), (5, 3)]
    assert all("injected failure of tile 5" in f["error"] for f in failed)
    assert (control / "attempts").read_text().split() == ["5"] * 3
    got = read_arrays(tmp_path / "failing.h5")
    assert int(got["done"].sum()) == 18 - 3


def readme_slurm_block(root: Path) -> dict:
    """The `executor` block of the README's SLURM section, as a user copies it."""
    text = (root / "README.md").read_text()
    section = text[text.index("### On a SLURM cluster") :]
    block = section[section.index("<<'EOF'\n") + len("<<'EOF'\n") : section.index("\nEOF\n")]
    return yaml.safe_load(block)["executor"]


def test_the_readmes_slurm_section_runs_a_sweep_on_slurm(
    slurm, reference, tmp_path, repo_root, capsys
):
    before = slurm.jobs()  # the module's executor's
    executor = readme_slurm_block(repo_root)
    assert executor["kind"] == "slurm"
    # What a site sets differently: this SLURM's partition, one small job on loopback.
    site = {"partition": slurm.partition, "jobs": 1, "cores": 1, "memory": "3GB"}
    executor["slurm"] |= site | {"interface": "lo", "log_directory": str(tmp_path / "logs")}
    path = write_job(tmp_path, "myjob", **JOB, executor=executor)
    command = ["run", path, "--executor", "slurm"]
    spread = cli_json(capsys, *command, "--dry-run", "--json")  # in this process: warm
    assert (spread["spread_executor"], spread["spread_workers"]) == ("slurm", 1)
    assert spread["spread_windows"] == 6 and spread["spread_windows_per_worker"] == "6.0"
    assert not list(tmp_path.glob("*.h5")) and slurm.jobs() == before  # it submits nothing

    done = cli_process(*command, "-q", env=ENV, timeout=300)
    assert done.rc == 0, done.err[-2000:]
    assert_same_results(read_arrays(tmp_path / "myjob.h5"), reference)
    assert read_attrs(tmp_path / "myjob.h5", "executor")["executor"] == "slurm"
    _no_jobs_left(slurm, keep=before)
    assert len(list((tmp_path / "logs").glob("*.err"))) == 1  # the worker job's log is there


BAD = [
    ({"partition": "nope"}, "SLURM refuses the worker job: allocation failure: Invalid partition"),
    ({"memory": "lots"}, "executor.slurm.memory: memory per job like 4GB"),
    ({"walltime": "1h"}, "executor.slurm.walltime: walltime as HH:MM:SS"),
    ({"processes": 4, "cores": 2}, "processes (4) exceed cores (2) per job"),
    ({"python": "/bin/false"}, "the SLURM worker jobs ended before a worker joined"),
]


@pytest.mark.parametrize("change, message", BAD, ids=[next(iter(c)) for c, _ in BAD])
def test_bad_slurm_settings_are_one_line_exit_2_and_no_file(
    slurm, tmp_path, capsys, change, message
):
    before = slurm.jobs()  # the module's executor's
    block = {**_slurm_block(), "jobs": 1, "log_directory": str(tmp_path / "logs"), **change}
    path = write_job(tmp_path, "bad", **JOB, executor={"kind": "slurm", "slurm": block})
    rc, _, err = cli(capsys, "run", path, "-q")
    assert rc == 2
    err = err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not list(tmp_path.glob("*.h5"))
    if "python" not in change:  # the failed worker job's output stays, the message says where
        assert not (tmp_path / "logs").exists()
    _no_jobs_left(slurm, keep=before)
    assert not list(Path.cwd().glob("slurm-*.out"))


def _no_jobs_left(slurm, keep=(), timeout=15):
    """Until SLURM lists no job but those of `keep` (a closed job sits in CG for a second)."""
    deadline = time.time() + timeout
    while set(slurm.jobs()) - set(keep):
        assert time.time() < deadline, f"jobs left behind: {slurm.jobs()}"
        time.sleep(0.1)


def test_a_job_that_hits_its_walltime_is_replaced_and_the_file_matches(
    executor, reference, control, slurm, tmp_path
):
    def expire(job_id):
        # SLURM's time limits are whole minutes, checked every 30 s: let the job pass one.
        start = slurm.command("squeue", "-h", "-j", job_id, "-o", "%M").strip()
        elapsed = walltime_s(start if start.count(":") == 2 else f"0:{start}")
        time.sleep(max(0, 62 - elapsed))
        slurm.command("scontrol", "update", f"JobId={job_id}", "TimeLimit=1")
        deadline = time.time() + 60
        while slurm.jobs().get(job_id) == "R":
            assert time.time() < deadline, "the job outlived its walltime"
            time.sleep(0.2)
        state = slurm.command("scontrol", "show", "job", job_id)
        assert "JobState=TIMEOUT" in state or "Reason=TimeLimit" in state, state

    before = len(executor.replaced)
    job_id, summary, output = _hold_and_lose(
        executor, control, tmp_path, "walltime", expire, oldest=True
    )
    assert summary["failed_tiles"] == []
    assert_same_results(read_arrays(output), reference)
    assert _replacement(executor, job_id)
    assert [r["job_id"] for r in executor.replaced[before:]] == [job_id]


def test_executor_flags_and_the_slurm_block(tmp_path, capsys):
    path = write_job(tmp_path, "f", **JOB, executor={"kind": "dask", "cluster": "local:2"})
    job, _ = load_job(path)
    from cylsweep.run.executors.choice import with_command_line

    spec = with_command_line(job, "slurm", None, None).executor
    assert (spec.kind, spec.cluster, spec.slurm) == ("slurm", None, None)
    bad = write_job(tmp_path, "g", **JOB, executor={"kind": "dask", "slurm": {"jobs": 1}})
    assert cli(capsys, "run", bad, "-q").rc == 2
    options = cluster_options(
        load_job(
            write_job(
                tmp_path,
                "h",
                **JOB,
                executor={
                    "kind": "slurm",
                    "slurm": {"walltime": "02:00:00", "job_extra": ["--exclusive"]},
                },
            )
        )[0].executor.slurm
    )
    assert options["processes"] == 1 and options["job_extra_directives"] == ["--exclusive"]
    assert options["worker_extra_args"][:2] == ["--lifetime", f"{7200 - 300}s"]
    assert yaml.safe_load(path.read_text())["executor"]["kind"] == "dask"


def test_jobs_that_never_start_a_worker_stop_the_replacing(monkeypatch):
    """The policy without SLURM: jobs that end before their worker joined are replaced until
    `MAX_START_FAILURES`, then the pending windows are cancelled with the reason."""
    from types import SimpleNamespace

    from cylsweep.run.executors import slurm as slurm_executor

    submitted = []

    class Cluster:
        def __init__(self):
            self.worker_spec, self.workers, self._i = {}, {}, 0
            self.scale(jobs=2)

        def scale(self, jobs):
            while len(self.worker_spec) < jobs:
                name = f"job-{self._i}"
                self._i += 1
                submitted.append(name)
                self.worker_spec[name] = {}
                self.workers[name] = SimpleNamespace(job_id=str(len(submitted)))

    cancelled = []
    ex = object.__new__(SlurmExecutor)
    ex.slurm_cluster, ex.slurm = Cluster(), SimpleNamespace(jobs=2)
    ex.client = SimpleNamespace(cancel=cancelled.extend)
    ex._futures = {"window-future": []}
    ex.replaced, ex.start_failures, ex.gave_up, ex._issued = [], 0, None, 2
    ex._lock, ex._joined = threading.Lock(), {"1"}  # job 1's worker joined, then was lost
    monkeypatch.setattr(slurm_executor, "squeue_states", lambda ids: {})  # all of them ended
    rounds = 0
    while ex.gave_up is None:
        assert ex.replace_lost_jobs(), "a lost job was not seen"
        rounds += 1
        assert rounds < 10
    assert ex.start_failures >= slurm_executor.MAX_START_FAILURES
    assert "ended before their worker joined" in ex.gave_up
    assert cancelled == ["window-future"]
    assert len(set(submitted)) == len(submitted)  # fresh names: none reused
    assert ex.replace_lost_jobs() == []  # and no more submitted
