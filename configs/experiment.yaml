# Parameters identified on the seed's experimental set-up (physics.md §2), SI units.
# `cylsweep info configs/experiment.yaml` shows their non-dimensional image.
theta:
  M: 14.0          # kg
  D: 3200.0        # N s/m
  L: 0.075         # m
  A_cap: 7.0e-4    # m^2
  A_rod: 5.4e-4    # m^2
  b: 5.3e8         # Pa
  C: 1.6e-4        # m^(5/2)/kg^(1/2)
  P: 7.0e6         # Pa
# A dimensional test input: 0.1 mm of spool travel at 1 Hz.
input: {kind: sine, amplitude: 1.0e-4, frequency: 1.0}
