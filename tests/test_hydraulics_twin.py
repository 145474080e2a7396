"""The twin with its drives as FMUs (grabtwin simulate --hydraulics):
the swing reaches the drive pressures as on the machine, the pressures stay
physical, and a supplier's FMU drops in through a mapping file alone."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLES, SUPPLIER_SLEW_SCRIPT, package_fmu, replayed, sample
from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log, write_log
from grabtwin.model.luff_geometry import lever_arm_m
from grabtwin.model.parameters import mechanical_model, static_luff_torque_nm
from grabtwin.spectra import longest_free_segment, signal_components
from grabtwin.twin.drives import FmuMappings
from grabtwin.twin.pressures import annulus_area_m2, piston_area_m2
from grabtwin.twin.replay import ReplayOptions, replay
from test_fmu_bridge_coupling import SLEW_MAPPING


def _replay(name, backend, hydraulics, **kw):
    ds, log = sample(name)
    return replay(ds, log, ReplayOptions(backend=backend, hydraulics=hydraulics, **kw))


def _components(name, columns):
    _, log = sample(name)
    return signal_components(columns, segment=longest_free_segment(log.columns))


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_swing_is_the_dominant_low_frequency_peak_of_the_slew_pressure(backend):
    """90 deg slew and stop, slew drive as FMU: the lowest strong component of
    p_a - p_b is the grab's swing, at the swing frequency of the same twin
    without hydraulics (the drive stiffens nothing at 0.15 Hz)."""
    name = "sample-01-slew90-L05"
    coupled = _components(name, _replay(name, backend, "slew").columns)
    mechanical = _components(name, replayed(name, backend).columns)
    swing = mechanical["grab_tangential"][0].frequency_hz
    dp = coupled["slew_dp"]
    dominant = max(dp, key=lambda c: c.amplitude)
    assert dominant.frequency_hz < 1.0  # the low-frequency band
    assert dominant.frequency_hz == pytest.approx(swing, rel=1e-2)


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
@pytest.mark.parametrize("name", SAMPLES)
def test_pressures_stay_between_tank_and_relief(name, backend):
    ds, log = sample(name)
    cols = _replay(name, backend, "full").columns
    for col, drive in (("p_slew_a", ds.slew_drive), ("p_slew_b", ds.slew_drive),
                       ("p_luff_piston", ds.luff_drive), ("p_luff_rod", ds.luff_drive)):
        p = cols[col]
        assert np.all(np.isfinite(p)), col
        assert p.min() >= drive.tank_pressure_pa and p.max() <= drive.relief_pressure_pa, col
    for col in ("slew_angle", "luff_angle"):
        rms = math.degrees(math.sqrt(np.mean((cols[col] - log[col]) ** 2)))
        # Measured 0.028-0.036 deg (slew), 0.028-0.058 deg (luff, sample-03).
        assert rms < 0.15, f"{col}: {rms:.4f} deg RMS with the drives as FMUs"
    assert np.all(np.abs(cols["valve_slew"]) <= 1.0) and np.all(np.abs(cols["valve_luff"]) <= 1.0)


def test_luff_cylinders_hold_boom_and_grab_at_the_static_pressures(tmp_path):
    """Boom and grab held still by the luff FMU: the piston pressure is the
    static one from geometry, masses and areas, given the rod pressure."""
    ds, log = sample("sample-01-slew90-L05")
    n = 2001  # 20 s at 100 Hz
    luff = float(log["luff_angle"][0])
    cols = {"time": np.arange(n) * 0.01, "slew_angle": np.zeros(n), "luff_angle": np.full(n, luff),
            "cable_length": np.full(n, 5.0)}
    path = tmp_path / "hold.csv"
    write_log(path, cols)
    sim = replay(ds, read_log(path), ReplayOptions(backend="pybullet", hydraulics="full")).columns
    d = ds.luff_drive
    model = mechanical_model(ds, 5.0)
    force = static_luff_torque_nm(model, luff) / float(lever_arm_m(ds, luff))
    tail = slice(-500, None)
    p_rod = sim["p_luff_rod"][tail].mean()
    expected = (force / d.cylinders + p_rod * annulus_area_m2(d)) / piston_area_m2(d)
    # Measured: the piston pressure 7.4e-13 .. 8.4e-13 relative off the
    # static one (round-off of the 170 bar balance; the last digits vary
    # between runs of the suite), the boom within 1.4e-10 deg of its
    # reference all along; tolerances 3.6x.
    assert sim["p_luff_piston"][tail].mean() == pytest.approx(expected, rel=3e-12)
    assert np.degrees(np.abs(sim["luff_angle"] - luff)).max() < 5e-10


# The bridge tests' supplier mapping, with the supplier's valve sized to pass
# at full command what ours passes with no load,
# Q_rated sqrt((p_s - p_t) / 2 / dp_rated) = 3.58 Q_rated here, in l/s.
SUPPLIER_MAPPING = SLEW_MAPPING.replace(
    'Kq_lps = {{ key = "slew_drive.valve_rated_flow_m3_s", scale = 1e3 }}',
    'Kq_lps = {{ key = "slew_drive.valve_rated_flow_m3_s", scale = 3577.7 }}',
)


def test_a_supplier_fmu_replaces_ours_through_a_mapping_file(tmp_path_factory, tmp_path):
    """Another toolchain's FMU (pythonfmu), other variable names, workshop
    units, a linear valve: coupled through a mapping file, no code change."""
    fmu = package_fmu("pythonfmu", SUPPLIER_SLEW_SCRIPT, tmp_path_factory.mktemp("supplier"))
    mapping = tmp_path / "supplier_slew.toml"
    (tmp_path / fmu.name).write_bytes(fmu.read_bytes())
    mapping.write_text(SUPPLIER_MAPPING.format(fmu=fmu.name, rate_sign="", effort_sign=""), encoding="utf-8")
    name = "sample-01-slew90-L05"
    ds, log = sample(name)
    cols = _replay(name, "pybullet", "slew", fmus=FmuMappings(slew=mapping)).columns
    d = ds.slew_drive
    # The torque the twin applied is the supplier's law on its own pressures,
    # converted from kN.m and bar by the mapping alone.
    torque = d.motors * d.mech_efficiency * d.gear_ratio * d.motor_displacement_m3 / (2 * math.pi) * (
        cols["p_slew_a"] - cols["p_slew_b"])
    np.testing.assert_allclose(cols["slew_torque"], torque, rtol=1e-9, atol=1e-6 * np.abs(torque).max())
    assert cols["p_slew_a"].min() >= d.tank_pressure_pa - 1.0 and cols["p_slew_a"].max() <= d.supply_pressure_pa + 1.0
    # During the slew the valve loop drives the supplier's motor along the log.
    # (After the stop this supplier's model pins its braking line at supply
    # pressure and the tank line at tank by clipping, which loses oil volume:
    # the carriage then settles off the log. A limitation of the fixture's
    # model, not of the coupling.)
    moving = log.time < 18.0
    rms = math.degrees(math.sqrt(np.mean((cols["slew_angle"][moving] - log["slew_angle"][moving]) ** 2)))
    assert rms < 0.1  # measured 0.030 deg


EXAMPLE_MACHINE = Path(__file__).parent / "fixtures" / "example-machine.toml"


def test_machine_with_its_oil_column_below_the_tracking_bandwidth_tracks_without_ringing():
    """The datasheet spec's example machine: heavy carriage, small motors,
    slew oil column at 0.53 Hz, below the 1 Hz tracking bandwidth. A
    position loop closed through the valve limit-cycled here (0.4 Hz, 233
    bar standard deviation after the slew); the cascade (tracking PID ->
    effort loop on the load pressure) keeps the drive an effort source, so
    the slew pressure carries the swing as without hydraulics: the
    dominant component of p_a - p_b within 1 % of the mechanics-only
    swing (measured -0.39 %), every other one below 10 % of its amplitude
    (measured 4.7 %), tracking 0.023 deg (slew) and 0.037 deg (luff) RMS."""
    ds = load_datasheet(EXAMPLE_MACHINE)
    _, log = sample("sample-01-slew90-L05")
    segment = longest_free_segment(log.columns)
    swing = signal_components(replay(ds, log, ReplayOptions(backend="mujoco")).columns,
                              segment=segment)["grab_tangential"][0].frequency_hz
    cols = replay(ds, log, ReplayOptions(backend="mujoco", hydraulics="full")).columns
    dp = signal_components(cols, segment=segment)["slew_dp"]
    dominant = max(dp, key=lambda c: c.amplitude)
    assert dominant.frequency_hz == pytest.approx(swing, rel=1e-2)
    assert all(c.amplitude < 0.1 * dominant.amplitude for c in dp if c is not dominant)
    for col, bound in (("slew_angle", 0.06), ("luff_angle", 0.1)):  # 2.6x and 2.7x the measured
        assert math.degrees(math.sqrt(np.mean((cols[col] - log[col]) ** 2))) < bound, col
    for col, drive in (("p_slew_a", ds.slew_drive), ("p_luff_piston", ds.luff_drive)):
        assert drive.tank_pressure_pa <= cols[col].min() and cols[col].max() <= drive.relief_pressure_pa
