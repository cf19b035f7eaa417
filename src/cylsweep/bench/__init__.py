"""`cylsweep bench`: throughput of the batched solver, against baselines, on two workloads.

Why: optimisation work needs numbers that one command reproduces, measured side by side in
one process, so that ratios survive a shared and noisy machine. The modules, one concept each:

- `workloads`: the steady problem, its seeded points, cylsweep's single-model kernel for it;
- `measure`: timing a kernel pass at one batch size and device split; lockstep; peak RSS;
- `baselines`: scipy LSODA / DOP853 and a plain `jit(vmap(diffeqsolve))`;
- `accuracy`: errors against a tight scipy reference, and the gate on them;
- `sweep_workload`: a shipped job end to end through `cylsweep.run.runner.run`, twice;
- `report`: bench.json, bench.md, bench.png/.svg;
- `command`: `run_bench`, which runs all of it in order.

The accuracy gate covers all five channels at 1e-6 in non-dimensional units; errors relative
to each channel's peak are reported beside them (see `cylsweep.bench.accuracy` for the
measurement behind that decision). A failed gate makes the command exit non-zero after the
files are written.

bench.json (one object; times in seconds, rates per second of wall time):

- `schema`, `mode` ("full" or "quick"), `created`, `total_wall_s`.
- `machine`: `cpu`, `cores`, `platform`, `devices`, `device_count`, `versions` (python and
  packages, `cylsweep.store.provenance` plus scipy and matplotlib), `git_commit`.
- `steady`: `problem` (model, input, tolerances, `duration`), `points` (`count`, `seed`, `box`,
  `draw`), `status` (counts per `Status` label over the unique points), `all_completed`,
  `runs` (one per batch size and device split: `batch`, `devices`, `calls_per_pass`,
  `trajectories`, `wall_s`, `wall_s_repeats`, `traj_per_s`, `element_steps`,
  `element_steps_per_s`, `steps_mean`, `steps_max`, `lockstep_efficiency`, `first_call_s`,
  `compile_s`, `status`), `best` (`batch`, `devices` of the fastest run) and that run's
  `traj_per_s`, `element_steps_per_s`, `lockstep_efficiency`, `compile_s`;
  `baselines` (`points` of the subsample; `scipy_lsoda`, `scipy_dop853`: `method`, `points`,
  `repeats`, `wall_s_repeats`, `traj_per_s` (median), `nfev_mean`; `plain_vmap`: `batch`,
  `devices`, `repeats`, `wall_s_repeats`, `traj_per_s` (median), `element_steps_per_s`,
  `steps_mean`, `lockstep_efficiency`, `first_call_s`, `compile_s`);
  `speedup_vs_scipy_lsoda`, `speedup_vs_scipy_dop853`, `speedup_vs_plain_vmap` (of `best`),
  `speedup_vs_plain_vmap_same_batch` (cylsweep on one device at the plain baseline's batch);
  `coordinates` (`pressure`, `casimir`, `volume`: the best configuration in each state
  coordinate system, with `traj_per_s`, `speedup_vs_pressure`, `steps_mean`,
  `max_abs_diff_vs_pressure`, and the other fields of a run);
  `peak_rss_mb`, `peak_rss_mb_after_baselines` (process peak so far, MiB).
- `accuracy`: `points`, `reference`, `norm`, `bound`, `gated_channels`, `cylsweep` (error per
  channel), `max_gated`, `cylsweep_relative_to_peak`, `baselines` (errors per channel of each
  baseline), `passed`, `failure` (the gate's one-line message, or null).
- `sweep`: `config`, `points`, `trajectories`, `first_wall_s`, `wall_s` (second run),
  `compile_s`, `traj_per_s`, `element_steps`, `element_steps_per_s`, `lockstep_efficiency`
  (tile-size weighted), `lockstep_efficiency_step_weighted`, `tile_lockstep_efficiency_min`,
  `_max`, `tiles`, `tiles_with_fallback`, `fallback_points`, `engine_wall_s` (the file's
  `wall_time_s`), `status` (per model), `peak_rss_mb`.
- `targets`: per goal `op`, `goal`, `measured`, `met`, `applies` (the sweep goals are for
  configs/quick.yaml and do not apply to `--quick`, which runs configs/smoke.yaml).

The steady workload's definition and the point draw are in `cylsweep.bench.workloads`; the
timing protocol is in `cylsweep.bench.measure`; the baselines' exact set-up in
`cylsweep.bench.baselines`.
"""
