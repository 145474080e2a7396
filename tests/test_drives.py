"""The hydraulic drives' controller: the tracking PID asks for an effort, the
effort loop turns it into a valve command on the load pressure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import sample
from grabtwin.twin.drives import (
    EFFORT_TO_TRACKING_BANDWIDTH,
    EffortLoop,
    FmuMappings,
    SlewFmuDrive,
    hydraulic_tracking_bandwidth_hz,
)


def test_tracking_bandwidth_is_capped_by_the_valve():
    tau = 0.05
    cap = 1.0 / (2.0 * math.pi * EFFORT_TO_TRACKING_BANDWIDTH * tau)  # 0.707 Hz
    assert hydraulic_tracking_bandwidth_hz(1.0, tau) == pytest.approx(cap)
    assert hydraulic_tracking_bandwidth_hz(0.5, tau) == 0.5  # a slower request stands


def test_effort_loop_is_rate_feedforward_plus_pressure_error():
    loop = EffortLoop(flow_per_rate=0.01, flow_per_unit_m3_s=2e-3, pressure_rate_per_flow=1e11,
                      pressure_per_effort=1e-2, bandwidth_rad_s=20.0)
    # effort met: only the flow the motion consumes, 0.01 m3/rad * 0.1 rad/s / 2e-3 m3/s
    assert loop(1e6, 0.1, 1e4) == pytest.approx(0.5)
    # 1 bar short: k = 20 / (1e11 * 2e-3) = 1e-7 per Pa
    assert loop(1e6, 0.0, 1e4 - 1e5) == pytest.approx(0.01)
    assert loop(1e9, 0.0, 0.0) == 1.0 and loop(-1e9, 0.0, 0.0) == -1.0  # the lever's range


def test_slew_drive_builds_the_asked_torque_as_a_second_order_loop(tmp_path):
    """Motor blocked, the PID asking for a constant torque: the effort loop
    closes around the lines' compliance and leakage, G = 4 beta / V_t, leak
    pole a = G g, effort-loop gain omega_e = 1 / tau:

        dp / p_ref = omega_e / (tau s^2 + (1 + a tau) s + a + omega_e)

    so it settles at omega_e / (a + omega_e) of the asked torque (the PID's
    integrator takes the rest in a replay) after a step response with
    zeta = (1 + a tau) / (2 sqrt(tau (a + omega_e))). Sample valve: 0.974,
    zeta 0.506, peak 1.128 of the asked torque. The step is small (10 bar)
    so the orifice law stays near its linearisation; measured peak 1.1301
    (analytic 1.1284), final 0.9740 (analytic 0.9745). Tolerances, about 3x
    those deviations, which come from the 2 ms control step and the orifice
    law's curvature: 0.005 on the peak, 0.2 % on the final value."""
    ds, _ = sample("sample-01-slew90-L05")
    d = ds.slew_drive
    displacement = d.motors * d.motor_displacement_m3 * d.gear_ratio / (2.0 * math.pi)
    p0 = 0.5 * (d.supply_pressure_pa + d.tank_pressure_pa)
    torque = 1e6 * d.mech_efficiency * displacement  # 10 bar of load pressure
    dt = 2e-3
    drive = SlewFmuDrive(ds, FmuMappings().slew_mapping(), pid=lambda q, qd, q_ref, qd_ref: torque, dt=dt,
                         t0=0.0, p_a0=p0, p_b0=p0, cache_dir=tmp_path)
    try:
        efforts = []
        for k in range(500):  # 1 s
            drive(k * dt, 0.0, 0.0, 0.0, 0.0)
            drive.finish(k * dt, 0.0, 0.0)
            efforts.append(drive._effort)
    finally:
        drive.close()
    efforts = np.array(efforts) / torque
    tau = d.valve_time_constant_s
    omega_e = 1.0 / tau
    a = 4.0 * d.bulk_modulus_pa / (2.0 * d.line_volume_m3) * d.leakage_m3_s_pa
    final = omega_e / (a + omega_e)
    zeta = (1.0 + a * tau) / (2.0 * math.sqrt(tau * (a + omega_e)))
    peak = final * (1.0 + math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2)))
    assert efforts.max() == pytest.approx(peak, abs=0.005)
    assert efforts[-1] == pytest.approx(final, rel=2e-3)
