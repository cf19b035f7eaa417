"""How a point function becomes a batch kernel: one trajectory per loop, or vmapped lanes.

Every solve in cylsweep is written for one point (one trajectory, scalar state), except the
grouped pair solve (`cylsweep.solve.group`), written for G points. A kernel runs it over a
batch in one of three ways, chosen per device kind:

- `group` (CPU devices, explicit solvers): `jax.lax.map` over groups of G points, each group
  one hoisted loop whose state is (G,) arrays with one shared step: the bookkeeping of a step
  is paid once for G points and the arithmetic runs on SIMD lanes. The implicit fallback
  solver stays per point (`map`).

- `map` (CPU devices): `jax.lax.map` over the points, so each trajectory is one scalar diffrax
  loop. XLA:CPU's `SmallWhileLoopHoistingPass` then compiles the whole loop into one function
  instead of running its body as a sequence of kernel launches ("thunks"), which is what a
  step costs otherwise (docs/architecture.md, "Execution on a CPU"). A batch of scalar loops
  also has no lockstep: each trajectory takes its own number of steps.
- `vmap` (accelerators): the points are lanes of one vectorised loop. On a GPU one trajectory
  per loop would be serial; lanes in lockstep, refilled between chunks (`cylsweep.engine.pools`),
  are the right shape there.

Calls are padded to the full batch size (`padded`, `cost_batches`), so that every call of a
job runs on one compiled kernel.

`auto` picks `group` when every device the work runs on is a CPU device, else `vmap`. The point
function and so the arithmetic of a step are the same either way; what differs is what a
batch shares (under `vmap` a lane can be affected by its batch, e.g. through diffrax's event
handling, which `cylsweep.solve.single` guards against).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Literal

import jax
import numpy as np

Batching = Literal["group", "map", "vmap"]
BATCHINGS = ("auto", "group", "map", "vmap")


def resolve(setting: str, devices: Sequence[Any] | None = None) -> Batching:
    """The batching for `setting` ("auto", "group", "map" or "vmap") on `devices` (default:
    JAX's default backend's devices): "auto" is `group` on CPU devices only, else `vmap`."""
    if setting not in BATCHINGS:
        raise ValueError(f"unknown batching {setting!r}; choose one of {', '.join(BATCHINGS)}")
    if setting != "auto":
        return setting  # type: ignore[return-value]
    platforms = {d.platform for d in devices} if devices else {jax.default_backend()}
    return "group" if platforms == {"cpu"} else "vmap"


def batch_kernel(point: Callable[..., Any], in_axes: tuple, batching: Batching) -> Any:
    """`jit` of `point` batched over the arguments whose `in_axes` entry is 0.

    `in_axes` has one entry per positional argument: 0 for an argument batched along its
    first axis, None for one shared by every point. Outputs are stacked along a first axis
    either way.
    """
    if batching == "vmap":
        return jax.jit(jax.vmap(point, in_axes=in_axes))
    if batching not in ("map", "group"):
        raise ValueError(f"unknown batching {batching!r}; use 'map' or 'vmap'")
    if any(axis not in (0, None) for axis in in_axes):
        raise ValueError(f"in_axes entries must be 0 or None, got {in_axes!r}")

    def mapped(*args: Any) -> Any:
        if len(args) != len(in_axes):
            raise TypeError(f"expected {len(in_axes)} arguments, got {len(args)}")
        lanes = tuple(a for a, axis in zip(args, in_axes, strict=True) if axis == 0)

        def one(lane: tuple) -> Any:
            it = iter(lane)
            full = [next(it) if axis == 0 else a for a, axis in zip(args, in_axes, strict=True)]
            return point(*full)

        return jax.lax.map(one, lanes)

    return jax.jit(mapped)


def padded(values: np.ndarray, size: int, *, front: bool = False) -> np.ndarray:
    """`values` extended to `size` entries (results of the extra ones are discarded).

    By repeating the last value after them, or with `front`, the first value before them.
    """
    if len(values) > size:
        raise ValueError(f"{len(values)} values do not fit a batch of {size}")
    if front:
        return np.concatenate([np.repeat(values[:1], size - len(values)), values])
    return np.concatenate([values, np.repeat(values[-1:], size - len(values))])


def cost_batches(order: np.ndarray, size: int) -> list[np.ndarray]:
    """Consecutive groups of `size` of indices sorted by rising cost, the partial group first.

    A batch costs what its slowest lane costs, padding included, so the one group that must
    be padded is the one of the cheapest points. Padded at its front (`padded(front=True)`),
    the lanes of a call of N x B lanes cut into N device slices of B are then exactly the
    batches of a one-device run with batch size B, plus slices of padding only, so a sweep
    gives the same bits on one device and on several.
    """
    first = len(order) % size
    groups = [order[:first]] if first else []
    return groups + [order[start : start + size] for start in range(first, len(order), size)]
