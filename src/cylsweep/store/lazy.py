"""Variables computed from a result file's variables when they are read, not before.

xarray reads a file's variables only when they are indexed (its lazy backend arrays), but
arithmetic on them, `where` included, reads them whole unless dask is installed and the
dataset is chunked. `derived` gives an `xarray.Variable` whose values are a function of the
part of other variables that a selection reads, so `cylsweep.open` can mask, extend and scale
the trajectories without reading them, with or without dask (`ds.chunk` works on it too).
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr
from xarray.backends import BackendArray
from xarray.core import indexing

#: An outer index of every axis: a slice or a 1-D array of integers each (no scalar).
Key = tuple[Any, ...]


class _Derived(BackendArray):
    """A lazy array of `shape` and `dtype` whose part `key` is `read(key)`."""

    def __init__(self, shape: Sequence[int], dtype: Any, read: Callable[[Key], np.ndarray]):
        self.shape = tuple(int(n) for n in shape)
        self.dtype = np.dtype(dtype)
        self._read = read
        self._token = uuid.uuid4().hex

    def __getitem__(self, key: indexing.ExplicitIndexer) -> np.ndarray:
        return indexing.explicit_indexing_adapter(
            key, self.shape, indexing.IndexingSupport.OUTER, self._outer
        )

    def _outer(self, key: tuple) -> np.ndarray:
        # Scalars become length-1 slices, so `read` sees every axis; they are dropped after.
        scalar = [isinstance(k, int | np.integer) for k in key]
        outer = tuple(
            slice(int(k) % n, int(k) % n + 1) if s else k
            for k, s, n in zip(key, scalar, self.shape, strict=True)
        )
        out = np.asarray(self._read(outer), dtype=self.dtype)
        return out[tuple(0 if s else slice(None) for s in scalar)]

    def __dask_tokenize__(self) -> str:
        return self._token


def derived(
    dims: Sequence[Hashable],
    shape: Sequence[int],
    dtype: Any,
    read: Callable[[Key], np.ndarray],
    attrs: Mapping[str, Any] | None = None,
    encoding: Mapping[str, Any] | None = None,
) -> xr.Variable:
    """A variable whose part `key` (an outer `Key` of all its axes) is `read(key)`."""
    data = indexing.LazilyIndexedArray(_Derived(shape, dtype, read))
    return xr.Variable(tuple(dims), data, dict(attrs or {}), dict(encoding or {}))


def take(variable: xr.Variable, key: Key) -> np.ndarray:
    """The part `key` of `variable` (outer indexing), read into memory."""
    return np.asarray(variable[key].values)


def outer(array: np.ndarray, key: Key) -> np.ndarray:
    """The part `key` of an in-memory array, by outer indexing, every axis kept."""
    for axis in reversed(range(len(key))):
        array = array[(slice(None),) * axis + (key[axis],)]
    return array
