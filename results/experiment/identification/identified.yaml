# θ identified by `cylsweep identify configs/synth.yaml --data results/experiment/identification.csv.gz --free D,b,C`
# (the proposed model; the other parameters are those of configs/synth.yaml).
theta:
  M: 14.0    # kg
  D: 5649.462403452577    # N s/m
  L: 0.075    # m
  A_cap: 0.0007    # m^2
  A_rod: 0.00054    # m^2
  b: 502514743.02836    # Pa
  C: 0.00016896827331671458    # m^(5/2)/kg^(1/2)
  P: 7000000.0    # Pa
identified:
  model: proposed
  data: results/experiment/identification.csv.gz
  free: [D, b, C]
  standard_error: {D: 26.525588111298873, b: 1551035.7470966708, C: 2.132172999240145e-07}
  converged: true
