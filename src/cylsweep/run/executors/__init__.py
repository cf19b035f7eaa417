"""Where a sweep's windows are solved; the driver stays the only writer of the file.

- `base`: the `Executor` protocol and what an executor reports (`TileFailure`).
- `local`: all local devices, in this process.
- `dask`: one task per window on a Dask cluster (a LocalCluster or a scheduler).
- `slurm`: the Dask executor on workers in SLURM jobs, replaced when they end.
- `choice`: the executor a job asks for, the command-line flags, and how work is split.
"""
