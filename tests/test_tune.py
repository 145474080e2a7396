"""``grabtwin tune``: the damping controller tuned in the full twin,
resumable after a SIGKILL without running an evaluation twice.

One short tune (the sample machine at 5 m, the textbook gains and 3 design
points + 2 Nelder-Mead evaluations, a 20 deg slew judged one swing period
after the residual's start: 21 closed-loop runs with the baselines) is run twice side by side:
once uninterrupted (the reference) and once killed during its refinement
and resumed with the same command. Every evaluation is deterministic (the
pressure noise is seeded; the twin gives the same columns bit for bit in
another process, measured), so the two must agree exactly: no tolerance.
"""

from __future__ import annotations

import csv
import json
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import pytest

from grabtwin.assist.closed_loop import SlewManoeuvre
from grabtwin.assist.damping import DampingController
from grabtwin.assist.tune import TuneInputError, tune
from grabtwin.assist.tune_command import main
from grabtwin.io.datasheet import load_datasheet

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = Path(str(resources.files("grabtwin") / "data" / "sample" / "sample-01-slew90-L05.toml"))
SHORT = ["--cable-length", "5:5:1", "--runs", "3", "--refine", "2", "--manoeuvre", "20:1"]
SHORT_API = dict(cable_lengths="5:5:1", runs=3, refine=2, manoeuvre=SlewManoeuvre(angle_deg=20.0, after_stop_periods=1.0))
TOTAL = 1 + 1 + 3 + 2 + 14  # uncontrolled, textbook, design, refinement, baselines (damping at 0 is the tuned run itself)
LIMIT_S = 300  # per command: a stuck process fails the test instead of hanging it


def _command(out: Path) -> list[str]:
    return [sys.executable, "-m", "grabtwin.assist.tune_command", str(SAMPLE), "--out", str(out), *SHORT]


def _count(store: Path, where: str = "") -> int:
    """Rows in a run store another process may be writing (0 before it exists)."""
    if not store.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=5.0) as conn:
            return int(conn.execute(f"SELECT COUNT(*) FROM runs {where}").fetchone()[0])
    except sqlite3.OperationalError:  # the tables are not created yet
        return 0


def _rows(store: Path) -> list[tuple]:
    with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as conn:
        return conn.execute("SELECT phase, run_index, param_hash, status, fid, components FROM runs "
                            "ORDER BY phase, run_index").fetchall()


@dataclass
class Tunes:
    reference: Path
    resumed: Path
    rows_at_kill: int
    refine_rows_at_kill: int
    resumed_stdout: str
    reference_stderr: str


@pytest.fixture(scope="module")
def tunes(tmp_path_factory) -> Tunes:
    base = tmp_path_factory.mktemp("tune")
    reference_dir, resumed_dir = base / "reference", base / "resumed"
    # The reference runs alongside the interrupted one (the machine's two cores).
    reference = subprocess.Popen(_command(reference_dir), cwd=ROOT, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
    try:
        victim = subprocess.Popen(_command(resumed_dir), cwd=ROOT, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)
        store = resumed_dir / "runs.sqlite"
        deadline = time.monotonic() + LIMIT_S
        # Killed once the refinement has recorded its first point: the design
        # is done, the refinement half done, the baselines not started.
        while _count(store, "WHERE phase = 'refine'") < 1:
            if victim.poll() is not None:
                pytest.fail(f"the tune ended (status {victim.returncode}) before it could be killed: "
                            f"{victim.stderr.read()}")
            if time.monotonic() > deadline:
                victim.kill()
                pytest.fail("no refinement run in the store in time")
            time.sleep(0.02)
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=30)
        victim.stderr.close()
        assert victim.returncode == -signal.SIGKILL
        rows_at_kill, refine_rows = _count(store), _count(store, "WHERE phase = 'refine'")
        resumed = subprocess.run(_command(resumed_dir), cwd=ROOT, capture_output=True, text=True, timeout=LIMIT_S)
        assert resumed.returncode == 0, resumed.stderr
        _, reference_err = reference.communicate(timeout=LIMIT_S)
        assert reference.returncode == 0, reference_err
    finally:
        if reference.poll() is None:
            reference.kill()
            reference.wait()
    return Tunes(reference_dir, resumed_dir, rows_at_kill, refine_rows, resumed.stdout, reference_err)


def test_a_killed_tune_resumed_gives_the_uninterrupted_result_running_nothing_twice(tunes):
    ref, res = tunes.reference, tunes.resumed
    # Killed mid-way: the design done, part of the refinement, no baseline.
    assert 1 + 1 + 3 + 1 <= tunes.rows_at_kill < TOTAL and tunes.refine_rows_at_kill >= 1
    # The same result: the same gains and cost, the same baselines, bit for bit.
    for name in ("gains.csv", "baselines.csv", "damping.toml"):
        assert (res / name).read_text() == (ref / name).read_text(), name
    ref_json, res_json = (json.loads((d / "tune.json").read_text()) for d in (ref, res))
    assert res_json["lengths"] == ref_json["lengths"]
    # ... made of the same evaluations: every row of the stores alike.
    assert _rows(res / "runs.sqlite") == _rows(ref / "runs.sqlite")
    # No evaluation ran twice: the resumed tune ran exactly what the killed
    # one had not recorded, and found the rest in the store.
    assert {k: ref_json["evaluations"][k] for k in ("total", "done", "skipped", "failed")} == \
        {"total": TOTAL, "done": TOTAL, "skipped": 0, "failed": 0}
    assert res_json["evaluations"]["total"] == TOTAL
    assert res_json["evaluations"]["skipped"] == tunes.rows_at_kill
    assert res_json["evaluations"]["done"] == TOTAL - tunes.rows_at_kill
    assert _count(res / "runs.sqlite") == TOTAL
    # Its progress lines are one per evaluation it ran; the table is printed.
    assert "| cable [m] |" in tunes.resumed_stdout and "| 5 |" in tunes.resumed_stdout
    assert f"{TOTAL - tunes.rows_at_kill} evaluation(s) run, {tunes.rows_at_kill} found in the store" \
        in tunes.resumed_stdout


def test_rerunning_a_finished_tune_evaluates_nothing(tunes, tmp_path):
    again = tmp_path / "again"
    shutil.copytree(tunes.reference, again, ignore=shutil.ignore_patterns("*.lock"))
    result = tune(SAMPLE, again, **SHORT_API)
    assert (result.evaluations, result.evaluations_done, result.evaluations_skipped) == (TOTAL, 0, TOTAL)
    assert result.result["lengths"] == json.loads((tunes.reference / "tune.json").read_text())["lengths"]
    assert (again / "gains.csv").read_text() == (tunes.reference / "gains.csv").read_text()
    for name in ("decay.png", "decay_L5m.png"):
        assert (again / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_damping_file_loads_with_the_gains_of_gains_csv(tunes):
    controller = DampingController.from_file(tunes.reference / "damping.toml")
    with (tunes.reference / "gains.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [g.cable_length_m for g in controller.settings.schedule] == [float(r["cable_length"]) for r in rows] \
        == [5.0]
    for g, row in zip(controller.settings.schedule, rows):
        # Written from the same floats (shortest round-trip repr in both): equal, not close.
        assert (g.damping_ratio, g.frequency_ratio, g.pole_ratio) == \
            (float(row["damping_ratio"]), float(row["frequency_ratio"]), float(row["pole_ratio"]))
    # It refers to the copy of the datasheet beside it: the machine tuned.
    assert controller.datasheet == load_datasheet(SAMPLE)
    # The tuned controller beats the uncontrolled slew (the cost is its
    # residual ratio plus penalties; the uncontrolled run's is >= 1).
    row = rows[0]
    assert float(row["residual_ratio"]) < 0.1 and float(row["cost"]) < float(row["residual_ratio"]) + 5.0


def test_a_cable_length_outside_the_datasheet_is_refused_naming_the_option(tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(SAMPLE), "--out", str(out), "--cable-length", "0.5:40:3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("grabtwin tune: error: --cable-length 0.5 m: outside the datasheet's [cable] "
                          "length_min_m..length_max_m = 1..100 m"), err
    assert len(err.splitlines()) == 1 and not out.exists()  # refused before anything ran or was written
    with pytest.raises(TuneInputError, match=r"^cable_lengths 150 m: outside .* = 1\.\.100 m"):
        tune(SAMPLE, out, cable_lengths=[5.0, 150.0])
    assert main([str(SAMPLE), "--out", str(out), "--cable-length", "5:40"]) == 2
    assert "--cable-length '5:40': expected MIN:MAX:N" in capsys.readouterr().err
