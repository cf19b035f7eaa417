"""Traced kernels on disk: a second process (here: a second kernel object) loads instead of
tracing, and gives the same bits; a damaged file is traced again; any change of the argument
shapes is a different file."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from cylsweep import kernel_store
from cylsweep.bench.workloads import STEADY, KernelOutput, draw_points, steady_tail
from cylsweep.kernel_store import StoredKernel
from cylsweep.models import formulation
from cylsweep.solve import SOLVERS, TRACE_COUNTS, solve_core
from cylsweep.tile import _theta


@pytest.fixture
def store(tmp_path):
    before = kernel_store.directory()
    kernel_store.set_directory(tmp_path / "kernels")
    yield tmp_path / "kernels"
    kernel_store.set_directory(before)


def _kernel() -> StoredKernel:
    """A fresh kernel object each call, as a new process would build it."""
    import jax

    form, solver = formulation("proposed"), SOLVERS["tsit5"]()

    def point(signal, d, a, p, t1, ts, controls):
        from cylsweep.solve import initial_state

        theta = _theta(d, a, p)
        out = solve_core(
            form, solver, 4000, signal, theta, initial_state("balanced", theta), 0.0 * t1, t1,
            ts, controls, (1.0, 1.0, 1.0, 1.0),
        )  # fmt: skip
        return KernelOutput(
            jnp.stack(out.outputs, -1), out.status, out.num_accepted, out.num_rejected
        )

    jitted = jax.jit(jax.vmap(point, in_axes=(None, 0, 0, 0, None, None, None)))
    return StoredKernel("test-steady", ("proposed", 4000), jitted, KernelOutput)


def _args(n: int) -> tuple:
    D, A, P = (jnp.asarray(x) for x in draw_points(n))
    return (STEADY.signal(), D, A, P, *steady_tail())


def _traces() -> int:
    return sum(TRACE_COUNTS.values())


def test_a_stored_kernel_is_loaded_not_traced_and_gives_the_same_bits(store):
    args = _args(3)
    before = _traces()
    first = _kernel()(*args)
    assert _traces() == before + 1
    assert len(list(store.glob("test-steady-*.jaxexport"))) == 1
    second = _kernel()(*args)
    assert _traces() == before + 1, "the second kernel traced instead of loading"
    assert isinstance(second, KernelOutput)
    for a, b in zip(vars(first).values(), vars(second).values(), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_the_stored_kernel_computes_what_the_jitted_one_does(store):
    args = _args(2)
    stored = _kernel()(*args)
    kernel_store.set_directory(None)
    plain = _kernel()(*args)
    for a, b in zip(vars(stored).values(), vars(plain).values(), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=0)


def test_a_new_shape_is_a_new_file_and_a_damaged_file_is_traced_again(store):
    _kernel()(*_args(2))
    _kernel()(*_args(4))
    files = sorted(store.glob("test-steady-*.jaxexport"))
    assert len(files) == 2
    for path in files:
        path.write_bytes(path.read_bytes()[:100])
    before = _traces()
    out = _kernel()(*_args(4))
    assert _traces() == before + 1
    assert np.asarray(out.status).shape == (4,)
    assert max(p.stat().st_size for p in store.glob("test-steady-*.jaxexport")) > 100


def test_the_key_follows_the_source():
    digest = kernel_store.source_hash()
    assert len(digest) == 64 and digest == kernel_store.source_hash()
