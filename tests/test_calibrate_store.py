"""Run store: persistence, key guard, record rules, best()."""

from __future__ import annotations

import sqlite3

import pytest

from grabtwin.calibrate.store import RunStore, StoreError, param_hash

KEY = {"datasheet": {"grab.mass_kg": 11500.0}, "logs": ["abc"], "design": {"kind": "lhs", "runs": 4, "seed": 1}}


def test_records_survive_reopen_and_keep_values_bit_exact(tmp_path):
    path = tmp_path / "runs.sqlite"
    params = {"a": 0.1 + 0.2, "b": 1.0e-12 / 3.0}
    with RunStore(path, KEY) as store:
        store.record("initial", 0, params, fid=0.5, components={"per_log": [0.4, 0.6]}, wall_time_s=1.5)
        store.record("doe", 0, {"a": 1.0, "b": 2.0}, status="failed", error="Traceback: boom", wall_time_s=0.1)
        store.record("doe", 1, {"a": 2.0, "b": 2.0}, fid=0.75, components=None)
    with RunStore(path, dict(KEY)) as store:
        runs = store.completed_runs()
        assert [(r.phase, r.run_index, r.status) for r in runs] == [
            ("initial", 0, "ok"),
            ("doe", 0, "failed"),
            ("doe", 1, "ok"),
        ]
        assert runs[0].parameters == params  # float64 round trip is exact
        assert runs[0].param_hash == param_hash(params)
        assert runs[0].components == {"per_log": [0.4, 0.6]}
        assert runs[1].error == "Traceback: boom" and runs[1].fid is None
        assert store.find(params).phase == "initial"
        assert store.count() == 3 and store.count("doe", "failed") == 1
        # best(): ok runs only, highest FID first.
        assert [(r.phase, r.fid) for r in store.best(5)] == [("doe", 0.75), ("initial", 0.5)]
        assert [r.fid for r in store.best(5, phase="doe")] == [0.75]


def test_other_key_is_refused_unless_starting_over(tmp_path):
    path = tmp_path / "runs.sqlite"
    with RunStore(path, KEY) as store:
        store.record("doe", 0, {"a": 1.0}, fid=0.5)
    other = {**KEY, "design": {"kind": "lhs", "runs": 8, "seed": 1}}
    with pytest.raises(StoreError) as info:
        RunStore(path, other)
    message = str(info.value)
    assert str(path) in message and "refusing to mix designs" in message
    assert "differing entries: design" in message and "1 runs" in message
    # The refused open left the store untouched and unlocked.
    with RunStore(path, KEY) as store:
        assert store.count() == 1
    with RunStore(path, other, start_over=True) as store:
        assert store.count() == 0
        assert store.key == other
    with pytest.raises(StoreError, match="different calibration"):
        RunStore(path, KEY)


def test_a_run_is_recorded_once_and_records_are_validated(tmp_path):
    with RunStore(tmp_path / "runs.sqlite", KEY) as store:
        store.record("doe", 3, {"a": 1.0}, fid=0.1)
        with pytest.raises(StoreError, match="already recorded"):
            store.record("doe", 3, {"a": 1.0}, fid=0.1)
        with pytest.raises(StoreError, match="finite fid"):
            store.record("doe", 4, {"a": 1.0}, fid=float("nan"))
        with pytest.raises(StoreError, match="needs its error text"):
            store.record("doe", 4, {"a": 1.0}, status="failed")
        with pytest.raises(StoreError, match="phase must be"):
            store.record("warmup", 0, {"a": 1.0}, fid=0.1)
        with pytest.raises(StoreError, match="not JSON-able"):
            store.record("doe", 4, {"a": 1.0}, fid=0.1, components={"x": object()})
        assert store.count() == 1


def test_second_writer_is_refused(tmp_path):
    path = tmp_path / "runs.sqlite"
    with RunStore(path, KEY):
        with pytest.raises(StoreError, match="open in another process"):
            RunStore(path, KEY)
    RunStore(path, KEY).close()  # released on close


def test_wal_mode_and_not_a_store(tmp_path):
    path = tmp_path / "runs.sqlite"
    with RunStore(path, KEY) as store:
        store.record("doe", 0, {"a": 1.0}, fid=0.2)
        # Readers (a progress monitor) see committed runs while the writer is open.
        reader = sqlite3.connect(path)
        assert reader.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert reader.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 1
        reader.close()
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not a database at all, just text" * 100)
    with pytest.raises(StoreError, match="not a usable run store"):
        RunStore(junk, KEY)
    with pytest.raises(StoreError, match="not JSON-able"):
        RunStore(tmp_path / "x.sqlite", {"bad": object()})
