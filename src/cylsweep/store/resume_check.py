"""What `--resume` checks of a result file before it trusts it, each refusal one line.

The file is opened read-only for these checks, so a refusal changes no byte. In order: the
superblock's addresses, the list of attributes, the attributes a resume reads (config hash,
code, format version, `run_history`), every dataset of the plan's layout with its shape and
dtype, and every per-point dataset read back whole (`check_whole`).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cylsweep.errors import StoreError
from cylsweep.store.layout import DONE, FORMAT_VERSION, TILE_VARIABLES, TRAJECTORIES, Layout


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:300]


def read_history(attrs: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A file's `run_history`: a JSON list of one object per finished run, each with its
    `wall_s`; [] if there is none. A `ValueError` if it is anything else."""
    text = attrs.get("run_history", "[]")
    try:
        history = json.loads(text) if isinstance(text, str) else None
    except json.JSONDecodeError:
        history = None
    if not isinstance(history, list) or not all(
        isinstance(run, dict) and isinstance(run.get("wall_s"), int | float) for run in history
    ):
        raise ValueError("attribute run_history is not a list of runs")
    return history


def check_resumable(
    f: h5py.File, path: Path, expected_hash: str, layout: Layout, code: str | None
) -> None:
    """Refuse, in one line, a file this job cannot continue, before anything of it is used.

    The superblock's addresses and the list of the file's attributes must read back (the
    library uses them only when it writes), the attributes a resume reads must be there and
    of their kind, the config and code must be this job's, every dataset of the layout must
    be there with its shape and dtype (a `done` mask of another shape would mark points the
    grid does not have), and the data must read back whole (`check_whole`).
    """
    try:
        _check_superblock(path)
        attrs = f.attrs
        list(attrs)  # each attribute write walks this list; a damaged one fails only there
        found = _text(attrs, "config_hash")
        if found != expected_hash:
            raise StoreError(
                f"{path} was written by a different config (hash {found[:12]}, this "
                f"config {expected_hash[:12]}); use --overwrite to replace it or -o for "
                "another file"
            )
        written_by = _text(attrs, "code_id", required=False)
        if code is not None and written_by != code:
            raise StoreError(
                f"{path} was written by other code (cylsweep {written_by or 'before 12'}, "
                f"this is {code}): a resume would mix results of two versions; use "
                "--resume --allow-other-version to continue it anyway (the file then says "
                "so), or --overwrite"
            )
        version = _text(attrs, "format_version")
        if version != FORMAT_VERSION:
            raise ValueError(f"format_version {version!r}, this cylsweep writes {FORMAT_VERSION}")
        read_history(attrs)
        for name, (shape, dtype) in layout.datasets().items():
            _check_dataset(f.get(name), name, shape, dtype)
    except StoreError:
        raise
    except Exception as exc:
        raise StoreError(_damaged(path, exc)) from None
    check_whole(f, path)


def _text(attrs: Mapping[str, Any], name: str, *, required: bool = True) -> str | None:
    """The attribute `name`, which must be text; None if absent and not `required`."""
    value = attrs.get(name)
    if value is None and required:
        raise ValueError(f"no attribute {name}")
    if value is not None and not isinstance(value, str):
        raise ValueError(f"attribute {name} is not text")
    return value


#: An address the superblock leaves undefined.
_UNDEFINED = (1 << 64) - 1


def _check_superblock(path: Path) -> None:
    """The addresses of a version 0 superblock (what `libver="earliest"` writes) that the
    library uses only when it writes the file: a damaged one passes every read, then fails the
    first flush. (Later versions carry a checksum, which the library verifies on opening.)"""
    with open(path, "rb") as fh:
        head = fh.read(56)
    if len(head) < 56 or head[8] != 0:
        return
    if head[13:15] != b"\x08\x08":
        raise ValueError("superblock: addresses and lengths are not 8 bytes")
    base, free_space, _, driver = struct.unpack("<4Q", head[24:56])
    if (base, free_space, driver) != (0, _UNDEFINED, _UNDEFINED):
        raise ValueError("superblock: base, free-space or driver address damaged")


def _check_dataset(ds: object, name: str, shape: tuple[int, ...], dtype: np.dtype) -> None:
    if not isinstance(ds, h5py.Dataset):
        raise ValueError(f"no dataset {name}")
    if ds.shape != shape:
        raise ValueError(f"dataset {name} has shape {ds.shape}, the job's is {shape}")
    strings = h5py.check_string_dtype(dtype) is not None
    found_strings = h5py.check_string_dtype(ds.dtype) is not None
    if strings != found_strings or (not strings and ds.dtype != dtype):
        raise ValueError(f"dataset {name} has dtype {ds.dtype}, the job's is {dtype}")


def _damaged(path: Path, exc: BaseException) -> str:
    return (
        f"{path} is damaged ({one_line(exc)}); it cannot be resumed: rerun with "
        "--overwrite (a damaged HDF5 file cannot be repaired)"
    )


#: What resume reads back whole: every per-point dataset.
_RESUMED = tuple(v.name for v in (*TILE_VARIABLES, DONE) if v is not TRAJECTORIES)


def check_whole(f: h5py.File, path: Path) -> None:
    """Refuse, in one line, a file whose datasets cannot all be read back.

    The per-point datasets are read back whole (a few dozen bytes a point; each chunk carries a
    Fletcher-32 checksum, so zeroed or overwritten bytes fail the read). The trajectories'
    chunk index is walked and each chunk must lie inside the file, without decompressing the
    data, which would cost far more (docs/performance.md, version 10); a damaged trajectory chunk
    fails its checksum when it is read, rather than giving wrong numbers.
    """
    try:
        for name in _RESUMED:
            if name in f:  # the derivatives are there only if the job asks for them
                f[name][...]
        if TRAJECTORIES.name in f:
            size = path.stat().st_size
            outside = []

            def check(chunk: Any) -> None:
                if chunk.byte_offset + chunk.size > size:
                    outside.append(chunk.chunk_offset)

            f[TRAJECTORIES.name].id.chunk_iter(check)
            if outside:
                raise ValueError(f"{len(outside)} trajectory chunks lie outside the file")
    except Exception as exc:
        raise StoreError(_damaged(path, exc)) from None
