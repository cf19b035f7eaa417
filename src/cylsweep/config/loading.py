"""Reading a YAML configuration file strictly, and one-line errors for what is wrong in it.

Every block forbids unknown keys, a file may not give a key twice, and a number is a finite int
or float, never a string or a boolean. A validation problem becomes a `ConfigError` whose
message names the file and the key path, for example `job.yaml: grid.A.linspace: A* must lie
in (0, 1]`. Numbers such as `1e-8` are read as YAML 1.2 reads them, as floats.

A file is at most `MAX_CONFIG_BYTES` long, nests at most `MAX_CONFIG_DEPTH` deep and holds no
list of more than `MAX_LIST_ITEMS` items: the size is checked before the file is parsed, the
others as it is parsed, so no file can exhaust the memory, the stack or the user's patience.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Self

import yaml
from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
)

from cylsweep.errors import ConfigError, ParameterError

# Bounds, far above any real file: a job file is a few kB, nests five deep (grid, axis, values,
# value) and lists tens of values on an axis. Parsing the largest file allowed takes about 2 s.
#: Bytes in a configuration file.
MAX_CONFIG_BYTES = 256 * 1024
#: Levels of nesting of mappings and lists, the top-level mapping being the first.
MAX_CONFIG_DEPTH = 32
#: Items in one list, such as an axis's `values`.
MAX_LIST_ITEMS = 10_000

# A number in a file is an int or a float, never a string or a boolean (`"3"`, `true`), and
# finite: an inf or nan would pass the bounds below and make every point a solver failure.
Number = Annotated[float, Strict(), AllowInfNan(False)]
PositiveNumber = Annotated[Number, Field(gt=0)]
Integer = Annotated[int, Strict()]


class Block(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    def model_copy(self, *, update: Mapping[str, Any] | None = None, deep: bool = False) -> Self:
        """pydantic's copy, refusing a key that is not a field: pydantic's own sets whatever
        it is given, so a misspelt or renamed key would be carried along and never used."""
        unknown = sorted(set(update or ()) - set(type(self).model_fields))
        if unknown:
            raise TypeError(f"{type(self).__name__} has no field {', '.join(unknown)}")
        return super().model_copy(update=update, deep=deep)


# pydantic puts the branch of a union in the key path: a kind of input (a tag of a
# discriminated union), or a type such as `literal['paper', 'balanced']` or
# `tuple[float, float, float, float]`. Each schema module adds its tags to `UNION_TAGS`
# (`cylsweep.config.blocks`).
UNION_TAGS: set[str] = set()
_UNION_BRANCH = re.compile(r"\w+\[.*\]")


def _is_branch(part: Any) -> bool:
    return isinstance(part, str) and (part in UNION_TAGS or bool(_UNION_BRANCH.fullmatch(part)))


def _location(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc if not _is_branch(p) and not str(p).startswith("function-")]
    return ".".join(parts) if parts else "(top level)"


def _other_branch(error: dict[str, Any]) -> bool:
    """Whether the error is that of a union branch the value was not meant for: the names for
    anything but a string, the list form for a string (`initial_state: resting`)."""
    loc = error["loc"]
    if not any(isinstance(p, str) and _UNION_BRANCH.fullmatch(p) for p in loc):
        return False
    if error["type"] == "literal_error":
        return not isinstance(error["input"], str)
    return _is_branch(loc[-1]) and isinstance(error["input"], str)


_PLAIN_NUMBER = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")


def _got(value: Any) -> str:
    if isinstance(value, str) and _PLAIN_NUMBER.fullmatch(value.strip()):
        return f", got the string {value!r} (remove the quotes)"
    return f", got {value!r}"


def format_validation_error(error: ValidationError) -> str:
    """The first problem of a pydantic error as `key.path: message`, on one line.

    Unknown keys come first: a misspelt key also shows up as a missing one, and the spelling is
    what the user has to fix.
    """
    errors = sorted(
        error.errors(), key=lambda e: (e["type"] != "extra_forbidden", _other_branch(e))
    )
    first = errors[0]
    message = first["msg"].removeprefix("Value error, ").replace("a valid tuple", "a list")
    if first["type"] == "extra_forbidden":
        message = "unknown key (check the spelling; see the README for the allowed keys)"
    elif first["type"] == "missing":
        message = "required key is missing"
    elif first["type"] in ("float_type", "int_type", "finite_number") and isinstance(
        first["input"], str | bool | int | float
    ):
        message += _got(first["input"])
    more = sum(not _other_branch(e) for e in errors[1:])
    suffix = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
    return f"{_location(first['loc'])}: {message}{suffix}".replace("\n", " ")


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key: Any, line: int, first_line: int):
        super().__init__(f"duplicate key {key!r}")
        self.key, self.line, self.first_line = key, line, first_line


class _Bound(yaml.YAMLError):
    def __init__(self, message: str, line: int):
        super().__init__(message)
        self.message, self.line = message, line


class _Loader(yaml.SafeLoader):
    """Safe loading that refuses a key given twice in one mapping (plain YAML keeps the last),
    reads `1e-8` as a number, as YAML 1.2 does (PyYAML's YAML 1.1 wants `1.0e-8`), and refuses
    nesting deeper than `MAX_CONFIG_DEPTH` or a list longer than `MAX_LIST_ITEMS` before the
    node is built (PyYAML composes by recursion: 500 brackets end in a RecursionError)."""

    _depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        line = self.peek_event().start_mark.line + 1
        if self._depth == MAX_CONFIG_DEPTH:
            raise _Bound(
                f"nested more than {MAX_CONFIG_DEPTH} levels deep; a configuration nests a few "
                "levels: check the brackets and the indentation",
                line,
            )
        if isinstance(parent, yaml.SequenceNode) and index == MAX_LIST_ITEMS:
            raise _Bound(
                f"a list of more than {MAX_LIST_ITEMS:,} items; for a long axis give linspace "
                "or logspace with num instead of values",
                line,
            )
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        lines: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # `<<: *defaults` may be overridden by the keys beside it
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                first = lines.get(key)
            except TypeError:
                continue  # an unhashable key: the base constructor says so
            if first is not None:
                raise _DuplicateKey(key, line, first)
            lines[key] = line
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping, strictly.

    Safe loading only; a key given twice in one mapping is refused (plain YAML keeps the
    last), and `1e-8` is read as a float, as YAML 1.2 reads it. Nothing is validated
    against a schema here; see `parse`.

    **Arguments:**

    - `path`: the file, UTF-8 text.

    **Returns:** the top-level mapping, as a dict.

    **Raises:** `ConfigError`, one line naming the file (and the line where known), if the
    file is missing or unreadable, not UTF-8, malformed YAML, has a duplicate key or a
    forbidden character, or its top level is not a mapping; or if it is too long, nests too
    deep or holds too long a list (see the module's bounds).
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            raw = handle.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"{path}: longer than {MAX_CONFIG_BYTES // 1024} KiB, the most a configuration file "
            "may be (a job file is a few kB); for a long axis give linspace or logspace with "
            "num instead of values"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start} "
            f"(line {line}); save the file as UTF-8"
        ) from None
    return read_yaml_text(text, path)


def read_yaml_text(text: str, source: str | Path) -> dict[str, Any]:
    """`read_yaml` of text that is not a file: a job stored in a result file, or sent to a
    worker. The same reading, bounds included.

    **Raises:** `ConfigError`, one line naming `source`, as `read_yaml`.
    """
    path = source
    # The resolved form of a file at the size bound may be longer (block lists, full floats).
    if len(text) > 4 * MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: longer than {4 * MAX_CONFIG_BYTES // 1024} KiB of YAML")
    try:
        data = yaml.load(text, Loader=_Loader)
    except _DuplicateKey as exc:
        raise ConfigError(
            f"{path}: line {exc.line}: key {exc.key!r} is given twice in one mapping (first at "
            f"line {exc.first_line}); keep one"
        ) from None
    except _Bound as exc:
        raise ConfigError(f"{path}: line {exc.line}: {exc.message}") from None
    except yaml.reader.ReaderError as exc:
        line = text[: exc.position].count("\n") + 1
        raise ConfigError(
            f"{path}: line {line}: character U+{exc.character:04X} is not allowed ({exc.reason})"
        ) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}: malformed YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top level")
    return data


def parse(model: type[BaseModel], data: dict[str, Any], source: str | Path) -> Any:
    """Validate a mapping read from a file against a configuration schema.

    **Arguments:**

    - `model`: the pydantic schema, e.g. `JobConfig` or `InfoConfig`.
    - `data`: the mapping, as `read_yaml` returns it.
    - `source`: the file it came from, named in error messages.

    **Returns:** the validated `model` instance.

    **Raises:** `ConfigError` with `source: key.path: message` for the first problem (an
    unknown key first, then the others, with a count of the rest), or for a
    `ParameterError` raised by a validator.
    """
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{source}: {format_validation_error(exc)}") from None
    except ParameterError as exc:
        raise ConfigError(f"{source}: {exc}") from None
