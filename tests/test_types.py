"""The array code's annotations hold: mypy finds no error in `cylsweep.model` and
`cylsweep.solve` (issue 26, item 5), and the package says it is typed (PEP 561).

The arrays are annotated with the jaxtyping names of `cylsweep.model.arraytypes`; mypy reads
`Float[X, "..."]` as `X`. Its configuration is `[tool.mypy]` in pyproject.toml: the rest of
the package is read for its types, but its own errors are not reported. The cache lives in
the temporary directory, so a second run takes about a second; a cold one about half a
minute (it reads JAX's, numpy's and diffrax's annotations).
"""

from __future__ import annotations

import getpass
import importlib.util
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("src/cylsweep/model", "src/cylsweep/solve")


@pytest.mark.skipif(
    importlib.util.find_spec("mypy") is None,
    reason='mypy is not installed (it comes with `pip install -e ".[test]"`)',
)
def test_the_array_code_type_checks():
    cache = Path(tempfile.gettempdir()) / f"cylsweep-mypy-cache-{getpass.getuser()}"
    done = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(cache), *PACKAGES],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"mypy found errors:\n{done.stdout}{done.stderr}"
    assert "no issues found" in done.stdout, done.stdout  # it did check something


def test_the_package_says_it_is_typed():
    assert (ROOT / "src" / "cylsweep" / "py.typed").is_file()
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    package_data = pyproject["tool"]["setuptools"]["package-data"]["cylsweep"]
    assert "py.typed" in package_data  # so that the wheel carries it
