# A tiny job for tests: 3 x 3 x 3 points, both test inputs, short durations.
name: smoke
models: [conventional, proposed]
grid:
  D: {logspace: [-2, 0], num: 3}
  A: {linspace: [0.5, 1.0], num: 3}
  P: {logspace: [-2.5, -1.5], num: 3}
inputs:
  - {kind: sine, amplitude: 0.01, frequency: 0.15}
  - {kind: sine, amplitude: 0.01, frequency: 0.05}
duration: {periods: 2}
samples: 100
initial_state: balanced
solver: {method: tsit5, rtol: 1.0e-8, atol: 1.0e-10, max_steps: 100000}
reference: conventional
store: {trajectories: true, dtype: float32, compression: gzip}
tile_size: 3
output: results/smoke.h5
