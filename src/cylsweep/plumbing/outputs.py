"""Writing outputs without losing anything.

A command checks its targets before it works: `refuse_existing` refuses any existing file (for
outputs a user may have edited, such as a data file or an identified config), and
`refuse_foreign` refuses files that are not of the kind the command writes under that name
(so a command replaces its own earlier outputs, and nothing else). Every file is written to a
temporary file beside its target and renamed onto it at the end (`replacing`); a command that
fails removes its temporary files and the directories it created while they are empty
(`writing_into`), and reports a write error on one line.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_HEAD_BYTES = 4096


def refuse_existing(path: Path, overwrite: bool, error: type[Exception], what: str) -> None:
    """Refuse a directory at `path`, and an existing file unless `overwrite`."""
    if path.is_dir():
        raise error(f"{path} is a directory; give the name of the {what} to write")
    if path.exists() and not overwrite:
        raise error(
            f"{path} exists and would be replaced; pass --overwrite to replace it, "
            "or choose another name"
        )


def _head(path: Path) -> bytes:
    with open(path, "rb") as handle:
        return handle.read(_HEAD_BYTES)


def foreign_reason(path: Path, markers: Sequence[str] = ()) -> str | None:
    """Why the existing file `path` is not an output of the kind written under its name.

    By suffix: .png must be a PNG image and .svg an SVG drawing; .json a JSON object holding
    the top-level keys `markers`; any other file must contain each of `markers` in its first
    4 KiB. None when it is such an output (or does not exist).
    """
    if not path.exists():
        return None
    if path.is_dir():
        return "a directory"
    try:
        head = _head(path)
        if path.suffix == ".png":
            return None if head.startswith(PNG_SIGNATURE) else "not a PNG image"
        if path.suffix == ".svg":
            return None if b"<svg" in head else "not an SVG drawing"
        if path.suffix == ".json":
            value = json.loads(path.read_text(encoding="utf-8"))
            if isinstance(value, dict) and all(k in value for k in markers):
                return None
            return "a JSON file with other contents"
        text = head.decode("utf-8", errors="replace")
    except (OSError, ValueError) as exc:
        return f"unreadable ({exc})"
    return None if all(m in text for m in markers) else "a file with other contents"


def refuse_foreign(
    targets: Mapping[Path, Sequence[str]], overwrite: bool, error: type[Exception], command: str
) -> None:
    """Refuse, unless `overwrite`, to replace a target that is not an output of `command`."""
    for path, markers in targets.items():
        if path.is_dir():
            raise error(f"{path} is a directory where `{command}` writes a file; move it away")
        reason = None if overwrite else foreign_reason(path, markers)
        if reason is not None:
            raise error(
                f"{path} exists and is not an output of `cylsweep {command}` ({reason}); "
                "pass --overwrite to replace it, or choose another -o"
            )


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary file beside `path` to write; renamed onto `path` when the block succeeds,
    removed when it fails. Creates the parent directories."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o644)  # mkstemp's 0600 is for the temporary file only
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename in (None, name, str(tmp)):
            raise OSError(exc.errno, exc.strerror, str(path)) from None  # name the target
        raise


def _missing_ancestors(directory: Path) -> list[Path]:
    """`directory` and its parents that do not exist yet, deepest first."""
    out = []
    for d in (directory, *directory.parents):
        if d.exists():
            break
        out.append(d)
    return out


@contextlib.contextmanager
def writing_into(directory: Path, error: type[Exception]) -> Iterator[None]:
    """On failure, remove the directories under `directory` that the block created, where
    they are empty; report an OSError as `error` on one line."""
    created = _missing_ancestors(Path(directory))
    try:
        yield
    except BaseException as exc:
        for d in created:
            with contextlib.suppress(OSError):
                d.rmdir()  # only an empty one
        if isinstance(exc, OSError):
            where = exc.filename or directory
            raise error(f"{where}: cannot write ({exc.strerror or exc})") from None
        raise


#: The suffixes a default output directory's name drops: result files, partial ones, data.
_DATA_SUFFIXES = {".h5", ".hdf5", ".nc", ".partial", ".csv", ".txt", ".mat", ".npz", ".gz"}


def default_output_dir(source: str | Path, *, under: str | None = None) -> Path:
    """Where a command writes without -o: results/[under/]<the source's name without its data
    suffixes>/ (results/quick/ for quick.h5, results/experiment/run1/ for run1.csv.gz)."""
    name = Path(source).name
    while Path(name).suffix.lower() in _DATA_SUFFIXES:
        name = name[: -len(Path(name).suffix)]
    folder = Path("results") if under is None else Path("results") / under
    return folder / (name or Path(source).name)
