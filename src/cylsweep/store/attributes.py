"""The result file's attributes: one table of every file attribute, beside the variable table.

`cylsweep.store.layout` lists the file's variables; this module lists its global attributes:
each one's name, kind, meaning and when it is written. The writer refuses an attribute the
table does not hold (`checked`), and the reader (`cylsweep.store.reader`) reads exactly the
table's attributes and checks each against its kind (`parse`), so that no attribute is written
or read from a list kept by hand elsewhere.

Kinds: `text` (a string), `json` (a string holding JSON; `parse` returns the value), `number`
(a float or int), `flag` (0 or 1).
"""

from __future__ import annotations

import json
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

Kind = Literal["text", "json", "number", "flag"]
When = Literal["creation", "end of run", "resume"]


@dataclass(frozen=True)
class Attribute:
    """One global attribute of the result file."""

    name: str
    kind: Kind
    meaning: str
    written: When


ATTRIBUTES: tuple[Attribute, ...] = (
    Attribute("title", "text", "what the file is: 'cylsweep sweep NAME'", "creation"),
    Attribute("Conventions", "text", "the CF conventions the file follows", "creation"),
    Attribute("format_version", "text", "the version of this file format", "creation"),
    Attribute("config_yaml", "text", "the job's config, resolved, as YAML", "creation"),
    Attribute("config_hash", "text", "sha256 of the resolved config", "creation"),
    Attribute("versions", "json", "versions of cylsweep and its numerical stack", "creation"),
    Attribute("git_commit", "text", "the commit of the source tree ('' outside git)", "creation"),
    Attribute("code_id", "text", "'VERSION+SOURCE': the code that created the file", "creation"),
    Attribute("cpu", "text", "the CPU of the machine that created the file", "creation"),
    Attribute("devices", "text", "the devices the sweep ran on", "creation"),
    Attribute("executor", "text", "local, dask or slurm", "creation"),
    Attribute("cluster", "text", "the cluster's address, where there was one", "creation"),
    Attribute("created", "text", "when the file was created (ISO 8601, UTC)", "creation"),
    Attribute("fit_method", "text", "how the FIT was computed", "creation"),
    Attribute("fit_reference", "text", "the model the FIT measures against", "creation"),
    Attribute("fit_candidate", "text", "the model whose FIT is measured", "creation"),
    Attribute("tile_block", "json", "the (D, A, P) block of a tile", "creation"),
    Attribute(
        "run_history",
        "json",
        "one entry per finished run: when, points, wall_s, code",
        "end of run",
    ),
    Attribute("wall_time_s", "number", "wall seconds of the finished runs, in all", "end of run"),
    Attribute(
        "trajectories_per_s", "number", "the finished runs' trajectories per second", "end of run"
    ),
    Attribute("complete", "flag", "1 once every point is done", "end of run"),
    Attribute(
        "boundary_search",
        "json",
        "a boundary search's file: its level, channel and lattice (`cylsweep boundary`)",
        "creation",
    ),
    Attribute(
        "boundary", "json", "the boundary search's record: rounds, points, estimate", "end of run"
    ),
    Attribute("failed_tiles", "json", "the tiles that failed on every attempt", "end of run"),
    Attribute("mixed_versions", "flag", "1 if a resume let other code continue the file", "resume"),
)

BY_NAME: dict[str, Attribute] = {a.name: a for a in ATTRIBUTES}
NAMES: tuple[str, ...] = tuple(BY_NAME)


def checked(values: Mapping[str, Any]) -> dict[str, Any]:
    """`values`, to be written as file attributes, each checked against the table.

    **Raises:** `ValueError` for an attribute the table does not hold, or a value not of its
    kind (a programming error: the table and the writer disagree).
    """
    out = {}
    for name, value in values.items():
        if name not in BY_NAME:
            raise ValueError(f"{name!r} is not a result-file attribute (store/attributes.py)")
        parse(name, value)
        out[name] = value
    return out


def parse(name: str, value: Any) -> Any:
    """The value of attribute `name` as stored (`bytes` decoded), checked against its kind:
    a `json` attribute's JSON parsed, a number as float, a flag as bool.

    **Raises:** `ValueError` if the value is not of the attribute's kind.
    """
    kind = BY_NAME[name].kind
    if isinstance(value, bytes):
        value = value.decode()
    if kind in ("text", "json") and not isinstance(value, str):
        raise ValueError(f"attribute {name} is not text")
    if kind == "json":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            raise ValueError(f"attribute {name} is not JSON") from None
    if kind == "number":
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"attribute {name} is not a number")
        return float(value)
    if kind == "flag":
        if int(value) not in (0, 1):
            raise ValueError(f"attribute {name} is not 0 or 1")
        return bool(int(value))
    return value


def read(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """The table's attributes present in `attrs` (an h5py `AttributeManager`), text decoded,
    each checked by `parse`; only the table's are read (HDF5 can hang on a damaged attribute
    it reads, so none is read that nobody uses).

    **Raises:** `ValueError` naming the first attribute not of its kind.
    """
    out = {}
    for name in NAMES:
        if name in attrs:
            value = attrs[name]
            value = value.decode() if isinstance(value, bytes) else value
            parse(name, value)
            out[name] = value
    return out
