"""Replaying the bundled machine logs: the joints follow the log, the grab
swings like the recorded one, and the two engines agree."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import SAMPLES, motion_stop_time, replayed, sample
from grabtwin.io.machine_log import read_log, write_log
from grabtwin.model.parameters import mechanical_model
from grabtwin.twin.replay import ReplayOptions, replay
from grabtwin.validation.fit import fit_damped_modes
from grabtwin.validation.free_swing import hanging_grab
from grabtwin.validation.pendulum import swing_frequencies_hz


def free_swing_window(log, columns, settle_s=2.0):
    """Tangential and radial grab displacement after the motion stopped."""
    t = columns["time"]
    m = t > motion_stop_time(log) + settle_s
    x, y = columns["grab_x"][m], columns["grab_y"][m]
    r, th = np.hypot(x, y), np.arctan2(y, x)
    return t[m], r.mean() * (th - th.mean()), r - r.mean()


def swing_amplitude_m(tangential, radial):
    """Amplitude of the horizontal swing, from its RMS (sqrt(2) * RMS is the
    amplitude of a sinusoid): robust to sensor noise and to the mix of modes."""
    return math.sqrt(2.0 * np.mean(tangential**2 + radial**2))


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
@pytest.mark.parametrize("name", SAMPLES)
def test_joints_track_the_log(name, backend):
    _, log = sample(name)
    sim = replayed(name, backend).columns
    for col in ("slew_angle", "luff_angle"):
        rms = math.degrees(math.sqrt(np.mean((sim[col] - log[col]) ** 2)))
        # Measured 0.0034-0.0060 deg (slew), 0.0062-0.0113 deg (luff, sample-03).
        assert rms < 0.03, f"{col}: {rms:.4f} deg RMS"
    np.testing.assert_array_equal(sim["time"], log.time)
    for col in sim:
        assert np.all(np.isfinite(sim[col])), col


@pytest.mark.parametrize("name", SAMPLES)
def test_swing_amplitude_is_that_of_the_recording_within_a_factor_two(name):
    _, log = sample(name)
    _, *recorded = free_swing_window(log, log.columns)
    _, *simulated = free_swing_window(log, replayed(name, "pybullet").columns)
    ratio = swing_amplitude_m(*simulated) / swing_amplitude_m(*recorded)
    # Ballpark datasheet, before calibration: the acceptance band is 0.5-2.
    assert 0.5 <= ratio <= 2.0, ratio


@pytest.mark.parametrize("name", SAMPLES)
def test_backends_agree_on_the_swing_after_the_stop(name):
    ds, log = sample(name)
    model = mechanical_model(ds, float(log["cable_length"][0]))
    # The closed form only seeds the fit (the boom is not held rigidly here).
    guesses = swing_frequencies_hz(hanging_grab(model, "tangential"), 2)
    fits = {}
    for backend in ("pybullet", "mujoco"):
        t, tangential, _ = free_swing_window(log, replayed(name, backend).columns)
        fits[backend] = fit_damped_modes(t, tangential, guesses)
    bullet, mj = fits["pybullet"][0], fits["mujoco"][0]
    # The same model to round-off, each grab read at its joints' state.
    # Measured: frequency <= 5.1e-12, amplitude <= 1.65e-10 apart (sample-02).
    assert bullet.frequency_hz == pytest.approx(mj.frequency_hz, rel=3e-11)
    assert bullet.amplitude == pytest.approx(mj.amplitude, rel=5e-10)


def test_pressures_carry_the_drive_efforts():
    ds, log = sample("sample-01-slew90-L05")
    sim = replayed("sample-01-slew90-L05", "mujoco").columns
    d = ds.slew_drive
    dp = sim["p_slew_a"] - sim["p_slew_b"]
    expected = 2 * math.pi * sim["slew_torque"] / (d.motors * d.motor_displacement_m3 * d.gear_ratio * d.mech_efficiency)
    # p_a and p_b sit about a mean of ~130 bar: their difference carries
    # float rounding of that size (1e-16 * 1.3e7 Pa), nothing more.
    np.testing.assert_allclose(dp, expected, rtol=1e-9, atol=1e-6)
    # At rest before the slew the luff cylinders carry boom and grab.
    assert np.all(sim["p_luff_piston"][:50] > ds.luff_drive.tank_pressure_pa)


def test_a_hoisting_log_lowers_the_grab_by_the_rope_paid_out(tmp_path):
    """cable_length changing within a log: the winch pays out rope, the rest
    length of the ropes follows, the grab goes down by as much."""
    ds, log = sample("sample-01-slew90-L05")
    t = log.time[:3001]  # 30 s
    cols = {k: np.array(log[k][:3001]) for k in ("time", "slew_angle", "luff_angle")}
    # Pay out 1 m between 5 s and 15 s (smoothstep), then hold.
    s = np.clip((t - 5.0) / 10.0, 0.0, 1.0)
    cols["cable_length"] = 5.0 + 1.0 * s * s * (3 - 2 * s)
    cols["slew_angle"][:] = 0.0
    cols["luff_angle"][:] = cols["luff_angle"][0]  # the tip must not move
    path = tmp_path / "hoist.csv"
    write_log(path, cols)
    sim = replay(ds, read_log(path), ReplayOptions(backend="mujoco")).columns
    drop = sim["grab_z"][:400].mean() - sim["grab_z"][-500:].mean()
    # 1 m more rope, plus the extra elastic stretch of the longer rope under
    # the same weight: k drops from EA/5 to EA/6.
    model = mechanical_model(ds, 5.0)
    extra_stretch = model.static_stretch_m(6.0) - model.static_stretch_m(5.0)
    # Measured: 1.2e-6 m off the 1 m + 2.21 mm expected (the swing and
    # bounce the hoist leaves, averaged over the last 5 s).
    assert drop == pytest.approx(1.0 + extra_stretch, abs=5e-6)
    # Reported at the nearest 2 ms step: within 1 ms x 0.15 m/s peak rate.
    np.testing.assert_allclose(sim["cable_length"], cols["cable_length"], atol=1.5e-4)


def test_a_log_outside_the_machine_ranges_is_refused_by_name(tmp_path):
    ds, log = sample("sample-01-slew90-L05")
    cols = {k: np.array(log[k][:500]) for k in ("time", "slew_angle", "luff_angle", "cable_length")}
    cols["cable_length"][120:] = ds.cable.length_max_m + 5.0
    path = tmp_path / "long.csv"
    write_log(path, cols)
    with pytest.raises(ValueError, match=r"long.csv: column 'cable_length' row 121: .*length_max_m"):
        replay(ds, read_log(path))
    cols = {k: np.array(log[k][:500]) for k in ("time", "slew_angle", "luff_angle", "cable_length")}
    cols["luff_angle"][:] = math.radians(ds.boom.luff_max_deg + 2.0)
    write_log(path, cols)
    with pytest.raises(ValueError, match=r"column 'luff_angle' row 1: .*luff_max_deg"):
        replay(ds, read_log(path), ReplayOptions(hydraulics="full"))


@pytest.mark.parametrize("t_end_s", [1e12, 24 * 3600.0 + 0.5])
def test_a_log_longer_than_a_day_is_refused_before_it_is_stepped(tmp_path, capsys, t_end_s):
    # Two rows spanning 1e12 s would be 5e14 steps of 2 ms: refused by the
    # log-vs-machine check, naming file, time column and span, before a
    # reference or a model is built (no memory error, no traceback).
    ds = sample("sample-01-slew90-L05")[0]
    path = tmp_path / "endless.csv"
    write_log(path, {"time": np.array([0.0, t_end_s]), "slew_angle": np.zeros(2),
                     "luff_angle": np.full(2, 1.1), "cable_length": np.full(2, 5.0)})
    with pytest.raises(ValueError, match=r"endless\.csv: column 'time': the log spans .* s \(t = 0\.0 \.\.\. "
                                         r".* s\), .* replay steps of 0\.002 s; a replay takes at most 86400 s"):
        replay(ds, read_log(path))
    from grabtwin.cli import main

    assert main(["simulate", ds.source, str(path), "--out", str(tmp_path / "sim.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "endless.csv: column 'time': the log spans" in err
