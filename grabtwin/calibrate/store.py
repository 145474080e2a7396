"""Resumable run store of one calibration (SQLite).

One file holds one calibration: a header row with the calibration key (a
JSON-able dict of everything that determines the results, given by the
caller) and one row per finished evaluation. Every row is committed on its
own as soon as the evaluation finishes (WAL journal, synchronous=FULL), so a
process killed mid-design loses at most the evaluations that were still
running; a rerun reads what is there and executes only what is missing.

Only the process that owns the store writes to it; worker processes return
results to it. A lock file next to the store refuses a second concurrent
writer, which would otherwise execute the same missing runs twice.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import sqlite3
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:  # POSIX only; elsewhere the concurrent-writer guard is skipped.
    import fcntl
except ImportError:  # pragma: no cover - non-POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = ["PHASES", "RunRecord", "RunStore", "StoreError", "canonical_json", "key_hash", "param_hash"]

# 'initial' is the objective at the datasheet's ballpark values (the reference
# the calibration must beat); 'doe' the design; 'refine' the optimiser's points.
PHASES = ("initial", "doe", "refine")
_SCHEMA_VERSION = 1
_PHASE_ORDER_SQL = "CASE phase WHEN 'initial' THEN 0 WHEN 'doe' THEN 1 ELSE 2 END"


class StoreError(RuntimeError):
    """The run store cannot be used as asked (mismatching key, corrupt file, double record, ...)."""


def canonical_json(value: Any) -> str:
    """Deterministic JSON (sorted keys, no whitespace, shortest float repr) used for hashing."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def key_hash(key: Mapping[str, Any]) -> str:
    return hashlib.sha256(canonical_json(dict(key)).encode("utf-8")).hexdigest()


def param_hash(parameters: Mapping[str, float]) -> str:
    """Identity of a parameter set: equal iff every value is bit-for-bit equal (floats round-trip JSON)."""
    return hashlib.sha256(canonical_json({k: float(v) for k, v in parameters.items()}).encode()).hexdigest()


@dataclass(frozen=True)
class RunRecord:
    phase: str
    run_index: int
    parameters: dict[str, float]
    param_hash: str
    status: str  # 'ok' | 'failed'
    fid: float | None
    components: Any
    error: str | None
    wall_time_s: float | None
    finished_utc: str


_SCHEMA = """
CREATE TABLE IF NOT EXISTS calibration (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    schema_version INTEGER NOT NULL,
    key_hash TEXT NOT NULL,
    key_json TEXT NOT NULL,
    created_utc TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    phase TEXT NOT NULL CHECK (phase IN ('initial', 'doe', 'refine')),
    run_index INTEGER NOT NULL CHECK (run_index >= 0),
    param_hash TEXT NOT NULL,
    parameters TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    fid REAL,
    components TEXT,
    error TEXT,
    wall_time_s REAL,
    finished_utc TEXT NOT NULL,
    PRIMARY KEY (phase, run_index)
);
CREATE INDEX IF NOT EXISTS runs_by_param_hash ON runs (param_hash);
CREATE TABLE IF NOT EXISTS meta (
    name TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
"""

_COLUMNS = "phase, run_index, parameters, param_hash, status, fid, components, error, wall_time_s, finished_utc"


def _utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def _key_differences(stored: Mapping[str, Any], requested: Mapping[str, Any]) -> list[str]:
    names = sorted(set(stored) | set(requested))
    return [n for n in names if canonical_json(stored.get(n)) != canonical_json(requested.get(n))]


class RunStore:
    """SQLite store of one calibration's evaluations; see the module docstring."""

    def __init__(self, path: str | Path, key: Mapping[str, Any], *, start_over: bool = False) -> None:
        self.path = Path(path)
        try:
            self.key: dict[str, Any] = json.loads(canonical_json(dict(key)))
        except (TypeError, ValueError) as exc:
            raise StoreError(f"{self.path}: calibration key is not JSON-able: {exc}") from None
        self.key_hash = key_hash(self.key)
        self._conn: sqlite3.Connection | None = None
        self._lock_fh = self._acquire_lock()
        try:
            self._conn = self._connect()
            self._init_header(start_over)
        except BaseException:
            self.close()
            raise

    # -- opening -------------------------------------------------------------
    def _acquire_lock(self):
        if fcntl is None:  # pragma: no cover - non-POSIX
            return None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(f"{self.path}.lock", "a+")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            raise StoreError(
                f"{self.path}: run store is open in another process; "
                "two calibrations writing one store would execute the same runs twice"
            ) from None
        # The lock dies with the process (even on SIGKILL), so a killed run never blocks its resume.
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        return fh

    def _release_lock(self) -> None:
        if self._lock_fh is not None:
            self._lock_fh.close()
            self._lock_fh = None

    def _connect(self) -> sqlite3.Connection:
        try:
            # Autocommit mode: each INSERT is its own durable transaction.
            conn = sqlite3.connect(self.path, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
            conn.executescript(_SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{self.path}: not a usable run store: {exc}") from None
        return conn

    def _init_header(self, start_over: bool) -> None:
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            row = conn.execute("SELECT schema_version, key_hash, key_json FROM calibration WHERE id = 1").fetchone()
            if row is not None and not start_over:
                version, stored_hash, stored_json = row
                if version != _SCHEMA_VERSION:
                    raise StoreError(
                        f"{self.path}: run store schema version {version}, this code reads {_SCHEMA_VERSION}"
                    )
                if stored_hash != self.key_hash:
                    stored_key = json.loads(stored_json)
                    n_runs = conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
                    differing = _key_differences(stored_key, self.key)
                    raise StoreError(
                        f"{self.path}: run store belongs to a different calibration "
                        f"(key {stored_hash[:12]}, requested {self.key_hash[:12]}; differing entries: "
                        f"{', '.join(differing) or '(none at top level)'}); refusing to mix designs. "
                        f"Start over (discarding its {n_runs} runs) or use another store file."
                    )
            elif row is None and not start_over and conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0]:
                raise StoreError(f"{self.path}: run store has runs but no calibration header (corrupt)")
            else:
                conn.execute("DELETE FROM runs")
                conn.execute("DELETE FROM meta")
                conn.execute(
                    "INSERT OR REPLACE INTO calibration (id, schema_version, key_hash, key_json, created_utc) "
                    "VALUES (1, ?, ?, ?, ?)",
                    (_SCHEMA_VERSION, self.key_hash, canonical_json(self.key), _utc_now()),
                )
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise

    # -- writing -------------------------------------------------------------
    def record(
        self,
        phase: str,
        run_index: int,
        parameters: Mapping[str, float],
        *,
        status: str = "ok",
        fid: float | None = None,
        components: Any = None,
        error: str | None = None,
        wall_time_s: float | None = None,
    ) -> RunRecord:
        """Commit one finished evaluation; a (phase, run_index) can be recorded once only."""
        where = f"{self.path}: run {phase}/{run_index}"
        if phase not in PHASES:
            raise StoreError(f"{where}: phase must be one of {PHASES}")
        if isinstance(run_index, bool) or not isinstance(run_index, int) or run_index < 0:
            raise StoreError(f"{where}: run_index must be an integer >= 0")
        if status == "ok":
            if fid is None or not math.isfinite(fid) or error is not None:
                raise StoreError(f"{where}: an ok run needs a finite fid and no error (fid={fid!r})")
        elif status == "failed":
            if not error:
                raise StoreError(f"{where}: a failed run needs its error text")
        else:
            raise StoreError(f"{where}: status must be 'ok' or 'failed', got {status!r}")
        params = {k: float(v) for k, v in parameters.items()}
        try:
            components_json = None if components is None else json.dumps(components, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise StoreError(f"{where}: components are not JSON-able: {exc}") from None
        rec = RunRecord(
            phase=phase,
            run_index=run_index,
            parameters=params,
            param_hash=param_hash(params),
            status=status,
            fid=None if fid is None else float(fid),
            components=None if components_json is None else json.loads(components_json),
            error=error,
            wall_time_s=None if wall_time_s is None else float(wall_time_s),
            finished_utc=_utc_now(),
        )
        try:
            self._conn.execute(
                f"INSERT INTO runs ({_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    rec.phase,
                    rec.run_index,
                    canonical_json(params),
                    rec.param_hash,
                    rec.status,
                    rec.fid,
                    components_json,
                    rec.error,
                    rec.wall_time_s,
                    rec.finished_utc,
                ),
            )
        except sqlite3.IntegrityError:
            raise StoreError(f"{where}: already recorded; a run is never recorded twice") from None
        return rec

    def set_meta(self, name: str, value: str) -> None:
        self._conn.execute("INSERT OR REPLACE INTO meta (name, value) VALUES (?, ?)", (name, value))

    def get_meta(self, name: str) -> str | None:
        row = self._conn.execute("SELECT value FROM meta WHERE name = ?", (name,)).fetchone()
        return None if row is None else row[0]

    # -- reading -------------------------------------------------------------
    @staticmethod
    def _to_record(row: tuple) -> RunRecord:
        phase, run_index, parameters, p_hash, status, fid, components, error, wall, finished = row
        return RunRecord(
            phase=phase,
            run_index=run_index,
            parameters=json.loads(parameters),
            param_hash=p_hash,
            status=status,
            fid=fid,
            components=None if components is None else json.loads(components),
            error=error,
            wall_time_s=wall,
            finished_utc=finished,
        )

    def completed_runs(self, phase: str | None = None) -> list[RunRecord]:
        """Every recorded run (ok and failed), ordered by phase then run index."""
        sql = f"SELECT {_COLUMNS} FROM runs"
        args: tuple = ()
        if phase is not None:
            sql += " WHERE phase = ?"
            args = (phase,)
        sql += f" ORDER BY {_PHASE_ORDER_SQL}, run_index"
        return [self._to_record(r) for r in self._conn.execute(sql, args)]

    def get(self, phase: str, run_index: int) -> RunRecord | None:
        row = self._conn.execute(
            f"SELECT {_COLUMNS} FROM runs WHERE phase = ? AND run_index = ?", (phase, run_index)
        ).fetchone()
        return None if row is None else self._to_record(row)

    def find(self, parameters: Mapping[str, float]) -> RunRecord | None:
        """A recorded run at exactly these parameters (first by phase, index), or None."""
        row = self._conn.execute(
            f"SELECT {_COLUMNS} FROM runs WHERE param_hash = ? ORDER BY {_PHASE_ORDER_SQL}, run_index LIMIT 1",
            (param_hash(parameters),),
        ).fetchone()
        return None if row is None else self._to_record(row)

    def best(self, n: int = 1, phase: str | None = None) -> list[RunRecord]:
        """The n ok runs of highest FID; ties broken by phase then run index (deterministic)."""
        sql = f"SELECT {_COLUMNS} FROM runs WHERE status = 'ok'"
        args: tuple = ()
        if phase is not None:
            sql += " AND phase = ?"
            args = (phase,)
        sql += f" ORDER BY fid DESC, {_PHASE_ORDER_SQL}, run_index LIMIT ?"
        return [self._to_record(r) for r in self._conn.execute(sql, (*args, int(n)))]

    def count(self, phase: str | None = None, status: str | None = None) -> int:
        sql, args = "SELECT COUNT(*) FROM runs WHERE 1 = 1", []
        if phase is not None:
            sql += " AND phase = ?"
            args.append(phase)
        if status is not None:
            sql += " AND status = ?"
            args.append(status)
        return int(self._conn.execute(sql, args).fetchone()[0])

    # -- lifetime ------------------------------------------------------------
    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        self._release_lock()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
