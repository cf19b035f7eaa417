"""Traced kernels on disk: a second process (here: a second kernel object) loads instead of
tracing and gives the same bits; a damaged file is traced again; another argument shape is
another file. The sweep's own kernels go through the same store in every command-line test."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cylsweep.engine import kernel_store
from cylsweep.engine.kernel_store import StoredKernel

TRACES = {"n": 0}


class Out(eqx.Module):
    root: Any
    iterations: Any


@pytest.fixture
def store(tmp_path):
    before = kernel_store.directory()
    kernel_store.set_directory(tmp_path / "kernels")
    yield tmp_path / "kernels"
    kernel_store.set_directory(before)


def _kernel() -> StoredKernel:
    """A fresh kernel object each call, as a new process would build it: Newton's iteration
    for the cube root of each x in a while loop, with a traced tolerance."""

    def point(x, tol):
        TRACES["n"] += 1

        def step(state):
            y, k = state
            return y - (y**3 - x) / (3 * y**2), k + 1

        def going(state):
            y, k = state
            return (jnp.abs(y**3 - x) > tol * x) & (k < 100)

        y, k = jax.lax.while_loop(going, step, (x, 0))
        return Out(y, k)

    jitted = jax.jit(jax.vmap(point, in_axes=(0, None)))
    return StoredKernel("test-cube-root", ("newton",), jitted, Out)


def _args(n: int) -> tuple:
    return jnp.linspace(1.0, 30.0, n), jnp.asarray(1e-14)


def test_a_stored_kernel_is_loaded_not_traced_and_gives_the_same_bits(store):
    args = _args(3)
    before = TRACES["n"]
    first = _kernel()(*args)
    assert TRACES["n"] == before + 1
    assert len(list(store.glob("test-cube-root-*.jaxexport"))) == 1
    second = _kernel()(*args)
    assert TRACES["n"] == before + 1, "the second kernel traced instead of loading"
    assert isinstance(second, Out)
    np.testing.assert_array_equal(np.asarray(first.root), np.asarray(second.root))
    np.testing.assert_array_equal(np.asarray(first.iterations), np.asarray(second.iterations))
    np.testing.assert_allclose(np.asarray(first.root) ** 3, np.asarray(args[0]), rtol=1e-13)


def test_the_stored_kernel_computes_what_the_jitted_one_does(store):
    args = _args(4)
    stored = _kernel()(*args)
    kernel_store.set_directory(None)
    plain = _kernel()(*args)
    np.testing.assert_array_equal(np.asarray(stored.root), np.asarray(plain.root))


def test_a_new_shape_is_a_new_file_and_a_damaged_file_is_traced_again(store):
    _kernel()(*_args(2))
    _kernel()(*_args(5))
    files = sorted(store.glob("test-cube-root-*.jaxexport"))
    assert len(files) == 2
    for path in files:
        path.write_bytes(path.read_bytes()[:100])
    before = TRACES["n"]
    out = _kernel()(*_args(5))
    assert TRACES["n"] == before + 1
    assert np.asarray(out.root).shape == (5,)
    assert max(p.stat().st_size for p in store.glob("test-cube-root-*.jaxexport")) > 100


def test_a_different_tolerance_value_reuses_the_kernel(store):
    kernel = _kernel()
    kernel(*_args(3))
    before = TRACES["n"]
    loose = kernel(_args(3)[0], jnp.asarray(1e-3))
    assert TRACES["n"] == before
    assert (np.asarray(loose.iterations) <= np.asarray(kernel(*_args(3)).iterations)).all()


def test_the_key_follows_the_source():
    digest = kernel_store.source_hash()
    assert len(digest) == 64 and digest == kernel_store.source_hash()


def test_one_kernel_runs_without_a_store_then_with_one_and_says_how_it_prepared(store):
    kernel = _kernel()
    args = _args(5)
    heard = []
    with kernel_store.listening(heard.append):
        kernel_store.set_directory(None)
        plain = kernel(*args)
        kernel(*args)  # the same signature: nothing more to say
        kernel_store.set_directory(store)
        stored = kernel(*args)
    np.testing.assert_array_equal(np.asarray(stored.root), np.asarray(plain.root))
    assert heard == [
        "compiling the test-cube-root kernel (newton) (no kernel store)",
        "compiling the test-cube-root kernel (newton): traced now, kept for later runs on "
        "this machine",
    ]
    with kernel_store.listening(heard.append):
        _kernel()(*args)
    assert heard[-1] == "loading the test-cube-root kernel (newton) from the kernel store"
