"""The persistent compilation cache: on by default, off when asked, private to the user, and
jaxlib 0.10's false SIGILL line dropped from stderr (and nothing else)."""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import pytest

from cylsweep.engine import compilation_cache, kernel_store
from cylsweep.runtime import stderr_filter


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
        "from cylsweep.runtime import stderr_filter\n"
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
