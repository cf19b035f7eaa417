"""The background tile writer: every tile handed over is written in order, a failed write stops
the run at the next hand-over, and nothing after a failure is written."""

from __future__ import annotations

import threading

import pytest

from cylsweep.run.tile_writer import TileWriter


def test_tiles_are_written_in_order_on_another_thread_and_finish_waits_for_them():
    release = threading.Event()
    written: list[int] = []
    threads: set[str] = set()

    def write(tile: int) -> None:
        release.wait(timeout=10)
        threads.add(threading.current_thread().name)
        written.append(tile)

    writer = TileWriter(write, backlog=8)
    for tile in range(5):
        writer.submit(tile)  # returns while the writer is blocked: the solve goes on
    assert written == []
    release.set()
    writer.finish()
    assert written == [0, 1, 2, 3, 4]
    assert threads == {"cylsweep-writer"}


def test_a_failed_write_stops_the_run_at_the_next_hand_over_and_drops_later_tiles():
    written: list[int] = []
    failed = threading.Event()

    def write(tile: int) -> None:
        if tile == 1:
            failed.set()
            raise OSError("no space left on the disk")
        written.append(tile)

    writer = TileWriter(write)
    writer.submit(0)
    writer.submit(1)
    assert failed.wait(timeout=10)
    with pytest.raises(OSError, match="no space"):
        for tile in range(2, 1000):  # the error surfaces at a hand-over, not at the end
            writer.submit(tile)
    writer.finish()  # raised once already: not again
    assert written == [0]


def test_finish_writes_what_was_handed_over_before_an_interrupt():
    written: list[int] = []
    writer = TileWriter(written.append)
    with pytest.raises(KeyboardInterrupt):
        try:
            writer.submit(0)
            writer.submit(1)
            raise KeyboardInterrupt
        finally:
            writer.finish()
    assert written == [0, 1]
