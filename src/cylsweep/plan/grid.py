"""The sweep grid over (input, D*, A*, P*) and its tiles.

A tile is a block of the grid for one input: `bD x bA x bP` consecutive points, filled from the
last axis (P*) first, so that with the default size a tile is a few whole P* rows. Tiles are the
unit of storage chunks and of crash safety: a tile's data is written and flushed before the
tile is marked done. The unit of work is a *window*, consecutive tiles of one input solved as
one pool of points, so that the ranking by cost, the batches and the stiff fallback span
several tiles.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import overload

import numpy as np


@dataclass(frozen=True)
class Grid:
    """Axes of the sweep: D*, A*, P* values and the number of inputs."""

    D: np.ndarray
    A: np.ndarray
    P: np.ndarray
    n_inputs: int

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(input, D, A, P)."""
        return (self.n_inputs, len(self.D), len(self.A), len(self.P))

    @property
    def n_points(self) -> int:
        return int(np.prod(self.shape))


@dataclass(frozen=True)
class Tile:
    """A block of the grid: one input, and index ranges along D*, A*, P*."""

    index: int
    input: int
    d: slice
    a: slice
    p: slice

    @property
    def region(self) -> tuple[int, slice, slice, slice]:
        """Index into arrays laid out as (input, D, A, P)."""
        return (self.input, self.d, self.a, self.p)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.d.stop - self.d.start, self.a.stop - self.a.start, self.p.stop - self.p.start)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def points(self, grid: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """D*, A*, P* of the tile's points, flattened in (D, A, P) order."""
        d, a, p = np.meshgrid(grid.D[self.d], grid.A[self.a], grid.P[self.p], indexing="ij")
        return d.ravel(), a.ravel(), p.ravel()


def block_shape(grid: Grid, tile_size: int) -> tuple[int, int, int]:
    """(bD, bA, bP) of at most `tile_size` points, filling P*, then A*, then D*."""
    return block_for(grid.shape, tile_size)


def block_for(shape: tuple[int, int, int, int], tile_size: int) -> tuple[int, int, int]:
    """`block_shape` from the grid's (input, D, A, P) shape alone."""
    _, n_d, n_a, n_p = shape
    b_p = min(n_p, tile_size)
    b_a = min(n_a, tile_size // b_p) if b_p == n_p else 1
    b_d = min(n_d, tile_size // (b_p * b_a)) if b_a == n_a else 1
    return (max(b_d, 1), max(b_a, 1), b_p)


def tile_count(shape: tuple[int, int, int, int], tile_size: int) -> int:
    """The number of tiles of a grid of `shape`, without making them."""
    b_d, b_a, b_p = block_for(shape, tile_size)
    n_in, n_d, n_a, n_p = shape
    return n_in * -(-n_d // b_d) * -(-n_a // b_a) * -(-n_p // b_p)


class Tiles(Sequence[Tile]):
    """All tiles of the grid, input-major, then in (D, A, P) order, made when asked for.

    Tile `i` follows from `i` by arithmetic, so a grid of 10^9 points costs no memory for its
    tiles until they are used.
    """

    def __init__(self, grid: Grid, tile_size: int):
        self.block = block_shape(grid, tile_size)
        _, n_d, n_a, n_p = grid.shape
        self._extent = (n_d, n_a, n_p)
        b_d, b_a, b_p = self.block
        self._counts = (-(-n_d // b_d), -(-n_a // b_a), -(-n_p // b_p))
        self._per_input = self._counts[0] * self._counts[1] * self._counts[2]
        self._len = grid.n_inputs * self._per_input

    def __len__(self) -> int:
        return self._len

    @property
    def counts(self) -> tuple[int, int, int]:
        """How many tiles one input has along D, A and P: `of_input(i)` holds them in C order
        of these counts."""
        return self._counts

    @overload
    def __getitem__(self, index: int) -> Tile: ...

    @overload
    def __getitem__(self, index: slice) -> list[Tile]: ...

    def __getitem__(self, index: int | slice) -> Tile | list[Tile]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self._len))]
        if index < 0:
            index += self._len
        if not 0 <= index < self._len:
            raise IndexError(f"tile {index} of {self._len}")
        i, rest = divmod(index, self._per_input)
        _, c_a, c_p = self._counts
        d, rest = divmod(rest, c_a * c_p)
        a, p = divmod(rest, c_p)
        starts = (d * self.block[0], a * self.block[1], p * self.block[2])
        d_s, a_s, p_s = (
            slice(start, min(start + b, n))
            for start, b, n in zip(starts, self.block, self._extent, strict=True)
        )
        return Tile(index=index, input=i, d=d_s, a=a_s, p=p_s)

    def __iter__(self) -> Iterator[Tile]:
        return (self[i] for i in range(self._len))

    def of_input(self, i: int) -> list[Tile]:
        return self[i * self._per_input : (i + 1) * self._per_input]


def tiles(grid: Grid, tile_size: int) -> Tiles:
    """All tiles of the grid, input-major, then in (D, A, P) order."""
    return Tiles(grid, tile_size)


def windows(tiles: Sequence[Tile], max_points: int) -> Iterator[list[Tile]]:
    """Consecutive tiles of one input, grouped up to `max_points` points (at least one tile)."""
    window: list[Tile] = []
    points = 0
    for tile in tiles:
        if window and (tile.input != window[0].input or points + tile.size > max_points):
            yield window
            window, points = [], 0
        window.append(tile)
        points += tile.size
    if window:
        yield window
