"""How a solve ended: the one table from which every status code, label and mapping derives.

Two vocabularies, one table:

- `Ending`: how one diffrax run (a solve, a segment or a chunk of one) stopped, read from
  diffrax's result code by `ending_of`. A run that meets the domain's boundary ends with
  `Ending.EVENT`; which boundary it met is known only from the state.
- `Status` (defined in `cylsweep.codes`, which reading a file needs without JAX): how a
  model's solve ended, as stored in result files (uint8) and reported. `status_of` combines
  an ending with the index of the boundary nearest at the end:

  - `completed`: it reached the end of the test period.
  - `left_domain_<boundary>`: the state reached that boundary of the model's domain
    (`cylsweep.model.domain`); t_e is the crossing time.
  - `stalled`: the step-size controller asked for a step below the floor (`stall_step` times
    the test period): numerical existence ends where the solver cannot go on, for example at
    the end of the stroke, where V -> 0 (physics.md §7).
  - `max_steps`: the step budget ran out.
  - `solver_failure`: any other non-success of the solver.

`status_of` works on NumPy and JAX arrays alike, so the kernels and the host-side pools map
endings to statuses the same way.
"""

from __future__ import annotations

from enum import IntEnum

import diffrax
import jax.numpy as jnp
import numpy as np

from cylsweep.codes import Status
from cylsweep.model.arraytypes import IntArray, IntLike
from cylsweep.model.domain import BOUNDARIES


class Ending(IntEnum):
    """How one diffrax run stopped."""

    COMPLETED = 0
    EVENT = 1
    STALLED = 2
    MAX_STEPS = 3
    FAILURE = 4


#: The first `LEFT_DOMAIN_*` code; the others follow in the order of `BOUNDARIES`.
FIRST_LEFT_DOMAIN = int(Status.LEFT_DOMAIN_S_MIN)
assert [s.name for s in Status if s.is_left_domain] == [
    "LEFT_DOMAIN_" + b.upper() for b in BOUNDARIES
]

#: diffrax's result for each ending; any other result is `Ending.FAILURE`.
_DIFFRAX_RESULT = {
    Ending.COMPLETED: diffrax.RESULTS.successful,
    Ending.EVENT: diffrax.RESULTS.event_occurred,
    Ending.STALLED: diffrax.RESULTS.dt_min_reached,
    Ending.MAX_STEPS: diffrax.RESULTS.max_steps_reached,
}

#: The status of each ending but `EVENT`, whose status depends on the boundary.
_STATUS_OF_ENDING = {
    Ending.COMPLETED: Status.COMPLETED,
    Ending.STALLED: Status.STALLED,
    Ending.MAX_STEPS: Status.MAX_STEPS,
    Ending.FAILURE: Status.SOLVER_FAILURE,
}


def ending_of(result: diffrax.RESULTS) -> IntArray:
    """The `Ending` code (traced int) of a diffrax result."""
    code = jnp.full((), int(Ending.FAILURE))  # one solve's result (a lane under vmap)
    for ending, diffrax_result in _DIFFRAX_RESULT.items():
        code = jnp.where(result == diffrax_result, int(ending), code)
    return code


def status_of(ending: IntLike, boundary: IntLike) -> IntLike:
    """`Status` codes from `Ending` codes and the index into `BOUNDARIES` of the nearest
    boundary at the end; NumPy arrays give a uint8 NumPy array, JAX arrays an int32 one."""
    xp = np if isinstance(ending, np.ndarray | np.generic | int) else jnp
    failure = int(Status.SOLVER_FAILURE)
    status = xp.where(ending == int(Ending.EVENT), FIRST_LEFT_DOMAIN + boundary, failure)
    for code, meaning in _STATUS_OF_ENDING.items():
        status = xp.where(ending == int(code), int(meaning), status)
    return status.astype(np.uint8 if xp is np else "int32")


def label(code: int) -> str:
    """The label of a stored status code."""
    return Status(int(code)).label
