"""The SLURM executor: the Dask executor on workers in SLURM jobs, submitted through dask-jobqueue.

`cylsweep run JOB --executor slurm` (or `executor: {kind: slurm, slurm: {...}}`) starts a
`dask_jobqueue.SLURMCluster` whose scheduler runs in the driver, submits `slurm.jobs` worker
jobs of `slurm.cores` cores and `slurm.memory` each (one single-threaded worker process per
core unless `slurm.processes` says fewer), and solves the windows as `cylsweep.run.executors.dask`
does: the driver stays the only writer of the result file.

Before anything is submitted, the job script is checked with `sbatch --test-only` (a bad
partition, account, walltime or directive is a one-line error, exit code 2, no file).

Lost jobs are replaced by an explicit policy, not by Dask's adaptive scaling: a `SLURMCluster`
keeps a job that SLURM ended (cancelled, walltime, node failure) in its plan, so neither
`scale` nor `adapt` submits another one (the scheduler drops the worker, and the job's name
stays planned for good; docs/cluster.md). A watcher thread of the driver therefore
asks `squeue` about the cluster's jobs whenever a worker leaves the scheduler and every
`RECHECK_S` seconds; a job that is no longer pending or running is forgotten and a new one
submitted, so `slurm.jobs` jobs stay queued or running while windows are pending. The lost
worker's window goes back to pending in the scheduler and runs on the next worker; a window
whose task raises is retried and then recorded as failed, as with `kind: dask`. A job that ends
before its worker ever joined (a bad `python`, a crashing node) counts towards
`MAX_START_FAILURES`, after which the watcher stops submitting and the pending windows are
recorded as failed with the reason, instead of being resubmitted for ever.

Workers retire themselves before their walltime (`--lifetime`, `LIFETIME_MARGIN_S` before it,
staggered) when the walltime allows, so that a planned end costs a finished window at most.
"""

from __future__ import annotations

import contextlib
import getpass
import logging
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from cylsweep.config.job import ExecutorSpec, SlurmSpec
from cylsweep.errors import ExecutorError
from cylsweep.plan.grid import Tile
from cylsweep.plan.resolve import Plan
from cylsweep.progress import NO_PROGRESS, ProgressMeter
from cylsweep.run.executors.base import TileFailure, Write
from cylsweep.run.executors.dask import (
    DaskExecutor,
    Security,
    one_line,
    tls,
    worker_environment,
)

log = logging.getLogger(__name__)

#: squeue states of a job that may still run a worker; any other state, or none, is lost.
ALIVE = {"PD", "CF", "R", "RQ", "RS", "RF", "RH", "RD", "S", "SI", "SO", "ST"}
#: Seconds between `squeue` calls when no worker left (a leaving worker triggers one at once).
RECHECK_S = 30.0
#: How often the watcher looks at the scheduler's workers (in this process, no SLURM call).
WATCH_S = 0.5
#: After a worker left, `squeue` is asked each second for this long: SLURM may list the job as
#: running for a moment after its worker died (or the nanny brings the worker back).
SUSPECT_S = 60.0
#: Jobs that end before their worker joined, after which no more are submitted.
MAX_START_FAILURES = 4
#: Workers retire this long before their walltime, when the walltime is at least twice it.
LIFETIME_MARGIN_S = 300


def walltime_s(text: str) -> int:
    """Seconds of a `[D-]HH:MM:SS` walltime."""
    days, _, hms = text.rpartition("-")
    h, m, s = (int(x) for x in hms.split(":"))
    return (int(days) if days else 0) * 86400 + h * 3600 + m * 60 + s


def cluster_options(slurm: SlurmSpec, security: Security | None = None) -> dict[str, Any]:
    """The `SLURMCluster` keyword arguments of a `slurm` block."""
    processes = slurm.processes or slurm.cores
    exports = [f"export {k}={shlex.quote(v)}" for k, v in worker_environment({}).items()]
    extra_args: list[str] = []
    wall = walltime_s(slurm.walltime)
    if wall >= 2 * LIFETIME_MARGIN_S:
        lifetime = wall - LIFETIME_MARGIN_S
        stagger = min(LIFETIME_MARGIN_S // 2, lifetime // 10)
        extra_args = ["--lifetime", f"{lifetime}s", "--lifetime-stagger", f"{stagger}s"]
    options: dict[str, Any] = {
        "cores": slurm.cores,
        "processes": processes,
        "memory": slurm.memory,
        "walltime": slurm.walltime,
        "queue": slurm.partition,
        "account": slurm.account,
        "job_extra_directives": list(slurm.job_extra),
        "python": slurm.python or sys.executable,
        "log_directory": slurm.log_directory,
        "interface": slurm.interface,
        "job_script_prologue": exports,
        "worker_extra_args": extra_args,
        "job_name": "cylsweep-worker",
        "silence_logs": "error",
        # No dashboard (an HTTP server on the node's network that nobody asked for); the
        # scheduler's small HTTP endpoint takes a free port, not 8787.
        "scheduler_options": {"dashboard": False, "dashboard_address": ":0"},
    }
    if security is not None:
        options |= {"security": security, "protocol": "tls://"}
    return options


def check_job_script(script: str) -> None:
    """`sbatch --test-only` of the worker job script; `ExecutorError` with SLURM's reason."""
    with tempfile.NamedTemporaryFile("w", suffix=".sh", prefix="cylsweep-worker-") as f:
        f.write(script)
        f.flush()
        try:
            done = subprocess.run(
                ["sbatch", "--test-only", f.name], capture_output=True, text=True, timeout=60
            )
        except FileNotFoundError:
            raise ExecutorError("kind: slurm needs sbatch, which is not on PATH") from None
        except subprocess.TimeoutExpired:
            raise ExecutorError("sbatch --test-only did not answer in 60 s") from None
    if done.returncode != 0:
        lines = [ln.strip() for ln in done.stderr.splitlines() if ln.strip()]
        reason = lines[-1] if lines else f"exit code {done.returncode}"
        raise ExecutorError(f"SLURM refuses the worker job: {reason}")


def squeue_states(job_ids: list[str]) -> dict[str, str] | None:
    """State code of each of `job_ids` that SLURM still lists; None when squeue fails."""
    if not job_ids:
        return {}
    try:
        done = subprocess.run(
            ["squeue", "-h", "-u", getpass.getuser(), "-o", "%i %t"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if done.returncode != 0:
        return None
    states = dict(line.split()[:2] for line in done.stdout.splitlines() if line.strip())
    return {j: states[j] for j in job_ids if j in states}


def _import_slurm_cluster() -> type:
    """`dask_jobqueue.SLURMCluster`, without the SIGINT handler that importing dask-jobqueue
    installs (`sys.exit()`: Ctrl-C would end the driver with exit code 0)."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGINT) if main else None
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise ExecutorError(
            'kind: slurm needs dask-jobqueue: pip install "cylsweep[cluster]"'
        ) from None
    finally:
        if main and previous is not None:
            signal.signal(signal.SIGINT, previous)
    return SLURMCluster


class SlurmExecutor(DaskExecutor):
    """Windows as Dask tasks on SLURM worker jobs that it keeps at `slurm.jobs`."""

    kind = "slurm"

    def __init__(self, spec: ExecutorSpec):
        SLURMCluster = _import_slurm_cluster()
        self.slurm = spec.slurm or SlurmSpec()
        logs = Path(self.slurm.log_directory) if self.slurm.log_directory else None
        new_logs = logs is not None and not logs.exists()
        self.slurm_cluster = None
        self.replaced: list[dict[str, Any]] = []  # each lost job: name, job id, state, when
        self.start_failures = 0
        self.gave_up: str | None = None
        self._stop = threading.Event()
        self._watcher: threading.Thread | None = None
        self._lock = threading.Lock()
        self._joined: set[str] = set()
        try:
            self.slurm_cluster = SLURMCluster(**cluster_options(self.slurm, tls(spec.security)))
            check_job_script(self.slurm_cluster.job_script())
            self.slurm_cluster.scale(jobs=self.slurm.jobs)
            self._issued = self.slurm.jobs
            t0 = time.perf_counter()
            self._wait_for_a_worker()
            self.first_worker_s = time.perf_counter() - t0
        except BaseException as exc:
            self._close_cluster()
            if new_logs:  # nothing left behind by a start that failed
                with contextlib.suppress(OSError):
                    logs.rmdir()
            if isinstance(exc, ExecutorError):
                raise
            if isinstance(exc, (OSError, RuntimeError, ValueError, TimeoutError)):
                raise ExecutorError(f"cannot start SLURM workers: {one_line(exc)}") from None
            raise
        address = self.slurm_cluster.scheduler_address
        try:
            super().__init__(
                spec.model_copy(update={"scheduler": address, "kind": "dask"}),
                security=self.slurm_cluster.security,
            )
        except BaseException:
            self._close_cluster()
            raise
        self.spec = spec
        self._watcher = threading.Thread(
            target=self._watch, args=(self._worker_names(),), name="cylsweep-slurm", daemon=True
        )
        self._watcher.start()

    # -- start-up --------------------------------------------------------------------------

    def _wait_for_a_worker(self) -> None:
        cluster = self.slurm_cluster
        deadline = time.monotonic() + self.slurm.queue_timeout
        asked = time.monotonic()
        while not cluster.scheduler_info.get("workers"):
            ids = self._job_ids()
            # squeue each second for a minute, then every 10 s while the jobs queue.
            wait = 1.0 if time.monotonic() - deadline + self.slurm.queue_timeout < 60 else 10.0
            if ids and time.monotonic() - asked >= wait:
                asked = time.monotonic()
                states = squeue_states(ids)
                if states is not None and not any(s in ALIVE for s in states.values()):
                    raise ExecutorError(
                        "the SLURM worker jobs ended before a worker joined (job ids "
                        f"{', '.join(ids)}); see their output"
                        + (f" in {self.slurm.log_directory}" if self.slurm.log_directory else "")
                    )
            if time.monotonic() > deadline:
                states = squeue_states(ids) or {}
                raise ExecutorError(
                    f"no SLURM worker joined in {self.slurm.queue_timeout:g} s (jobs "
                    f"{states or 'not submitted'}); raise executor.slurm.queue_timeout"
                )
            time.sleep(0.1)

    def _job_ids(self) -> list[str]:
        return [j.job_id for j in list(self.slurm_cluster.workers.values()) if j.job_id]

    # -- the replacement policy ------------------------------------------------------------

    def _worker_names(self) -> set[str]:
        return {str(w["name"]) for w in self.slurm_cluster.scheduler_info["workers"].values()}

    def _watch(self, seen: set[str]) -> None:
        cluster = self.slurm_cluster
        last_check = time.monotonic()
        suspect_until = 0.0  # a worker left: ask squeue each second until its job is gone
        while not self._stop.wait(WATCH_S):
            try:
                names = self._worker_names()
                for job_name, job in list(cluster.workers.items()):
                    if job.job_id and any(
                        n == job_name or n.startswith(f"{job_name}-") for n in names
                    ):
                        self._joined.add(job.job_id)
                now = time.monotonic()
                if seen - names:
                    suspect_until = now + SUSPECT_S
                seen = names
                since = now - last_check
                if (now < suspect_until and since >= 1.0) or since > RECHECK_S:
                    last_check = now
                    if self.replace_lost_jobs():
                        suspect_until = 0.0
            except Exception as exc:  # never let the watcher die silently
                log.warning("cylsweep SLURM watcher: %s", one_line(exc))

    def replace_lost_jobs(self) -> list[str]:
        """Forget the jobs SLURM no longer runs or queues and submit as many new ones."""
        with self._lock:
            cluster = self.slurm_cluster
            if cluster is None or self.gave_up is not None:
                return []
            jobs = {name: job for name, job in list(cluster.workers.items()) if job.job_id}
            states = squeue_states([job.job_id for job in jobs.values()])
            if states is None:
                return []
            lost = [name for name, job in jobs.items() if states.get(job.job_id) not in ALIVE]
            if not lost:
                return []
            for name in lost:
                job = jobs[name]
                self.replaced.append(
                    {
                        "name": name,
                        "job_id": job.job_id,
                        "state": states.get(job.job_id, "gone"),
                        "at": time.time(),
                    }
                )
                if job.job_id not in self._joined:
                    self.start_failures += 1
                cluster.worker_spec.pop(name, None)
                cluster.workers.pop(name, None)
            # Fresh names for the new jobs: a reused one would be closed (scancel) by the
            # SpecCluster's delayed clean-up of the lost worker of that name.
            self._issued += len(lost)
            cluster._i = max(cluster._i, self._issued)
            if self.start_failures >= MAX_START_FAILURES:
                self.gave_up = (
                    f"{self.start_failures} SLURM worker jobs ended before their worker joined;"
                    " no more submitted"
                )
                log.error("cylsweep: %s", self.gave_up)
                if self.client is not None:
                    self.client.cancel(list(self._futures))
                return lost
            cluster.scale(jobs=self.slurm.jobs)
            return lost

    # -- the executor ----------------------------------------------------------------------

    def provenance(self) -> dict[str, str]:
        where = super().provenance()
        s = self.slurm
        partition = f", partition {s.partition}" if s.partition else ""
        where["executor"] = "slurm"
        where["cluster"] = (
            f"SLURMCluster, {s.jobs} jobs x {s.processes or s.cores} worker processes "
            f"({s.cores} cores, {s.memory}, walltime {s.walltime}{partition}); "
            f"scheduler {self.address}"
        )
        return where

    def run(
        self, plan: Plan, todo: list[Tile], write: Write, progress: ProgressMeter = NO_PROGRESS
    ) -> list[TileFailure]:
        failures = super().run(plan, todo, write, progress)
        if self.gave_up is not None:
            failures = [
                TileFailure(f.tile, f.input, f.attempts, f"{self.gave_up}; {f.error}")
                for f in failures
            ]
        return failures

    def _close_cluster(self) -> None:
        if self.slurm_cluster is not None:
            try:
                self.slurm_cluster.close()
            finally:
                self.slurm_cluster = None

    def close(self) -> None:
        self._stop.set()
        if self._watcher is not None:
            self._watcher.join(timeout=10)
        with self._lock:
            super().close()
            self._close_cluster()
