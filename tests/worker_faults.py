"""Faults injected into Dask workers from the outside, without a hook in the product code.

`inject(client, fault)` registers a worker plugin that wraps `Engine.solve_window` in every
worker, present and future: `fault(tile_index)` runs before each tile of a window, and may
raise or wait. `remove(client)` restores the engine. The module is pickled by value, so that
workers which cannot import the tests (SLURM jobs) still receive it.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import cloudpickle
from distributed.diagnostics.plugin import WorkerPlugin

NAME = "cylsweep-test-fault"

cloudpickle.register_pickle_by_value(sys.modules[__name__])


class InjectFault(WorkerPlugin):
    def __init__(self, fault: Callable[[int], None]):
        self.fault = fault
        self.original = None

    def setup(self, worker) -> None:
        from cylsweep.engine.engine import Engine

        original = self.original = Engine.solve_window
        fault = self.fault

        def solve_window(engine, window):
            for tile in window:
                fault(tile.index)
            return original(engine, window)

        Engine.solve_window = solve_window

    def teardown(self, worker) -> None:
        from cylsweep.engine.engine import Engine

        if self.original is not None:
            Engine.solve_window = self.original


def inject(client, fault: Callable[[int], None]) -> None:
    client.register_plugin(InjectFault(fault), name=NAME)


def remove(client) -> None:
    client.unregister_worker_plugin(NAME)
