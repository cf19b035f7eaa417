"""The process settings cylsweep needs before JAX and equinox start; imports neither.

- `EQX_ON_ERROR=nan`: equinox's runtime checks return NaN instead of raising through a host
  callback. A callback is a custom call, which stops XLA:CPU from hoisting a solver's loop
  into one function (`cylsweep.engine.batching`), and JAX refuses to cache programs that hold one
  (`cylsweep.engine.compilation_cache`). A failed check yields NaN, which a sweep records as a
  failed point. A value the user set is kept.
- XLA:CPU's small-while-loop threshold raised to `LOOP_BYTES`: a loop is hoisted into one
  function only if it touches fewer bytes than this, and the default of jaxlib 0.10 is below
  what one pair solve carries (its samples). jaxlib 0.12 hoists these loops without it, and
  accepts the option. Added to `XLA_FLAGS`, merged with any `--xla_backend_extra_options`
  already there; a threshold the user set is kept.

Both are read once per process (EQX_ON_ERROR when equinox is imported, XLA_FLAGS when JAX
starts its CPU backend), so `cylsweep/__init__.py` calls `configure` first.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

LOOP_BYTES = 1_000_000_000
_EXTRA = "--xla_backend_extra_options="
_THRESHOLD = "xla_cpu_small_while_loop_byte_threshold"


def xla_flags(current: str) -> str:
    """`current` XLA_FLAGS with the loop threshold added to its backend extra options."""
    flags = current.split()
    for i, flag in enumerate(flags):
        if flag.startswith(_EXTRA):
            options = [o for o in flag.removeprefix(_EXTRA).split(",") if o]
            if any(o.split("=", 1)[0] == _THRESHOLD for o in options):
                return current
            flags[i] = _EXTRA + ",".join([*options, f"{_THRESHOLD}={LOOP_BYTES}"])
            return " ".join(flags)
    return " ".join([*flags, f"{_EXTRA}{_THRESHOLD}={LOOP_BYTES}"])


def configure(environ: MutableMapping[str, str] = os.environ) -> None:
    """Set EQX_ON_ERROR and XLA_FLAGS in `environ` as the module docstring says.

    If equinox was imported before cylsweep (and the user did not choose EQX_ON_ERROR), it
    has already read the variable; its module-level setting is then changed too, since a
    host callback in every solver loop would make the sweep about forty times slower.
    """
    chosen = "EQX_ON_ERROR" in environ
    environ.setdefault("EQX_ON_ERROR", "nan")
    environ["XLA_FLAGS"] = xla_flags(environ.get("XLA_FLAGS", ""))
    errors = sys.modules.get("equinox._errors")
    if not chosen and errors is not None and environ is os.environ:
        errors.EQX_ON_ERROR = "nan"
