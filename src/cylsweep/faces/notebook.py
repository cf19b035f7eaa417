"""The notebook's display of a sweep: one output line of a notebook cell, updated in place
(IPython's display, no widget needed), with the numbers of `cylsweep.progress.Tracker`."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

from cylsweep.progress import ProgressMeter, TrackedMeter


def in_notebook() -> bool:
    """Whether this process is a Jupyter kernel (IPython with a kernel attached)."""
    shell = sys.modules.get("IPython")
    if shell is None:
        return False
    ip = shell.get_ipython()
    return ip is not None and getattr(ip, "kernel", None) is not None


class NotebookLine(TrackedMeter):
    """One output line of a notebook cell, updated in place; stages print above it.

    `display` is IPython's `display` (injectable for tests); it must accept
    `display_id=True` and return a handle with `update`.
    """

    def __init__(self, display: Callable[..., Any] | None = None):
        if display is None:
            from IPython.display import display
        super().__init__()
        self.display = display
        self.handle: Any = None
        self.last = 0.0

    def begin(self) -> None:
        self.handle = self.display(_Text(self.tracker.line()), display_id=True)

    def refresh(self, force: bool = False) -> None:
        now = time.perf_counter()
        if self.handle is not None and (force or now - self.last > 0.2):
            self.handle.update(_Text(self.tracker.line()))
            self.last = now

    def stage(self, text: str) -> None:
        print(text)

    def stop(self) -> None:
        self.refresh(force=True)


class _Text:
    """Plain text for IPython's display (shown as text/plain)."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


def auto_meter() -> ProgressMeter:
    """The notebook line in a Jupyter kernel, else the terminal bar."""
    if in_notebook():
        return NotebookLine()
    from cylsweep.cli.progress import TerminalBar

    return TerminalBar()
