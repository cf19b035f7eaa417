"""The persistent compilation cache: on by default, off when asked, private to the user down
to every file, a damaged JAX entry replaced with one line, and jaxlib 0.10's false SIGILL line
dropped from stderr (and nothing else)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import jax
import pytest

from cylsweep.engine import compilation_cache, kernel_store
from cylsweep.plumbing import stderr_filter


@pytest.fixture
def restore_cache_dir():
    before = jax.config.jax_compilation_cache_dir, kernel_store.directory()
    yield
    jax.config.update("jax_compilation_cache_dir", before[0])
    kernel_store.set_directory(before[1])


def test_on_by_default_in_the_user_cache(monkeypatch, tmp_path, restore_cache_dir):
    monkeypatch.delenv(compilation_cache.ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    target = tmp_path / "cylsweep" / "jax"
    assert compilation_cache.enable(warn=False) == target
    assert jax.config.jax_compilation_cache_dir == str(target / "xla")
    assert target.stat().st_mode & 0o077 == 0


def test_off_when_asked(monkeypatch, restore_cache_dir):
    for value in ("off", "OFF"):
        monkeypatch.setenv(compilation_cache.ENV_VAR, value)
        assert compilation_cache.enable() is None


def test_directory_from_the_environment(monkeypatch, tmp_path, restore_cache_dir):
    target = tmp_path / "cache"
    monkeypatch.setenv(compilation_cache.ENV_VAR, str(target))
    assert compilation_cache.enable() == target
    assert jax.config.jax_compilation_cache_dir == str(target / "xla")
    assert kernel_store.directory() == target / "kernels" and target.stat().st_mode & 0o077 == 0


def test_default_directory_follows_xdg(monkeypatch, tmp_path, restore_cache_dir):
    monkeypatch.setenv(compilation_cache.ENV_VAR, "default")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compilation_cache.enable() == tmp_path / "cylsweep" / "jax"


def test_unusable_directory_disables_instead_of_failing(monkeypatch, tmp_path, restore_cache_dir):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(compilation_cache.ENV_VAR, str(blocker / "cache"))
    assert compilation_cache.enable() is None


def test_directory_writable_by_others_is_refused(monkeypatch, tmp_path, capsys, restore_cache_dir):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv(compilation_cache.ENV_VAR, str(shared))
    before = jax.config.jax_compilation_cache_dir
    assert compilation_cache.enable() is None
    assert jax.config.jax_compilation_cache_dir == before
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "writable by other users" in err[0] and "chmod go-w" in err[0]


def _cache_with_files(root: Path) -> Path:
    """A cache as a run leaves it: private directories, private files."""
    for sub in ("", "kernels", "xla"):
        (root / sub).mkdir(mode=0o700, exist_ok=True)
    for name in ("kernels/k-0123.jaxexport", "xla/jit_f-0123-cache"):
        (root / name).write_bytes(b"entry")
        (root / name).chmod(0o600)
    return root


def _writable(path: Path) -> None:
    path.chmod(0o777 if path.is_dir() else 0o666)


def _a_link(path: Path) -> None:
    target = path.parent.parent.parent / "elsewhere"
    target.write_bytes(path.read_bytes())
    path.unlink()
    path.symlink_to(target)


@pytest.mark.parametrize(
    ("name", "make_unsafe", "why"),
    [
        ("kernels", _writable, "is writable by other users"),
        ("xla", _writable, "is writable by other users"),
        ("kernels/k-0123.jaxexport", _writable, "is writable by other users"),
        ("xla/jit_f-0123-cache", _writable, "is writable by other users"),
        ("xla/jit_f-0123-cache", _a_link, "is a symbolic link"),
    ],
)
def test_a_cache_with_anything_unsafe_inside_is_refused(
    monkeypatch, tmp_path, capsys, restore_cache_dir, name, make_unsafe, why
):
    target = _cache_with_files(tmp_path / "cache")
    monkeypatch.setenv(compilation_cache.ENV_VAR, str(target))
    assert compilation_cache.enable() == target  # as a run leaves it: used
    jax.config.update("jax_compilation_cache_dir", None)
    kernel_store.set_directory(None)
    capsys.readouterr()
    make_unsafe(target / name)
    assert compilation_cache.enable() is None
    assert jax.config.jax_compilation_cache_dir is None and kernel_store.directory() is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{target / name} {why}" in err[0], err


def _run(cache: Path) -> tuple[list[str], int, int]:
    """A process that compiles one small program with the cache in `cache`, under umask 002
    (jax writes its entries with the umask's mode): (stderr's lines, cache hits, misses)."""
    code = (
        "import os, sys\n"
        "os.umask(0o002)\n"
        "import jax, jax.numpy as jnp\n"
        "from cylsweep.engine import compilation_cache\n"
        "assert compilation_cache.enable(sys.argv[1]) is not None\n"
        "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0)\n"
        "events = []\n"
        "jax.monitoring.register_event_listener(lambda name, **kw: events.append(name))\n"
        "assert abs(float(jax.jit(lambda x: jnp.sin(x) * 2)(0.5)) - 0.958851) < 1e-6\n"
        "print(sum(e.endswith('cache_hits') for e in events),"
        " sum(e.endswith('cache_misses') for e in events))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(cache)],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ),
    )
    assert done.returncode == 0, done.stderr
    hits, misses = map(int, done.stdout.split())
    return done.stderr.splitlines(), hits, misses


def test_a_damaged_jax_entry_is_replaced_with_one_line_and_the_next_run_hits(tmp_path):
    cache = tmp_path / "cache"
    err, hits, misses = _run(cache)
    assert (err, hits, misses) == ([], 0, 1)
    (entry,) = (cache / "xla").glob("*-cache")
    assert entry.stat().st_mode & 0o777 == 0o600, "jax's entry is not private"
    data = bytearray(entry.read_bytes())
    data[len(data) // 2] ^= 0xFF
    entry.write_bytes(bytes(data))
    err, hits, misses = _run(cache)
    assert len(err) == 1 and "could not be read" in err[0] and "rewritten" in err[0], err
    assert (hits, misses) == (0, 1)
    assert entry.read_bytes() != bytes(data) and entry.stat().st_mode & 0o777 == 0o600
    assert _run(cache) == ([], 1, 0), "the next run did not hit the cache cleanly"


def test_without_the_hook_jaxs_warning_drops_the_entries(tmp_path, capsys, restore_cache_dir):
    """The fallback where jax's functions have other names: its warning names the program, not
    the key, so every entry of that program goes."""
    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    for name in ("jit_f-aa-cache", "jit_f-aa-atime", "jit_f-bb-cache", "jit_fg-cc-cache"):
        (tmp_path / name).write_bytes(b"entry")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        compilation_cache._drop_on_warning()
        warnings.warn(
            "Error reading persistent compilation cache entry for 'jit_f': error: -3", stacklevel=1
        )
        warnings.warn("another warning", stacklevel=1)
    assert [p.name for p in tmp_path.iterdir()] == ["jit_fg-cc-cache"]
    assert [str(w.message) for w in seen] == ["another warning"]
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "jit_f could not be read" in err[0]


FALSE_LINE = (
    b"E1216 04:13:05.509925    5236 cpu_aot_loader.cc:195] Loading XLA:CPU AOT result. Target "
    b"machine feature +prefer-no-gather is not  supported on the host machine. ... SIGILL.\n"
)


def test_filter_drops_only_the_false_line():
    other = b"E1216 04:13:05.5 5236 cpu_compiler.cc:1] a real error\n"
    out, held = stderr_filter.filter_chunks(b"before\n" + FALSE_LINE + other)
    assert out == b"before\n" + other and held == b""


def test_filter_passes_progress_at_once_and_holds_a_possible_log_line():
    out, held = stderr_filter.filter_chunks(b"\r 50% done")
    assert out == b"\r 50% done" and held == b""
    out, held = stderr_filter.filter_chunks(FALSE_LINE[:40])
    assert out == b"" and held == FALSE_LINE[:40]
    out, held = stderr_filter.filter_chunks(held + FALSE_LINE[40:] + b"tail")
    assert out == b"tail" and held == b""


def test_filter_in_a_process_keeps_other_output_and_order():
    code = (
        "import os, sys\n"
        "from cylsweep.plumbing import stderr_filter\n"
        "stderr_filter.install()\n"
        f"os.write(2, {FALSE_LINE!r})\n"
        "print('kept 1', file=sys.stderr, flush=True)\n"
        f"os.write(2, {FALSE_LINE[:30]!r}); os.write(2, {FALSE_LINE[30:]!r})\n"
        "print('kept 2', file=sys.stderr)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, timeout=120, env=dict(os.environ)
    )
    assert done.returncode == 0
    assert done.stderr.decode().splitlines() == ["kept 1", "kept 2"]
