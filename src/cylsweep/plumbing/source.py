"""The cylsweep package's own source: its files and their hash, which key the stored kernels
(`cylsweep.engine.kernel_store`) and name the code that wrote a result file
(`cylsweep.store.provenance.code_id`)."""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

#: The cylsweep package.
PACKAGE = Path(__file__).resolve().parent.parent


def source_files() -> list[Path]:
    """cylsweep's source files, all of the package: a kernel's body is written in `solve` and
    `model` as much as in `engine`."""
    return sorted(PACKAGE.rglob("*.py"))


@lru_cache(maxsize=1)
def source_hash() -> str:
    """sha256 of cylsweep's source files (`source_files`: names and contents)."""
    digest = hashlib.sha256()
    for path in source_files():
        digest.update(str(path.relative_to(PACKAGE)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()
