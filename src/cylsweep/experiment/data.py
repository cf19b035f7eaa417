"""The measured-data format: a CSV file (optionally gzipped) or an HDF5 file, loader and writer.

**CSV.** Optional comment lines starting with `#`, then a header row of column names, then a
units row, then one row per sample, comma-separated:

    # any comment
    time,u,s,p_cap,p_rod,p_supply
    s,m,m,Pa,Pa,Pa
    0.000,1.2e-06,0.0001,2.71e+06,3.50e+06,7.00e+06
    ...

**HDF5.** One 1-D float dataset per column at the root (`/time`, `/u`, `/s`, `/p_cap`,
`/p_rod`, optionally `/p_supply`), each with a `units` attribute holding the unit above.

Columns: `time` [s] (strictly increasing, near-uniform), `u` spool displacement [m], `s` piston
displacement [m], `p_cap` and `p_rod` chamber pressures [Pa]; `p_supply` [Pa] is optional.
Columns may come in any order; other columns are ignored. Units are SI and must be written
exactly as above: the loader converts nothing, so a file in mm or bar is refused, not misread.
Every problem is a one-line `ExperimentError` naming the file, the column and, for values, the
line of the CSV file (or the sample index of the HDF5 file).

**Bounds.** A file may hold at most `MAX_SAMPLES` samples, a CSV file at most `MAX_CSV_BYTES` of
text (after decompression) in lines of at most `MAX_LINE_CHARS` characters, and a gzipped file
may expand at most `MAX_GZIP_RATIO`-fold. Each is checked before the memory it would need is
taken: the declared shape of an HDF5 dataset before it is read, a CSV file row by row as it is
read through the decompressor. CSV text is UTF-8; a byte-order mark at its start is skipped.
"""

from __future__ import annotations

import csv
import gzip
import io
import operator
import zlib
from array import array as typed_array
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cylsweep.errors import ExperimentError
from cylsweep.plumbing.outputs import replacing
from cylsweep.store.disk import human

REQUIRED = ("time", "u", "s", "p_cap", "p_rod")
OPTIONAL = ("p_supply",)
UNITS = {"time": "s", "u": "m", "s": "m", "p_cap": "Pa", "p_rod": "Pa", "p_supply": "Pa"}
#: A time step may differ from the median step by this fraction (jitter of the sampling clock).
UNIFORM_TOLERANCE = 0.01
MIN_SAMPLES = 10
HDF5_SUFFIXES = (".h5", ".hdf5")

# Bounds, generous for real recordings (tens of millions of samples, a hundred-odd characters a
# row, compressing two- to ten-fold) and small enough that no file can exhaust the memory.
#: Samples per file: six float64 columns of this length take 4.8 GB.
MAX_SAMPLES = 100_000_000
#: Text of a CSV file, after decompression: MAX_SAMPLES rows of 170 characters.
MAX_CSV_BYTES = 16 << 30
#: Characters in one line of a CSV file, comments included.
MAX_LINE_CHARS = 65_536
#: How many times its compressed size a gzipped CSV file may expand to; noise-free data with a
#: 12-digit time column compress ten-fold, a file of repeated lines (a "gzip bomb") a thousand.
MAX_GZIP_RATIO = 100
# The ratio is checked once this much text is out, so that a tiny file is never refused for it.
_RATIO_FROM = 1 << 20


@dataclass(frozen=True)
class Measurement:
    """One experiment, SI units; every array has one entry per sample."""

    time: np.ndarray
    u: np.ndarray
    s: np.ndarray
    p_cap: np.ndarray
    p_rod: np.ndarray
    p_supply: np.ndarray | None = None
    source: str = ""

    @property
    def dt(self) -> float:
        """The median sampling interval [s]."""
        return float(np.median(np.diff(self.time)))

    @property
    def columns(self) -> dict[str, np.ndarray]:
        out = {name: getattr(self, name) for name in REQUIRED}
        if self.p_supply is not None:
            out["p_supply"] = self.p_supply
        return out


class _Budget(io.RawIOBase):
    """The bytes of `stream`, refused past `MAX_CSV_BYTES` and, where `compressed` is the file
    under a decompressing `stream`, past `MAX_GZIP_RATIO` times the bytes read from it."""

    def __init__(self, path: Path, stream, compressed=None):
        self.path, self.stream, self.compressed, self.count = path, stream, compressed, 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = self.stream.readinto(buffer)
        self.count += n
        if self.count > MAX_CSV_BYTES:
            raise ExperimentError(
                f"{self.path}: more than {human(MAX_CSV_BYTES)} of text, the most a CSV file "
                "may hold; write the data as HDF5, or split the recording"
            )
        if (
            self.compressed is not None
            and self.count > _RATIO_FROM
            and self.count > MAX_GZIP_RATIO * self.compressed.tell()
        ):
            raise ExperimentError(
                f"{self.path}: expands more than {MAX_GZIP_RATIO}-fold (its first "
                f"{human(self.compressed.tell())} give {human(self.count)} of text); measured "
                "data compress about ten-fold at most, so this is no recording: check the file "
                "(if it is one, decompress it and give the .csv)"
            )
        return n


class _Trickle(io.RawIOBase):
    """`raw` handed out 1 KiB at a time, so that what a decompressor has taken stays close to
    what it has given (Python 3.12's gzip reads 128 KiB ahead: the whole of a small bomb,
    which would let it expand 100 times that before the ratio is checked)."""

    def __init__(self, raw):
        self.raw, self.taken = raw, 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = self.raw.readinto(memoryview(buffer)[:1024])
        self.taken += n
        return n

    def tell(self) -> int:
        return self.taken


@contextmanager
def _open_text(path: Path) -> Iterator[io.TextIOWrapper]:
    """The file as UTF-8 text (without a leading byte-order mark), through a `_Budget`."""
    if path.suffix != ".gz" and path.stat().st_size > MAX_CSV_BYTES:
        raise ExperimentError(
            f"{path}: {human(path.stat().st_size)}, more than the {human(MAX_CSV_BYTES)} a CSV "
            "file may hold; write the data as HDF5, or split the recording"
        )
    with open(path, "rb") as raw:
        if path.suffix == ".gz":
            compressed = _Trickle(raw)
            with gzip.GzipFile(fileobj=compressed) as unzipped:
                budget = _Budget(path, unzipped, compressed=compressed)
                yield io.TextIOWrapper(io.BufferedReader(budget), "utf-8-sig", newline="")
        else:
            budget = _Budget(path, raw)
            yield io.TextIOWrapper(io.BufferedReader(budget), "utf-8-sig", newline="")


def _lines(path: Path, handle: io.TextIOWrapper) -> Iterator[str]:
    """The lines of `handle`, none longer than `MAX_LINE_CHARS` (read so, not cut after)."""
    n = 0
    while line := handle.readline(MAX_LINE_CHARS + 1):
        n += 1
        if len(line) > MAX_LINE_CHARS:
            raise ExperimentError(
                f"{path}: line {n} is longer than {MAX_LINE_CHARS} characters; one row per "
                "line, comma-separated, is expected"
            )
        yield line


def _read_csv(path: Path) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Columns and, for error messages, the file line of each data row."""
    try:
        with _open_text(path) as handle:
            return _parse_csv(path, handle)
    except (OSError, UnicodeDecodeError, EOFError, csv.Error, zlib.error) as exc:
        raise ExperimentError(f"{path}: cannot read as CSV ({exc})") from None


def _parse_csv(path: Path, handle: io.TextIOWrapper) -> tuple[dict[str, np.ndarray], np.ndarray]:
    rows = (
        (n, r)
        for n, r in enumerate(csv.reader(_lines(path, handle)), start=1)
        if r and not r[0].lstrip().startswith("#")
    )
    first, second = next(rows, None), next(rows, None)
    if second is None:
        raise ExperimentError(f"{path}: expected a header row and a units row")
    (_, header), (units_line, units) = first, second
    header = [h.strip() for h in header]
    units = [u.strip() for u in units]
    _check_header(path, header)
    if len(units) != len(header):
        raise ExperimentError(
            f"{path}: line {units_line}: the units row has {len(units)} entries for "
            f"{len(header)} columns"
        )
    for name, unit in zip(header, units, strict=True):
        _check_unit(path, name, unit, f"line {units_line}: ")
    keep = [j for j, name in enumerate(header) if name in UNITS]
    pick = operator.itemgetter(*keep)
    # 8 bytes a value as the rows come, rather than a list of strings per row.
    values, lines = typed_array("d"), typed_array("q")
    for line, row in rows:
        if len(lines) == MAX_SAMPLES:
            raise ExperimentError(
                f"{path}: line {line}: more than {MAX_SAMPLES:,} samples, the most a file may "
                "hold; split the recording or resample it to a lower rate"
            )
        if len(row) != len(header):
            raise ExperimentError(
                f"{path}: line {line}: {len(row)} values for {len(header)} columns"
            )
        try:
            values.extend(pick(list(map(float, row))))
        except ValueError:
            j, text = next((j, t) for j, t in enumerate(row) if not _is_number(t))
            raise ExperimentError(
                f"{path}: line {line}: column {header[j]}: {text.strip()!r} is not a number"
            ) from None
        lines.append(line)
    table = np.frombuffer(values, dtype=float).reshape(-1, len(keep))
    columns = {header[j]: table[:, i] for i, j in enumerate(keep)}
    return columns, np.frombuffer(lines, dtype=np.int64)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _shown(name: str) -> str:
    """A column name as written, or quoted with escapes where it holds characters that do not
    show or look like others (a byte-order mark, a no-break space, a Cyrillic a)."""
    return name if name.isascii() and name.isprintable() else ascii(name)


def _check_header(path: Path, header: list[str]) -> None:
    duplicates = sorted({h for h in header if header.count(h) > 1})
    if duplicates:
        raise ExperimentError(f"{path}: column {_shown(duplicates[0])} appears more than once")
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise ExperimentError(
            f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
            f"(required: {', '.join(REQUIRED)}; found: {', '.join(map(_shown, header))})"
        )


def _check_unit(path: Path, name: str, unit: str, where: str = "") -> None:
    if name in UNITS and unit != UNITS[name]:
        raise ExperimentError(
            f"{path}: {where}column {name} has unit {unit!r}, expected {UNITS[name]!r} "
            "(the loader converts nothing; write SI units)"
        )


def _dataset(handle, path: Path, name: str):
    """The dataset `name` at the root, None if absent; refuses links out of the file, dangling
    links and anything but a dataset of numbers."""
    import h5py

    link = handle.get(name, getlink=True)
    if link is None:
        return None
    if isinstance(link, h5py.ExternalLink):
        raise ExperimentError(
            f"{path}: dataset {name} is an external link to {link.path} in {link.filename}; "
            "external links are not followed: copy the data into the file"
        )
    node = handle.get(name)
    if node is None:
        raise ExperimentError(
            f"{path}: dataset {name} is a soft link to {link.path}, which does not exist; "
            "link it to a dataset of the file or write the data there"
        )
    if not isinstance(node, h5py.Dataset):
        raise ExperimentError(f"{path}: {name} is a group, not a dataset; write a 1-D dataset")
    kind = node.dtype.kind
    if kind not in "fiu":
        held = _KINDS.get(kind, f"values of type {node.dtype}")
        raise ExperimentError(
            f"{path}: dataset {name} holds {held}, not real numbers; "
            "write float64 values in SI units"
        )
    return node


_KINDS = {"S": "strings", "U": "strings", "O": "strings", "V": "records", "c": "complex numbers"}


def _read_hdf5(path: Path) -> dict[str, np.ndarray]:
    import h5py

    try:
        handle = h5py.File(path, "r")
    except OSError as exc:
        raise ExperimentError(f"{path}: cannot open as HDF5 ({exc})") from None
    name = ""
    try:
        with handle:
            nodes = {}
            for name in UNITS:
                node = _dataset(handle, path, name)
                if node is not None:
                    nodes[name] = node
            name = ""
            _check_header(path, list(nodes) + [k for k in handle if k not in UNITS])
            for name, node in nodes.items():
                unit = node.attrs.get("units")
                unit = unit.decode() if isinstance(unit, bytes) else unit
                if unit is None:
                    raise ExperimentError(f"{path}: dataset {name} has no units attribute")
                _check_unit(path, name, str(unit))
                _check_shape(path, name, node.shape)
            name = ""
            lengths = {node.shape[0] for node in nodes.values()}
            if len(lengths) != 1:
                raise ExperimentError(f"{path}: the datasets differ in length ({sorted(lengths)})")
            columns = {}
            for name, node in nodes.items():
                columns[name] = np.asarray(node[()], dtype=float)
    except (OSError, KeyError, RuntimeError) as exc:
        detail = exc.args[0] if exc.args else exc
        what = f"dataset {name}" if name else "the list of datasets"
        raise ExperimentError(
            f"{path}: cannot read {what} ({detail}); the file is damaged"
        ) from None
    return columns


def _check_shape(path: Path, name: str, shape: tuple[int, ...] | None) -> None:
    """The declared shape, checked before a byte is read: a tiny file may declare any size."""
    if shape is None or len(shape) != 1:
        raise ExperimentError(f"{path}: dataset {name} must be 1-D, has {shape}")
    if shape[0] > MAX_SAMPLES:
        raise ExperimentError(
            f"{path}: dataset {name} declares {shape[0]:,} samples, more than the "
            f"{MAX_SAMPLES:,} a file may hold; split the recording or resample it to a lower rate"
        )


def _check_values(path: Path, columns: dict[str, np.ndarray], where) -> None:
    n = len(columns["time"])
    if n < MIN_SAMPLES:
        raise ExperimentError(f"{path}: {n} samples; at least {MIN_SAMPLES} are needed")
    for name, array in columns.items():
        bad = np.flatnonzero(~np.isfinite(array))
        if bad.size:
            k = int(bad[0])
            more = f" (and {bad.size - 1} more)" if bad.size > 1 else ""
            raise ExperimentError(f"{path}: {where(k)}: column {name} is {float(array[k])!r}{more}")
    step = np.diff(columns["time"])
    back = np.flatnonzero(step <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise ExperimentError(
            f"{path}: {where(k)}: time {float(columns['time'][k])!r} does not increase "
            f"(previous {float(columns['time'][k - 1])!r}); time must be strictly increasing"
        )
    median = np.median(step)
    deviation = np.abs(step - median) / median
    worst = int(np.argmax(deviation))
    if deviation[worst] > UNIFORM_TOLERANCE:
        raise ExperimentError(
            f"{path}: {where(worst + 1)}: time step {step[worst]:.6g} s differs from the median "
            f"step {median:.6g} s by {100 * deviation[worst]:.3g} % (allowed "
            f"{100 * UNIFORM_TOLERANCE:g} %); resample to a uniform time grid"
        )


def load(path: str | Path) -> Measurement:
    """Read and check a measured-data file (CSV, CSV.gz or HDF5); see the module docstring."""
    path = Path(path)
    if not path.exists():
        raise ExperimentError(f"{path}: no such file")
    if path.suffix in HDF5_SUFFIXES:
        columns = _read_hdf5(path)

        def where(k: int) -> str:
            return f"sample {k}"
    else:
        columns, lines = _read_csv(path)

        def where(k: int) -> str:
            return f"line {lines[k]}"

    _check_values(path, columns, where)
    return Measurement(
        **{name: columns[name] for name in REQUIRED},
        p_supply=columns.get("p_supply"),
        source=str(path),
    )


def write(measurement: Measurement, path: str | Path, comment: str = "") -> Path:
    """Write `measurement` as CSV (gzipped, reproducibly, when the name ends in .gz) or HDF5.

    Values are written with 12 significant digits. A gzipped file carries no time stamp, so
    the same data give the same bytes. The file is written beside `path` and renamed onto it,
    so `path` is either the old file or the new one, never half of one; an existing file is
    replaced (the caller decides whether that is allowed).
    """
    path = Path(path)
    columns = measurement.columns
    with replacing(path) as tmp:
        if path.suffix in HDF5_SUFFIXES:
            import h5py

            with h5py.File(tmp, "w") as handle:
                for name, array in columns.items():
                    handle.create_dataset(name, data=np.asarray(array, dtype=float))
                    handle[name].attrs["units"] = UNITS[name]
                if comment:
                    handle.attrs["comment"] = comment
        else:
            payload = _csv_text(columns, comment).encode()
            if path.suffix == ".gz":
                with (
                    open(tmp, "wb") as raw,
                    gzip.GzipFile(filename="", fileobj=raw, mode="wb", mtime=0) as gz,
                ):
                    gz.write(payload)
            else:
                tmp.write_bytes(payload)
    return path


def _csv_text(columns: dict[str, np.ndarray], comment: str) -> str:
    text = io.StringIO()
    for line in comment.splitlines():
        text.write(f"# {line}\n")
    text.write(",".join(columns) + "\n")
    text.write(",".join(UNITS[c] for c in columns) + "\n")
    table = np.column_stack([np.asarray(a, dtype=float) for a in columns.values()])
    for row in table:
        text.write(",".join(f"{x:.12g}" for x in row) + "\n")
    return text.getvalue()
