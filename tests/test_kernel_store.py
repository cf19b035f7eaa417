"""Traced kernels on disk: a second process (here: a second kernel object) loads instead of
tracing and gives the same bits; a damaged, foreign or unsafe file is traced again and
replaced, with one warning line; another argument shape is another file. The sweep's own
kernels go through the same store in every command-line test."""

from __future__ import annotations

import hashlib
import logging
import struct
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cylsweep.engine import kernel_store
from cylsweep.engine.kernel_store import StoredKernel
from cylsweep.progress import Callbacks, reporting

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


def _kernel(power: int = 3) -> StoredKernel:
    """A fresh kernel object each call, as a new process would build it: Newton's iteration
    for the cube root (or another `power`'s root) of each x in a while loop, with a traced
    tolerance."""

    def point(x, tol):
        TRACES["n"] += 1

        def step(state):
            y, k = state
            return y - (y**power - x) / (float(power) * y ** (power - 1)), k + 1

        def going(state):
            y, k = state
            return (jnp.abs(y**power - x) > tol * x) & (k < 100)

        y, k = jax.lax.while_loop(going, step, (x, 0))
        return Out(y, k)

    jitted = jax.jit(jax.vmap(point, in_axes=(0, None)))
    key = ("newton",) if power == 3 else ("newton", power)
    return StoredKernel("test-cube-root", key, jitted, Out)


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
    # A kernel's body is written in solve/ and model/ as well as engine/: an edit there too
    # must key a new kernel, not run the stored one.
    package = Path(kernel_store.__file__).resolve().parent.parent
    from cylsweep.plumbing.source import source_files

    names = {p.relative_to(package).as_posix() for p in source_files()}
    assert {"solve/group.py", "model/equations.py", "engine/kernels.py"} <= names


def test_one_kernel_runs_without_a_store_then_with_one_and_says_how_it_prepared(store):
    kernel = _kernel()
    args = _args(5)
    heard = []
    with reporting(Callbacks(on_stage=heard.append)):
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
    with reporting(Callbacks(on_stage=heard.append)):
        _kernel()(*args)
    assert heard[-1] == "loading the test-cube-root kernel (newton) from the kernel store"


def _stored(store: Path) -> Path:
    (path,) = store.glob("test-cube-root-*.jaxexport")
    return path


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


def test_a_stored_file_is_private_and_carries_its_key_and_checksum(store):
    _kernel()(*_args(3))
    path = _stored(store)
    assert path.stat().st_mode & 0o777 == 0o600 and store.stat().st_mode & 0o777 == 0o700
    magic, key, digest, payload = path.read_bytes().split(b"\n", 3)
    assert magic == b"cylsweep-kernel/1"
    assert len(key) == 64 and path.name.endswith(f"-{key[:32].decode()}.jaxexport")
    assert digest == hashlib.sha256(payload).hexdigest().encode()


def _flip_the_constant_three(data: bytes) -> bytes:
    """The f64 3.0 of Newton's step with one mantissa bit flipped: still a valid module, which
    computes something else."""
    at = data.find(struct.pack("<d", 3.0))
    assert at > 0, "the constant is not in the stored module"
    return data[:at] + bytes([data[at] ^ 0x01]) + data[at + 1 :]


DAMAGE = {
    "a flipped bit": (_flip_the_constant_three, "does not match its checksum"),
    "a truncated write": (lambda data: data[: len(data) // 2], "does not match its checksum"),
    "the old format": (lambda data: data.split(b"\n", 3)[-1], "has no cylsweep-kernel/1 header"),
}


@pytest.mark.parametrize("damage", DAMAGE)
def test_a_damaged_file_is_traced_again_and_replaced_with_one_line(store, caplog, damage):
    args = _args(3)
    fresh = _kernel()(*args)
    path = _stored(store)
    change, why = DAMAGE[damage]
    path.write_bytes(change(path.read_bytes()))
    before = TRACES["n"]
    with caplog.at_level(logging.INFO, logger="cylsweep.kernels"):
        again = _kernel()(*args)
    assert TRACES["n"] == before + 1, "the damaged file was loaded"
    np.testing.assert_array_equal(np.asarray(again.root), np.asarray(fresh.root))
    np.testing.assert_array_equal(np.asarray(again.iterations), np.asarray(fresh.iterations))
    (line,) = _warnings(caplog)
    assert str(path) in line and why in line and "traced again" in line and "\n" not in line
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="cylsweep.kernels"):
        _kernel()(*args)
    assert TRACES["n"] == before + 1 and _warnings(caplog) == [], "the file was not replaced"


def test_another_kernels_file_in_its_place_is_refused(store, caplog):
    args = _args(3)
    cube = _kernel()(*args)
    (cube_file,) = store.glob("*.jaxexport")
    _kernel(power=2)(*args)
    (square_file,) = set(store.glob("*.jaxexport")) - {cube_file}
    cube_file.write_bytes(square_file.read_bytes())
    before = TRACES["n"]
    with caplog.at_level(logging.WARNING, logger="cylsweep.kernels"):
        again = _kernel()(*args)
    assert TRACES["n"] == before + 1, "the square root's kernel ran as the cube root's"
    np.testing.assert_array_equal(np.asarray(again.root), np.asarray(cube.root))
    (line,) = _warnings(caplog)
    assert "holds another kernel" in line


def _writable(path: Path) -> None:
    path.chmod(0o666)


def _a_link(path: Path) -> None:
    """A link to a good copy elsewhere: still refused, since its target is out of reach of the
    checks."""
    target = path.parent.parent / "elsewhere.jaxexport"
    target.write_bytes(path.read_bytes())
    target.chmod(0o600)
    path.unlink()
    path.symlink_to(target)


@pytest.mark.parametrize(
    ("make_unsafe", "why"),
    [(_writable, "is writable by other users"), (_a_link, "is a symbolic link")],
    ids=["writable by others", "a symbolic link"],
)
def test_an_unsafe_file_is_not_loaded_but_replaced(store, caplog, make_unsafe, why):
    args = _args(3)
    _kernel()(*args)
    path = _stored(store)
    make_unsafe(path)
    before = TRACES["n"]
    with caplog.at_level(logging.WARNING, logger="cylsweep.kernels"):
        _kernel()(*args)
    assert TRACES["n"] == before + 1, "an unsafe file was loaded"
    (line,) = _warnings(caplog)
    assert why in line
    assert not path.is_symlink() and path.stat().st_mode & 0o777 == 0o600
