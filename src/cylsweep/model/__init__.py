"""The physics: parameters, inputs, the two models' equations and their domain.

- `params`: θ (dimensional), θ* = (D*, A*, P*) and the scales between them.
- `inputs`: the spool input signals u(t).
- `equations`: both nominal models (physics.md §1, §5); the one source of their equations.
- `domain`: where the state may be, and the margins to its boundary.
- `physical_forms`: the same models restated as port-Hamiltonian systems, for study.
- `nondimensional`: the image θ*, the scales and the input of a dimensional set-up.

Nothing here solves anything; `cylsweep.solve` does.
"""
