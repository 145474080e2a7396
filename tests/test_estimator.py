"""The soft sensor (grabtwin.assist.estimator, ``grabtwin estimate``): what it
reads, that it is causal, how close it comes to the commissioning sensors on
logs it was not fitted to, and how it copes with bad pressures.

The twin is fitted to sample-01 (tests/fixtures/sample-01-calibrated.toml,
the README's main job) and the estimate checked on sample-02 and sample-03:
the fit saw neither. The tolerances are the figures measured here with a
margin; where they are wider than issue #10's, the comment says so.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import FIXTURES, SAMPLE_DIR
from grabtwin.assist.estimate import degraded_pressures, estimate_log, swing_errors
from grabtwin.assist.estimator import SwingEstimator
from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log, write_log

CLI = [sys.executable, "-m", "grabtwin.cli"]
CALIBRATED = FIXTURES / "sample-01-calibrated.toml"
LOG_02 = SAMPLE_DIR / "sample-02-slew90-L12.csv"
LOG_03 = SAMPLE_DIR / "sample-03-luff-slew-L08.csv"


@pytest.fixture(scope="module")
def ds():
    return load_datasheet(CALIBRATED)


@pytest.fixture(scope="module")
def errors(ds):
    return {name: swing_errors(ds, log, estimate_log(ds, log))
            for name, log in (("02", read_log(LOG_02)), ("03", read_log(LOG_03)))}


class _NoGrab(dict):
    def get(self, key, default=None):
        if key.startswith("grab_"):
            raise AssertionError(f"the estimator read {key}")
        return super().get(key, default)

    def __getitem__(self, key):
        if key.startswith("grab_"):
            raise AssertionError(f"the estimator read {key}")
        return super().__getitem__(key)


def test_never_reads_the_grab_sensors(ds):
    log = read_log(LOG_02)
    estimator = SwingEstimator(ds)
    names = [n for n in log.columns if n != "time"]
    for i in range(0, 3000, 7):
        estimator.step(float(log.time[i]), _NoGrab({n: float(log[n][i]) for n in names}))
    # Nor does the log runner: the grab columns moved, nothing else.
    moved = dataclasses.replace(log, columns={**log.columns, "grab_x": log["grab_x"] + 5.0,
                                              "grab_y": -log["grab_y"]})
    a, b = estimate_log(ds, log), estimate_log(ds, moved)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def test_causal(ds):
    """The estimate up to t is the same whatever comes after t."""
    log = read_log(LOG_03)
    cut = int(np.searchsorted(log.time, 40.0))
    short = dataclasses.replace(log, columns={k: v[:cut] for k, v in log.columns.items()})
    full, head = estimate_log(ds, log), estimate_log(ds, short)
    for key in head:
        np.testing.assert_array_equal(full[key][:cut], head[key])


@pytest.mark.parametrize("name", ["02", "03"])
def test_tangential_swing_on_logs_not_fitted_to(errors, name):
    e = errors[name]["phases"]["tangential"]
    # Measured (free swing, slew, converging): 02: 6.0 %, 4.4 %, 2.4 %, phase
    # +0.7 deg; 03: 7.6 %, 3.7 %, 2.2 %, phase +0.9 deg. The issue asks 10 %
    # and 10 deg in the free swing (goal 5 %). (With a rigid boom, before the
    # calibration fitted its sideways give: 7.4 % and 10.1 %, +3.0 and -1.3
    # deg.)
    assert e["free_swing"]["rms_fraction"] <= {"02": 0.07, "03": 0.085}[name]
    assert abs(e["free_swing"]["phase_deg"]) <= 2.0
    assert e["slew"]["rms_fraction"] <= 0.055
    # Converged within one swing period after the stop.
    assert e["converging"]["rms_fraction"] <= 0.035
    assert e["free_swing"]["amplitude_ratio"] == pytest.approx(1.0, abs=0.04)  # measured 1.02, 0.98


@pytest.mark.parametrize("name", ["02", "03"])
def test_radial_swing_on_logs_not_fitted_to(errors, name):
    e = errors[name]["phases"]["radial"]
    # Measured: 02: 5.4 % (phase +0.5 deg), 03: 14.9 % (+1.4 deg), without
    # commissioning (test_sensor_commissioning has it); the issue asks 20 %.
    # The radial rest offset is left out (see below).
    assert e["free_swing"]["rms_fraction"] <= {"02": 0.065, "03": 0.165}[name]
    assert abs(e["free_swing"]["phase_deg"]) <= 2.5


def test_rest_offset_is_reported(errors):
    """The recorded grab rests 0.15 m out from the twin's sheave vertical on
    sample-02 (a boom deflection the twin lacks); the estimate rests at 0."""
    rest = errors["02"]["rest_offset_m"]["radial"]
    assert rest["recorded"] == pytest.approx(0.15, abs=0.01)
    assert abs(rest["estimated"]) < 0.01


@pytest.mark.parametrize("path", [LOG_02, LOG_03])
def test_robust_to_noise_offset_and_dropouts(ds, errors, path):
    name = path.name[7:9]
    # 2 bar of white noise on every pressure, 3 bar offset on p_slew_a, 5 % dropouts.
    spoiled = degraded_pressures(read_log(path))
    got = swing_errors(ds, spoiled, estimate_log(ds, spoiled))["phases"]
    clean = errors[name]["phases"]
    for plane in ("tangential", "radial"):
        for phase in ("slew", "free_swing"):
            # Measured ratios 0.96-1.16 (the issue: within 1.5x).
            assert got[plane][phase]["rms_fraction"] <= 1.5 * clean[plane][phase]["rms_fraction"], (plane, phase)


def test_cli_writes_the_estimate_and_its_error(tmp_path):
    out = tmp_path / "est.csv"
    done = subprocess.run([*CLI, "estimate", str(CALIBRATED), str(LOG_02), "--out", str(out), "--check"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    est = read_log(out)
    np.testing.assert_array_equal(est.time, read_log(LOG_02).time)
    assert {"est_swing_tangential", "est_swing_radial", "est_freq_tangential"} <= set(est.columns)
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["passed"] is True
    assert set(report["phases"]) == {"tangential", "radial"}
    assert math.isfinite(report["phases"]["tangential"]["free_swing"]["phase_deg"])


def test_cli_check_fails_beyond_the_tolerances(tmp_path):
    """The ballpark datasheet's swing is 5.2 % fast at 12 m (0.1265 Hz with
    the joints locked, recorded 0.1202 Hz): the estimate drifts in the free
    swing, and --check says so."""
    out = tmp_path / "est.csv"
    done = subprocess.run([*CLI, "estimate", str(SAMPLE_DIR / "sample-02-slew90-L12.toml"), str(LOG_02),
                           "--out", str(out), "--check"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "beyond" in done.stdout
    assert json.loads(out.with_suffix(".json").read_text())["passed"] is False


def test_cli_check_needs_the_grab_sensors(tmp_path):
    log = read_log(LOG_02)
    bare = tmp_path / "bare.csv"
    write_log(bare, {k: v for k, v in log.columns.items() if not k.startswith("grab_")})
    done = subprocess.run([*CLI, "estimate", str(CALIBRATED), str(bare), "--out", str(tmp_path / "e.csv"),
                           "--check"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "grab_x" in done.stderr and str(bare) in done.stderr
    # Without --check it estimates and writes no error report.
    done = subprocess.run([*CLI, "estimate", str(CALIBRATED), str(bare), "--out", str(tmp_path / "e.csv")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert not (tmp_path / "e.json").exists()


def test_cli_with_a_surveyed_map(tmp_path, errors):
    """--modes: the frequencies from a `grabtwin modes` survey (the engine's
    free swing with the drives holding the joints, 1e-3 from the locked
    joints the built map takes): the estimate barely moves."""
    modes = tmp_path / "modes"
    done = subprocess.run([*CLI, "modes", str(CALIBRATED), "--out", str(modes), "--cable-length", "11:13:2",
                           "--luff", "62:66:2"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "est.csv"
    done = subprocess.run([*CLI, "estimate", str(CALIBRATED), str(LOG_02), "--out", str(out), "--modes", str(modes),
                           "--check"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    got = json.loads(out.with_suffix(".json").read_text())["phases"]
    for plane in ("tangential", "radial"):
        # Measured on this 2 x 2 grid (straight lines between its points):
        # 7.4 % -> 6.7 % tangentially, 13.3 % -> 17.6 % radially (on a 3 x 3
        # grid 8.3 % and 15.9 %): the phase follows the map's frequency closely.
        built = errors["02"]["phases"][plane]["free_swing"]["rms_fraction"]
        assert got[plane]["free_swing"]["rms_fraction"] == pytest.approx(built, abs=0.05), plane
