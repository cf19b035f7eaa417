"""The executor's own LocalCluster (`--cluster local:N`) is private to its user: it listens
on loopback only, speaks TLS only, and a peer without the credentials made for it, of this
user or another, gets no answer from the scheduler or a worker. Ctrl-C stops it without a
traceback from any worker.
"""

import os
import signal
import subprocess
import textwrap
import time

import psutil
import pytest
from distributed import Client, Security

from cli_helpers import CYLSWEEP, ENV
from cylsweep.config.job import ExecutorSpec
from cylsweep.errors import ExecutorError
from cylsweep.run.executors.dask import DaskExecutor, check_scheduler
from sweep_helpers import KILL_JOB, done_count, write_job

#: Another account (nobody): a user of the same machine who should not reach the cluster.
OTHER_UID = 65534


@pytest.fixture(scope="module")
def executor():
    e = DaskExecutor(ExecutorSpec(kind="dask", cluster="local:1"))
    yield e
    e.close()


def _addresses(executor):
    cluster = executor.cluster
    return [cluster.scheduler_address, *(w.worker_address for w in cluster.workers.values())]


def _listening(process):
    return {
        (c.laddr.ip, c.laddr.port)
        for c in process.net_connections(kind="inet")
        if c.status == psutil.CONN_LISTEN
    }


def test_it_listens_on_loopback_only_and_speaks_tls(executor):
    # The worker processes, whole; in this process (which other tests share), the sockets of
    # the cluster: the scheduler's and nannies' listeners and the scheduler's HTTP server.
    pids = executor.client.run(os.getpid).values()
    workers = set().union(*(_listening(psutil.Process(pid)) for pid in pids))
    assert workers and {ip for ip, _ in workers} == {"127.0.0.1"}, workers
    cluster = executor.cluster
    http = getattr(cluster.scheduler, "http_server", None)
    served = {s.getsockname()[:2] for s in getattr(http, "_sockets", {}).values()}
    assert {ip for ip, _ in served} <= {"127.0.0.1"}, served
    mine = _listening(psutil.Process())
    for address in _addresses(executor):
        assert address.startswith("tls://"), address
        host, port = address.removeprefix("tls://").rsplit(":", 1)
        assert host == "127.0.0.1" and (host, int(port)) in mine | workers, address
    assert "TLS" in executor.provenance()["cluster"]


def test_a_client_without_its_credentials_cannot_run_code(executor):
    address = executor.address
    with Client(address, security=executor.security, timeout=10) as mine:
        assert mine.run(os.getuid)  # the credentials work: the refusals below are theirs
    check_scheduler(address, executor.security, 10)
    # Dask's own client: no TLS, TLS without a certificate, TLS with credentials of its own.
    for security in (None, Security(), Security.temporary()):
        with pytest.raises(ExecutorError, match="cannot use the Dask scheduler"):
            check_scheduler(address, security, 3)


#: A peer as another user, with the standard library only: a TLS connection to each address,
#: with the client certificate and key read from stdin if any, then a read. A Dask server
#: speaks first once the connection is up (its handshake), so a reply means it let the peer in.
PROBE = textwrap.dedent(
    """
    import os, socket, ssl, sys, tempfile
    pem = sys.stdin.read()
    cert = None
    if pem:
        cert = tempfile.mkstemp(suffix=".pem")[1]
        with open(cert, "w") as file:
            file.write(pem)
    for address in sys.argv[1:]:
        host, port = address.removeprefix("tls://").rsplit(":", 1)
        context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
        context.check_hostname = False
        context.verify_mode = ssl.CERT_NONE
        if cert:
            context.load_cert_chain(cert)
        try:
            with socket.create_connection((host, int(port)), timeout=5) as raw:
                with context.wrap_socket(raw) as conn:
                    answer = conn.recv(64)
        except (OSError, ssl.SSLError) as exc:
            answer = b""
        print(os.getuid(), address, "let in" if answer else "refused")
    """
)


def _probe_as(uid, pem, addresses):
    done = subprocess.run(
        ["/usr/bin/python3", "-c", PROBE, *addresses],
        input=pem,
        user=uid,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to act as another user")
@pytest.mark.skipif(not os.access("/usr/bin/python3", os.X_OK), reason="no system Python")
def test_another_user_is_refused_by_the_scheduler_and_every_worker(executor):
    addresses = _addresses(executor)
    refused = _probe_as(OTHER_UID, "", addresses)
    assert refused == [f"{OTHER_UID} {a} refused" for a in addresses]
    # The same probe holding the cluster's credentials is let in: the refusal is the TLS's.
    security = executor.security
    let_in = _probe_as(OTHER_UID, security.tls_client_key + security.tls_client_cert, addresses)
    assert let_in == [f"{OTHER_UID} {a} let in" for a in addresses]


def test_ctrl_c_stops_the_cluster_without_a_worker_traceback(tmp_path):
    grid = {"D": {"logspace": [-2, 0], "num": 6}, "A": {"linspace": [0.6, 1.0], "num": 4}}
    job = {**KILL_JOB, "grid": {**KILL_JOB["grid"], **grid}, "window_size": 2}
    path = write_job(tmp_path, "stopped", **job)
    output = tmp_path / "stopped.h5"
    run = subprocess.Popen(
        [*CYLSWEEP, "run", str(path), "-q", "--cluster", "local:2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        start_new_session=True,  # Ctrl-C at a terminal signals the whole process group
    )
    deadline = time.time() + 300
    while time.time() < deadline and run.poll() is None and done_count(output) <= 0:
        time.sleep(0.05)
    assert run.poll() is None, "the run ended before it could be interrupted"
    os.killpg(run.pid, signal.SIGINT)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "points are safe" in lines[0] and "--resume" in lines[0], lines
