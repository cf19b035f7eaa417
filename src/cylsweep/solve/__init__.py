"""Solving the models: one diffrax call, one model at a point, both models as one system.

- `settings`: the solvers offered and the numerical settings (`SolverSettings`, `Controls`).
- `status`: how a solve ended (`Ending`, `Status`), one table for every mapping.
- `integrate`: the one diffrax call behind every solve, with the domain event.
- `single`: one model at one point (`solve_core`, and `simulate`, the public form).
- `pair`: both models as one system, with the FIT integrals alongside (`pair_core`).
- `pair_newton`: the implicit solver's Newton systems of the pair, by their block structure.
- `fit`: the FIT ratio from those integrals.

Four result types, one per level: `Integration` (what diffrax returned, for any system),
`Solution` (one model's solve, arrays, batched under vmap), `PairSolution` (one segment of the
pair, with its FIT integrals) and `Simulation` (the host-side result of `simulate`).
"""
