"""The live recording (docs/spec/live-stream.md, "Recording"): Parquet dataset
directories rewritten atomically, read back by read_log, and what survives
kill -9."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from conftest import ready_line
from grabtwin.io.machine_log import LogDropoutWarning, LogError, read_log
from grabtwin.live.protocol import Sample
from grabtwin.live.recorder import (
    INPUT,
    SUMMARY_NAME,
    TIMING,
    TIMING_COLUMNS,
    TWIN,
    Recorder,
    RecorderError,
    RecordingExists,
    read_recording,
    read_timing,
    write_json_atomically,
)

ROOT = Path(__file__).resolve().parents[1]


def wait_for(condition, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.01)
    pytest.fail(f"{what} not within {timeout_s} s")


def input_row(k: int) -> dict[str, float]:
    # Values that do not survive a decimal round trip, and a dropout.
    return {"time": 0.01 * k + 1e-13, "slew_angle": math.sin(k) / 3, "luff_angle": 1.1 + k * 1e-17,
            "cable_length": 5.0 + math.pi * 1e-3 * k, "slew_rate": math.cos(k) / 7,
            "p_slew_a": math.nan if k % 17 == 3 else 1.5e6 + k / 3}


def twin_row(k: int) -> dict[str, float]:
    row = input_row(k)
    del row["p_slew_a"], row["slew_rate"]
    return {**row, "grab_x": 9.5 + k / 11, "swing_tangential": 1e-3 * math.sin(k / 9)}


def columns_of(rows: list[dict]) -> dict[str, np.ndarray]:
    return {name: np.array([r[name] for r in rows]) for name in rows[0]}


def record(out: Path, n: int, **options) -> None:
    with Recorder(out, **options) as recorder:
        for k in range(n):
            recorder.append(INPUT, input_row(k))
            recorder.append(TWIN, twin_row(k))
            recorder.append_timing(k, input_row(k)["time"], 0.5 + k, 0.5 + k + 1e-4 * (k % 5))
        recorder.close({"accepted": n, "lateness_p99": math.nan})


@pytest.mark.filterwarnings("ignore::grabtwin.io.machine_log.LogDropoutWarning")
def test_rows_round_trip_bit_exactly(tmp_path):
    n = 500
    record(tmp_path / "rec", n)
    for table, make in ((INPUT, input_row), (TWIN, twin_row)):
        expected = columns_of([make(k) for k in range(n)])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            log = read_log(tmp_path / "rec" / f"{table}.parquet")
        # NaN was written as null: the log's dropout, reported as one.
        assert [w.category for w in caught] == ([LogDropoutWarning] if table == INPUT else [])
        assert list(log.columns) == list(expected)
        for name, values in expected.items():
            np.testing.assert_array_equal(log[name], values, strict=True)  # NaN == NaN, exact bits otherwise
    rec = read_recording(tmp_path / "rec")
    assert rec.input.n_samples == rec.twin.n_samples == n and rec.gaps == ()
    assert list(rec.timing) == list(TIMING_COLUMNS) and rec.timing["seq"].dtype == np.int64
    np.testing.assert_array_equal(rec.timing["seq"], np.arange(n))
    assert rec.timing["lateness_s"][7] == rec.timing["done_s"][7] - rec.timing["arrival_s"][7]
    assert rec.summary == {"accepted": n, "lateness_p99": None}
    assert rec.input.dropouts["p_slew_a"].tolist() == [k for k in range(n) if k % 17 == 3]


def test_flush_happens_within_the_interval(tmp_path):
    recorder = Recorder(tmp_path / "rec", flush_interval_s=0.2)
    try:
        for k in range(10):
            recorder.append(INPUT, input_row(k))
        t0 = time.monotonic()
        part = tmp_path / "rec" / "input.parquet" / "part-000000.parquet"
        wait_for(part.exists, 2.0, "the first flush")
        assert time.monotonic() - t0 < 1.0  # well inside the interval plus one write
        assert pq.read_table(part).num_rows == 10
        for k in range(10, 25):
            recorder.append(INPUT, input_row(k))
        wait_for(lambda: pq.read_table(part).num_rows == 25, 2.0, "the second flush")
    finally:
        recorder.close()


def test_parts_roll_over_and_read_as_one_log(tmp_path):
    out = tmp_path / "rec"
    with Recorder(out, flush_interval_s=0.05, part_span_s=0.15) as recorder:
        for k in range(400):
            recorder.append(TWIN, twin_row(k))
            if k % 40 == 39:
                time.sleep(0.06)
    parts = sorted((out / "twin.parquet").iterdir())
    assert len(parts) >= 3 and all(p.suffix == ".parquet" for p in parts)
    assert [p.name for p in parts] == [f"part-{i:06d}.parquet" for i in range(len(parts))]
    sizes = [pq.read_table(p).num_rows for p in parts]  # every part is a whole file
    assert sum(sizes) == 400 and min(sizes) > 0
    log = read_log(out / "twin.parquet")
    for name, values in columns_of([twin_row(k) for k in range(400)]).items():
        np.testing.assert_array_equal(log[name], values, strict=True)
    assert not (out / SUMMARY_NAME).exists()  # closed without a summary


KILL_CHILD = r"""
import math, sys, time
from grabtwin.live.recorder import Recorder
recorder = Recorder(sys.argv[1])
k = 0
while True:
    now = time.monotonic()  # system-wide: the parent's clock too
    t = 0.002 * k
    recorder.append("input", {"time": t, "slew_angle": math.sin(k), "luff_angle": 1.0, "cable_length": 5.0})
    recorder.append_timing(k, t, now, now)
    if k == 0:
        print("started", flush=True)
    k += 1
    time.sleep(0.002)
"""


def test_a_killed_recorder_leaves_every_row_older_than_a_second(tmp_path):
    out = tmp_path / "rec"
    child = subprocess.Popen([sys.executable, "-c", KILL_CHILD, str(out)], cwd=ROOT,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert ready_line(child).strip() == "started"
        time.sleep(2.7)
        killed_at = time.monotonic()  # CLOCK_MONOTONIC: the child's clock too
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    log = read_log(out / "input.parquet")
    timing = read_timing(out / "timing.parquet")
    # Rows are contiguous from the first, and the newest is under the flush
    # interval (1 s) plus one write old.
    n = timing["seq"].size
    np.testing.assert_array_equal(timing["seq"], np.arange(n))
    assert n > 100 and killed_at - timing["arrival_s"][-1] < 1.5, killed_at - timing["arrival_s"][-1]
    # A flush may fall between a row's two appends: the input may lead by one.
    assert log.n_samples in (n, n + 1)
    np.testing.assert_array_equal(log["slew_angle"], np.sin(np.arange(log.n_samples)))
    np.testing.assert_array_equal(log.time, 0.002 * np.arange(log.n_samples))


def test_summary_is_written_atomically(tmp_path):
    path = tmp_path / "summary.json"
    write_json_atomically(path, {"lateness": [0.001, math.inf], "accepted": np.int64(3)})
    assert json.loads(path.read_text()) == {"lateness": [0.001, None], "accepted": 3}
    before = path.read_bytes()
    with pytest.raises(TypeError):
        write_json_atomically(path, {"bad": object()})  # fails half-way through the dump
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json", "summary.json.tmp"]


def test_summary_is_absent_until_close(tmp_path):
    recorder = Recorder(tmp_path / "rec", flush_interval_s=0.05)
    recorder.append(INPUT, input_row(0))
    time.sleep(0.1)
    assert not (tmp_path / "rec" / SUMMARY_NAME).exists()
    recorder.close({"accepted": 1})
    recorder.close({"accepted": 2})  # idempotent: the first summary stays
    assert json.loads((tmp_path / "rec" / SUMMARY_NAME).read_text()) == {"accepted": 1}


def test_samples_are_recorded_with_the_first_samples_columns(tmp_path):
    def sample(seq, **extra):
        values = {"time": float(seq), "slew_angle": 0.1, "luff_angle": 1.0, "cable_length": 5.0, **extra}
        return Sample(seq, float(seq), values)

    out = tmp_path / "rec"
    with Recorder(out) as recorder:
        recorder.append_sample(sample(0, p_slew_b=2e6, slew_rate=0.5))
        recorder.append_sample(sample(1, slew_rate=0.25))                     # p_slew_b missing: a dropout
        recorder.append_sample(sample(2, p_slew_b=3e6, slew_rate=0.0, grab_x=1.0))  # grab_x not recorded
        assert recorder.unrecorded_keys == {"grab_x"}
    with pytest.warns(UserWarning, match="p_slew_b"):
        log = read_log(out / "input.parquet")
    assert list(log.columns) == ["time", "slew_angle", "slew_rate", "luff_angle", "cable_length", "p_slew_b"]
    np.testing.assert_array_equal(log["p_slew_b"], [2e6, np.nan, 3e6])


def test_a_row_with_other_keys_is_refused(tmp_path):
    with Recorder(tmp_path / "rec") as recorder:
        recorder.append(TIMING, {"seq": 0, "time": 0.0})
        with pytest.raises(ValueError, match=r"table 'timing': row keys \['seq'\] differ"):
            recorder.append(TIMING, {"seq": 1})
        with pytest.raises(ValueError, match="differ"):
            recorder.append(TIMING, {"seq": 1, "time": 1.0, "extra": 2.0})
        with pytest.raises(ValueError, match="column 'seq': 1.5 is not an int"):
            recorder.append(TIMING, {"seq": 1.5, "time": 1.0})
        with pytest.raises(ValueError, match="column 'time': None is not a number"):
            recorder.append(TIMING, {"seq": 1, "time": None})
        recorder.append(TIMING, {"seq": 2, "time": 2.0})  # the refused rows left nothing behind
        with pytest.raises(ValueError, match="'x': 'a' is not a number"):
            recorder.append("other", {"x": "a"})
        with pytest.raises(ValueError, match="table name"):
            recorder.append("../evil", {"x": 1.0})
    timing = read_timing(tmp_path / "rec" / "timing.parquet")
    assert timing["seq"].tolist() == [0, 2] and timing["time"].tolist() == [0.0, 2.0]


def test_an_existing_recording_is_never_overwritten(tmp_path):
    record(tmp_path / "rec", 3)
    with pytest.raises(RecordingExists, match="already holds a recording"):
        Recorder(tmp_path / "rec")


def test_a_failed_write_is_reported(tmp_path):
    recorder = Recorder(tmp_path / "rec", flush_interval_s=0.05)
    recorder.append(TWIN, twin_row(0))
    wait_for((tmp_path / "rec" / "twin.parquet" / "part-000000.parquet").exists, 2.0, "the first flush")
    shutil.rmtree(tmp_path / "rec" / "twin.parquet")
    recorder.append(TWIN, twin_row(1))
    with pytest.raises(RecorderError, match="writing failed"):
        wait_for(lambda: recorder.append(TWIN, twin_row(2)) and False, 2.0, "the error")
    with pytest.raises(RecorderError):
        recorder.close()


def test_a_recording_with_a_silence_reports_the_gap(tmp_path):
    out = tmp_path / "rec"
    times = [0.0, 0.01, 0.02, 0.03, 0.04, 2.0, 2.01, 2.02]
    with Recorder(out) as recorder:
        for k, t in enumerate(times):
            recorder.append(INPUT, {"time": t, "slew_angle": 0.0, "luff_angle": 1.0, "cable_length": 5.0})
            recorder.append(TWIN, {"time": t, "slew_angle": 0.0, "luff_angle": 1.0, "cable_length": 5.0})
            recorder.append_timing(k, t, t, t)
    with pytest.raises(LogError, match="gap"):
        read_log(out / "input.parquet")  # the log rule stands for read_log
    rec = read_recording(out)
    assert [(g.t_before_s, g.t_after_s) for g in rec.gaps] == [(0.04, 2.0)] and rec.summary is None


# --- read_log on dataset directories ------------------------------------------

def test_an_empty_dataset_directory_is_a_clear_error(tmp_path):
    (tmp_path / "x.parquet").mkdir()
    (tmp_path / "x.parquet" / "part-000000.parquet.tmp").write_bytes(b"half")
    with pytest.raises(LogError, match=r"x\.parquet: Parquet dataset directory without parts"):
        read_log(tmp_path / "x.parquet")


def test_dataset_parts_are_validated_like_one_file(tmp_path):
    d = tmp_path / "x.parquet"
    d.mkdir()
    t = np.arange(6) * 0.01
    base = {"time": t, "slew_angle": t, "luff_angle": np.ones(6), "cable_length": np.full(6, 5.0)}
    pq.write_table(pa.table({k: v[:3] for k, v in base.items()}), d / "part-000000.parquet")
    bad = {k: v[3:] for k, v in base.items()}
    bad["cable_length"] = np.array([5.0, np.inf, 5.0])
    pq.write_table(pa.table(bad), d / "part-000001.parquet")
    with pytest.raises(LogError, match=r"^" + str(d).replace(".", r"\.") + r": column 'cable_length' row 5: non-finite"):
        read_log(d)
    pq.write_table(pa.table({k: v[3:] for k, v in base.items() if k != "slew_angle"}), d / "part-000001.parquet")
    with pytest.raises(LogError, match=r"part part-000001\.parquet: columns .* differ from the first part's"):
        read_log(d)
    (d / "part-000001.parquet").write_bytes(b"not parquet")
    with pytest.raises(LogError, match=r"part part-000001\.parquet: not a readable Parquet file"):
        read_log(d)
    os.remove(d / "part-000001.parquet")
    assert read_log(d).n_samples == 3
