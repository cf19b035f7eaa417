# The committed reference result: a coarse 4^3 grid over the seed's space, both of its test
# inputs, FIT and status only. `python scripts/make_reference.py` regenerates coarse.h5;
# tests/test_reference_result.py recomputes it and compares, so physics regressions fail CI.
name: reference-coarse
models: [conventional, proposed]
grid:
  D: {logspace: [-4, 1], num: 4}
  A: {linspace: [0.05, 1.0], num: 4}
  P: {logspace: [-3, 0], num: 4}
inputs:
  - {kind: sine, amplitude: 0.01, frequency: 0.002}
  - {kind: sine, amplitude: 0.01, frequency: 0.15}
duration: {periods: 5}
samples: 2
initial_state: paper
solver:
  method: tsit5
  rtol: 1.0e-8
  atol: 1.0e-10
  max_steps: 1000000
  fallback: {method: kvaerno5, after_steps: 20000}
reference: conventional
store: {trajectories: false, compression: none}
tile_size: 64
output: results/reference/coarse.h5
