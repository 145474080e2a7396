"""Machine log (recorded DWHG run) reader and writer, contract: spec/machine-log.md.

Rules enforced by read_log (each violation is a LogError naming the file, the
column and, where there is one, the first bad row as "row <1-based data row>
(line <file line>)"; Parquet has no lines, so there it is "row <n>"):

- CSV: UTF-8 (a leading byte-order mark is tolerated), comma-separated; lines
  starting with '#' before the header are comments; one header row; every
  data row has as many fields as the header; trailing blank lines are
  ignored, a blank line between data rows is a row with the wrong field count.
  Parquet: the same column names; nulls are the empty cells; comments are
  kept in the file's metadata when written by write_log. A directory named
  *.parquet is a dataset (what grabtwin.live.recorder writes): its *.parquet
  parts in name order, concatenated, read as one file.
- Header: a name may carry its unit as `name[unit]`; the unit must be one of
  the accepted units (grabtwin.io.units) and, for a listed column, one of its
  quantity (slew_angle[m] is an error); empty brackets (time[]) are an error,
  not the SI unit (that is the bare name); two headers that give the same bare
  name (slew_angle, slew_angle[deg]) are an error.
- Required columns: time, slew_angle, luff_angle, cable_length.
- Every cell of a listed column is a number; empty cells are allowed only in
  the pressure columns (p_slew_a, p_slew_b, p_luff_piston, p_luff_rod), where
  they are sensor dropouts: NaN in `columns`, their rows in `dropouts`, and a
  LogDropoutWarning naming file, column, count and the first rows.
- Every value of a listed column is finite (the spec demands it for the
  required columns; a NaN or inf elsewhere would poison replay and
  calibration just the same, and a dropout is an empty cell, not "nan"),
  also once converted to SI (1e308 bar is not a pressure: it overflows);
  the step between two times is finite too.
- Parquet integer columns: a listed one is read exactly or refused (an
  integer beyond 2**53 that a float64 does not hold exactly is an error
  naming the column and row); an unlisted one whose integers a float64 does
  not hold exactly is kept exactly, as their text.
- Valve commands lie in -1 ... 1 (-100 ... 100 in %).
- time strictly increases; a step longer than max_gap_periods median sample
  periods is a gap: LogError (with `.gap`) naming the row and both times. A
  gap is reported, never bridged.
- At least two data rows (a log without a sample period cannot be replayed);
  none at all is "no data rows".

Listed columns are converted to SI. Columns the spec does not list are kept
"raw": values as written (no unit conversion; their unit, if any, is still
checked against the accepted units), float64 with NaN for empty cells when
every cell is a number, otherwise the strings.
"""

from __future__ import annotations

import csv
import errno
import json
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from grabtwin.io.units import (
    ACCEPTED_UNITS,
    COLUMN_QUANTITY,
    PRESSURE_COLUMNS,
    RATE_COLUMN,
    REQUIRED_COLUMNS,
    UNIT_FACTORS,
    VALVE_COLUMNS,
    si_unit,
)

# Every column the contract lists, in the spec's table order (the one name
# the stream protocol and the recorder take the column set from).
LOG_COLUMNS: tuple[str, ...] = tuple(COLUMN_QUANTITY)

_PARQUET_COMMENTS_KEY = b"grabtwin.comments"
_HEADER = re.compile(r"^(?P<name>[^\[\]]*?)\s*\[(?P<unit>[^\[\]]*)\]$")
_FIRST_ROWS_SHOWN = 5


@dataclass(frozen=True)
class LogGap:
    """A time step longer than the allowed number of sample periods.

    row: 1-based data row of the first sample after the gap.
    """

    row: int
    t_before_s: float
    t_after_s: float


class LogError(ValueError):
    """A machine log breaks the contract. `gap` is set when the problem is a gap."""

    def __init__(self, message: str, gap: LogGap | None = None):
        super().__init__(message)
        self.gap = gap


class LogDropoutWarning(UserWarning):
    """A pressure column has empty cells (sensor dropouts)."""


@dataclass(frozen=True, eq=False)
class MachineLog:
    """A validated log. Arrays are read-only; listed columns are in SI units."""

    source: str
    comments: tuple[str, ...]
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    dropouts: dict[str, np.ndarray]

    @property
    def time(self) -> np.ndarray:
        return self.columns["time"]

    @property
    def n_samples(self) -> int:
        return int(self.columns["time"].shape[0])

    @property
    def sample_period_s(self) -> float:
        """Nominal sample period: the median time step (robust to jitter and gaps)."""
        return float(np.median(np.diff(self.columns["time"])))

    def has(self, name: str) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"{self.source}: no column {name!r} (has: {', '.join(self.columns)})") from None

    def rate(self, column: str) -> np.ndarray:
        """Rate of slew_angle, luff_angle or cable_length: the logged rate column
        when there is one, else derived (np.gradient over time, second order
        also for jittered steps)."""
        if column not in RATE_COLUMN:
            raise ValueError(f"{self.source}: rate() takes one of {', '.join(RATE_COLUMN)} (got {column!r})")
        logged = RATE_COLUMN[column]
        if logged in self.columns:
            return self.columns[logged]
        return np.gradient(self[column], self.time)


def find_gaps(time_s: np.ndarray, *, max_gap_periods: float = 5.0) -> tuple[LogGap, ...]:
    """Every step of `time_s` longer than max_gap_periods median steps."""
    t = np.asarray(time_s, dtype=np.float64)
    if t.ndim != 1 or t.shape[0] < 2:
        return ()
    dt = np.diff(t)
    # The relative margin absorbs decimal-to-binary rounding of the time
    # stamps, so that a step of exactly max_gap_periods periods is no gap.
    limit = max_gap_periods * float(np.median(dt)) * (1.0 + 1e-9)
    return tuple(LogGap(int(k) + 2, float(t[k]), float(t[k + 1])) for k in np.flatnonzero(dt > limit))


# ---------------------------------------------------------------------------
# Column input, common to CSV, Parquet and write_log: either the cells as text
# or numbers with a mask of empty cells.

@dataclass
class _Cells:
    text: Sequence[str] | None = None
    values: np.ndarray | None = None
    empty: np.ndarray | None = None
    type_name: str | None = None      # Parquet type that is neither numeric nor text
    text_at: Callable[[int], str] | None = None   # cell text for messages when `values` came parsed
    # A Parquet integer column with a value that a float64 does not hold
    # exactly: (first such row, its value, the column as exact text).
    inexact: tuple[int, int, np.ndarray] | None = None


def _strict_float(cell: str) -> float:
    # Python's float() also takes "1_000" and non-ASCII digits; a recorder
    # writes neither, and the fast CSV path (np.loadtxt) refuses both.
    if not cell.isascii() or "_" in cell:
        raise ValueError(cell)
    return float(cell)


def _parse_text(cells: Sequence[str], allow_empty: bool) -> tuple[np.ndarray, np.ndarray, int | None]:
    """(values, empty mask, index of the first bad cell or None)."""
    n = len(cells)
    empty = np.zeros(n, dtype=bool)
    joined = "".join(cells)
    if joined.isascii() and "_" not in joined:
        try:
            return np.fromiter(map(float, cells), np.float64, n), empty, None
        except ValueError:
            pass
    values = np.full(n, np.nan)
    for i, cell in enumerate(cells):
        if not cell.strip():
            if not allow_empty:
                return values, empty, i
            empty[i] = True
            continue
        try:
            values[i] = _strict_float(cell)
        except ValueError:
            return values, empty, i
    return values, empty, None


def _parse_header(source: str, headers: Sequence[str]) -> tuple[list[str], list[str]]:
    names: list[str] = []
    units: list[str] = []
    first_header: dict[str, str] = {}
    for index, raw in enumerate(headers):
        header = raw.strip()
        if "[" in header or "]" in header:
            match = _HEADER.match(header)
            if match is None:
                raise LogError(f"{source}: column {header!r}: malformed unit brackets (write name[unit])")
            name, unit = match["name"].strip(), match["unit"].strip()
            if not unit:
                raise LogError(f"{source}: column {header!r}: empty unit brackets "
                               f"(write name[unit], or the bare name for the SI unit)")
        else:
            name, unit = header, ""
        if not name:
            raise LogError(f"{source}: column {index + 1} ({raw!r}): empty column name")
        if name in first_header:
            raise LogError(f"{source}: column {name!r}: duplicate column "
                           f"({first_header[name]!r} and {header!r} both give {name!r})")
        first_header[name] = header
        quantity = COLUMN_QUANTITY.get(name)
        if unit:
            if quantity is not None and unit not in UNIT_FACTORS[quantity]:
                fits = ", ".join(UNIT_FACTORS[quantity])
                if unit in ACCEPTED_UNITS:
                    raise LogError(f"{source}: column {header!r}: unit {unit!r} does not fit "
                                   f"the column's quantity, {quantity} (accepted: {fits})")
                raise LogError(f"{source}: column {header!r}: unknown unit {unit!r} "
                               f"(accepted for {quantity}: {fits})")
            if quantity is None and unit not in ACCEPTED_UNITS:
                raise LogError(f"{source}: column {header!r}: unknown unit {unit!r} "
                               f"(accepted: {', '.join(sorted(ACCEPTED_UNITS))})")
        names.append(name)
        units.append(unit)
    for name in REQUIRED_COLUMNS:
        if name not in first_header:
            raise LogError(f"{source}: column {name!r}: missing required column")
    return names, units


def _finish(
    source: str,
    comments: tuple[str, ...],
    names: list[str],
    units: list[str],
    cells: list[_Cells],
    n_rows: int,
    label: Callable[[int], str],
    max_gap_periods: float,
    *,
    freeze: bool = True,
) -> MachineLog:
    """Validate converted columns and build the log (no warnings issued here)."""
    if n_rows == 0:
        raise LogError(f"{source}: no data rows")
    if n_rows < 2:
        raise LogError(f"{source}: only 1 data row; a log needs at least 2 samples for a sample period")
    columns: dict[str, np.ndarray] = {}
    dropouts: dict[str, np.ndarray] = {}
    for name, unit, cell in zip(names, units, cells):
        quantity = COLUMN_QUANTITY.get(name)
        where = f"{source}: column {name!r}"
        allow_empty = quantity is None or name in PRESSURE_COLUMNS
        if cell.type_name is not None:
            if quantity is not None:
                raise LogError(f"{where}: type {cell.type_name} is not numeric")
            columns[name] = cell.values
            continue
        if cell.inexact is not None:
            row, integer, text = cell.inexact
            if quantity is not None:
                raise LogError(f"{where} {label(row)}: integer {integer} is not exactly representable "
                               f"as a 64-bit float (beyond 2**53); write the column as float64")
            # Not a listed column: kept exactly, as the text of its integers.
            columns[name] = text
            continue
        if cell.text is not None:
            values, empty, bad = _parse_text(cell.text, allow_empty)
            if bad is not None:
                if quantity is None:
                    # Not a listed column: keep the text as it is.
                    columns[name] = np.asarray(list(cell.text), dtype=str)
                    continue
                shown = cell.text[bad]
                problem = "empty cell" if not shown.strip() else f"non-numeric value {shown!r}"
                raise LogError(f"{where} {label(bad)}: {problem}")
        else:
            values, empty = cell.values, cell.empty
            if not allow_empty and empty.any():
                raise LogError(f"{where} {label(int(np.argmax(empty)))}: empty cell (null)")
        if quantity is None:
            columns[name] = values
            continue
        bad_values = ~np.isfinite(values) & ~empty
        if bad_values.any():
            i = int(np.argmax(bad_values))
            if cell.text is not None:
                shown = cell.text[i]
            elif cell.text_at is not None:
                shown = cell.text_at(i)
            else:
                shown = repr(float(values[i]))
            raise LogError(f"{where} {label(i)}: non-finite value {shown!r}")
        factor = UNIT_FACTORS[quantity][unit] if unit else 1.0
        if name in VALVE_COLUMNS:
            # Checked in the file's unit so that 100 % is exactly full stroke.
            limit = 1.0 / factor
            outside = np.abs(values) > limit
            if outside.any():
                i = int(np.argmax(outside))
                raise LogError(f"{where} {label(i)}: valve command {float(values[i])!r} outside "
                               f"-{limit:g} ... {limit:g}{' ' + unit if unit else ''}")
        if factor != 1.0:
            with np.errstate(over="ignore"):
                converted = values * factor
            overflow = ~np.isfinite(converted) & ~empty
            if overflow.any():
                i = int(np.argmax(overflow))
                if cell.text is not None:
                    shown = cell.text[i].strip()
                elif cell.text_at is not None:
                    shown = cell.text_at(i).strip()
                else:
                    shown = repr(float(values[i]))
                raise LogError(f"{where} {label(i)}: value {shown} {unit} overflows to infinity "
                               f"in {si_unit(quantity)} (beyond the largest 64-bit float)")
            values = converted
        if name in PRESSURE_COLUMNS:
            dropouts[name] = np.flatnonzero(empty)
        columns[name] = values
    time = columns["time"]
    with np.errstate(over="ignore"):
        steps = np.diff(time)
    if not np.isfinite(steps).all():
        k = int(np.argmax(~np.isfinite(steps)))
        raise LogError(f"{source}: column 'time' {label(k + 1)}: the step from {float(time[k])!r} s to "
                       f"{float(time[k + 1])!r} s overflows a 64-bit float")
    if not (steps > 0.0).all():
        k = int(np.argmax(~(steps > 0.0)))
        raise LogError(f"{source}: column 'time' {label(k + 1)}: time {float(time[k + 1])!r} s is not after "
                       f"the previous row's {float(time[k])!r} s (time must be strictly increasing)")
    gaps = find_gaps(time, max_gap_periods=max_gap_periods)
    if gaps:
        gap = gaps[0]
        period = float(np.median(steps))
        raise LogError(
            f"{source}: column 'time' {label(gap.row - 1)}: gap of {gap.t_after_s - gap.t_before_s:.6g} s "
            f"from t = {gap.t_before_s!r} s (row {gap.row - 1}) to t = {gap.t_after_s!r} s (row {gap.row}), "
            f"longer than {max_gap_periods:g} sample periods of {period:.6g} s "
            f"({len(gaps)} such gap{'s' if len(gaps) > 1 else ''} in the log; gaps are not bridged)",
            gap=gap,
        )
    if freeze:
        for array in (*columns.values(), *dropouts.values()):
            array.setflags(write=False)
    return MachineLog(source, comments, columns, dict(zip(names, units)), dropouts)


def _dropout_warnings(log: MachineLog, label: Callable[[int], str]) -> list[str]:
    messages = []
    for name, rows in log.dropouts.items():
        if rows.size:
            first = ", ".join(label(int(i)) for i in rows[:_FIRST_ROWS_SHOWN])
            more = ", ..." if rows.size > _FIRST_ROWS_SHOWN else ""
            messages.append(f"{log.source}: column {name!r}: {rows.size} empty cell"
                            f"{'s' if rows.size > 1 else ''} (sensor dropouts, NaN in the log) at {first}{more}")
    return messages


# ---------------------------------------------------------------------------
# CSV

def _read_csv(path: Path, source: str, max_gap_periods: float) -> tuple[MachineLog, Callable[[int], str]]:
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise LogError(f"{source}: line {line}: not UTF-8 (byte {raw[exc.start]:#04x} at offset {exc.start})") from None
    text = text.removeprefix("\ufeff")
    lines = text.replace("\r\n", "\n").split("\n")
    h = 0
    while h < len(lines) and lines[h].startswith("#"):
        h += 1
    comments = tuple(line[1:].removeprefix(" ") for line in lines[:h])
    if h == len(lines) or not lines[h].strip():
        raise LogError(f"{source}: line {h + 1}: no header row (expected the column names after the comments)")
    try:
        headers = next(csv.reader([lines[h]]))
    except csv.Error as exc:
        raise LogError(f"{source}: line {h + 1}: unreadable header ({exc})") from None
    names, units = _parse_header(source, headers)
    data = lines[h + 1:]
    while data and not data[-1].strip():
        data.pop()
    first_line = h + 2  # 1-based file line of the first data row
    n_cols = len(names)
    cells: list[_Cells] | None = None
    table = None
    if data:
        try:
            # Fast path for the usual all-numeric file; anything unusual falls
            # back to the csv module, which is the one that reports problems.
            table = np.loadtxt(data, delimiter=",", dtype=np.float64, ndmin=2, comments=None)
        except ValueError:
            table = None
    if table is not None and table.shape == (len(data), n_cols):
        def text_at(j: int) -> Callable[[int], str]:
            return lambda i: next(csv.reader([data[i]]))[j]

        no_empty = np.zeros(len(data), bool)
        cells = [_Cells(values=table[:, j].copy(), empty=no_empty, text_at=text_at(j)) for j in range(n_cols)]
        n_rows = len(data)

        def label(i: int) -> str:
            return f"row {i + 1} (line {first_line + i})"
    else:
        rows: list[list[str]]
        row_line: list[int] | range
        if not any('"' in line or "\r" in line for line in data):
            # Without quotes a CSV row is its line split at commas; this is
            # several times faster than the csv module on a 9000-row log.
            rows = [line.split(",") if line else [] for line in data]
            row_line = range(first_line, first_line + len(data))
        else:
            rows, row_line = [], []
            reader = csv.reader(data)
            try:
                for row in reader:
                    rows.append(row)
                    row_line.append(first_line - 1 + reader.line_num)
            except csv.Error as exc:
                raise LogError(f"{source}: line {first_line + reader.line_num}: unreadable CSV ({exc})") from None

        def label(i: int) -> str:
            return f"row {i + 1} (line {row_line[i]})"

        for i, row in enumerate(rows):
            if len(row) != n_cols:
                raise LogError(f"{source}: {label(i)}: {len(row)} field{'' if len(row) == 1 else 's'}, "
                               f"the header has {n_cols}")
        n_rows = len(rows)
        cells = [_Cells(text=column) for column in zip(*rows)] if rows else [_Cells(text=()) for _ in names]
    log = _finish(source, comments, names, units, cells, n_rows, label, max_gap_periods)
    return log, label


def _format_column(values: np.ndarray) -> list[str]:
    if values.dtype.kind == "f":
        # repr is the shortest text that reads back to the same double.
        return ["" if v != v else repr(v) for v in values.tolist()]
    return [str(v) for v in values.tolist()]


# ---------------------------------------------------------------------------
# Parquet

def _parquet_cells(column) -> _Cells:
    import pyarrow as pa
    import pyarrow.compute as pc

    kind = column.type
    if pa.types.is_integer(kind):
        empty = np.asarray(column.is_null().to_numpy(zero_copy_only=False), dtype=bool)
        integers = np.asarray(pc.fill_null(column, 0).to_numpy(zero_copy_only=False))
        values = integers.astype(np.float64)
        # Beyond 2**53 a float64 holds only some integers: check those exactly
        # (in Python ints, which neither overflow nor round).
        for i in np.flatnonzero(np.abs(values) >= 2.0**53):
            integer = int(integers[i])
            if int(values[i]) != integer:
                text = np.asarray(["" if e else str(v) for v, e in zip(integers.tolist(), empty)], dtype=str)
                return _Cells(values=values, empty=empty, inexact=(int(i), integer, text))
        values[empty] = np.nan
        return _Cells(values=values, empty=empty)
    if pa.types.is_floating(kind):
        empty = column.is_null().to_numpy(zero_copy_only=False)
        values = pc.fill_null(column.cast(pa.float64()), float("nan")).to_numpy(zero_copy_only=False)
        return _Cells(values=np.array(values, dtype=np.float64), empty=np.asarray(empty, dtype=bool))
    if pa.types.is_string(kind) or pa.types.is_large_string(kind):
        return _Cells(text=["" if v is None else v for v in column.to_pylist()])
    return _Cells(values=column.to_numpy(zero_copy_only=False), type_name=str(kind))


def parquet_parts(path: str | Path) -> list[Path]:
    """The files of a Parquet dataset directory, in name order (the order
    they were written); temporary files (*.tmp) and hidden files are not parts."""
    return sorted(p for p in Path(path).glob("*.parquet") if p.is_file() and not p.name.startswith("."))


def read_parquet_table(path: str | Path):
    """A Parquet file, or a dataset directory's parts concatenated, as one
    pyarrow Table (no machine-log validation). Schema metadata (comments) is
    the first part's. LogError names the path (and the part) on a problem."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    source = str(path)
    p = Path(path)
    if p.is_dir():
        parts = parquet_parts(p)
        if not parts:
            raise LogError(f"{source}: Parquet dataset directory without parts (no *.parquet file in it)")
    elif p.is_file():
        parts = [p]
    else:
        raise FileNotFoundError(errno.ENOENT, "no such file or directory", source)
    tables = []
    for part in parts:
        where = source if part is p else f"{source}: part {part.name}"
        try:
            tables.append(pq.read_table(part))
        except (pa.ArrowException, OSError) as exc:
            raise LogError(f"{where}: not a readable Parquet file ({exc})") from None
        first, this = tables[0].schema, tables[-1].schema
        if this.names != first.names:
            raise LogError(f"{where}: columns {this.names} differ from the first part's {first.names} "
                           f"(every part of a dataset has the same columns)")
        if not this.equals(first):
            f, g = next((f, g) for f, g in zip(this, first) if not f.equals(g))
            raise LogError(f"{where}: column {f.name!r}: {f} differs from the first part's {g}")
    if len(tables) == 1:
        return tables[0]
    return pa.concat_tables(tables).replace_schema_metadata(tables[0].schema.metadata)


def _read_parquet(path: Path, source: str, max_gap_periods: float) -> tuple[MachineLog, Callable[[int], str]]:
    table = read_parquet_table(path)
    metadata = table.schema.metadata or {}
    comments: tuple[str, ...] = ()
    if _PARQUET_COMMENTS_KEY in metadata:
        try:
            comments = tuple(str(c) for c in json.loads(metadata[_PARQUET_COMMENTS_KEY]))
        except (ValueError, TypeError) as exc:
            raise LogError(f"{source}: metadata {_PARQUET_COMMENTS_KEY.decode()!r} is not a JSON list ({exc})") from None
    names, units = _parse_header(source, table.column_names)

    def label(i: int) -> str:
        return f"row {i + 1}"

    cells = [_parquet_cells(table.column(j)) for j in range(table.num_columns)]
    log = _finish(source, comments, names, units, cells, table.num_rows, label, max_gap_periods)
    return log, label


# ---------------------------------------------------------------------------
# Public API

def read_log(path: str | Path, *, max_gap_periods: float = 5.0) -> MachineLog:
    """Read and validate a machine log (.csv or .parquet, by suffix; a
    .parquet directory is a dataset of parts read as one file)."""
    source = str(path)
    if not (isinstance(max_gap_periods, (int, float)) and math.isfinite(max_gap_periods) and max_gap_periods > 0):
        raise ValueError(f"max_gap_periods must be a positive number (got {max_gap_periods!r})")
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        log, label = _read_csv(p, source, max_gap_periods)
    elif suffix == ".parquet":
        log, label = _read_parquet(p, source, max_gap_periods)
    else:
        raise LogError(f"{source}: unsupported file type {p.suffix!r} (expected .csv or .parquet)")
    for message in _dropout_warnings(log, label):
        warnings.warn(message, LogDropoutWarning, stacklevel=2)
    return log


def write_log(path: str | Path, columns: Mapping[str, np.ndarray], *, comments: Iterable[str] = ()) -> None:
    """Write a log (.csv or .parquet, by suffix) in SI units with bare names.

    The columns are validated with the reader's rules first (except the gap
    rule: a gap is a fact about a recording, which the reader reports), so
    nothing is written that breaks the contract. NaN in a pressure column is
    a dropout, written as an empty cell (null in Parquet); columns the spec
    does not list are written as they are.
    """
    source = str(path)
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise LogError(f"{source}: unsupported file type {p.suffix!r} (expected .csv or .parquet)")
    comment_lines = tuple(comments)
    for c in comment_lines:
        if not isinstance(c, str) or "\n" in c or "\r" in c:
            raise LogError(f"{source}: comment {c!r} must be a single line of text")
    names = list(columns)
    arrays: list[np.ndarray] = []
    for name in names:
        if (not isinstance(name, str) or not name or name != name.strip() or name.startswith("#")
                or any(ch in name for ch in '[],"\n\r')):
            raise LogError(f"{source}: column {name!r}: not a bare column name (SI names without units)")
        array = np.asarray(columns[name])
        if array.ndim != 1:
            raise LogError(f"{source}: column {name!r}: must be 1-D (got shape {array.shape})")
        if name in COLUMN_QUANTITY:
            if array.dtype.kind not in "iuf":
                raise LogError(f"{source}: column {name!r}: dtype {array.dtype} is not numeric")
            array = array.astype(np.float64)
        arrays.append(array)
    lengths = {array.shape[0] for array in arrays}
    if len(lengths) > 1:
        raise LogError(f"{source}: columns differ in length ({', '.join(f'{n}: {a.shape[0]}' for n, a in zip(names, arrays))})")
    n_rows = lengths.pop() if lengths else 0
    _parse_header(source, names)
    cells = []
    for name, array in zip(names, arrays):
        if name in COLUMN_QUANTITY:
            empty = np.isnan(array) if name in PRESSURE_COLUMNS else np.zeros(n_rows, bool)
            cells.append(_Cells(values=array, empty=empty))
        else:
            cells.append(_Cells(values=array, empty=np.zeros(n_rows, bool), type_name="raw"))
    # Validation only (the arrays are not frozen): raw columns pass through.
    _finish(source, comment_lines, names, [""] * len(names), cells, n_rows,
            lambda i: f"row {i + 1}", math.inf, freeze=False)
    if suffix == ".csv":
        text_columns = [_format_column(array) for array in arrays]
        with p.open("w", encoding="utf-8", newline="") as handle:
            for c in comment_lines:
                handle.write(f"# {c}\n")
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(names)
            writer.writerows(zip(*text_columns))
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        fields = {}
        for name, array in zip(names, arrays):
            if name in PRESSURE_COLUMNS:
                fields[name] = pa.array(array, mask=np.isnan(array))
            else:
                fields[name] = pa.array(array)
        table = pa.table(fields).replace_schema_metadata(
            {_PARQUET_COMMENTS_KEY: json.dumps(list(comment_lines)).encode("utf-8")})
        pq.write_table(table, p)
