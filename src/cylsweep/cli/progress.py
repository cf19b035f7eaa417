"""The progress bar of a sweep in a terminal."""

from __future__ import annotations

import time
from typing import Any


def sweep_progress() -> Any:
    """`runner.Progress` hooks that draw a rich progress bar on the terminal."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from cylsweep.run.runner import Progress as Hooks

    bar = Progress(
        TextColumn("[bold]sweep"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("points"),
        TextColumn("{task.fields[tiles]}"),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        transient=False,
    )
    state = {"task": None, "t0": 0.0, "done0": 0, "done": 0, "tiles": 0, "tiles_total": 0}

    def start(total, done, tiles_total=0, tiles_done=0):
        bar.start()
        state.update(t0=time.perf_counter(), done0=done, done=done)
        state.update(tiles=tiles_done, tiles_total=tiles_total)
        state["task"] = bar.add_task(
            "sweep",
            total=total,
            completed=done,
            rate="",
            tiles=f"tiles {tiles_done}/{tiles_total}",
        )

    def advance(points):
        state["done"] += points
        state["tiles"] += 1
        elapsed = time.perf_counter() - state["t0"]
        rate = 2 * (state["done"] - state["done0"]) / elapsed if elapsed > 0 else 0.0
        bar.update(
            state["task"],
            advance=points,
            rate=f"{rate:.1f} traj/s",
            tiles=f"tiles {state['tiles']}/{state['tiles_total']}",
        )

    return Hooks(start=start, advance=advance, stop=bar.stop)
