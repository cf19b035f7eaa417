"""Progress of a sweep for a person: a bar in a terminal, a line that updates in a notebook.

The runner reports through `Progress` hooks:

- `start(total, done, tiles_total, tiles_done)` once the file is open;
- `note(text)` for a phase without a count, such as kernels being compiled;
- `solved(points)` as points finish inside a window (the local executor, per batch of solves);
- `written(points)` as each tile is written (every executor);
- `stop()` at the end.

`Tracker` turns those into one count that only moves forward (points solved, or written
where an executor reports no finer progress), a rate and an ETA, so that every renderer
shows the same numbers. `terminal_progress` draws them with rich; `notebook_progress` updates
one line of a notebook cell's output (IPython's display, no widget needed).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Progress:
    """Callbacks of a sweep's progress; each is optional."""

    start: Callable[..., None] = lambda total, done, tiles_total=0, tiles_done=0: None
    note: Callable[[str], None] = lambda text: None
    solved: Callable[[int], None] = lambda points: None
    written: Callable[[int], None] = lambda points: None
    stop: Callable[[], None] = lambda: None


@dataclass
class Tracker:
    """The numbers every renderer shows: points done, tiles written, rate and ETA."""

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
        eta = "" if self.eta is None else f", ETA {_clock(self.eta)}"
        return (
            f"sweep: {self.done}/{self.total} points ({share:.0f} %), tiles "
            f"{self.tiles}/{self.tiles_total}, {self.rate:.1f} traj/s, "
            f"{_clock(self.elapsed)} elapsed{eta}"
        )


def _clock(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def _tracked(
    tracker: Tracker,
    begin: Callable[[], None],
    refresh: Callable[[], None],
    note: Callable[[str], None],
    stop: Callable[[], None],
) -> Progress:
    """`Progress` hooks that count into `tracker`, then `begin` the display (at start) or
    `refresh` it (as points come)."""

    def start(total: int, done: int, tiles_total: int = 0, tiles_done: int = 0) -> None:
        tracker.start(total, done, tiles_total, tiles_done)
        begin()

    def solved(points: int) -> None:
        tracker.solved(points)
        refresh()

    def written(points: int) -> None:
        tracker.written(points)
        refresh()

    return Progress(start=start, note=note, solved=solved, written=written, stop=stop)


def terminal_progress() -> Progress:
    """A rich progress bar on the terminal (stderr), with a line for each note."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
    from rich.progress import Progress as Bar

    tracker = Tracker()
    bar = Bar(
        TextColumn("[bold]sweep"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("points"),
        TextColumn("{task.fields[tiles]}"),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TextColumn("{task.fields[eta]}"),
        # soft_wrap: a note is one line in a log, where rich would break it at 80 columns
        console=Console(stderr=True, soft_wrap=True),
        transient=False,
    )
    task: list[Any] = []

    def refresh() -> None:
        if task:
            eta = "" if tracker.eta is None else f"ETA {_clock(tracker.eta)}"
            bar.update(
                task[0],
                completed=tracker.done,
                rate=f"{tracker.rate:.1f} traj/s",
                tiles=f"tiles {tracker.tiles}/{tracker.tiles_total}",
                eta=eta,
            )

    def begin() -> None:
        bar.start()
        fields = {"rate": "", "tiles": "", "eta": ""}  # the columns read them from the start
        task.append(bar.add_task("sweep", total=tracker.total, completed=tracker.done, **fields))
        refresh()

    def note(text: str) -> None:
        bar.console.print(f"[dim]{text}[/dim]")

    return _tracked(tracker, begin, refresh, note, bar.stop)


def in_notebook() -> bool:
    """Whether this process is a Jupyter kernel (IPython with a kernel attached)."""
    shell = sys.modules.get("IPython")
    if shell is None:
        return False
    ip = shell.get_ipython()
    return ip is not None and getattr(ip, "kernel", None) is not None


def notebook_progress(display: Callable[..., Any] | None = None) -> Progress:
    """One output line of a notebook cell, updated in place; notes print above it.

    `display` is IPython's `display` (injectable for tests); it must accept
    `display_id=True` and return a handle with `update`.
    """
    if display is None:
        from IPython.display import display

    tracker = Tracker()
    handle: list[Any] = []
    last = [0.0]

    def show(force: bool = False) -> None:
        now = time.perf_counter()
        if handle and (force or now - last[0] > 0.2):
            handle[0].update(_Text(tracker.line()))
            last[0] = now

    def begin() -> None:
        handle.append(display(_Text(tracker.line()), display_id=True))

    return _tracked(tracker, begin, show, print, lambda: show(force=True))


class _Text:
    """Plain text for IPython's display (shown as text/plain)."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


def auto_progress() -> Progress:
    """The notebook line in a Jupyter kernel, else the terminal bar."""
    return notebook_progress() if in_notebook() else terminal_progress()


@dataclass
class Steps:
    """Progress of a command made of stages of re-solves (`worst`, `certify`, `identify`).

    `stage(text)` says what is being done now; `solved(points)` counts points solved in it;
    `stop()` ends the display.
    """

    stage: Callable[[str], None] = lambda text: None
    solved: Callable[[int], None] = lambda points: None
    stop: Callable[[], None] = lambda: None


_steps_log = logging.getLogger("cylsweep.steps")


def terminal_steps(command: str) -> Steps:
    """A spinner on stderr with the stage, the points solved so far and the elapsed time;
    nothing shown when stderr is not a terminal (a log, a pipe, a test). Every stage is
    also logged (INFO on `cylsweep.steps`: `-v`)."""
    if not sys.stderr.isatty():
        return Steps(stage=lambda text: _steps_log.info("%s", text))
    from rich.console import Console
    from rich.progress import Progress as Bar
    from rich.progress import SpinnerColumn, TextColumn, TimeElapsedColumn

    bar = Bar(
        SpinnerColumn(),
        TextColumn(f"[bold]{command}[/bold]"),
        TextColumn("{task.description}"),
        TextColumn("{task.fields[points]} points solved"),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=True,
    )
    task = bar.add_task("", total=None, points=0)
    count = [0]
    bar.start()

    def stage(text: str) -> None:
        _steps_log.info("%s", text)
        bar.update(task, description=text)

    def solved(points: int) -> None:
        count[0] += int(points)
        bar.update(task, points=count[0])

    return Steps(stage=stage, solved=solved, stop=bar.stop)
