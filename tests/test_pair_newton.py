"""The block solver of the pair's Newton systems against a dense solve, on real Jacobians.

An implicit stage solves (γh J − I) x = b over the pair state. `PairBlockSolver` assumes the
structure of that operator (two independent 4 x 4 model blocks, integrals that feed nothing
back) and factorises the blocks without pivoting. Here the operator is built from the models'
own Jacobians at random states, including states next to the boundaries where the valve's
square root makes J large, for step sizes from tiny to far beyond the stiff scale, and the
solution is compared with numpy's pivoted dense solve of the same matrix.
"""

import functools

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from cylsweep.model.equations import State, formulation, outputs
from cylsweep.model.params import ThetaStar
from cylsweep.solve.pair_newton import PairBlockSolver, pair_solver

# Both coordinate choices of a sweep, and either model as the reference.
PAIRS = [("conventional", "proposed", c) for c in ("pressure", "casimir")] + [
    ("proposed", "conventional", "pressure")
]


def _random_case(rng):
    theta = ThetaStar(
        D=10 ** rng.uniform(-4, 1), A=rng.uniform(0.05, 1.0), P=10 ** rng.uniform(-3, 0)
    ).as_theta()
    P = float(theta.P)
    edge = rng.choice(["inside", "low", "high"])
    near = {"inside": rng.uniform(0.05, 0.95), "low": 1e-9, "high": 1 - 1e-9}[edge]
    x = State(
        s=rng.uniform(-0.45, 0.45),
        v=rng.normal() * 1e-3,
        p_cap=near * P,
        p_rod=rng.uniform(0.05, 0.95) * P,
    )
    return theta, x, rng.uniform(-0.01, 0.01), 10 ** rng.uniform(-6, 4)


def _operator(forms, theta, x, u, gamma_h):
    """γh J − I of the pair's vector field (models and FIT integrals) at state x."""
    ref, cand = forms
    y0 = (ref.encode(x, theta), cand.encode(x, theta), (jnp.zeros(5),) * 3)

    def field(z):
        y_ref, y_cand, _ = z
        o_ref = jnp.stack(outputs(ref.decode(y_ref, theta), theta))
        o_cand = jnp.stack(outputs(cand.decode(y_cand, theta), theta))
        return (ref.rates(y_ref, u, theta), cand.rates(y_cand, u, theta), (o_ref, o_ref**2, o_cand))

    def relation(z):
        return jax.tree.map(lambda f, zi: gamma_h * f - zi, field(z), z)

    return lx.linearise(lx.JacobianLinearOperator(lambda z, _: relation(z), y0)), y0


@functools.partial(jax.jit, static_argnums=0)
def _block_and_dense(forms, theta, x, u, gamma_h, b):
    """The block solver's solution of the operator at (x, u, γh), and the operator's matrix."""
    operator, _ = _operator(forms, theta, x, u, gamma_h)
    return lx.linear_solve(operator, b, PairBlockSolver()).value, operator.as_matrix()


@pytest.mark.parametrize(("reference", "candidate", "coordinates"), PAIRS)
def test_block_solve_equals_a_dense_solve(reference, candidate, coordinates):
    forms = (formulation(reference, coordinates), formulation(candidate, coordinates))
    rng = np.random.default_rng(7)
    for _ in range(40):
        theta, x, u, gamma_h = _random_case(rng)
        x = State(*(jnp.asarray(c) for c in x))
        b = (
            tuple(jnp.asarray(rng.normal()) for _ in range(4)),
            tuple(jnp.asarray(rng.normal()) for _ in range(4)),
            tuple(jnp.asarray(rng.normal(size=5)) for _ in range(3)),
        )
        got, dense = _block_and_dense(forms, theta, x, jnp.asarray(u), jnp.asarray(gamma_h), b)
        dense = np.asarray(dense)
        flat_b = np.asarray(ravel_pytree(b)[0])
        expected = np.linalg.solve(dense, flat_b)
        flat_got = np.asarray(ravel_pytree(got)[0])
        residual = np.linalg.norm(dense @ flat_got - flat_b) / np.linalg.norm(flat_b)
        error = np.linalg.norm(flat_got - expected) / np.linalg.norm(expected)
        # As accurate as a pivoted LU can be: error within a few cond(M) * eps.
        bound = 10 * np.linalg.cond(dense) * np.finfo(float).eps
        assert error <= bound and residual < 1e-8, (theta, x, gamma_h, error, bound)


def test_the_structure_the_solver_assumes_holds():
    """Zero blocks where the solver assumes them, and −I on the integrals."""
    forms = (formulation("conventional", "pressure"), formulation("proposed", "pressure"))
    theta, x, u, gamma_h = _random_case(np.random.default_rng(3))
    dense = np.asarray(_operator(forms, theta, x, u, gamma_h)[0].as_matrix())
    assert np.all(dense[:4, 4:] == 0) and np.all(dense[4:8, :4] == 0)
    assert np.all(dense[8:, 8:] == -np.eye(15)) and np.all(dense[:8, 8:] == 0)
    assert np.any(dense[8:, :8] != 0)  # the coupling the solver does use


def test_implicit_methods_get_the_block_solver_and_explicit_ones_do_not():
    implicit = pair_solver("kvaerno5")
    assert isinstance(implicit.root_finder.linear_solver, PairBlockSolver)
    assert not hasattr(pair_solver("tsit5"), "root_finder")
