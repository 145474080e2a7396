"""Acceptance of the calibration (issue 4) on the bundled sample recordings.

1. On each sample log, calibration lifts the FID from the ballpark's
   0.85-0.91 to >= 0.97 (both printed).
2. Calibrated on sample-01 (5 m of rope), the twin predicts the swing
   frequency of sample-02 (12 m) and sample-03 (8 m) within 1 % (the
   issue's figure; held here to the 0.5 % the README states, measured
   <= 0.19 %).
3. Killed mid-design (SIGKILL) and run again, ``grabtwin calibrate`` ends with
   the result of an uninterrupted run and executes no run twice.

Reduced but real calibrations, to keep this file near 40 s on two cores:

* Factors: the two values the swing frequency depends on -- the pendulum
  arm (grab.com_below_attachment_m) and the grab's inertia
  (grab.inertia_scale, the default band). The other mechanics factors
  (slew inertia/friction/damping, rope EA) move the swing frequencies by
  < 0.1 % over their default bands (test_other_mechanics_factors_barely_move_the_swing
  below), and the hydraulic ones are not read with ideal drives.
* Centre-of-mass band 0.8-1.6 x the datasheet's 3.23 m, not the default
  0.8-1.25 x: the recorded frequencies need an arm of ~4.7-5.2 m (the
  double-pendulum closed form fitted to the three recorded cable lengths
  gives 4.4-5.3 m for inertia scales 0.5-1.5 x), above the default band's
  4.04 m, where the FID stops at ~0.966. 1.6 x = 5.17 m keeps the centre of
  mass well inside the 7.69 m grab.
* 8-point Latin hypercube + 10 refinement evaluations, MuJoCo, 2 workers.

Why the thresholds hold with margin: the twin's tangential and radial swing
frequencies are within 0.1 % of each other (a box-shaped grab), the
recordings' differ by 1.7-1.9 %; a calibration can put both within ~1 % of
their recorded values, and with every swing component 1 % off FID =
(1 - 0.01)^2 = 0.980. The ballpark datasheet is 5-9 % off (FID 0.85-0.91).
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest
from conftest import SAMPLE_DIR, SAMPLES

from grabtwin.calibrate.calibration import run_calibration
from grabtwin.calibrate.executors import LocalProcessExecutor
from grabtwin.calibrate.factors import default_factors, factors_from_mapping
from grabtwin.calibrate.objective import ReplayObjective
from grabtwin.calibrate.store import RunStore
from grabtwin.cli import main
from grabtwin.io.datasheet import flat_values, load_datasheet, with_values
from grabtwin.twin.replay import ReplayOptions

DS = SAMPLE_DIR / "sample-01-slew90-L05.toml"  # one machine: the three datasheets are identical
OPTIONS = ReplayOptions(backend="mujoco")
SWING_FACTORS = {
    "factors": {
        "grab.com_below_attachment_m": {"low": 0.8, "high": 1.6, "relative": True},
        "grab.inertia_scale": {"low": 0.625, "high": 1.6, "relative": True, "log_scale": True},
    }
}
SWING_FACTORS_TOML = """
[factors."grab.com_below_attachment_m"]
low = 0.8
high = 1.6
relative = true

[factors."grab.inertia_scale"]
low = 0.625
high = 1.6
relative = true
log_scale = true
"""
DESIGN = {"design": "lhs", "runs": 8, "seed": 0, "refine_evaluations": 10, "refine_starts": 2}
FID_MIN = 0.97
# The README's figures (measured with this design, MuJoCo, 2 workers; the
# design and refinement are deterministic): initial FID of the ballpark
# datasheet and calibrated FID per sample.
INITIAL_FID = {"sample-01-slew90-L05": 0.8497, "sample-02-slew90-L12": 0.8965, "sample-03-luff-slew-L08": 0.8800}
CALIBRATED_FID = {"sample-01-slew90-L05": 0.9809, "sample-02-slew90-L12": 0.9722,
                  "sample-03-luff-slew-L08": 0.9842}
# Tangential swing predicted at 12 m and 8 m: measured +0.19 % (slew_dp,
# 12 m) at most; bound 0.5 %, the README's figure (2.6x).
PREDICTION_TOLERANCE = 0.005
# The radial components' offset from the recording changes with the cable
# length by at most 0.58 % (luff_piston, 12 m: -1.33 % against -1.91 % at
# 5 m); bound 1 % (1.7x).
RADIAL_OFFSET_DRIFT = 0.01
# The ballpark is 4-7 % off at 12 m and 8 m.
BALLPARK_OFF = 0.03


@pytest.fixture(scope="module")
def calibrations(tmp_path_factory):
    """Each sample log calibrated on its own: name -> (outcome, objective)."""
    ds = load_datasheet(DS)
    factors = factors_from_mapping(SWING_FACTORS, ds)
    out = {}
    with LocalProcessExecutor(2) as executor:
        for name in SAMPLES:
            objective = ReplayObjective(ds, (str(SAMPLE_DIR / f"{name}.csv"),), OPTIONS)
            store_path = tmp_path_factory.mktemp(name) / "runs.sqlite"
            with RunStore(store_path, {"acceptance": name}) as store:
                outcome = run_calibration(objective, factors, flat_values(ds), store=store, executor=executor,
                                          **DESIGN)
            out[name] = (outcome, objective)
    return out


@pytest.mark.parametrize("name", SAMPLES)
def test_calibration_reaches_fid_097_on_each_sample(calibrations, name):
    outcome, _ = calibrations[name]
    print(f"\n{name}: FID initial {outcome.initial_fid:.4f} -> calibrated {outcome.best_fid:.4f} "
          f"({outcome.runs_done} runs, {outcome.runs_failed} failed) at "
          + ", ".join(f"{k} = {v:.4g}" for k, v in outcome.best_parameters.items()))
    assert outcome.initial_fid < 0.92  # the ballpark is several % off: there is something to calibrate
    assert outcome.initial_fid == pytest.approx(INITIAL_FID[name], abs=5e-4)
    assert outcome.best_fid >= FID_MIN
    assert outcome.best_fid == pytest.approx(CALIBRATED_FID[name], abs=5e-4)
    assert outcome.runs_failed == 0


def _main_components(doc):
    """signal -> (f_real, f_sim) of the strongest-weighted recorded component."""
    out = {}
    for m in doc["logs"][0]["matches"]:
        if m["signal"] not in out or m["weight"] > out[m["signal"]][2]:
            out[m["signal"]] = (m["f_real_hz"], m["f_sim_hz"], m["weight"])
    return {s: (fr, fs) for s, (fr, fs, _) in out.items()}


@pytest.mark.parametrize("target", ["sample-02-slew90-L12", "sample-03-luff-slew-L08"])
def test_calibrated_on_5m_predicts_the_swing_at_another_cable_length(calibrations, target):
    """The swing a slew excites is tangential: slew_dp (the issue's figure) and
    grab_tangential must be predicted within 0.5 %.

    The radial swing (luff_piston, grab_radial) carries a structural offset:
    the recordings' radial swing is 1.7-1.9 % faster than the tangential one,
    the twin's box-shaped grab swings at the same frequency both ways. What
    a calibration at one length can be held to there is that the offset does
    not grow with the cable length: within 1 % of the offset at 5 m
    (measured -1.91 % / -1.82 % at 5 m, -1.33 .. -1.54 % at 12 m and 8 m)."""
    cal_outcome, cal_objective = calibrations["sample-01-slew90-L05"]
    ds = load_datasheet(DS)
    params = cal_outcome.best_parameters
    _, cal_doc = cal_objective(params)
    target_objective = calibrations[target][1]
    _, ballpark_doc = target_objective({})
    _, predicted_doc = target_objective(params)
    at_5m = _main_components(cal_doc)
    predicted = _main_components(predicted_doc)
    ballpark = _main_components(ballpark_doc)
    print(f"\ncalibrated on sample-01 (5 m) at {params}; predicting {target}:")
    for s, (f_real, f_sim) in predicted.items():
        print(f"  {s:16s} recorded {f_real:.4f} Hz  predicted {f_sim:.4f} Hz ({(f_sim / f_real - 1) * 100:+.2f} %)"
              f"  ballpark {ballpark[s][1]:.4f} Hz ({(ballpark[s][1] / f_real - 1) * 100:+.2f} %)")
    for s in ("slew_dp", "grab_tangential"):
        f_real, f_sim = predicted[s]
        assert abs(f_sim / f_real - 1.0) <= PREDICTION_TOLERANCE, s
        assert abs(ballpark[s][1] / f_real - 1.0) > BALLPARK_OFF  # the ballpark could not
    for s in ("luff_piston", "grab_radial"):
        offset_here = predicted[s][1] / predicted[s][0] - 1.0
        offset_5m = at_5m[s][1] / at_5m[s][0] - 1.0
        assert abs(offset_here - offset_5m) <= RADIAL_OFFSET_DRIFT, s
    assert with_values(ds, params)  # still a valid machine


def test_other_mechanics_factors_barely_move_the_swing():
    """Why the reduced design may leave them out: at the ends of their default
    bands, the two with the largest effect (carriage inertia, rope EA) move
    every swing frequency by < 0.1 % (measured: <= 0.06 %), against the 9 %
    the ballpark is off. (Slew friction and damping: <= 0.03 %.)"""
    ds = load_datasheet(DS)
    objective = ReplayObjective(ds, (str(SAMPLE_DIR / "sample-01-slew90-L05.csv"),), OPTIONS)
    _, base = objective({})
    f0 = _main_components(base)
    for key in ("upper_carriage.slew_inertia_kg_m2", "cable.axial_stiffness_n"):
        factor = next(f for f in default_factors(ds) if f.key == key)
        for value in (factor.low, factor.high):
            _, doc = objective({key: value})
            for s, (_, f_sim) in _main_components(doc).items():
                assert abs(f_sim / f0[s][1] - 1.0) < 1e-3, (key, value, s)


# --- kill and resume through the command ----------------------------------------
KILL_CASE = ["--backend", "mujoco", "--runs", "5", "--refine", "3", "--workers", "1"]


def _stored(store_path):
    """(phase, run_index) -> finished_utc, read without taking the writer's lock."""
    conn = sqlite3.connect(f"file:{store_path}?mode=ro", uri=True)
    try:
        return {(p, i): t for p, i, t in conn.execute("SELECT phase, run_index, finished_utc FROM runs")}
    except sqlite3.OperationalError:  # tables not created yet
        return {}
    finally:
        conn.close()


def test_killed_calibration_resumes_to_the_uninterrupted_result(tmp_path, capsys):
    factors = tmp_path / "factors.toml"
    factors.write_text(SWING_FACTORS_TOML)
    log = str(SAMPLE_DIR / "sample-01-slew90-L05.csv")
    killed_out = tmp_path / "killed"
    args = ["calibrate", str(DS), log, "--factors", str(factors), *KILL_CASE]
    proc = subprocess.Popen([sys.executable, "-m", "grabtwin.cli", *args, "--out", str(killed_out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store_path = killed_out / "runs.sqlite"
    deadline = time.monotonic() + 120.0
    try:
        # Mid-design: the initial run and two design points recorded, three to go.
        while len(_stored(store_path) if store_path.exists() else {}) < 3:
            assert proc.poll() is None, "the calibration ended before it could be killed"
            assert time.monotonic() < deadline, "no progress within 120 s"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    before = _stored(store_path)
    assert 3 <= len(before) < 1 + 5, before  # killed inside the design

    assert main([*args, "--out", str(killed_out)]) == 0
    assert f"resuming {len(before)} stored run(s)" in capsys.readouterr().out
    resumed = json.loads((killed_out / "result.json").read_text())
    after = _stored(store_path)
    # No run done twice: the runs stored before the kill are the same rows,
    # and the resumed call executed exactly the ones that were missing.
    assert {k: after[k] for k in before} == before
    assert resumed["timing"]["runs_executed_now"] == len(after) - len(before)

    reference_out = tmp_path / "reference"
    assert main([*args, "--out", str(reference_out)]) == 0
    reference = json.loads((reference_out / "result.json").read_text())
    for key in ("fid", "fid_initial", "runs", "components", "parameters", "best_run"):
        assert resumed[key] == reference[key], key
    assert set(after) == set(_stored(reference_out / "runs.sqlite"))
