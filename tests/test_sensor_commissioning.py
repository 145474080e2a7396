"""The soft sensor commissioned on a log of its machine
(grabtwin.assist.sensor_commissioning): the swing length per plane, what it
does to the swing frequencies, and the estimate on logs it was not
commissioned on (``grabtwin estimate --commission``, ``grabtwin live
--commission``)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import FIXTURES, SAMPLE_DIR
from grabtwin.assist.estimate import estimate_log, swing_errors
from grabtwin.assist.estimator import sensor_map
from grabtwin.assist.sensor_commissioning import SensorCommissioning, commission_sensor
from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log, write_log
from grabtwin.model.parameters import mechanical_model
from grabtwin.spectra import longest_free_segment
from grabtwin.twin.replay import ReplayOptions, replay

CLI = [sys.executable, "-m", "grabtwin.cli"]
BALLPARK = SAMPLE_DIR / "sample-01-slew90-L05.toml"
CALIBRATED = FIXTURES / "sample-01-calibrated.toml"
LOGS = {name[7:9]: SAMPLE_DIR / f"{name}.csv"
        for name in ("sample-01-slew90-L05", "sample-02-slew90-L12", "sample-03-luff-slew-L08")}
G = 9.81


def test_a_length_is_added_to_the_pendulum():
    """1 / omega^2 = 1 / omega_twin^2 + dL / g: a simple pendulum of length L
    commissioned with dL swings as one of L + dL."""
    c = SensorCommissioning(tangential_length_m=0.7, radial_length_m=None, gravity_m_s2=G)
    f = math.sqrt(G / 8.0) / (2 * math.pi)
    tangential, radial = c.frequencies_hz(f, 1.01 * f)
    assert tangential == pytest.approx(math.sqrt(G / 8.7) / (2 * math.pi), rel=1e-14)
    assert radial == 1.01 * f  # not measured: the twin's stands
    with pytest.raises(ValueError, match="more than the twin's whole pendulum"):
        SensorCommissioning(tangential_length_m=-9.0, gravity_m_s2=G).frequencies_hz(f, f)


@pytest.fixture(scope="module")
def ballpark():
    return load_datasheet(BALLPARK)


def test_the_twins_own_swing_needs_no_length(ballpark, tmp_path_factory):
    """Commissioned on the twin's own free swing, the sensor finds nothing
    to add: the map it is measured against is that twin's free swing with
    its drives holding the joints. The log: sample-01 with a 9 degree slew
    (its slew scaled by 0.1) and the joints held still from its last motion
    on (the recorded joints go on moving a little with the machine's own
    swing, which a replay would force on the twin), replayed. Measured:
    -0.0001 m tangentially, +0.008 m radially; against the locked joints
    +0.015 and +0.069 m (the drives' yield, which the estimator also gets
    from the measured angles: counted twice). After the full 90
    degrees the replayed swing is 0.27 % faster tangentially and 0.24 %
    slower radially than the linear map (-0.05 and +0.04 m): what the
    linear model leaves out at that amplitude."""
    log = read_log(LOGS["01"])
    columns = dict(log.columns)
    t = columns["time"]
    start = columns["slew_angle"][0]
    columns["slew_angle"] = start + 0.1 * (columns["slew_angle"] - start)
    for name in ("slew_rate", "valve_slew"):
        columns[name] = 0.1 * columns[name]
    still = t >= longest_free_segment(columns)[0]
    for name in ("slew_angle", "luff_angle"):
        columns[name] = np.where(still, columns[name][np.argmax(still)], columns[name])
    for name in ("slew_rate", "luff_rate", "valve_slew", "valve_luff"):
        columns[name] = np.where(still, 0.0, columns[name])
    held = tmp_path_factory.mktemp("held") / "held.csv"
    write_log(held, columns)
    simulated = replay(ballpark, read_log(held), ReplayOptions(backend="mujoco")).columns
    path = held.with_name("sim.csv")
    write_log(path, simulated)
    sim = read_log(path)
    c = commission_sensor(ballpark, [sim])
    assert abs(c.tangential_length_m) < 0.005
    assert abs(c.radial_length_m) < 0.012
    locked = commission_sensor(ballpark, [sim], sensor_map(ballpark, mechanical_model(ballpark, 5.0)))
    assert locked.radial_length_m > 0.05
    assert {m.source for m in c.measured} == {"grab_tangential", "grab_radial"}


def test_the_samples_swing_a_constant_length_longer_than_the_ballpark_twin(ballpark):
    """The same machine at 5, 8 and 12 m of rope: one length per plane, to
    within 0.07 m (measured +1.604, +1.673, +1.632 m tangentially; +1.261,
    +1.278, +1.293 m radially), where the twin's frequency is 8.7, 6.9 and
    5.1 % high tangentially: no constant ratio."""
    per_log = {name: commission_sensor(ballpark, [read_log(path)]) for name, path in LOGS.items()}
    for plane in ("tangential", "radial"):
        lengths = [c.length_m(plane) for c in per_log.values()]
        assert max(lengths) - min(lengths) < 0.08, (plane, lengths)
        assert min(lengths) > 1.2
    # Both logs together: the mean of each one's.
    both = commission_sensor(ballpark, [read_log(LOGS["01"]), read_log(LOGS["02"])])
    assert both.tangential_length_m == pytest.approx(
        0.5 * (per_log["01"].tangential_length_m + per_log["02"].tangential_length_m), rel=1e-12)


def test_without_grab_sensors_the_pressures_commission_it(ballpark, tmp_path):
    """A log with no grab sensors: the length from Δp_slew's and the luff
    piston pressure's free swing, within 0.05 m of the grab sensors'
    (measured +0.045 and +0.011 m on sample-01, whose pressures oscillate
    0.21 % and 0.06 % slower than the grab)."""
    log = read_log(LOGS["01"])
    bare = tmp_path / "bare.csv"
    write_log(bare, {k: v for k, v in log.columns.items() if not k.startswith("grab_")})
    with_sensors, without = commission_sensor(ballpark, [log]), commission_sensor(ballpark, [read_log(bare)])
    assert {m.source for m in without.measured} == {"slew_dp", "luff_piston"}
    for plane in ("tangential", "radial"):
        assert without.length_m(plane) == pytest.approx(with_sensors.length_m(plane), abs=0.05)


@pytest.mark.parametrize("commissioned, estimated", [("01", "02"), ("01", "03"), ("02", "03"), ("03", "02")])
def test_the_ballpark_twin_commissioned_on_one_log_reads_the_others(ballpark, commissioned, estimated):
    """The datasheet's ballpark twin, not calibrated, commissioned on one
    sample: the swing on the others within the issue's tolerances (free
    swing tangential 10 % and 10 degrees, radial 20 %, slew 25 %).
    Uncommissioned the same twin is 5.1-8.7 % fast and the estimate drifts
    away (test_estimator: --check fails). Measured (free RMS, phase; radial;
    slew): 01->02 6.0 %, +1.3 deg; 3.2 %; 4.2 %. 01->03 8.0 %, +0.7; 14.0 %;
    4.1 %. 02->03 7.8 %, +0.3; 14.0 %; 3.9 %. 03->02 5.5 %, -0.4; 3.5 %;
    4.0 %. Estimating sample-01 (5 m) from 02 or 03 misses the tangential
    10 % (10.6 and 11.8 %, BENCHMARKS.md): the length from 8 or 12 m leaves
    its frequency 0.2-0.3 % low."""
    c = commission_sensor(ballpark, [read_log(LOGS[commissioned])])
    log = read_log(LOGS[estimated])
    e = swing_errors(ballpark, log, estimate_log(ballpark, log, commissioning=c))
    t, r = e["phases"]["tangential"], e["phases"]["radial"]
    assert e["passed"], e["tolerances"]
    assert t["free_swing"]["rms_fraction"] <= 0.09
    assert abs(t["free_swing"]["phase_deg"]) <= 3.0
    assert r["free_swing"]["rms_fraction"] <= 0.16
    assert t["slew"]["rms_fraction"] <= 0.05
    # Converged within one swing period after the stop.
    assert t["converging"]["rms_fraction"] <= 0.04


def test_a_log_without_a_free_swing_is_refused_by_name(ballpark, tmp_path):
    log = read_log(LOGS["01"])
    still = tmp_path / "still.csv"
    n = log.n_samples
    columns = {k: (np.full(n, np.median(v)) if k != "time" else v) for k, v in log.columns.items()}
    write_log(still, columns)
    with pytest.raises(ValueError, match="still.csv: no free swing"):
        commission_sensor(ballpark, [read_log(still)])


def test_a_map_that_does_not_reach_the_logs_rope_is_refused(ballpark):
    """Against a given map (grabtwin estimate --modes) the log's rope length
    must lie on its grid: the map would clamp, and the length be wrong."""
    from grabtwin.twin.swing_modes import SwingFrequencyMap

    model = mechanical_model(ballpark, 12.0)
    short = SwingFrequencyMap.build(model, None, cable_range_m=(8.0, 15.0), lengths=3, luffs=2)
    with pytest.raises(ValueError, match=r"sample-01-slew90-L05.csv: its free swing at 5 m of rope lies outside "
                                         r"the frequency map's cable lengths 8-15 m"):
        commission_sensor(ballpark, [read_log(LOGS["01"])], short)
    assert commission_sensor(ballpark, [read_log(LOGS["02"])], short).tangential_length_m is not None


def test_cli_commission(tmp_path):
    out = tmp_path / "est.csv"
    done = subprocess.run([*CLI, "estimate", str(BALLPARK), str(LOGS["02"]), "--out", str(out), "--check",
                           "--commission", str(LOGS["01"])], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "commissioned on 1 log(s): swing length tangential +1.60" in done.stdout
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["passed"] is True
    assert report["commissioning"]["tangential_length_m"] == pytest.approx(1.604, abs=0.005)
    assert [m["log"] for m in report["commissioning"]["measured"]] == [str(LOGS["01"])] * 2
    # A commissioning log that is no log: exit 2, one line naming it.
    bad = tmp_path / "bad.csv"
    bad.write_text("time,slew_angle\n0,x\n")
    done = subprocess.run([*CLI, "estimate", str(BALLPARK), str(LOGS["02"]), "--out", str(out),
                           "--commission", str(bad)], capture_output=True, text=True, timeout=180)
    assert done.returncode == 2
    assert str(bad) in done.stderr and len(done.stderr.strip().splitlines()) == 1
