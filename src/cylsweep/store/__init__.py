"""The result file: what it holds, how it is written safely, and which file a run writes.

- `layout`: the table of every variable of the file (names, dimensions, types, fills, units),
  used by the writer and every reader.
- `writer`: `ResultStore`, creation, crash-safe tile writes and resume.
- `choose`: which file a run writes: a new one, the one it resumes, or `NAME.partial`.
- `disk`: the free-space check and the reserve behind it.
- `provenance`: what a file records about how it was made.
"""

from __future__ import annotations

import sys
from pathlib import Path


def abandoned() -> list[Path]:
    """`writer.ABANDONED`, the files whose handle could not be closed after a failed write,
    read without importing the writer (and JAX with it): a process that never imported it
    wrote no file."""
    writer = sys.modules.get(f"{__name__}.writer")
    return list(writer.ABANDONED) if writer is not None else []
