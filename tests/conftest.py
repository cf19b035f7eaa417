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

# pytest-xdist's workers inherit the variable from the controlling process, so they share its
# cache, and only the process that made the directory removes it.
if "CYLSWEEP_COMPILATION_CACHE" not in os.environ:
    _CACHE = tempfile.mkdtemp(prefix="cylsweep-test-cache-")
    os.environ["CYLSWEEP_COMPILATION_CACHE"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)

import jax
import pytest

jax.config.update("jax_enable_x64", True)

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def repo_root() -> Path:
    return ROOT
