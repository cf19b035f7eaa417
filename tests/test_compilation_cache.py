"""The opt-in persistent compilation cache: off unless asked, and where it is asked to be."""

from __future__ import annotations

import jax
import pytest

from cylsweep import compilation_cache


@pytest.fixture
def restore_cache_dir():
    before = jax.config.jax_compilation_cache_dir
    yield
    jax.config.update("jax_compilation_cache_dir", before)


def test_off_unless_asked(monkeypatch, restore_cache_dir):
    monkeypatch.delenv(compilation_cache.ENV_VAR, raising=False)
    assert compilation_cache.enable() is None
    monkeypatch.setenv(compilation_cache.ENV_VAR, "off")
    assert compilation_cache.enable() is None


def test_directory_from_the_environment(monkeypatch, tmp_path, restore_cache_dir):
    target = tmp_path / "cache"
    monkeypatch.setenv(compilation_cache.ENV_VAR, str(target))
    assert compilation_cache.enable() == target
    assert target.is_dir() and jax.config.jax_compilation_cache_dir == str(target)


def test_default_directory_follows_xdg(monkeypatch, tmp_path, restore_cache_dir):
    monkeypatch.setenv(compilation_cache.ENV_VAR, "default")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compilation_cache.enable() == tmp_path / "cylsweep" / "jax"


def test_unusable_directory_disables_instead_of_failing(monkeypatch, tmp_path, restore_cache_dir):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(compilation_cache.ENV_VAR, str(blocker / "cache"))
    assert compilation_cache.enable() is None
