"""The tracking loop must not pump the swing: with the twin's drives every
swing mode's damping ratio is >= 0, over the operating range of both
machines, in the linearisation and in the twin itself."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLE_DIR, sample
from grabtwin.io.datasheet import load_datasheet, with_values
from grabtwin.io.machine_log import MachineLog
from grabtwin.model.parameters import ModelOptions, mechanical_model
from grabtwin.twin.controller import Pid
from grabtwin.twin.drives import TorqueDrive
from grabtwin.twin.replay import ReplayOptions, replay
from grabtwin.twin.swing_modes import ideal_drives, linear_swing_modes
from grabtwin.validation.fit import fit_damped_modes
from grabtwin.validation.rig import Pose, run_rig

MACHINES = {
    "sample": SAMPLE_DIR / "sample-01-slew90-L05.toml",
    "example": Path(__file__).parent / "fixtures" / "example-machine.toml",
}


def _lengths(ds):
    lo, hi = ds.cable.length_min_m, ds.cable.length_max_m
    return sorted({lo, *(x for x in (5.0, 15.0, 40.0) if lo < x < hi), hi})


@pytest.mark.parametrize("boom", ["rigid", "bending"])
@pytest.mark.parametrize("machine", sorted(MACHINES))
@pytest.mark.parametrize("hydraulics", ["none", "full"])
def test_every_swing_mode_is_damped_over_the_operating_range(machine, hydraulics, boom):
    # Worst measured: +2.5e-6 (example machine, 120 m, luff 80 deg); the
    # triple-pole PID this replaced gave -6.8e-3 (radial, 5 m, 75 deg). The
    # boom bending sideways at the samples' calibrated 2.3e5 N/m (the
    # softest they found) changes no sign: worst +2.5e-6 again (tangential,
    # the longest rope, luff 80 deg).
    ds = load_datasheet(MACHINES[machine])
    if boom == "bending":
        ds = with_values(ds, {"boom.lateral_stiffness_n_m": 2.3e5})
    for length in _lengths(ds):
        model = mechanical_model(ds, length)
        for luff_deg in (ds.boom.luff_min_deg, 0.5 * (ds.boom.luff_min_deg + ds.boom.luff_max_deg),
                         ds.boom.luff_max_deg):
            luff = math.radians(luff_deg)
            modes = linear_swing_modes(model, luff, drives=ideal_drives(ds, model, luff, 1.0, hydraulics))
            for mode in (*modes.tangential, *modes.radial):
                if mode.kind in ("swing", "boom"):
                    assert mode.damping_ratio >= 0.0, (length, luff_deg, mode)


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_the_twins_free_swing_decays(backend):
    # The least damped swing of the sample machine (5 m, the luff at 75 deg):
    # the twin's own free swing, fitted, against the linearisation. Measured
    # zeta 4.6e-4 tangential and 2.65e-3 radial on both engines, 3.2e-5 and
    # 1.3e-5 from the linear figures (the fit's resolution over 6 periods).
    ds, _ = sample("sample-01-slew90-L05")
    luff, length = math.radians(75.0), 5.0
    model = mechanical_model(ds, length)
    drives = ideal_drives(ds, model, luff)
    modes = linear_swing_modes(model, luff, drives=drives)

    rec = run_rig(ds, length, Pose(luff, swing_rad=(0.01, 0.01)), backend=backend, duration_s=36.0,
                  timestep_s=2e-3, options=ModelOptions(),
                  slew=lambda twin: TorqueDrive(Pid(drives.slew, twin.timestep_s)),
                  luff=lambda twin: TorqueDrive(Pid(drives.luff, twin.timestep_s)), sample_every=10)
    t = rec.time_s
    keep = t > 1.0
    signals = {"tangential": rec.grab_com_m[keep, 1], "radial": rec.grab_com_m[keep, 0] - rec.grab_com_m[keep, 0].mean()}
    for plane, x in signals.items():
        linear = modes.first(plane)
        fit = fit_damped_modes(t[keep], x, [linear.freq_hz])[0]
        zeta = fit.decay_per_s / (2 * math.pi * fit.frequency_hz)
        assert zeta > 0.0, plane
        assert zeta == pytest.approx(linear.damping_ratio, abs=6e-5), plane


def test_a_twin_slewing_back_and_forth_for_a_shift_stays_bounded():
    # Sample 01 slewed there and back 14 times (19 min of machine time): with
    # the triple-pole PID its swing grew ~20x by then and the twin diverged at
    # 28 min; now the swing after each stop at the dump stays within what the
    # first one left (each slew adds to or takes from the swing it finds:
    # measured 0.45 ... 0.88 of the first).
    ds, log = sample("sample-01-slew90-L05")
    t = log.time - log.time[0]
    period = t[-1] + log.sample_period_s
    passes = 14
    cols = {"time": np.concatenate([t + r * period for r in range(passes)])}
    for c in ("slew_angle", "luff_angle", "cable_length"):
        cols[c] = np.concatenate([log[c] if r % 2 == 0 else log[c][::-1] for r in range(passes)])
    shift = MachineLog(source="there-and-back", comments=(), columns=cols, units={}, dropouts={})
    sim = replay(ds, shift, ReplayOptions(backend="mujoco")).columns

    def swing_after_stop(r):
        window = (sim["time"] > r * period + 45.0) & (sim["time"] < (r + 1) * period)  # after the stop
        y = sim["grab_y"][window] * np.cos(sim["slew_angle"][window]) - \
            sim["grab_x"][window] * np.sin(sim["slew_angle"][window])
        return np.ptp(y)

    # The forward passes (the backward ones slew in that window).
    first = swing_after_stop(0)
    later = [swing_after_stop(r) for r in range(2, passes, 2)]
    assert max(later) < 1.2 * first, (first, later)
