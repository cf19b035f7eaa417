"""JSON results of slow analysis steps, kept beside the figures and reused while valid.

The certificate and the worst-case search each take a minute or more. Their results are
stored in the output directory with a key (the result file's config hash, how many of its
points are done, and the step's own parameters); a later command with the same key reuses
them, any change of key recomputes. Writes are atomic.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cylsweep.plumbing.outputs import replacing


def _jsonable(value: Any) -> Any:
    """NaN and infinities as null, so the file is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def write_json(path: Path, value: Any) -> None:
    text = json.dumps(_jsonable(value), indent=2, allow_nan=False) + "\n"
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


_MISSING = object()


def stored(path: Path, key: dict[str, Any], default: Any = None) -> Any:
    """The value stored at `path` under `key`; `default` if there is none under that key."""
    if path.exists():
        try:
            entry = json.loads(path.read_text())
            if entry.get("key") == _jsonable(key):
                return entry["value"]
        except (OSError, ValueError, AttributeError, KeyError):
            pass  # unreadable or foreign: none
    return default


def store(path: Path, key: dict[str, Any], value: Any) -> None:
    """Store `value` at `path` under `key` (atomically)."""
    write_json(path, {"key": key, "value": value})


def cached(path: Path, key: dict[str, Any], compute: Callable[[], Any]) -> tuple[Any, bool]:
    """The value stored at `path` under `key`, or `compute()` stored there; (value, reused)."""
    value = stored(path, key, _MISSING)
    if value is not _MISSING:
        return value, True
    value = compute()
    write_json(path, {"key": key, "value": value})
    return _jsonable(value), False
