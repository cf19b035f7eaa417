"""Process-wide plumbing that every command needs and no concept owns.

- `xla_setup`: XLA and equinox options, set before JAX starts.
- `stderr_filter`: drops jaxlib's false SIGILL lines from stderr.
- `hang_guard`: a deadline for reading a possibly damaged HDF5 file.
- `outputs`: writing output files without losing anything (temporary name, then rename), and
  where a command writes without -o.
- `figures`: one look for every figure, saved as PNG (and a vector format on request).
- `json_cache`: JSON results of slow steps kept beside the outputs, reused while valid.
- `source`: the package's source files and their hash.
"""
