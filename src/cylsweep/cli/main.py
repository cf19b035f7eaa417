"""`cylsweep`: parse the arguments, run the command, report a `CylsweepError` in one line.

Nothing here imports JAX, matplotlib or h5py: `--version`, `--help` and the errors found
before a command computes answer at once (docs/performance.md; tests/test_startup.py). Each
command imports what it uses, and turns on the compilation cache just before it needs JAX
(`cylsweep.cli.commands`).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

from cylsweep import store
from cylsweep.cli.parser import build_parser
from cylsweep.errors import CylsweepError
from cylsweep.plumbing import hang_guard, stderr_filter


def _logging(verbosity: int) -> None:
    """-v: what the command does (INFO), -vv: more (DEBUG), to stderr."""
    if verbosity:
        import logging

        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s", "%H:%M:%S"))
        root = logging.getLogger("cylsweep")
        root.addHandler(handler)
        root.setLevel(logging.DEBUG if verbosity > 1 else logging.INFO)


def _figures_to_files() -> None:
    """Figures go to files; never open a window: matplotlib's Agg backend, chosen without
    importing matplotlib (a command that draws imports it; its worker processes inherit it)."""
    if "matplotlib" in sys.modules:
        sys.modules["matplotlib"].use("Agg")
    else:
        os.environ["MPLBACKEND"] = "Agg"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _logging(getattr(args, "verbose", 0))
    _figures_to_files()
    hang_guard.enable(args.command)
    try:
        return args.func(args)
    except CylsweepError as exc:
        print(f"cylsweep {args.command}: error: {exc}", file=sys.stderr)
        if store.abandoned():
            stderr_filter.exit_now(exc.exit_code)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"cylsweep {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Whoever read the output stopped (`| head`). Point stdout at /dev/null so that the
        # interpreter's own flush at exit does not raise again, and exit as a shell reports a
        # command ended by SIGPIPE.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    finally:
        hang_guard.disable()


if __name__ == "__main__":
    sys.exit(main())
