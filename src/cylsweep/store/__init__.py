"""The result file: what it holds, how it is written safely, and which file a run writes.

- `layout`: the table of every variable of the file (names, dimensions, types, fills, units),
  used by the writer and every reader.
- `writer`: `ResultStore`, creation, crash-safe tile writes and resume.
- `choose`: which file a run writes: a new one, the one it resumes, or `NAME.partial`.
- `disk`: the free-space check and the reserve behind it.
- `provenance`: what a file records about how it was made.
"""
