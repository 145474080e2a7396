"""Crash-safe recording of the live runtime (docs/spec/live-stream.md, "Recording").

Layout of a recording directory DIR:

    DIR/input.parquet/part-000000.parquet ...   accepted samples: a machine log, `time` first
    DIR/twin.parquet/part-000000.parquet ...    the twin's simulated log at the same times
    DIR/timing.parquet/part-000000.parquet ...  seq, time, arrival_s, done_s, lateness_s
    DIR/summary.json                            written once, at shutdown

Each table is a Parquet dataset directory (grabtwin.io.machine_log.read_log
reads it as one log). The current part holds the rows of up to part_span_s
of wall time (and at most PART_MAX_ROWS rows) and is rewritten whole at every flush, to a temporary name in
the same directory, fsynced and renamed over the part: every file on disk is
a complete Parquet file, there are few of them, and a crash (kill -9, power
cut) loses only the rows since the last flush. Rewriting a part costs
O(part) per flush; at 60 s of 1 kHz rows that is a few MB, well inside a
one-second interval, and it happens on the writer thread.

Values are float64 (int64 where a column's first value is an int); NaN is
stored as null, which is how a log holds a dropout. The machine-log reader
takes nulls only in the pressure columns, so a stream dropout in another
listed column (a rate, a valve, grab_*) leaves an input log that read_log
refuses at that row, naming it.

The caller's thread only appends floats to per-column array.array buffers
under a lock; the writer thread swaps the buffers out, wraps them as numpy
arrays without copying and writes (pyarrow releases the GIL while writing).
Keeping the writer's own Python work that small matters: while it holds the
GIL the real-time thread waits, up to a switch interval (5 ms) at a time.
"""

from __future__ import annotations

import json
import math
import os
from array import array
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from grabtwin.io.machine_log import (
    LOG_COLUMNS,
    LogGap,
    MachineLog,
    find_gaps,
    read_log,
    read_parquet_table,
)
from grabtwin.live.protocol import Sample, json_safe

INPUT = "input"
TWIN = "twin"
TIMING = "timing"
TIMING_COLUMNS: tuple[str, ...] = ("seq", "time", "arrival_s", "done_s", "lateness_s")
SUMMARY_NAME = "summary.json"
_PART = "part-{:06d}.parquet"
_NAN = float("nan")


class RecorderError(RuntimeError):
    """The writer thread failed (disk full, ...): the recording is incomplete."""


class RecordingExists(ValueError):
    """The output directory already holds a recording (never overwritten)."""


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json_atomically(path: Path, data: Mapping[str, Any]) -> None:
    """JSON (NaN/inf as null) via a temporary file, fsync and rename: the file
    is either absent or whole."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as handle:
        json.dump(json_safe(data), handle, indent=2, allow_nan=False)
        handle.write("\n")
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    _fsync_path(path.parent)


class _Table:
    """One dataset directory. `buffers` belongs to the caller (under the
    recorder's lock); everything else to the writer thread."""

    def __init__(self, directory: Path, columns: tuple[str, ...], int_columns: frozenset[str]):
        import pyarrow as pa

        self.directory = directory
        self.columns = columns
        self.keys = frozenset(columns)
        self.typecodes = tuple("q" if c in int_columns else "d" for c in columns)
        self.buffers = self.new_buffers()
        self.schema = pa.schema([(c, pa.int64() if c in int_columns else pa.float64()) for c in columns])
        self.batches: list = []
        self.part = 0
        self.part_started: float | None = None
        self.unwritten = False  # batches of the current part not yet on disk

    def new_buffers(self) -> list[array]:
        return [array(code) for code in self.typecodes]

    def flush(self, buffers: list[array], part_span_s: float) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if len(buffers[0]):
            # from_pandas: NaN -> null, which is a log's dropout (an empty cell).
            arrays = [pa.array(np.frombuffer(buffer, dtype=np.float64 if buffer.typecode == "d" else np.int64),
                               from_pandas=True) for buffer in buffers]
            self.batches.append(pa.RecordBatch.from_arrays(arrays, schema=self.schema))
            self.unwritten = True
            if self.part_started is None:
                self.part_started = time.monotonic()
        if not self.unwritten:
            return
        final = self.directory / _PART.format(self.part)
        tmp = final.with_name(final.name + ".tmp")  # not *.parquet: readers never see it
        pq.write_table(pa.Table.from_batches(self.batches, schema=self.schema), str(tmp))
        _fsync_path(tmp)
        os.replace(tmp, final)
        _fsync_path(self.directory)
        self.unwritten = False
        if (time.monotonic() - self.part_started >= part_span_s
                or sum(b.num_rows for b in self.batches) >= PART_MAX_ROWS):
            self.part += 1
            self.batches = []
            self.part_started = None


# A part is also closed at this many rows: the current part is held in memory
# to be rewritten at each flush, so at a fast stream (1 kHz, or a log played
# at x12) a part of 60 s would hold 1e5 rows and more; 10,000 rows of the
# widest table (~25 columns) are 2 MB.
PART_MAX_ROWS = 10_000


def _fits(typecode: str, value: Any) -> bool:
    try:
        array(typecode, [value])
    except (TypeError, OverflowError):
        return False
    return True


class Recorder:
    """Records tables of numeric rows into a recording directory.

    append() from the real-time thread; a background thread writes every
    flush_interval_s; close(summary) flushes, stops the thread and writes
    summary.json. A table's columns (and their order) are its first row's;
    a later row with other keys is a programming error (ValueError). Values
    are numbers: a column whose first value is an int is int64 (later values
    must be ints), any other float64, NaN stored as null.
    """

    def __init__(self, out_dir: str | Path, *, flush_interval_s: float = 1.0, part_span_s: float = 60.0):
        if not (math.isfinite(flush_interval_s) and flush_interval_s > 0):
            raise ValueError(f"flush_interval_s must be > 0 (got {flush_interval_s!r})")
        if not part_span_s > 0:
            raise ValueError(f"part_span_s must be > 0 (got {part_span_s!r})")
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        existing = sorted(p.name for p in self.out_dir.iterdir() if p.suffix == ".parquet" or p.name == SUMMARY_NAME)
        if existing:
            raise RecordingExists(f"{self.out_dir}: already holds a recording ({', '.join(existing)}); "
                                  f"choose a new directory")
        self.flush_interval_s = float(flush_interval_s)
        self.part_span_s = float(part_span_s)
        # Keys of samples that carried a listed column the first one did not
        # (the input table's columns are the first sample's).
        self.unrecorded_keys: set[str] = set()
        self._input_columns: tuple[str, ...] | None = None
        self._input_keys: frozenset[str] = frozenset()
        self._tables: dict[str, _Table] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="grabtwin-recorder", daemon=True)
        self._thread.start()

    # -- caller side ---------------------------------------------------------

    def append(self, table: str, row: Mapping[str, float]) -> None:
        """One row of `table` (input, twin, timing, or another name)."""
        entry = self._tables.get(table)
        if entry is None:
            entry = self._create(table, row)
        elif row.keys() != entry.keys:
            raise ValueError(f"recorder: table {table!r}: row keys {sorted(row)} differ from the table's "
                             f"columns {list(entry.columns)} (fixed by its first row)")
        self._put(table, entry, [row[c] for c in entry.columns])

    def append_sample(self, sample: Sample) -> None:
        """An accepted sample as a row of the input log. Its columns are the
        first sample's: time, then its listed columns in the spec's order; a
        later sample without one of them records a dropout (NaN), one with an
        extra column has it left out (named in unrecorded_keys)."""
        values = sample.values
        columns = self._input_columns
        if columns is None:
            columns = self._input_columns = tuple(c for c in LOG_COLUMNS if c in values)
            self._input_keys = frozenset(columns)
        if values.keys() != self._input_keys:
            self.unrecorded_keys.update(values.keys() - self._input_keys)
        self.append(INPUT, {c: values.get(c, _NAN) for c in columns})

    def append_timing(self, seq: int, time_s: float, arrival_s: float, done_s: float) -> None:
        """The timing row of one sample; lateness is done - arrival (spec:
        arrival to the moment the twin has simulated up to its time)."""
        self.append(TIMING, {"seq": seq, "time": time_s, "arrival_s": arrival_s, "done_s": done_s,
                             "lateness_s": done_s - arrival_s})

    def _create(self, name: str, row: Mapping[str, float]) -> _Table:
        if self._closed:
            raise RecorderError(f"recorder: {self.out_dir}: closed")
        if not name or not name.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"recorder: table name {name!r}: letters, digits, '_' and '-' only")
        if not row:
            raise ValueError(f"recorder: table {name!r}: the first row has no columns")
        ints = set()
        for key, value in row.items():
            if not isinstance(key, str) or not key:
                raise ValueError(f"recorder: table {name!r}: column name {key!r} is not a non-empty string")
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"recorder: table {name!r}: column {key!r}: {value!r} is not a number")
            if isinstance(value, (int, np.integer)):
                ints.add(key)
        directory = self.out_dir / f"{name}.parquet"
        directory.mkdir()
        _fsync_path(self.out_dir)
        entry = _Table(directory, tuple(row), frozenset(ints))
        with self._lock:
            self._tables = {**self._tables, name: entry}  # the writer iterates a snapshot
        return entry

    def _put(self, name: str, entry: _Table, values: list) -> None:
        if self._error is not None:
            raise RecorderError(f"recorder: {self.out_dir}: writing failed: {self._error}") from self._error
        if self._closed:
            raise RecorderError(f"recorder: {self.out_dir}: closed")
        with self._lock:
            buffers = entry.buffers
            try:
                for buffer, value in zip(buffers, values):
                    buffer.append(value)
            except (TypeError, OverflowError):
                n = len(buffers[-1])  # the last column was not reached: take the row back out
                for buffer in buffers:
                    del buffer[n:]
                bad = next(i for i, (b, v) in enumerate(zip(buffers, values)) if not _fits(b.typecode, v))
                raise ValueError(f"recorder: table {name!r}: column {entry.columns[bad]!r}: {values[bad]!r} "
                                 f"is not {'an int' if buffers[bad].typecode == 'q' else 'a number'}") from None

    # -- writer side ---------------------------------------------------------

    def _flush_all(self) -> None:
        with self._lock:
            tables = self._tables
            taken = {name: t.buffers for name, t in tables.items()}
            for t in tables.values():
                t.buffers = t.new_buffers()
        for name, t in tables.items():
            t.flush(taken[name], self.part_span_s)

    def _run(self) -> None:
        # Flushes on a fixed schedule, so a slow write does not push later ones back.
        next_flush = time.monotonic() + self.flush_interval_s
        try:
            while not self._stop.wait(max(0.0, next_flush - time.monotonic())):
                self._flush_all()
                next_flush = max(next_flush + self.flush_interval_s, time.monotonic())
            self._flush_all()
        except BaseException as exc:  # reported to the caller by append()/close()
            self._error = exc

    # -- shutdown ------------------------------------------------------------

    def close(self, summary: Mapping[str, Any] | None = None) -> None:
        """Flush everything, stop the writer, then write summary.json (if given;
        atomically). Idempotent. RecorderError if any write failed."""
        if not self._closed:
            self._closed = True
            self._stop.set()
            self._thread.join()
            if summary is not None:
                write_json_atomically(self.out_dir / SUMMARY_NAME, summary)
        if self._error is not None:
            raise RecorderError(f"recorder: {self.out_dir}: writing failed: {self._error}") from self._error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


# ---------------------------------------------------------------------------
# Reading

@dataclass(frozen=True, eq=False)
class Recording:
    """A recording directory, read back. gaps: steps in the input's time
    longer than 5 median periods (a stream's losses and silences), reported
    here instead of failing the read."""

    input: MachineLog
    twin: MachineLog
    timing: dict[str, np.ndarray]
    summary: dict | None
    gaps: tuple[LogGap, ...]


def read_timing(path: str | Path) -> dict[str, np.ndarray]:
    """A timing table (dataset directory or file) as numpy columns."""
    table = read_parquet_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}


def read_recording(out_dir: str | Path) -> Recording:
    """The input log, twin log, timing table and summary (None if the run
    did not shut down cleanly) of a recording directory. The logs are read
    by read_log with every rule but the gap rule, whose findings are `gaps`."""
    root = Path(out_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such recording directory")
    no_gap_rule = sys.float_info.max
    input_log = read_log(root / f"{INPUT}.parquet", max_gap_periods=no_gap_rule)
    twin_log = read_log(root / f"{TWIN}.parquet", max_gap_periods=no_gap_rule)
    timing = read_timing(root / f"{TIMING}.parquet")
    summary_path = root / SUMMARY_NAME
    summary = json.loads(summary_path.read_text(encoding="utf-8")) if summary_path.exists() else None
    return Recording(input_log, twin_log, timing, summary, find_gaps(input_log.time))
