"""Test set-up: float64 before any array exists, one compilation cache for the session, and a
repository-root fixture.

The cache lives in a temporary directory of this session (inherited by the commands the tests
start), so the tests neither read nor fill the user's cache, and a kernel that several tests
compile in separate processes is compiled once.
"""

import atexit
import os
import shutil
import tempfile
from pathlib import Path

_CACHE = tempfile.mkdtemp(prefix="cylsweep-test-cache-")
os.environ.setdefault("CYLSWEEP_COMPILATION_CACHE", _CACHE)
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def repo_root() -> Path:
    return ROOT
