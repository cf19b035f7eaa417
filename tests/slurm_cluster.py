"""A one-node SLURM on localhost for the tests: munged, slurmctld and slurmd, started as root
without systemd from Debian's packages (installed with apt-get if missing), everything in one
temporary directory, stopped by PID.

    with LocalSlurm.start() as slurm:   # SlurmUnavailableError: this machine cannot
        slurm.env["SLURM_CONF"]         # what sbatch, squeue, scancel and scontrol need

Nothing outside the directory is touched: munged has its own key and socket, the daemons their
own ports (free ones, picked at start), state and spool directories and logs.
"""

from __future__ import annotations

import os
import pwd
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

#: Debian 12 packages: slurmctld and slurmd pull in slurm-client (sbatch, squeue, ...) and munge.
PACKAGES = ["slurmctld", "slurmd", "slurm-client", "munge"]
DAEMONS = ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "scancel", "scontrol"]


class SlurmUnavailableError(RuntimeError):
    """This machine cannot run a local SLURM (the reason is the message): tests skip."""


class SlurmStartError(RuntimeError):
    """SLURM is installed but a daemon did not come up: a failure, not a skip."""


def _which(name: str) -> str | None:
    return shutil.which(name) or next(
        (p for d in ("/usr/sbin", "/usr/bin", "/sbin") if os.access(p := f"{d}/{name}", os.X_OK)),
        None,
    )


def install() -> None:
    """The packages, with apt-get, if a daemon or client is missing (or
    `SlurmUnavailableError`)."""
    if all(_which(name) for name in DAEMONS):
        return
    if os.geteuid() != 0:
        raise SlurmUnavailableError("SLURM is not installed and installing it needs root")
    if shutil.which("apt-get") is None:
        raise SlurmUnavailableError("SLURM is not installed and there is no apt-get to install it")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    install = ["apt-get", "install", "-y", "-qq", "--no-install-recommends", *PACKAGES]
    done = subprocess.run(install, env=env, capture_output=True, text=True)
    if done.returncode != 0:  # stale or missing package lists: update them once
        subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True)
        done = subprocess.run(install, env=env, capture_output=True, text=True)
    missing = [name for name in DAEMONS if not _which(name)]
    if done.returncode != 0 or missing:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SlurmUnavailableError(f"apt-get could not install {' '.join(PACKAGES)}: {last}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def node_line(memory_mb: int, cpus: int) -> str:
    """This machine's node line from `slurmd -C` (which has a RealMemory already: a second one
    is an error), its RealMemory lowered to `memory_mb` if the machine has more, and `cpus`
    CPUs (with `SlurmdParameters=config_overrides`: the tests' workers mostly wait, and a job
    in CG, or a second command-line sweep, must not wait for a free core)."""
    out = subprocess.run([_which("slurmd"), "-C"], capture_output=True, text=True, check=True)
    fields = dict(item.split("=", 1) for item in out.stdout.split() if "=" in item)
    memory = min(int(fields["RealMemory"]), memory_mb)
    return f"NodeName={fields['NodeName']} CPUs={cpus} RealMemory={memory}"


class LocalSlurm:
    """Munged, slurmctld and slurmd of one node, in a temporary directory, until `stop`."""

    def __init__(self, directory: Path, memory_mb: int = 16000, cpus: int = 8):
        self.dir = directory
        self.procs: list[tuple[str, subprocess.Popen]] = []
        line = node_line(memory_mb, cpus)
        self.node = line.split()[0].removeprefix("NodeName=")
        self.partition = "debug"
        self.conf = directory / "slurm.conf"
        self.env = {**os.environ, "SLURM_CONF": str(self.conf)}
        munge = directory / "munge"
        self.socket = munge / "munge.socket"
        for sub in ("state", "spool", "log"):
            (directory / sub).mkdir()
        self.conf.write_text(
            "\n".join(
                [
                    "ClusterName=cylsweep-test",
                    f"SlurmctldHost={self.node}(127.0.0.1)",
                    f"SlurmctldPort={_free_port()}",
                    f"SlurmdPort={_free_port()}",
                    "SlurmUser=root",
                    "SlurmdUser=root",
                    "AuthType=auth/munge",
                    "CredType=cred/munge",
                    f"AuthInfo=socket={self.socket}",
                    f"StateSaveLocation={directory / 'state'}",
                    f"SlurmdSpoolDir={directory / 'spool'}",
                    f"SlurmctldPidFile={directory / 'slurmctld.pid'}",
                    f"SlurmdPidFile={directory / 'slurmd.pid'}",
                    f"SlurmctldLogFile={directory / 'log' / 'slurmctld.log'}",
                    f"SlurmdLogFile={directory / 'log' / 'slurmd.log'}",
                    "MailProg=/bin/true",
                    "AccountingStorageType=accounting_storage/none",
                    "JobAcctGatherType=jobacct_gather/none",
                    "ProctrackType=proctrack/linuxproc",
                    "TaskPlugin=task/none",
                    "MpiDefault=none",
                    "SchedulerType=sched/backfill",
                    "SelectType=select/cons_tres",
                    "SelectTypeParameters=CR_CPU",
                    "ReturnToService=2",
                    "JobRequeue=0",
                    "KillWait=2",
                    "MinJobAge=5",
                    "InactiveLimit=0",
                    "OverTimeLimit=0",
                    "SlurmdParameters=config_overrides",
                    f"{line} NodeAddr=127.0.0.1 State=UNKNOWN",
                    f"PartitionName={self.partition} Nodes={self.node} Default=YES "
                    "MaxTime=INFINITE State=UP",
                    "",
                ]
            )
        )

    @classmethod
    def start(cls, timeout: float = 30.0) -> LocalSlurm:
        if os.geteuid() != 0:
            raise SlurmUnavailableError("a local SLURM runs its daemons as root; this is not root")
        install()
        directory = Path(tempfile.mkdtemp(prefix="cylsweep-slurm-"))
        directory.chmod(0o755)
        slurm = cls(directory)
        try:
            slurm._start_munge()
            slurm._spawn("slurmctld", [_which("slurmctld"), "-D", "-i", "-f", str(slurm.conf)])
            slurm._spawn("slurmd", [_which("slurmd"), "-D", "-f", str(slurm.conf)])
            slurm.wait_idle(timeout)
        except BaseException:
            slurm.stop()
            raise
        return slurm

    def _spawn(self, name: str, args: list[str], **kwargs) -> None:
        log = open(self.dir / "log" / f"{name}.out", "wb")  # noqa: SIM115 (closed with the proc)
        proc = subprocess.Popen(
            args,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=self.env,
            start_new_session=True,
            **kwargs,
        )
        log.close()
        self.procs.append((name, proc))

    def _start_munge(self) -> None:
        user = pwd.getpwnam("munge")
        munge = self.socket.parent
        munge.mkdir(mode=0o755)
        key = munge / "munge.key"
        key.write_bytes(os.urandom(1024))
        key.chmod(0o600)
        for path in (munge, key):
            os.chown(path, user.pw_uid, user.pw_gid)
        args = [
            _which("munged"),
            "--foreground",
            f"--socket={self.socket}",
            f"--key-file={key}",
            f"--log-file={munge / 'munged.log'}",
            f"--pid-file={munge / 'munged.pid'}",
            f"--seed-file={munge / 'munged.seed'}",
        ]
        self._spawn("munged", args, user=user.pw_uid, group=user.pw_gid)
        deadline = time.time() + 10
        while not self.socket.exists():
            self._check_alive()
            if time.time() > deadline:
                raise SlurmStartError("munged did not create its socket in 10 s")
            time.sleep(0.05)

    def _check_alive(self) -> None:
        for name, proc in self.procs:
            if proc.poll() is not None:
                text = (self.dir / "log" / f"{name}.out").read_text(errors="replace")
                raise SlurmStartError(
                    f"{name} exited with {proc.returncode}: {text.strip()[-300:]}"
                )

    def command(self, *args: str, check: bool = True) -> str:
        done = subprocess.run(args, env=self.env, capture_output=True, text=True, timeout=30)
        if check and done.returncode != 0:
            raise RuntimeError(f"{' '.join(args)}: {done.stderr.strip()}")
        return done.stdout

    def node_state(self) -> str:
        return self.command("sinfo", "-h", "-n", self.node, "-o", "%T").strip()

    def wait_idle(self, timeout: float) -> None:
        """Until the node is idle (no job left, not even completing)."""
        deadline = time.time() + timeout
        state = ""
        while time.time() < deadline:
            self._check_alive()
            done = subprocess.run(
                ["sinfo", "-h", "-n", self.node, "-o", "%T"],
                env=self.env,
                capture_output=True,
                text=True,
            )
            state = done.stdout.strip()
            if done.returncode == 0 and state == "idle":
                return
            time.sleep(0.2)
        raise SlurmStartError(f"the SLURM node is not idle after {timeout:.0f} s: {state!r}")

    def jobs(self) -> dict[str, str]:
        """Job id -> state code (R, PD, CG, ...) of the jobs SLURM still lists."""
        out = self.command("squeue", "-h", "-o", "%i %t")
        return dict(line.split() for line in out.splitlines() if line.strip())

    def stop(self) -> None:
        """Cancel every job, then stop each daemon this object started, by its PID."""
        if any(name == "slurmctld" and p.poll() is None for name, p in self.procs):
            subprocess.run(["scancel", "--full", "-u", "root"], env=self.env, capture_output=True)
            deadline = time.time() + 15  # until the jobs' slurmstepd have ended
            while time.time() < deadline:
                try:
                    if not self.jobs():
                        break
                except (RuntimeError, subprocess.TimeoutExpired):
                    break
                time.sleep(0.2)
        for _, proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for _, proc in reversed(self.procs):
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.procs = []
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> LocalSlurm:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
