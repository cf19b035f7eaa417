"""The command's displays of progress (`cylsweep.progress.ProgressMeter`s), drawn with rich
on stderr:

- `TerminalBar`: `cylsweep run`'s bar (points, tiles, rate, elapsed time, ETA from one
  `cylsweep.progress.Tracker`), with a line for each stage, such as a kernel compiled;
- `terminal_steps(command)`: an analysis or experiment command's spinner (the stage, the
  points re-solved, the elapsed time) in a terminal, each stage also logged at INFO on
  `cylsweep.steps` (`-v`); only the log (`LogStages`) when stderr is no terminal.

rich is imported when a display is made, so that `cylsweep --help` does not pay for it.
"""

from __future__ import annotations

import logging
import sys
from typing import Any

from cylsweep.progress import ProgressMeter, TrackedMeter, hms

_steps_log = logging.getLogger("cylsweep.steps")


class TerminalBar(TrackedMeter):
    """A rich progress bar of a sweep on the terminal (stderr), with a line for each stage."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as Bar

        super().__init__()
        self.bar = Bar(
            TextColumn("[bold]sweep"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("points"),
            TextColumn("{task.fields[tiles]}"),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TextColumn("{task.fields[eta]}"),
            # soft_wrap: a stage is one line in a log, where rich would break it at 80 columns
            console=Console(stderr=True, soft_wrap=True),
            transient=False,
        )
        self.task: Any = None

    def begin(self) -> None:
        self.bar.start()
        fields = {"rate": "", "tiles": "", "eta": ""}  # the columns read them from the start
        tracker = self.tracker
        self.task = self.bar.add_task(
            "sweep", total=tracker.total, completed=tracker.done, **fields
        )
        self.refresh()

    def refresh(self) -> None:
        if self.task is not None:
            tracker = self.tracker
            eta = "" if tracker.eta is None else f"ETA {hms(tracker.eta)}"
            self.bar.update(
                self.task,
                completed=tracker.done,
                rate=f"{tracker.rate:.1f} traj/s",
                tiles=f"tiles {tracker.tiles}/{tracker.tiles_total}",
                eta=eta,
            )

    def stage(self, text: str) -> None:
        self.bar.console.print(f"[dim]{text}[/dim]")

    def stop(self) -> None:
        self.bar.stop()


class LogStages(ProgressMeter):
    """Each stage logged (INFO on `cylsweep.steps`: `-v`); nothing drawn."""

    def stage(self, text: str) -> None:
        _steps_log.info("%s", text)


class TerminalSpinner(LogStages):
    """A spinner on stderr with the stage, the points solved so far and the elapsed time;
    each stage is also logged (`LogStages`). Shown from its creation; gone at `stop`."""

    def __init__(self, command: str):
        from rich.console import Console
        from rich.progress import Progress as Bar
        from rich.progress import SpinnerColumn, TextColumn, TimeElapsedColumn

        self.bar = Bar(
            SpinnerColumn(),
            TextColumn(f"[bold]{command}[/bold]"),
            TextColumn("{task.description}"),
            TextColumn("{task.fields[points]} points solved"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        self.task = self.bar.add_task("", total=None, points=0)
        self.points = 0
        self.bar.start()

    def stage(self, text: str) -> None:
        super().stage(text)
        self.bar.update(self.task, description=text)

    def solved(self, points: int) -> None:
        self.points += int(points)
        self.bar.update(self.task, points=self.points)

    def stop(self) -> None:
        self.bar.stop()


def terminal_steps(command: str) -> ProgressMeter:
    """The display of a command made of stages (`worst`, `certify`, `identify`, ...): the
    spinner in a terminal, else (a log, a pipe, a test) the stages logged only."""
    if not sys.stderr.isatty():
        return LogStages()
    return TerminalSpinner(command)
