"""A replay held at rest: the swing after the stop is the twin's own, not the log's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import SAMPLE_DIR, sample

from grabtwin.calibrate.objective import ReplayObjective
from grabtwin.io.datasheet import with_values
from grabtwin.spectra import longest_free_segment
from grabtwin.twin.replay import ReplayOptions, hold_at_rest

# The main job's fit to sample-01 (README, "Calibration"; tests/test_calibrate_boom.py).
FIT_01 = {"boom.lateral_stiffness_n_m": 2.292e5, "cable.axial_stiffness_n": 4.695e7,
          "grab.com_below_attachment_m": 4.301, "grab.inertia_scale": 0.9968}


def test_the_references_are_held_over_the_segment_and_nothing_else_changes():
    _, log = sample("sample-03-luff-slew-L08")
    t0, t1 = longest_free_segment(log.columns)
    t1 = 0.5 * (t0 + t1)  # a segment that ends inside the log: after it the log is as recorded again
    held = hold_at_rest(log, (t0, t1))
    inside = (log.time >= t0) & (log.time <= t1)
    first = int(np.argmax(inside))
    for angle, rate in (("slew_angle", "slew_rate"), ("luff_angle", "luff_rate")):
        assert np.all(held[angle][inside] == log[angle][first]) and np.all(held[rate][inside] == 0.0)
        assert np.array_equal(held[angle][~inside], log[angle][~inside])
        assert np.array_equal(held[rate][~inside], log[rate][~inside])
        assert np.ptp(log[angle][inside]) > 0.0  # the recording does move there
        assert not held[angle].flags.writeable
    for name in set(log.columns) - {"slew_angle", "slew_rate", "luff_angle", "luff_rate"}:
        assert held[name] is log[name]
    assert held.source == log.source


@pytest.mark.parametrize("segment", [(10.0, 5.0), (-1.0, 20.0), (20.0, 1e4), (float("nan"), 20.0)])
def test_a_segment_that_is_not_inside_the_log_is_refused_by_name(segment):
    _, log = sample("sample-01-slew90-L05")
    with pytest.raises(ValueError, match=r"sample-01-slew90-L05\.csv: segment .* is not a time span inside the log"):
        hold_at_rest(log, segment)


def test_the_decay_a_tracked_replay_shows_is_the_logs_and_held_the_swing_hardly_decays():
    """With the ideal drives a replay's carriage follows the recorded one's
    small turns after the stop (0.33 mrad RMS on sample-01), which the real
    swing made, so the twin's swing decays as the machine's: tangential
    0.0053 against 0.0064 recorded at the main job's fit. Held at rest, the
    same twin's swing barely decays, +1.5e-4 tangentially and -5.6e-5
    radially: its only losses are the boom hinge's damping and the 0.05 mrad
    RMS the tracking PD still lets the carriage turn, and the two directions
    trade a little energy through the swing's nonlinearity. The bounds: 0.7x
    the recorded ratio tracked (measured 0.83x); held, 5 % of it and 2e-4
    either way (measured 2.3 % and 1.5e-4), an order below a borrowed decay
    (0.0053 here) or a pumped one (-0.003 ... -0.008, issue #12); the
    carriage within 0.1 mrad RMS."""
    ds, _ = sample("sample-01-slew90-L05")
    fit = with_values(ds, FIT_01)
    objective = ReplayObjective(fit, (str(SAMPLE_DIR / "sample-01-slew90-L05.csv"),), ReplayOptions(backend="mujoco"),
                                terms=("fid", "gain", "decay"))
    rec = objective.recorded()[0]
    held = dataclasses.replace(rec, log=hold_at_rest(rec.log, rec.segment))
    tracked = objective.score(objective.simulate(fit, rec).columns, rec)[1].rows()
    sim = objective.simulate(fit, held).columns
    at_rest = objective.score(sim, held)[1].rows()
    recorded = tracked["tangential"]["zeta_real"]
    assert recorded == pytest.approx(0.0064, abs=2e-4)
    assert tracked["tangential"]["zeta_sim"] > 0.7 * recorded
    assert 0.0 < at_rest["tangential"]["zeta_sim"] < 0.05 * recorded
    for direction in ("tangential", "radial"):
        assert abs(at_rest[direction]["zeta_sim"]) < 2e-4, (direction, at_rest[direction]["zeta_sim"])
        # Held rigidly the swing is a little faster: the recorded carriage and
        # boom give to it, as a pendulum's pivot on a spring does (measured
        # +0.26 % tangentially, +0.69 % radially).
        assert 0.0 < at_rest[direction]["f_sim_hz"] / tracked[direction]["f_sim_hz"] - 1.0 < 0.01
    t = sim["time"]
    inside = (t >= rec.segment[0]) & (t <= rec.segment[1])
    assert np.std(sim["slew_angle"][inside]) < 1e-4


def test_on_the_operators_valve_the_carriage_and_its_decay_are_the_twins_own(tmp_path):
    """``grabtwin simulate --hydraulics full --operator-valve`` (replay_controlled
    without a controller): the full twin with the log's valve_slew on its
    slew valve and nothing else. The written valve is the log's; the
    carriage's slew, its stop and its small turns under the swing are the
    twin's, not the log's, and so is the swing's decay. On sample-01's
    ballpark datasheet the slew ends 3.1 deg short of the recorded one (the
    datasheet's valve), the carriage then turns 0.41 mrad RMS (recorded
    0.33) and the tangential swing decays at 1.21x the recorded damping
    ratio, where the tracked replay of the same twin shows 0.38x: issue
    #12's 25 % holds here. The radial swing decays too (+0.0037): nothing on
    the slew valve pumps it. Refused without the full twin, by the option's
    name."""
    import subprocess
    import sys

    from grabtwin.io.machine_log import read_log

    sheet = SAMPLE_DIR / "sample-01-slew90-L05.toml"
    log = sheet.with_suffix(".csv")
    cli = [sys.executable, "-m", "grabtwin.cli", "simulate", str(sheet), str(log), "--backend", "mujoco"]
    out = tmp_path / "operator.csv"
    done = subprocess.run([*cli, "--out", str(out), "--hydraulics", "full", "--operator-valve"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    sim = read_log(out)
    assert any("nothing closing a loop on the slew angle" in c for c in sim.comments)
    ds, _ = sample("sample-01-slew90-L05")
    objective = ReplayObjective(ds, (str(log),), ReplayOptions(backend="mujoco", hydraulics="full"),
                                terms=("fid", "gain", "decay"))
    rec = objective.recorded()[0]
    assert np.allclose(sim["valve_slew"], rec.log["valve_slew"], rtol=0.0, atol=1e-6)
    rows = objective.score(dict(sim.columns), rec)[1].rows()
    tangential, radial = rows["tangential"], rows["radial"]
    assert tangential["zeta_sim"] / tangential["zeta_real"] == pytest.approx(1.0, abs=0.25)
    assert radial["zeta_sim"] > 0.0
    t = sim.time
    inside = (t >= rec.segment[0]) & (t <= rec.segment[1])
    end_deg = np.degrees(sim["slew_angle"][inside][0] - rec.log["slew_angle"][inside][0])
    assert -5.0 < end_deg < -1.0, end_deg
    assert -5.0 < np.degrees(sim["slew_angle"][-1] - rec.log["slew_angle"][-1]) < -1.0
    turns, recorded_turns = np.std(sim["slew_angle"][inside]), np.std(rec.log["slew_angle"][inside])
    assert 0.5 < turns / recorded_turns < 2.0, (turns, recorded_turns)
    refused = subprocess.run([*cli, "--out", str(tmp_path / "x.csv"), "--operator-valve"],
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "--operator-valve" in refused.stderr and "--hydraulics full" in refused.stderr
    assert not (tmp_path / "x.csv").exists()
