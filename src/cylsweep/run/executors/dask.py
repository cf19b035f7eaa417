"""The Dask executor: one task per window, solved by `Engine.solve_window` in a worker process.

The unit of work is the plan's window (consecutive tiles of one input, `sweep.Plan.windows`),
as in the local executor, so both give the same batches and the same bits. What travels: the
driver sends each task the resolved job as YAML text and a window index; the worker re-plans
from that text (once per job: `_engine` keeps one `Engine` per plan hash, so a worker compiles
each kernel once, not once per window) and sends back the tiles' numpy arrays. No JAX object
crosses a process boundary, and the driver alone writes the result file, each window's
pending tiles as the window completes (`distributed.as_completed`).

Workers are configured before JAX starts its backend in them (`prepare_worker`, run by a
worker plugin when the worker joins and again at the top of every task): float64, XLA's
Eigen thread pool off and `CYLSWEEP_WORKER_DEVICES` host devices (default 1), so that
workers × threads does not exceed the cores, and no GPU memory preallocation, so that
several workers can share a GPU. A LocalCluster gets the same environment before its
processes spawn.

The local cluster is private to its user. Loopback is no protection on a shared machine:
anyone there can connect to 127.0.0.1, and anyone who connects to a Dask scheduler runs code
as you (tasks are pickles). So a LocalCluster speaks TLS with credentials made for it, in
memory, at start (`Security.temporary()`): the scheduler and workers accept only peers that
present them, and only this process and the workers it spawns hold them.

An existing scheduler (`--scheduler`) is checked before a `Client` is made: a connection, the
comm handshake and an `identity` request that must answer as a scheduler, all within
`connect_timeout` (`check_scheduler`). A peer that accepts and never answers, an HTTP port
or a malformed address is then one line, not a hang or a traceback from `Client.__del__`.

Faults: a worker that dies is replaced by its nanny and the scheduler reruns its tasks
elsewhere; a task that raises is retried `executor.retries` times (Dask's `retries=`) and
then reported back to the runner as a `TileFailure` for each of its pending tiles, while the
other windows complete.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import threading
import time
import uuid
from asyncio import CancelledError
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from cylsweep.config.job import (
    ExecutorSpec,
    SecuritySpec,
    job_from_mapping,
    local_cluster_workers,
)
from cylsweep.config.loading import read_yaml_text
from cylsweep.engine.devices import backend_started, describe, sweep_devices
from cylsweep.engine.engine import Engine
from cylsweep.engine.process import prepare
from cylsweep.engine.tangents import solve_with_tangents
from cylsweep.errors import ExecutorError
from cylsweep.plan.grid import Tile
from cylsweep.plan.records import TileResult
from cylsweep.plan.resolve import Plan, plan_job, resolved_yaml
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.run.executors.base import TileFailure, Write, default_workers

try:
    from distributed import Client, LocalCluster, Security, as_completed
    from distributed.comm import connect
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:  # the `cluster` extra is not installed
    raise ExecutorError(
        'the Dask executor needs dask[distributed]: pip install "cylsweep[cluster]"'
    ) from None

#: Host devices per worker process (a CPU worker's `Engine` splits its batches over them).
WORKER_DEVICES_ENV = "CYLSWEEP_WORKER_DEVICES"

#: XLA's Eigen thread pool would give each worker as many threads as the node has cores.
XLA_SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false"

#: Loopback only: a LocalCluster never listens on another interface.
LOOPBACK = "127.0.0.1"

#: Set in a LocalCluster's workers: Ctrl-C is the driver's to handle (it closes the cluster),
#: so a worker ignores SIGINT rather than print its own KeyboardInterrupt traceback.
LOCAL_WORKER_ENV = "CYLSWEEP_LOCAL_WORKER"


def worker_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment a worker process needs before JAX starts in it."""
    base = dict(os.environ if base is None else base)
    flags = base.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        flags = f"{flags} {XLA_SINGLE_THREAD}".strip()
    return {
        "XLA_FLAGS": flags,
        "XLA_PYTHON_CLIENT_PREALLOCATE": base.get("XLA_PYTHON_CLIENT_PREALLOCATE", "false"),
        "OMP_NUM_THREADS": base.get("OMP_NUM_THREADS", "1"),
        "OPENBLAS_NUM_THREADS": base.get("OPENBLAS_NUM_THREADS", "1"),
        "MKL_NUM_THREADS": base.get("MKL_NUM_THREADS", "1"),
    }


def prepare_worker() -> None:
    """Configure JAX in this process, if its backend has not started yet; idempotent."""
    if not backend_started():
        os.environ.update(worker_environment())
        # as in the CLI; the cache is on unless CYLSWEEP_COMPILATION_CACHE=off
        prepare(cpu_slots=int(os.environ.get(WORKER_DEVICES_ENV, "1")))


def prepare_driver() -> None:
    """The driver solves nothing: keep its JAX off the GPU memory that workers on the same
    node need (no effect once JAX's backend has started)."""
    if not backend_started():
        os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")


class WorkerSetup(WorkerPlugin):
    """Runs `prepare_worker` in every worker as it joins, before any task."""

    name = "cylsweep-worker-setup"

    def setup(self, worker: Any) -> None:
        prepare_worker()
        # A worker that its nanny restarts did not inherit the ignored SIGINT (see
        # `_sigint_ignored`); the setup runs on the worker's event loop, its main thread.
        if (
            os.environ.get(LOCAL_WORKER_ENV)
            and threading.current_thread() is threading.main_thread()
        ):
            signal.signal(signal.SIGINT, signal.SIG_IGN)


_PLANS: dict[str, Plan] = {}
_ENGINES: dict[str, Engine] = {}


def _engine(config_yaml: str) -> tuple[Plan, Engine]:
    """The plan of a job and this worker's one `Engine` for it (compiled once per process)."""
    if config_yaml not in _PLANS:
        source = "the job sent by the driver"
        job = job_from_mapping(read_yaml_text(config_yaml, source), source)
        _PLANS[config_yaml] = plan_job(job)
    plan = _PLANS[config_yaml]
    if plan.hash not in _ENGINES:
        _ENGINES[plan.hash] = Engine(plan, sweep_devices())
    return plan, _ENGINES[plan.hash]


def solve_window(config_yaml: str, window_index: int) -> list[dict[str, Any]]:
    """The task: solve one window of the plan; numpy arrays and plain numbers back, per tile."""
    prepare_worker()
    plan, engine = _engine(config_yaml)
    window = plan.windows[window_index]
    results = engine.solve_window(window)
    finished = time.time()
    return [
        {"tile": r.tile.index, "data": r.data, "stats": r.stats, "finished": finished}
        for r in results
    ]


def solve_point_batch(
    config_yaml: str, input_index: int, D: np.ndarray, A: np.ndarray, P: np.ndarray
) -> dict[str, np.ndarray]:
    """The task of an adaptive search: arbitrary points of one input, with derivatives."""
    prepare_worker()
    _, engine = _engine(config_yaml)
    return solve_with_tangents(engine, input_index, D, A, P)


def worker_description() -> str:
    """The devices of this worker (runs `prepare_worker` first)."""
    prepare_worker()
    return describe(sweep_devices())


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while worker processes spawn, so that they inherit it ignored (Python
    installs its KeyboardInterrupt handler only where SIGINT is not ignored)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def start_local_cluster(workers: int, security: Security) -> LocalCluster:
    """A LocalCluster of `workers` processes, one thread each, on loopback, no dashboard,
    reachable only with `security`'s credentials."""
    with _sigint_ignored():
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host=LOOPBACK,
            protocol="tls",
            security=security,
            dashboard_address=None,
            worker_dashboard_address=None,
            env={**worker_environment(), LOCAL_WORKER_ENV: "1"},
            # A private cluster's user reads failures from cylsweep (a tile's one line), not
            # from its workers' logs; at Ctrl-C a worker whose heartbeat meets the closed
            # scheduler would log a traceback at ERROR (seen once in CI).
            silence_logs=logging.CRITICAL,
        )


def check_scheduler(address: str, security: Security | None, timeout: float) -> None:
    """Raise `ExecutorError` unless a Dask scheduler answers at `address` within `timeout`
    seconds: connection, handshake and an `identity` reply together."""

    async def identity() -> Any:
        args = (security or Security()).get_connection_args("client")
        comm = await connect(address, timeout=timeout, **args)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded() -> Any:
        return await asyncio.wait_for(identity(), timeout)

    # On a thread of its own: the caller may be inside a running event loop (a notebook).
    with ThreadPoolExecutor(1) as pool:
        try:
            reply = pool.submit(asyncio.run, bounded()).result()
        except TimeoutError:
            raise ExecutorError(
                f"cannot use the Dask scheduler at {address}: no answer within "
                f"{timeout:g} s (executor.connect_timeout); is it a Dask scheduler's address?"
            ) from None
        except (OSError, ValueError, TypeError) as exc:  # refused, malformed, TLS refused
            raise ExecutorError(
                f"cannot use the Dask scheduler at {address}: {one_line(exc)}"
            ) from None
        except Exception:  # an answer that is not Dask's protocol (e.g. a frame of 3 EiB)
            reply = None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise ExecutorError(
            f"cannot use the Dask scheduler at {address}: what answers there is not a Dask "
            "scheduler; give the scheduler's port (8786 by default), not the dashboard's (8787)"
        )


def tls(spec: SecuritySpec | None) -> Security | None:
    """`distributed.Security` from the job's `executor.security` block."""
    if spec is None:
        return None
    return Security(
        tls_ca_file=spec.ca_file,
        tls_client_cert=spec.cert,
        tls_client_key=spec.key,
        require_encryption=spec.require_encryption,
    )


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}"[:500]


class DaskExecutor:
    """Windows of tiles as Dask tasks. `security` overrides `spec.security` (e.g. a dask-jobqueue
    cluster's own)."""

    kind = "dask"

    def __init__(
        self,
        spec: ExecutorSpec,
        *,
        security: Security | None = None,
    ):
        self.spec = spec
        self.cluster: LocalCluster | None = None
        self.client: Client | None = None
        #: Seconds from a task's end in its worker to the end of its tile's write, per tile.
        self.handoff_s: list[float] = []
        self._futures: dict[Any, list[Tile]] = {}
        address = spec.scheduler
        security = security or tls(spec.security)
        try:
            if address is None:
                workers = local_cluster_workers(spec.cluster) if spec.cluster else default_workers()
                security = Security.temporary()
                self.cluster = start_local_cluster(workers, security)
                address = self.cluster.scheduler_address
            else:
                check_scheduler(address, security, spec.connect_timeout)
            self.client = Client(
                address,
                timeout=spec.connect_timeout,
                security=security,
                set_as_default=False,
            )
            self.client.register_plugin(WorkerSetup())
            devices = self.client.run(worker_description)
        except (OSError, TimeoutError, ValueError) as exc:
            self.close()
            raise ExecutorError(
                f"cannot use the Dask scheduler at {address}: {one_line(exc)}"
            ) from None
        self.address = address
        self.devices = devices
        #: The credentials the client connects with (a LocalCluster's own, made at start).
        self.security = security

    def provenance(self) -> dict[str, str]:
        if self.cluster is not None:
            n = len(self.cluster.workers)
            cluster = (
                f"LocalCluster, {n} worker processes x 1 thread on {LOOPBACK}, "
                "TLS with credentials made for it"
            )
        else:
            cluster = f"scheduler {self.address}, {len(self.devices)} workers at start"
        kinds = sorted(set(self.devices.values()))
        devices = f"{len(self.devices)} workers: " + "; ".join(f"{k} each" for k in kinds)
        return {"executor": "dask", "cluster": cluster, "devices": devices}

    def run(
        self, plan: Plan, todo: list[Tile], write: Write, progress: ProgressMeter = NO_PROGRESS
    ) -> list[TileFailure]:
        assert self.client is not None
        text = resolved_yaml(plan)
        run_id = uuid.uuid4().hex[:8]
        futures = {
            self.client.submit(
                solve_window,
                text,
                w,
                key=f"cylsweep-window-{w}-{run_id}",
                retries=self.spec.retries,
                pure=False,
            ): pending
            for w, _, pending in plan.pending_windows(todo)
        }
        self._futures = (
            futures  # for an executor that must cancel them (cylsweep.run.executors.slurm)
        )
        failures: list[TileFailure] = []
        for future in as_completed(futures, loop=self.client.loop):
            tiles = futures[future]
            # `result()`, not `status`: a window whose worker dies after it finished but before
            # its result is fetched is recomputed elsewhere, and `result()` waits for that.
            try:
                outputs = future.result()
            except (Exception, CancelledError) as exc:
                attempts = self.spec.retries + 1
                error = one_line(exc)
                failures += [TileFailure(t.index, t.input, attempts, error) for t in tiles]
            else:
                results = {out["tile"]: out for out in outputs}
                for tile in tiles:
                    out = results[tile.index]
                    write(TileResult(tile=tile, data=out["data"], stats=out["stats"]))
                    self.handoff_s.append(time.time() - out["finished"])
            finally:
                future.release()
        return failures

    #: Points per task of `solve_points`: enough to fill a batch, few enough to spread.
    POINTS_PER_TASK = 256

    def solve_points(
        self,
        plan: Plan,
        input_index: int,
        points: tuple[np.ndarray, np.ndarray, np.ndarray],
        progress: ProgressMeter = NO_PROGRESS,
    ) -> dict[str, np.ndarray]:
        """`LocalExecutor.solve_points` on the cluster: the points in tasks of
        `POINTS_PER_TASK`, results joined in their order. A task that fails on every
        attempt raises `ExecutorError` (an adaptive search cannot go on without it)."""
        assert self.client is not None
        text = resolved_yaml(plan)
        D, A, P = (np.asarray(x, dtype=float).ravel() for x in points)
        starts = range(0, len(D), self.POINTS_PER_TASK)
        futures = [
            self.client.submit(
                solve_point_batch,
                text,
                input_index,
                *(x[k : k + self.POINTS_PER_TASK] for x in (D, A, P)),
                retries=self.spec.retries,
                pure=False,
            )
            for k in starts
        ]
        parts = []
        for future in futures:
            try:
                parts.append(future.result())
            except (Exception, CancelledError) as exc:
                raise ExecutorError(f"a batch of points failed: {one_line(exc)}") from None
            progress.solved(len(next(iter(parts[-1].values()))))
        per_model = {"t_e", "status", "num_steps", "t_e_gradient"}
        return {
            k: np.concatenate([p[k] for p in parts], axis=1 if k in per_model else 0)
            for k in parts[0]
        }

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None
