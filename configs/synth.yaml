# A synthetic test rig for `cylsweep synth`, `validate` and `identify`.
# theta is the nominal part of the truth: the seed's identified cylinder (physics.md §2).
theta:
  M: 14.0          # kg
  D: 3200.0        # N s/m
  L: 0.075         # m
  A_cap: 7.0e-4    # m^2
  A_rod: 5.4e-4    # m^2
  b: 5.3e8         # Pa
  C: 1.6e-4        # m^(5/2)/kg^(1/2)
  P: 7.0e6         # Pa
synth:
  sample_interval: 1.0e-3    # s, the seed's 1 ms
  bits: 16                   # converter resolution over each sensor range
  # What the nominal models leave out (cylsweep.experiment.truth).
  friction: {coulomb: 100.0, stribeck: 150.0, stribeck_velocity: 0.005, smoothing_velocity: 5.0e-4}
  leakage: 2.0e-13           # C_L [m^3/(s Pa)], cap -> rod
  noise:                     # standard deviation of the sensor noise, SI units
    u: 2.0e-7                # m
    s: 5.0e-6                # m
    p_cap: 1.0e4             # Pa
    p_rod: 1.0e4             # Pa
    p_supply: 1.0e4          # Pa
  ranges:                    # full scale of each sensor, SI units
    u: [-1.0e-3, 1.0e-3]     # spool LVDT, ±1 mm
    s: [-0.05, 0.05]         # potentiometer, 100 mm
    p_cap: [0.0, 1.0e7]      # pressure sensors, 0-10 MPa
    p_rod: [0.0, 1.0e7]
    p_supply: [0.0, 1.0e7]
  experiments:
    identification:          # chirp, as in the seed's identification
      input: {kind: chirp, amplitude: 1.0e-4, f0: 1.0, f1: 12.0, duration: 2.0}
      seed: 1
    crossval:                # a different input for cross-validation
      input: {kind: multisine, amplitude: 3.0e-5, frequencies: [0.5, 1.5, 2.5, 4.5, 7.5], duration: 2.0}
      seed: 2
