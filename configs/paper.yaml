# The seed's numerical study (section IV.A): 32^3 points over (D*, A*, P*), both test inputs,
# the printed initial state. Several tens of minutes on 2 cores at present (docs/performance.md).
name: paper
models: [conventional, proposed]
grid:
  D: {logspace: [-4, 1], num: 32}
  A: {linspace: [0.05, 1.0], num: 32}
  P: {logspace: [-3, 0], num: 32}
inputs:
  - {kind: sine, amplitude: 0.01, frequency: 0.002}
  - {kind: sine, amplitude: 0.01, frequency: 0.15}
duration: {periods: 5}
samples: 1000
initial_state: paper
solver:
  method: tsit5
  rtol: 1.0e-8
  atol: 1.0e-10
  max_steps: 1000000
  fallback: {method: kvaerno5, after_steps: 20000}
reference: conventional
store: {trajectories: true, dtype: float32, compression: gzip}
tile_size: 256
output: results/paper.h5
