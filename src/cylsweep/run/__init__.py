"""Running a job: size guards, the runner, and where the work is solved.

- `runner`: `run(job)`, from a job to a finished (or resumed) result file, with progress.
- `sizing`: disk and memory from the job's numbers alone, and the guard that refuses too much.
- `executors`: local, Dask and SLURM executors behind one protocol.
"""
