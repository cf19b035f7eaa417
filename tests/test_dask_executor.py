"""The Dask executor on an existing scheduler: a worker killed mid-sweep, a tile that always
fails, a killed driver resumed with and without the cluster, and the executor options.

One LocalCluster of two worker processes, on plain TCP as a user's own scheduler may be,
serves the module; its workers compile the kernels once. (The executor's own LocalCluster,
private to its user: tests/test_private_cluster.py.)
Every sweep is compared with a run of the same job by the local executor on one device,
whose batches have the layout a worker's have, so the results must be identical.
"""

import contextlib
import json
import logging
import os
import shutil
import signal
import socket
import threading
import time

import jax
import numpy as np
import psutil
import pytest
from distributed import Client, LocalCluster

import worker_faults
from cli_helpers import cli, cli_process
from cylsweep.analysis.summary import format_summary, summarize
from cylsweep.config.job import ExecutorSpec, SecuritySpec, load_job
from cylsweep.plan.resolve import plan_job
from cylsweep.progress import Callbacks
from cylsweep.run.executors.choice import with_command_line
from cylsweep.run.executors.dask import DaskExecutor, tls, worker_environment
from cylsweep.run.executors.local import LocalExecutor
from cylsweep.run.runner import apply_overrides, run
from sweep_helpers import (
    KILL_JOB,
    assert_same_results,
    kill_when_partly_done,
    read_arrays,
    read_attrs,
    run_history,
    write_job,
)

#: The kill-and-resume job of the local mode (18 one-point tiles), in 6 windows of 3.
JOB = {**KILL_JOB, "window_size": 3}
TILES = 18


def _job(path, output=None):
    job, _ = load_job(path)
    return apply_overrides(job, None if output is None else str(output), None)


@pytest.fixture(scope="module")
def cluster():
    c = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        env=worker_environment(),
        silence_logs=logging.ERROR,
    )
    yield c
    c.close()


@pytest.fixture(scope="module")
def one_device():
    return LocalExecutor(jax.local_devices()[:1])


@pytest.fixture(scope="module")
def reference(tmp_path_factory, one_device):
    directory = tmp_path_factory.mktemp("reference")
    path = write_job(directory, "local", **JOB)
    run(_job(path), resume=False, overwrite=False, executor=one_device)
    return read_arrays(directory / "local.h5")


def _dask(cluster, **spec):
    return DaskExecutor(
        ExecutorSpec(kind="dask", scheduler=cluster.scheduler_address, **spec.pop("spec", {})),
        **spec,
    )


def test_a_failing_window_is_retried_then_recorded_and_the_rest_completes(
    cluster, reference, one_device, tmp_path, monkeypatch, capsys
):
    attempts = tmp_path / "attempts.txt"

    def fail_tile_5(tile_index):  # runs in the workers: pickled by value
        if tile_index == 5:
            with open(attempts, "a") as log:
                log.write("5\n")
            raise RuntimeError("injected failure of tile 5")

    with Client(cluster.scheduler_address, set_as_default=False) as client:
        worker_faults.inject(client, fail_tile_5)
        try:
            path = write_job(tmp_path, "failing", **JOB)
            scheduler = cluster.scheduler_address
            code, out, err = cli(capsys, "run", path, "-q", "--scheduler", scheduler)
        finally:
            worker_faults.remove(client)
    # Tile 5 is in the window of tiles 3, 4, 5: the window's task fails, so do its tiles.
    window = next(w for w in plan_job(_job(path)).windows if 5 in {t.index for t in w})
    assert [t.index for t in window] == [3, 4, 5]
    assert code == 1
    assert "3 tile(s) failed" in err and "--resume" in err
    assert "FAILED   3 tile(s) after 3 attempts" in out and "injected failure" in out
    assert attempts.read_text().split() == ["5"] * 3  # 1 + retries (default 2)

    output = tmp_path / "failing.h5"
    got = read_arrays(output)
    expected_done = np.ones_like(got["done"], dtype=bool)
    for tile in window:
        expected_done[tile.region] = False
    np.testing.assert_array_equal(got["done"].astype(bool), expected_done)
    assert_same_results(got, reference, where=expected_done)
    attrs = read_attrs(output, "failed_tiles", "complete")
    failed = json.loads(attrs["failed_tiles"])
    assert attrs["complete"] == 0
    assert [(e["tile"], e["attempts"]) for e in failed] == [(3, 3), (4, 3), (5, 3)]
    assert all("RuntimeError: injected failure of tile 5" in e["error"] for e in failed)

    # --resume retries exactly that window (here on the local executor) and completes the file.
    summary = summarize(run(_job(path), resume=True, overwrite=False, executor=one_device))
    assert summary["failed_tiles"] == [] and "FAILED" not in format_summary(summary)
    got = read_arrays(output)
    assert got["done"].all()
    assert_same_results(got, reference)
    history = run_history(output)
    assert [(h["executor"], h["points"]) for h in history] == [("dask", TILES), ("local", 3)]


def test_killed_driver_resumes_with_and_without_the_cluster(
    cluster, reference, one_device, tmp_path
):
    path = write_job(tmp_path, "driver", **JOB)
    output = tmp_path / "driver.h5"
    address = cluster.scheduler_address
    at_kill = kill_when_partly_done(
        ["run", path, "-q", "--scheduler", address], output, low=3, total=TILES
    )
    copy = tmp_path / "driver_copy.h5"
    shutil.copyfile(output, copy)

    resumed = cli_process("run", path, "--resume", "-q", "--scheduler", address)
    assert resumed.rc == 0, resumed.err
    run(_job(path, copy), resume=True, overwrite=False, executor=one_device)

    for file, executor in ((output, "dask"), (copy, "local")):
        got = read_arrays(file)
        assert got["done"].all()
        assert_same_results(got, reference)
        history = run_history(file)
        assert [(h["executor"], h["points"], h["resumed"]) for h in history] == [
            (executor, TILES - at_kill, True)
        ]


def test_a_job_without_window_size_gets_three_windows_a_worker_and_the_same_bits(
    cluster, reference, tmp_path
):
    job = {k: v for k, v in JOB.items() if k != "window_size"}
    path = write_job(tmp_path, "sized", **job)
    executor = _dask(cluster)
    try:
        run(_job(path), resume=False, overwrite=False, executor=executor)
    finally:
        executor.close()
    got = read_arrays(tmp_path / "sized.h5")
    assert got["done"].all()
    assert_same_results(got, reference)
    stored = read_attrs(tmp_path / "sized.h5", "config_yaml")["config_yaml"]
    # 18 points on the module's 2 workers: 3 windows a worker, of 3 points
    assert "window_size: 3" in stored


# Last of the cluster's tests: the worker that replaces the killed one compiles from scratch.
def test_worker_killed_mid_sweep_the_sweep_finishes_with_local_results(
    cluster, reference, tmp_path
):
    executor = _dask(cluster)
    client = executor.client
    killed = {}

    def kill_a_busy_worker(points):
        if killed:
            return
        pids = client.run(os.getpid)
        busy = [w for w, keys in client.processing().items() if keys]
        killed["address"] = busy[0]
        killed["pid"] = pids[busy[0]]
        os.kill(killed["pid"], signal.SIGKILL)

    path = write_job(tmp_path, "killed", **JOB)
    try:
        run(
            _job(path),
            resume=False,
            overwrite=False,
            executor=executor,
            progress=Callbacks(on_written=kill_a_busy_worker),
        )
    finally:
        executor.close()
    assert killed, "no tile completed"
    assert not psutil.pid_exists(killed["pid"]) or (
        psutil.Process(killed["pid"]).status() == psutil.STATUS_ZOMBIE
    )
    got = read_arrays(tmp_path / "killed.h5")
    assert got["done"].all()
    assert_same_results(got, reference)
    attrs = read_attrs(tmp_path / "killed.h5", "executor", "cluster", "devices", "failed_tiles")
    assert attrs["executor"] == "dask"
    assert attrs["cluster"].startswith(f"scheduler {cluster.scheduler_address}")
    assert attrs["devices"] == "2 workers: 1 x cpu (cpu) each"
    history = run_history(tmp_path / "killed.h5")
    assert json.loads(attrs["failed_tiles"]) == []
    assert [h["executor"] for h in history] == ["dask"] and history[0]["failed_tiles"] == 0


BAD_OPTIONS = [
    (["--cluster", "local:0"], "--cluster: local:N needs N >= 1"),
    (["--cluster", "foo"], "--cluster: expected local:N"),
    (["--executor", "local", "--cluster", "local:2"], "--cluster needs --executor dask"),
    (["--cluster", "local:2", "--scheduler", "tcp://127.0.0.1:1"], "exclude each other"),
]


@pytest.mark.parametrize("options, message", BAD_OPTIONS, ids=["zero", "foo", "local", "both"])
def test_bad_executor_options_are_one_line_exit_2_and_no_file(tmp_path, capsys, options, message):
    path = write_job(tmp_path, "bad", **JOB)
    rc, _, err = cli(capsys, "run", path, "-q", *options)
    assert rc == 2
    err = err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not list(tmp_path.glob("*.h5"))


def test_bad_executor_block_in_the_job_file_names_its_key(tmp_path, capsys):
    path = write_job(tmp_path, "bad", **JOB, executor={"kind": "dask", "cluster": "local:x"})
    rc, _, err = cli(capsys, "run", path, "-q")
    assert rc == 2
    err = err.strip().splitlines()
    assert len(err) == 1 and "executor.cluster: expected local:N" in err[0], err
    tls = write_job(tmp_path, "tls", **JOB, executor={"kind": "dask", "scheduler": "tls://h:1"})
    rc, _, err = cli(capsys, "run", tls, "-q")
    assert rc == 2
    assert "a tls:// scheduler needs security" in err
    assert not list(tmp_path.glob("*.h5"))


def test_unreachable_scheduler_is_one_line_exit_2_and_no_file(tmp_path, capsys):
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = write_job(tmp_path, "lost", **JOB, executor={"kind": "dask", "connect_timeout": 2})
    address = f"tcp://127.0.0.1:{port}"
    rc, _, err = cli(capsys, "run", path, "-q", "--scheduler", address)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"cannot use the Dask scheduler at {address}" in lines[0], lines
    assert not list(tmp_path.glob("*.h5"))


@contextlib.contextmanager
def _peer(answer: bytes | None):
    """A TCP server on loopback that accepts and then sends `answer` to whatever it reads, or
    (None) never answers: the address, while the context is open."""
    server = socket.create_server(("127.0.0.1", 0))
    held = []

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            held.append(conn)
            if answer is not None:
                conn.recv(1024)
                conn.sendall(answer)

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        server.close()
        for conn in held:
            conn.close()


HTTP_400 = b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n"


@pytest.mark.parametrize(
    "answer, message",
    [(None, "no answer within 2 s"), (HTTP_400, "is not a Dask scheduler")],
    ids=["silent", "http"],
)
def test_a_peer_that_is_no_scheduler_is_one_line_within_the_connect_timeout(
    tmp_path, capsys, answer, message
):
    path = write_job(tmp_path, "wrong", **JOB, executor={"kind": "dask", "connect_timeout": 2})
    with _peer(answer) as address:
        started = time.perf_counter()
        rc, _, err = cli(capsys, "run", path, "-q", "--scheduler", address)
        took = time.perf_counter() - started
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"at {address}: " in lines[0] and message in lines[0], lines
    assert took < 2 + 10, took  # bounded by the timeout (was: forever, or a 3 EiB allocation)
    assert not list(tmp_path.glob("*.h5"))


def test_a_worker_address_given_as_the_scheduler_is_one_line(cluster, tmp_path, capsys):
    # A generous timeout: a loaded machine's worker once took over 5 s to answer the
    # handshake, and the test is about what the answer says, not how soon it comes.
    path = write_job(tmp_path, "worker", **JOB, executor={"kind": "dask", "connect_timeout": 30})
    worker = next(iter(cluster.workers.values())).worker_address
    rc, _, err = cli(capsys, "run", path, "-q", "--scheduler", worker)
    assert rc == 2
    assert err.strip().splitlines() == [
        f"cylsweep run: error: cannot use the Dask scheduler at {worker}: what answers there is "
        "not a Dask scheduler; give the scheduler's port (8786 by default), not the dashboard's "
        "(8787)"
    ]


def test_a_malformed_scheduler_address_is_one_line_and_nothing_at_exit(tmp_path):
    path = write_job(tmp_path, "malformed", **JOB)
    ran = cli_process("run", path, "-q", "--scheduler", "tcp://bad host:x", timeout=120)
    assert ran.rc == 2
    lines = ran.err.strip().splitlines()  # no traceback from Client.__del__ at exit either
    assert len(lines) == 1 and "cannot use the Dask scheduler at tcp://bad host:x" in lines[0]
    assert not list(tmp_path.glob("*.h5"))


def test_the_security_block_reaches_dask_as_tls_settings():
    spec = SecuritySpec(ca_file="ca.pem", cert="client.pem", key="client-key.pem")
    security = tls(spec)
    assert (security.tls_ca_file, security.tls_client_cert, security.tls_client_key) == (
        "ca.pem",
        "client.pem",
        "client-key.pem",
    )
    assert security.require_encryption
    assert tls(None) is None


def test_command_line_executor_flags_override_the_job_file(tmp_path):
    path = write_job(tmp_path, "on_cluster", **JOB, executor={"kind": "dask", "scheduler": "h:1"})
    job = _job(path)
    local = with_command_line(job, "local", None, None).executor
    assert (local.kind, local.scheduler, local.cluster) == ("local", None, None)
    mine = with_command_line(job, None, "local:3", None).executor
    assert (mine.kind, mine.scheduler, mine.cluster) == ("dask", None, "local:3")
    other = with_command_line(_job(write_job(tmp_path, "plain", **JOB)), None, None, "h:2").executor
    assert (other.kind, other.scheduler) == ("dask", "h:2")
    assert with_command_line(job, None, None, None) is job
    # Where tiles are solved is not what the result is: same hash, so files resume across.
    assert plan_job(job).hash == plan_job(with_command_line(job, "local", None, None)).hash


def test_a_boundary_search_on_the_cluster_writes_what_the_local_one_does(
    cluster, one_device, tmp_path
):
    """`cylsweep boundary` solves its rounds' points as tasks on the cluster's workers; each
    round fits one task, so its groups are the local executor's and the files agree."""
    from cylsweep.analysis.boundary import BoundaryFile
    from cylsweep.run.boundary import BoundarySpec, find_boundary

    job = _job(write_job(tmp_path, "bnd"))
    spec = BoundarySpec(base=1, levels=1)
    local = find_boundary(job, spec, tmp_path / "local.h5", executor=one_device)
    executor = _dask(cluster)
    try:
        remote = find_boundary(job, spec, tmp_path / "dask.h5", executor=executor)
    finally:
        executor.close()
    assert [e["points"] for e in remote["inputs"]] == [e["points"] for e in local["inputs"]]
    a, b = BoundaryFile.open(tmp_path / "local.h5").rf, BoundaryFile.open(tmp_path / "dask.h5").rf
    np.testing.assert_array_equal(a.done, b.done)
    np.testing.assert_array_equal(a.fit[a.done], b.fit[b.done])
