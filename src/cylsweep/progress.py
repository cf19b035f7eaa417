"""Progress, one protocol for everything that reports it (in the spirit of diffrax's
`AbstractProgressMeter`): a sweep, its executors and engine, the analysis commands, the
experiment commands and the kernel store all tell one `ProgressMeter`:

- `start(total, done, tiles_total, tiles_done)` once a sweep's file is open;
- `stage(text)` for a phase without a count: a stage of an analysis command, a kernel being
  compiled or loaded;
- `solved(points)` as points finish (a sweep's local executor per batch of solves, an
  analysis command per re-solve);
- `written(points)` as each tile of a sweep is written (every executor);
- `stop()` at the end.

`ProgressMeter` itself does nothing with them (`NO_PROGRESS` is the default of every
argument that takes a meter); a display overrides what it shows, and `Callbacks` makes a meter
of plain functions. `Tracker` turns a sweep's reports into one count that only moves forward
(points solved, or written where an executor reports no finer progress), a rate and an ETA,
so that every display shows the same numbers. The displays themselves live at the faces:
the terminal bar, spinner and log in `cylsweep.cli.progress`, the notebook line in
`cylsweep.faces.notebook`.

**The kernel store.** A kernel is compiled or loaded deep inside a call that a device thread
makes (`cylsweep.engine.kernels.DeviceQueue`), through kernels cached for the whole process
and shared by every engine, so passing a meter down to it would thread a progress argument
through every kernel call. Instead the code that owns a meter and makes the call says so
explicitly with `reporting(meter)`, which sets a `contextvars.ContextVar` for the current
thread (or task) only; `current()` is what the kernel store tells. The engine does this
around each kernel call it makes, on the thread that makes it, so no state is shared
between threads, engines or runs, and nothing is told once the call is over.

Only the standard library is imported here: every layer imports this module.
"""

from __future__ import annotations

import contextlib
import contextvars
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field


class ProgressMeter:
    """What is told of progress; every method does nothing here. Override those you show."""

    def start(self, total: int, done: int, tiles_total: int = 0, tiles_done: int = 0) -> None:
        """A sweep of `total` points begins, `done` of them (in `tiles_done` of `tiles_total`
        tiles) done before."""

    def stage(self, text: str) -> None:
        """What is being done now, for a phase without a count."""

    def solved(self, points: int) -> None:
        """`points` more points were solved."""

    def written(self, points: int) -> None:
        """A tile of `points` points was written."""

    def stop(self) -> None:
        """The work is over (also after an error)."""


#: The meter that shows nothing: the default wherever a meter is taken.
NO_PROGRESS = ProgressMeter()


@dataclass
class Callbacks(ProgressMeter):
    """A meter made of functions, each optional (a test's, a script's)."""

    on_start: Callable[..., None] | None = None
    on_stage: Callable[[str], None] | None = None
    on_solved: Callable[[int], None] | None = None
    on_written: Callable[[int], None] | None = None
    on_stop: Callable[[], None] | None = None

    def start(self, total: int, done: int, tiles_total: int = 0, tiles_done: int = 0) -> None:
        if self.on_start is not None:
            self.on_start(total, done, tiles_total, tiles_done)

    def stage(self, text: str) -> None:
        if self.on_stage is not None:
            self.on_stage(text)

    def solved(self, points: int) -> None:
        if self.on_solved is not None:
            self.on_solved(points)

    def written(self, points: int) -> None:
        if self.on_written is not None:
            self.on_written(points)

    def stop(self) -> None:
        if self.on_stop is not None:
            self.on_stop()


_CURRENT: contextvars.ContextVar[ProgressMeter] = contextvars.ContextVar(
    "cylsweep_progress", default=NO_PROGRESS
)


@contextlib.contextmanager
def reporting(meter: ProgressMeter) -> Iterator[ProgressMeter]:
    """Make `meter` the `current()` one in this thread (or task) while the context is open."""
    token = _CURRENT.set(meter)
    try:
        yield meter
    finally:
        _CURRENT.reset(token)


def current() -> ProgressMeter:
    """The meter of the work in progress on this thread (`reporting`), else `NO_PROGRESS`."""
    return _CURRENT.get()


@dataclass
class Tracker:
    """The numbers every display of a sweep shows: points done, tiles written, rate and ETA."""

    total: int = 0
    done0: int = 0
    tiles_total: int = 0
    tiles: int = 0
    solved_points: int = 0
    written_points: int = 0
    t0: float = field(default_factory=time.perf_counter)
    clock: Callable[[], float] = time.perf_counter

    def start(self, total: int, done: int, tiles_total: int = 0, tiles_done: int = 0) -> None:
        self.total, self.done0 = int(total), int(done)
        self.tiles_total, self.tiles = int(tiles_total), int(tiles_done)
        self.solved_points = self.written_points = 0
        self.t0 = self.clock()

    def solved(self, points: int) -> None:
        self.solved_points += int(points)

    def written(self, points: int) -> None:
        self.written_points += int(points)
        self.tiles += 1

    @property
    def done(self) -> int:
        """Points done: solved in this run, or written where that is further along."""
        return min(self.total, self.done0 + max(self.solved_points, self.written_points))

    @property
    def elapsed(self) -> float:
        return max(self.clock() - self.t0, 0.0)

    @property
    def rate(self) -> float:
        """Trajectories (two per point) per second of this run."""
        new = self.done - self.done0
        return 2 * new / self.elapsed if self.elapsed > 0 and new > 0 else 0.0

    @property
    def eta(self) -> float | None:
        """Seconds left at this run's rate so far; None before the first points."""
        new = self.done - self.done0
        if new <= 0:
            return None
        return (self.total - self.done) * self.elapsed / new

    def line(self) -> str:
        share = 100.0 * self.done / self.total if self.total else 100.0
        eta = "" if self.eta is None else f", ETA {hms(self.eta)}"
        return (
            f"sweep: {self.done}/{self.total} points ({share:.0f} %), tiles "
            f"{self.tiles}/{self.tiles_total}, {self.rate:.1f} traj/s, "
            f"{hms(self.elapsed)} elapsed{eta}"
        )


def hms(seconds: float) -> str:
    """'1:02:03' for 3723 seconds."""
    seconds = round(seconds)
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


class TrackedMeter(ProgressMeter):
    """A sweep's display: counts into `self.tracker`, then `begin()`s (at start) or
    `refresh()`es (as points come); subclasses draw."""

    def __init__(self) -> None:
        self.tracker = Tracker()

    def begin(self) -> None:
        """The sweep has started: show the display."""

    def refresh(self) -> None:
        """The numbers moved: show them."""

    def start(self, total: int, done: int, tiles_total: int = 0, tiles_done: int = 0) -> None:
        self.tracker.start(total, done, tiles_total, tiles_done)
        self.begin()

    def solved(self, points: int) -> None:
        self.tracker.solved(points)
        self.refresh()

    def written(self, points: int) -> None:
        self.tracker.written(points)
        self.refresh()
