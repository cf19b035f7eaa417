"""Drawing many maps at once: this process and one worker process per further core.

A worker draws its share of the `MapSpec`s with the Agg backend and hands back the bytes of
their files; this process draws the first share meanwhile and writes every file itself, so
the files are written (and a write error reported) as when it draws them all. With one core,
or one map, everything is drawn here.

A worker imports neither JAX nor the `cylsweep` package's `__init__` (which imports JAX:
about 2 s a process): it starts with a bare `cylsweep` package module whose path is the
package's directory, so that only `drawpool`, `mapdraw`, `figures` and `plumbing.outputs`
are loaded, with numpy and matplotlib. A worker that cannot start, fails or hangs has its
share drawn here instead (logged), so the maps come out either way.
"""

from __future__ import annotations

import logging
import os
import pickle
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from cylsweep.analysis.mapdraw import MapSpec, render_many

log = logging.getLogger(__name__)

#: How long a worker may take per map before its share is drawn here instead.
SECONDS_PER_MAP = 60.0
#: How many maps this process draws while a worker starts (imports matplotlib, draws its
#: first figure: about 1 s, a map takes 0.3-0.5 s once it runs), more than a worker's share.
HEAD_START = 1.5
_PACKAGE_DIR = Path(__file__).resolve().parent.parent

# The worker's entry: a bare package module, then this module's `serve`.
_BOOT = (
    "import sys, types\n"
    "package = types.ModuleType('cylsweep')\n"
    "package.__path__ = [sys.argv[1]]\n"
    "sys.modules['cylsweep'] = package\n"
    "import matplotlib\n"
    "matplotlib.use('Agg')\n"
    "from cylsweep.analysis.drawpool import serve\n"
    "serve(sys.argv[2], sys.argv[3])\n"
)


def available_cores() -> int:
    """The cores this process may run on (its affinity, where the system tells it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def split(specs: list[MapSpec], processes: int) -> list[list[MapSpec]]:
    """The shares of up to `processes` processes, this one's first: `HEAD_START` maps more
    than each worker's, and no worker without a map."""
    n = max(1, min(processes, len(specs)))
    while n > 1:
        here = min(len(specs), round((len(specs) + (n - 1) * HEAD_START) / n))
        rest = specs[here:]
        if len(rest) >= n - 1:
            return [specs[:here]] + [rest[k :: n - 1] for k in range(n - 1)]
        n -= 1
    return [specs]


def serve(job: str, answer: str) -> None:
    """A worker's work: render the specs pickled in `job`, pickle the files to `answer`."""
    with open(job, "rb") as f:
        specs, formats = pickle.load(f)
    files = {spec.name: files for spec, files in render_many(specs, formats)}
    meta = {"jax_imported": "jax" in sys.modules, "cylsweep_modules": _cylsweep_modules()}
    with open(answer, "wb") as f:
        pickle.dump((files, meta), f, protocol=pickle.HIGHEST_PROTOCOL)


def _cylsweep_modules() -> list[str]:
    return sorted(m for m in sys.modules if m == "cylsweep" or m.startswith("cylsweep."))


class _Worker:
    """One worker process and the files of its share of the maps."""

    def __init__(self, specs: list[MapSpec], formats: tuple[str, ...], scratch: Path, k: int):
        self.specs = specs
        self.job, self.answer = scratch / f"job{k}.pickle", scratch / f"answer{k}.pickle"
        with open(self.job, "wb") as f:
            pickle.dump((specs, formats), f, protocol=pickle.HIGHEST_PROTOCOL)
        self.stderr = open(scratch / f"stderr{k}.txt", "w+b")  # noqa: SIM115 (closed in stop)
        # -P: nothing of the working directory shadows numpy or matplotlib
        args = [
            sys.executable,
            "-P",
            "-c",
            _BOOT,
            str(_PACKAGE_DIR),
            str(self.job),
            str(self.answer),
        ]
        try:
            self.proc = subprocess.Popen(
                args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=self.stderr
            )
        except BaseException:
            self.stderr.close()
            raise

    def result(self) -> tuple[dict[str, dict[str, bytes]], dict[str, Any]] | None:
        """The worker's files and its notes, or None (logged) where it failed or hung."""
        try:
            rc = self.proc.wait(timeout=SECONDS_PER_MAP * len(self.specs) + 30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            rc = "timed out"
        try:
            if rc == 0:
                with open(self.answer, "rb") as f:
                    return pickle.load(f)
            self.stderr.seek(0)
            tail = self.stderr.read().decode(errors="replace").strip().splitlines()[-1:]
            log.warning("a map worker failed (%s: %s); drawing its maps here", rc, " ".join(tail))
        except (OSError, pickle.UnpicklingError, EOFError) as exc:
            log.warning("a map worker's answer is unreadable (%s); drawing its maps here", exc)
        return None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.stderr.close()


def render_all(
    specs: Sequence[MapSpec], formats: tuple[str, ...], processes: int | None = None
) -> Iterator[tuple[MapSpec, dict[str, bytes]]]:
    """Each spec with the bytes of its files by format, drawn on up to `processes` processes
    (by default one per available core); in no particular order."""
    shares = split(list(specs), processes or available_cores())
    if len(shares) <= 1:
        yield from render_many(specs, formats)
        return
    with tempfile.TemporaryDirectory(prefix="cylsweep-maps-") as scratch:
        workers: list[_Worker] = []
        here = shares[0]
        try:
            for k, share in enumerate(shares[1:], start=1):
                try:
                    workers.append(_Worker(share, formats, Path(scratch), k))
                except OSError as exc:
                    log.warning("cannot start a map worker (%s); drawing its maps here", exc)
                    here = here + share
            yield from render_many(here, formats)
            for worker in workers:
                answer = worker.result()
                if answer is None:
                    yield from render_many(worker.specs, formats)
                    continue
                files, meta = answer
                log.debug("a map worker drew %d maps (JAX imported: %s)", len(files), meta)
                for spec in worker.specs:
                    yield spec, files[spec.name]
        finally:
            for worker in workers:
                worker.stop()
