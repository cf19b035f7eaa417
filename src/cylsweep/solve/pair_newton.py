"""The Newton systems of an implicit step of the pair, solved by their block structure.

An implicit Runge–Kutta stage of the pair (`cylsweep.solve.pair`) solves (γh J − I) x = b, with J
the Jacobian of the pair's vector field in its state ((4 reference), (4 candidate), (S1, S2, E)).
The two models do not interact and the FIT integrals feed nothing back, so the operator is

    [[A_ref, 0,      0  ],
     [0,     A_cand, 0  ],
     [C_ref, C_cand, c I]]

with A the 4 x 4 blocks of the models and c = −1. `PairBlockSolver` builds the two blocks and
the coupling from 8 + 1 Jacobian-vector products (one product batched over 9 directions)
instead of materialising the 23 x 23 matrix (23 products) and factorising it with a per-lane
LAPACK call: the blocks are factorised and solved with unrolled scalar arithmetic, which
vectorises across the batch.

The blocks are factorised without pivoting. Their diagonal is −1 minus non-negative terms
(damping, the valve's ∂Q/∂p ≤ 0), and eliminating the kinematic row s' = v keeps it so;
`tests/test_pair_newton.py` checks the solutions against a dense solve for every formulation.
"""

from __future__ import annotations

from typing import Any, NoReturn

import diffrax
import jax
import jax.numpy as jnp
import lineax as lx

from cylsweep.model.arraytypes import RealArray, Value
from cylsweep.solve.settings import SOLVERS

#: The pair's state (or a vector on it): the two models' four components, then the integrals.
PairTree = tuple[tuple[Value, ...], tuple[Value, ...], tuple[Value, ...]]
#: `PairBlockSolver.init`: each model's LU blocks, the integrals' coupling columns (one per
#: model state component), and the integrals' diagonal.
_BlockState = tuple[tuple[list[list[Value]], ...], tuple[tuple[Value, ...], ...], Value]


def _lu_in_place(m: list[list[Value]]) -> list[list[Value]]:
    """Doolittle LU without pivoting: L (unit, below the diagonal) and U in one matrix."""
    n = len(m)
    a = [list(row) for row in m]
    for k in range(n):
        for i in range(k + 1, n):
            a[i][k] = a[i][k] / a[k][k]
            for j in range(k + 1, n):
                a[i][j] = a[i][j] - a[i][k] * a[k][j]
    return a


def _lu_solve(a: list[list[Value]], b: list[Value]) -> list[Value]:
    n = len(a)
    y = list(b)
    for i in range(n):
        for j in range(i):
            y[i] = y[i] - a[i][j] * y[j]
    x: list[Value] = [0.0] * n  # every entry is set before it is read
    for i in reversed(range(n)):
        s = y[i]
        for j in range(i + 1, n):
            s = s - a[i][j] * x[j]
        x[i] = s / a[i][i]
    return x


def _tangents(zero_state: PairTree) -> PairTree:
    """The 9 directions the blocks are built from, stacked along a leading axis of each leaf:
    the 8 unit vectors of the models' states, then all integrals at 1 and the models at 0."""
    count = 9

    def model_leaf(m: int, i: int, leaf: Value) -> RealArray:
        return jnp.zeros((count, *jnp.shape(leaf))).at[4 * m + i].set(1.0)

    models = tuple(
        tuple(model_leaf(m, i, leaf) for i, leaf in enumerate(zero_state[m])) for m in range(2)
    )
    integrals = tuple(
        jnp.zeros((count, *jnp.shape(leaf))).at[count - 1].set(1.0) for leaf in zero_state[2]
    )
    return (models[0], models[1], integrals)


class PairBlockSolver(lx.AbstractLinearSolver):
    """A lineax solver for operators on the pair state with the block structure above."""

    # `options` is lineax's dict of solver options, whatever a caller passes; none is used.

    def init(self, operator: lx.AbstractLinearOperator, options: dict[str, Any]) -> _BlockState:
        del options
        zero = jax.tree.map(jnp.zeros_like, operator.in_structure())
        # One batched product over the 9 directions, not 9 products: the same arithmetic, but
        # the vector field is traced (and compiled) once.
        out = jax.vmap(operator.mv)(_tangents(zero))
        blocks = tuple(
            _lu_in_place([[out[m][i][4 * m + j] for j in range(4)] for i in range(4)])
            for m in range(2)
        )
        coupling = tuple(tuple(leaf[c] for leaf in out[2]) for c in range(8))
        diagonal = out[2][0][8][0]
        return blocks, coupling, diagonal

    def compute(
        self, state: _BlockState, vector: PairTree, options: dict[str, Any]
    ) -> tuple[PairTree, lx.RESULTS, dict[str, Any]]:
        del options
        blocks, coupling, diagonal = state
        b_ref, b_cand, b_integrals = vector
        x_models = _lu_solve(blocks[0], list(b_ref)) + _lu_solve(blocks[1], list(b_cand))
        x_integrals = []
        for k, b in enumerate(b_integrals):
            rest = b
            for column, x in zip(coupling, x_models, strict=True):
                rest = rest - column[k] * x
            x_integrals.append(rest / diagonal)
        solution = (tuple(x_models[:4]), tuple(x_models[4:]), tuple(x_integrals))
        return solution, lx.RESULTS.successful, {}

    def transpose(self, state: _BlockState, options: dict[str, Any]) -> NoReturn:
        raise NotImplementedError("PairBlockSolver solves forward only; the pair has no adjoint")

    def conj(self, state: _BlockState, options: dict[str, Any]) -> NoReturn:
        raise NotImplementedError("PairBlockSolver is for real operators")

    def assume_full_rank(self) -> bool:
        return True


def pair_solver(method: str) -> diffrax.AbstractSolver:
    """The diffrax solver of the pair for `method`; implicit ones get `PairBlockSolver`."""
    if issubclass(SOLVERS[method], diffrax.AbstractImplicitSolver):
        root_finder = diffrax.with_stepsize_controller_tols(diffrax.VeryChord)(
            linear_solver=PairBlockSolver()
        )
        return SOLVERS[method](root_finder=root_finder)
    return SOLVERS[method]()
