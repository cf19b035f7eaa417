# The README's main job: about 12^3 points of the seed's space, both test inputs.
name: quick
models: [conventional, proposed]
grid:                                  # each axis: {linspace: [lo, hi], num: N} | {logspace: [lo_exp, hi_exp], num: N} | {values: [...]}
  D: {logspace: [-4, 1], num: 12}      # D*
  A: {linspace: [0.05, 1.0], num: 12}  # A*
  P: {logspace: [-3, 0], num: 12}      # P*
inputs:
  - {kind: sine, amplitude: 0.01, frequency: 0.002}
  - {kind: sine, amplitude: 0.01, frequency: 0.15}
duration: {periods: 5}
samples: 1000                          # output samples per trajectory over [0, T_u]
initial_state: paper                   # paper | balanced | [s, v, p_cap, p_rod]
solver:
  method: tsit5
  rtol: 1.0e-8
  atol: 1.0e-10
  max_steps: 1000000
  fallback: {method: kvaerno5, after_steps: 10000}
reference: conventional                # FIT reference model
store: {trajectories: true, dtype: float32, compression: gzip}
tile_size: 144
output: results/quick.h5
