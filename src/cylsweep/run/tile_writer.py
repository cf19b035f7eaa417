"""Writing solved tiles on a thread of their own, so the solve goes on while HDF5 compresses.

Compressing and writing a window's trajectories took a third of a warm quick run when the
driver did it between windows (docs/performance.md, version 12). A `TileWriter` takes each
tile as the engine hands it over and writes it, in order, on one background thread; the
driver goes on to the next window at once. It is still the file's only writer.

Nothing is lost or reordered: a tile is marked done only once its data are flushed
(`ResultStore.write_tile`), `finish` waits for every tile handed over (also when the run
stops on an error or Ctrl-C), and a write that fails stops the run at the next hand-over
with the writer's own error. At most `backlog` tiles wait, so a slow disk slows the solve
instead of filling memory.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

_STOP = object()


class TileWriter:
    """`submit(result)` queues a `TileResult` for `write(result)` on the writer thread."""

    def __init__(self, write: Callable[[Any], None], backlog: int = 64):
        self._write = write
        self._queue: queue.Queue = queue.Queue(maxsize=backlog)
        self._error: BaseException | None = None
        self._raised = False
        self._thread = threading.Thread(target=self._drain, name="cylsweep-writer", daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self._error is None:  # after a failure, later tiles are dropped, not written
                try:
                    self._write(item)
                except BaseException as exc:  # re-raised on the driver's thread
                    self._error = exc

    def _raise_failure(self) -> None:
        if self._error is not None and not self._raised:
            self._raised = True
            raise self._error

    def submit(self, result: Any) -> None:
        """Queue one tile; raises the error of an earlier write, if one failed."""
        self._raise_failure()
        self._queue.put(result)

    def finish(self) -> None:
        """Wait until every queued tile is written; raises a write's error, if one failed."""
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join()
        self._raise_failure()
