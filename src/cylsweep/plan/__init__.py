"""A sweep job resolved into work: the grid, its tiles and windows, and the plan.

- `grid`: the grid over (input, D*, A*, P*), its tiles (blocks of the grid, the unit of
  writing) and windows (consecutive tiles of one input, the unit of solving).
- `plan`: `plan_job` turns a `JobConfig` into the `Plan` the engine needs, with the job's hash.
"""
