"""Drive FMUs in small co-simulations against analytic references.

Each test couples one FMU (through fmpy's FMU2Slave, exactly as a master
would) to a few lines of mechanics and checks the physics the twin relies
on: the hydraulic natural frequency, the static holding pressure, the
pressure bounds set by the relief and make-up valves, the flow/volume
relations, and that bad parameters and inputs fail loudly by name.
"""

from __future__ import annotations

import math
from ctypes import byref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

from grabtwin.fmus.build import build_fmu
from grabtwin.fmus.parameters import (
    lever_arm_m,
    luff_parameters,
    slew_parameters,
    stroke_m,
    stroke_max_m,
)
from grabtwin.io.datasheet import load_datasheet

SAMPLE_DATASHEET = (
    Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"
)
H = 1.0e-3  # communication step of the twin, s


@pytest.fixture(scope="module")
def ds():
    return load_datasheet(SAMPLE_DATASHEET)


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory):
    """name -> (modelDescription, directory of the extracted FMU)."""
    cache = tmp_path_factory.getbasetemp() / "fmu-cache"
    out = {}
    for name in ("slew_drive", "luff_drive"):
        path = build_fmu(name, cache)
        out[name] = (read_model_description(str(path)), extract(str(path), tmp_path_factory.mktemp(name)))
    return out


@dataclass
class Drive:
    """One FMU instance with its variables by name and its log messages."""

    fmu: FMU2Slave
    variables: dict
    messages: list[str] = field(default_factory=list)
    time: float = 0.0
    _keep: object = None  # the ctypes callbacks must outlive the instance

    def set(self, **values: float) -> None:
        for name, value in values.items():
            v = self.variables[name]
            if v.type == "Integer":
                self.fmu.setInteger([v.valueReference], [int(value)])
            else:
                self.fmu.setReal([v.valueReference], [float(value)])

    def get(self, *names: str) -> list[float]:
        return self.fmu.getReal([self.variables[n].valueReference for n in names])

    def step(self, h: float = H) -> None:
        self.fmu.doStep(self.time, h)
        self.time += h

    def close(self) -> None:
        self.fmu.freeInstance()


def _callbacks(messages: list[str]):
    def logger(env, instance, status, category, message):
        messages.append(message.decode("utf-8", errors="replace"))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(cb))
    return cb, logger


def instantiate(unzipped, name: str) -> Drive:
    md, directory = unzipped[name]
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=directory,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=f"test_{name}",
    )
    messages: list[str] = []
    cb, logger = _callbacks(messages)
    fmu.instantiate(callbacks=cb)
    return Drive(fmu, {v.name: v for v in md.modelVariables}, messages, _keep=(cb, logger))


def open_drive(unzipped, name: str, parameters: dict) -> Drive:
    drive = instantiate(unzipped, name)
    drive.fmu.setupExperiment(startTime=0.0)
    drive.fmu.enterInitializationMode()
    drive.set(**parameters)
    drive.fmu.exitInitializationMode()
    return drive


def displacement_per_rad(ds) -> float:
    sd = ds.slew_drive
    return sd.motors * sd.motor_displacement_m3 * sd.gear_ratio / (2.0 * math.pi)


def zero_crossing_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """Frequency from the first and last of the sign changes of x, each
    located by linear interpolation between samples."""
    i = np.nonzero(np.sign(x[:-1]) * np.sign(x[1:]) < 0)[0]
    tc = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    assert len(tc) >= 10, "too few zero crossings to measure a frequency"
    return (len(tc) - 1) / (2.0 * (tc[-1] - tc[0]))


# --- slew drive ---------------------------------------------------------------


@pytest.mark.parametrize("efficiency", ["one", "datasheet"])
def test_slew_hydraulic_natural_frequency(unzipped, ds, efficiency):
    """Valve centred, no leakage: the lines are two hydraulic springs on the
    carriage inertia. Linearised: J domega/dt = eta Dm dp, d(dp)/dt =
    -2 beta Dm omega / V, so omega_h = sqrt(2 beta Dm^2 eta / (V J)); with
    eta = 1 the textbook sqrt(2 beta Dm^2 / (V J)). The mechanical
    efficiency case checks that eta enters the torque (and nothing else).

    With a centred valve and a pressure-independent bulk modulus the model
    is exactly linear, so the only deviation is the master's symplectic
    Euler at 1 ms, 2 asin(omega_h h / 2) / (omega_h h) - 1 = +1.5e-5 at
    3 Hz, which the expected frequency includes. Measured against it:
    -1.8e-10 (eta = 1), +7.5e-10 (datasheet eta), the zero-crossing
    interpolation's; tolerance 3e-9 (4x). Leaving the step's shift out would
    be 1.3e-5 off, missing eta 6.6 percent, a 1 percent error in V, beta or
    Dm 0.5 to 1 percent."""
    sd = ds.slew_drive
    eta = 1.0 if efficiency == "one" else sd.mech_efficiency
    dm = displacement_per_rad(ds)
    f_design_hz = 3.0
    # Carriage inertia that puts the eta = 1 resonance at 3 Hz.
    inertia = 2.0 * sd.bulk_modulus_pa * dm**2 / (sd.line_volume_m3 * (2.0 * math.pi * f_design_hz) ** 2)
    f_expected = math.sqrt(2.0 * sd.bulk_modulus_pa * dm**2 * eta / (sd.line_volume_m3 * inertia)) / (2 * math.pi)

    params = slew_parameters(ds, p_a_start=1.0e7, p_b_start=1.0e7)
    params.update(leakage_m3_s_pa=0.0, mech_efficiency=eta)
    drive = open_drive(unzipped, "slew_drive", params)
    try:
        omega = 0.01  # rad/s: +-2 MPa swing, well inside tank..relief
        n = 5000
        dp = np.empty(n)
        for k in range(n):
            drive.set(omega=omega, valve_cmd=0.0)
            drive.step()
            torque, p_a, p_b = drive.get("torque", "p_a", "p_b")
            omega += H * torque / inertia  # semi-implicit Euler
            dp[k] = p_a - p_b
        t = H * np.arange(1, n + 1)
    finally:
        drive.close()

    assert np.all(np.isfinite(dp))
    # the swing stays clear of the valves, so the linear analysis applies
    assert np.max(np.abs(dp)) < 0.5 * (1.0e7 - sd.tank_pressure_pa)
    x = 2.0 * math.pi * f_expected * H
    f_symplectic = f_expected * 2.0 * math.asin(0.5 * x) / x
    assert zero_crossing_frequency(t, dp) == pytest.approx(f_symplectic, rel=3e-9)


@pytest.mark.parametrize("command", [1.0, -1.0])
def test_slew_full_valve_step_against_blocked_motor(unzipped, ds, command):
    """Motor blocked (omega = 0), valve thrown fully open: the fed line rises
    to supply, the other drains to tank, every pressure stays within
    tank..relief and finite at every step, and the torque has the command's
    sign."""
    sd = ds.slew_drive
    drive = open_drive(unzipped, "slew_drive", slew_parameters(ds, p_a_start=1.0e7, p_b_start=1.0e7))
    try:
        trace = []
        for _ in range(2000):
            drive.set(valve_cmd=command, omega=0.0)
            drive.step()
            trace.append(drive.get("p_a", "p_b", "torque", "spool"))
        trace = np.array(trace)
    finally:
        drive.close()

    assert np.all(np.isfinite(trace))
    p = trace[:, :2]
    assert np.all(p >= sd.tank_pressure_pa) and np.all(p <= sd.relief_pressure_pa)
    fed, drained = (trace[-1, 0], trace[-1, 1]) if command > 0 else (trace[-1, 1], trace[-1, 0])
    # Leakage A->B through the supply and tank edges in series holds the
    # lines 1 % of the supply-tank span off the rails at most:
    # Q = 1.65e-12 * 25.6e6 = 4.2e-5 m^3/s needs (Q / K)^2 = 3 kPa per edge.
    span = sd.supply_pressure_pa - sd.tank_pressure_pa
    assert fed == pytest.approx(sd.supply_pressure_pa, abs=0.01 * span)
    assert drained == pytest.approx(sd.tank_pressure_pa, abs=0.01 * span)
    assert np.sign(trace[-1, 2]) == np.sign(command)


def test_slew_relief_holds_line_at_setting(unzipped, ds):
    """With the supply set above the relief setting (a mis-set relief), the
    fed line of a blocked motor is held exactly at relief: the ideal relief
    valve is a bound, not a stiff spring that overshoots."""
    sd = ds.slew_drive
    params = slew_parameters(ds, p_a_start=1.0e7, p_b_start=1.0e7)
    params["supply_pressure_pa"] = 1.2 * sd.relief_pressure_pa
    drive = open_drive(unzipped, "slew_drive", params)
    try:
        peak = 0.0
        for _ in range(1500):
            drive.set(valve_cmd=1.0, omega=0.0)
            drive.step()
            p_a, p_b = drive.get("p_a", "p_b")
            peak = max(peak, p_a, p_b)
    finally:
        drive.close()
    assert peak <= sd.relief_pressure_pa
    assert p_a == pytest.approx(sd.relief_pressure_pa, rel=1e-12)


def test_slew_overrunning_load_cavitates_and_relieves(unzipped, ds):
    """Valve centred while the carriage is driven on (an overrunning load):
    line A is emptied by the motor and held at tank by the make-up valve,
    line B is pumped up to relief, and the braking torque is the relief
    torque Dm eta (p_tank - p_relief)."""
    sd = ds.slew_drive
    dm = displacement_per_rad(ds)
    drive = open_drive(unzipped, "slew_drive", slew_parameters(ds, p_a_start=1.0e7, p_b_start=1.0e7))
    try:
        lo, hi = math.inf, -math.inf
        for _ in range(300):
            drive.set(valve_cmd=0.0, omega=0.2)
            drive.step()
            p_a, p_b, torque = drive.get("p_a", "p_b", "torque")
            lo, hi = min(lo, p_a, p_b), max(hi, p_a, p_b)
    finally:
        drive.close()
    assert lo >= sd.tank_pressure_pa and hi <= sd.relief_pressure_pa
    assert p_a == pytest.approx(sd.tank_pressure_pa, rel=1e-12)
    assert p_b == pytest.approx(sd.relief_pressure_pa, rel=1e-12)
    expected = dm * sd.mech_efficiency * (sd.tank_pressure_pa - sd.relief_pressure_pa)
    assert torque == pytest.approx(expected, rel=1e-12)


def test_slew_motor_flow_compresses_lines_linearly(unzipped, ds):
    """Valve centred, no leakage, carriage turning at constant omega: each
    line changes pressure at beta Dm omega / V (A falls, B rises), exactly
    linear in time, so backward Euler reproduces it to rounding."""
    sd = ds.slew_drive
    dm = displacement_per_rad(ds)
    omega = 0.01
    params = slew_parameters(ds, p_a_start=1.5e7, p_b_start=1.0e7)
    params["leakage_m3_s_pa"] = 0.0
    drive = open_drive(unzipped, "slew_drive", params)
    try:
        for _ in range(100):
            drive.set(valve_cmd=0.0, omega=omega)
            drive.step()
        p_a, p_b = drive.get("p_a", "p_b")
    finally:
        drive.close()
    rate = sd.bulk_modulus_pa * dm * omega / sd.line_volume_m3
    assert p_a == pytest.approx(1.5e7 - rate * 0.1, rel=1e-9)
    assert p_b == pytest.approx(1.0e7 + rate * 0.1, rel=1e-9)


@pytest.mark.parametrize("leakage_factor", [1.0, 2.0e3])
def test_slew_cross_port_leakage_equalises_lines_as_backward_euler(unzipped, ds, leakage_factor):
    """Valve centred, motor blocked, lines at different pressures: only the
    cross-port leakage g acts, so the sum p_a + p_b is conserved and each
    backward-Euler sub-step h divides the difference by exactly
    1 + 2 g h beta / V. This pins the leakage coupling between the chambers
    (solved by Gauss-Seidel sweeps with an error-bound stop): at the
    datasheet's g the sweeps contract by g / (C/h + g) = 6e-5, at 2000 g by
    0.11, where several sweeps are needed. Tolerance: each chamber's solve
    stops within 1e-10 (relief - tank) = 2.8 mPa, so after n sub-steps
    neither the sum nor the difference can be off by more than 2 n times
    that (the difference's errors decay, the sum's add up at worst)."""
    sd = ds.slew_drive
    g = leakage_factor * sd.leakage_m3_s_pa
    params = slew_parameters(ds, p_a_start=1.5e7, p_b_start=1.0e7)
    params["leakage_m3_s_pa"] = g
    h_sub = 2.5e-4  # HYD_MAX_SUBSTEP_S: four sub-steps per 1 ms step
    decay = 1.0 / (1.0 + 2.0 * g * h_sub * sd.bulk_modulus_pa / sd.line_volume_m3)
    solve_tolerance = 1e-10 * (sd.relief_pressure_pa - sd.tank_pressure_pa)
    drive = open_drive(unzipped, "slew_drive", params)
    try:
        for k in range(1, 101):
            drive.set(valve_cmd=0.0, omega=0.0)
            drive.step()
            p_a, p_b = drive.get("p_a", "p_b")
            bound = 2 * (4 * k) * solve_tolerance
            assert p_a - p_b == pytest.approx(5.0e6 * decay ** (4 * k), rel=1e-12, abs=bound)
            assert p_a + p_b == pytest.approx(2.5e7, rel=1e-12, abs=bound)
    finally:
        drive.close()
    assert p_a - p_b < (0.99 if leakage_factor == 1.0 else 1e-3) * 5.0e6  # the leakage did act


@pytest.mark.parametrize("step_s", [1.0e-3, 7.0e-3, 0.05])
def test_spool_lag_is_exact_first_order(unzipped, ds, step_s):
    """The spool follows 1 - exp(-t / tau) after a unit command step, exactly
    at every communication point whatever the step size (it is integrated
    exactly, not approximately); a command beyond the lever's range
    saturates at 1."""
    tau = ds.slew_drive.valve_time_constant_s
    drive = open_drive(unzipped, "slew_drive", slew_parameters(ds, p_a_start=1.0e7, p_b_start=1.0e7))
    try:
        for _ in range(int(round(0.2 / step_s))):
            drive.set(valve_cmd=3.0, omega=0.0)
            drive.step(step_s)
            (spool,) = drive.get("spool")
            assert spool == pytest.approx(1.0 - math.exp(-drive.time / tau), abs=1e-12)
    finally:
        drive.close()


def test_slew_result_converges_with_step_size(unzipped, ds):
    """Communication steps of 1 ms and 10 ms give the same pressures after a
    valve step (inputs constant, so the master's step only changes where the
    FMU reports): the internal sub-stepping makes the step size irrelevant
    to accuracy. Sub-steps 0.25 ms in both, differences are rounding."""
    results = []
    for step_s in (1.0e-3, 1.0e-2):
        drive = open_drive(unzipped, "slew_drive", slew_parameters(ds, p_a_start=1.0e7, p_b_start=1.0e7))
        try:
            for _ in range(int(round(0.3 / step_s))):
                drive.set(valve_cmd=0.4, omega=0.0)
                drive.step(step_s)
            results.append(drive.get("p_a", "p_b", "spool"))
        finally:
            drive.close()
    assert results[0] == pytest.approx(results[1], rel=1e-9)


# --- luff drive -----------------------------------------------------------------


def test_luff_holds_load_at_static_pressure(unzipped, ds):
    """A 1-DOF rigid boom (boom mass at com_from_pivot_m, grab as a point mass
    at the tip) held at 64 deg by a P controller on the valve. After
    settling, the piston pressure carries the load:
    p_piston = (F_static / cylinders + p_rod A_r) / A_p with
    F_static = gravity moment / lever arm.

    The hydraulic resonance (1.6 Hz) gets no damping from a critically
    centred valve at its null (zero flow-pressure coefficient), so the
    boom's pivot carries viscous damping of half critical for that mode;
    it acts only on motion, so the static balance is untouched. The loop
    (valve flow per angle error ~1 1/s) settles with a ~1 s time constant;
    after 12 s the residual transient is ~1e-5 relative, which leaves room
    for nothing but a wrong force law or wrong areas (a rod-area slip would
    be 5 to 40 percent off)."""
    ld, boom, g = ds.luff_drive, ds.boom, ds.machine.gravity_m_s2
    tip_mass = ds.grab.mass_kg
    a_p = math.pi / 4 * ld.piston_diameter_m**2
    a_r = math.pi / 4 * (ld.piston_diameter_m**2 - ld.rod_diameter_m**2)
    inertia = boom.mass_kg * boom.length_m**2 / 3.0 + tip_mass * boom.length_m**2

    def gravity_moment(luff):
        return g * math.cos(luff) * (boom.mass_kg * boom.com_from_pivot_m + tip_mass * boom.length_m)

    luff_ref = math.radians(64.0)
    s_max = stroke_max_m(ds)
    p_rod0 = 2.0e6
    f_static0 = gravity_moment(luff_ref) / lever_arm_m(ds, luff_ref)
    p_piston0 = 0.8 * (f_static0 / ld.cylinders + p_rod0 * a_r) / a_p  # start 20 % short of holding
    params = luff_parameters(ds, stroke_max_m=s_max, p_piston_start=p_piston0, p_rod_start=p_rod0)

    # Pivot damping: half critical for the hydraulic spring at luff_ref.
    s_ref = stroke_m(ds, luff_ref)
    v_p = ld.line_volume_m3 + ld.cylinders * a_p * s_ref
    v_r = ld.line_volume_m3 + ld.cylinders * a_r * (s_max - s_ref)
    k_hyd = ld.bulk_modulus_pa * ld.cylinders**2 * (a_p**2 / v_p + a_r**2 / v_r) * lever_arm_m(ds, luff_ref) ** 2
    damping = 2.0 * 0.5 * math.sqrt(k_hyd * inertia)
    gain = 100.0  # valve command per rad of angle error

    drive = open_drive(unzipped, "luff_drive", params)
    try:
        luff, rate = luff_ref - math.radians(1.0), 0.0
        for _ in range(12000):
            lever = lever_arm_m(ds, luff)
            drive.set(valve_cmd=gain * (luff_ref - luff), stroke=stroke_m(ds, luff), stroke_rate=lever * rate)
            drive.step()
            force, p_piston, p_rod, spool = drive.get("force", "p_piston", "p_rod", "spool")
            torque = force * lever - gravity_moment(luff) - damping * rate
            rate += H * torque / inertia
            luff += H * rate
    finally:
        drive.close()

    assert abs(rate) < 1e-4 and abs(spool) < 1e-3, "boom has not settled"
    # Measured: the boom 1.0e-5 deg off its reference, the piston pressure
    # +5.5e-6 relative off the static one (the loop's residual transient
    # after 12 s, ~1e-5 as estimated above); tolerances 3x and 3.6x.
    assert abs(luff - luff_ref) < math.radians(3e-5)
    f_static = gravity_moment(luff) / lever_arm_m(ds, luff)
    p_static = (f_static / ld.cylinders + p_rod * a_r) / a_p
    assert p_piston == pytest.approx(p_static, rel=2e-5)
    assert ld.tank_pressure_pa <= p_rod <= ld.relief_pressure_pa


def test_luff_chamber_pressures_follow_volume_change(unzipped, ds):
    """Valve centred, cylinders extending at constant rate: each chamber is a
    closed volume of oil with constant bulk modulus, so
    p = p0 - beta ln(V / V0) on the piston side (growing volume) and
    p = p0 + beta ln(V0 / V) on the rod side (shrinking). Backward Euler's
    error over 0.1 s is (Delta V / V) h_sub / 2t ~ 1e-6 relative."""
    ld = ds.luff_drive
    a_p = math.pi / 4 * ld.piston_diameter_m**2
    a_r = math.pi / 4 * (ld.piston_diameter_m**2 - ld.rod_diameter_m**2)
    s_max = stroke_max_m(ds)
    s0, v = 0.3 * s_max, 0.01
    params = luff_parameters(ds, stroke_max_m=s_max, p_piston_start=1.5e7, p_rod_start=5.0e6)
    drive = open_drive(unzipped, "luff_drive", params)
    try:
        for k in range(100):
            drive.set(valve_cmd=0.0, stroke=s0 + v * k * H, stroke_rate=v)
            drive.step()
        p_piston, p_rod, force = drive.get("p_piston", "p_rod", "force")
    finally:
        drive.close()
    s1 = s0 + v * 0.1
    vp0, vp1 = (ld.line_volume_m3 + ld.cylinders * a_p * s for s in (s0, s1))
    vr0, vr1 = (ld.line_volume_m3 + ld.cylinders * a_r * (s_max - s) for s in (s0, s1))
    assert p_piston == pytest.approx(1.5e7 - ld.bulk_modulus_pa * math.log(vp1 / vp0), rel=1e-5)
    assert p_rod == pytest.approx(5.0e6 + ld.bulk_modulus_pa * math.log(vr0 / vr1), rel=1e-5)
    assert force == pytest.approx(ld.cylinders * (p_piston * a_p - p_rod * a_r), rel=1e-12)


@pytest.mark.parametrize("command", [1.0, -1.0])
def test_luff_full_valve_step_against_blocked_cylinders(unzipped, ds, command):
    ld = ds.luff_drive
    s_max = stroke_max_m(ds)
    params = luff_parameters(ds, stroke_max_m=s_max, p_piston_start=1.0e7, p_rod_start=3.0e6)
    drive = open_drive(unzipped, "luff_drive", params)
    try:
        trace = []
        for _ in range(2000):
            drive.set(valve_cmd=command, stroke=0.5 * s_max, stroke_rate=0.0)
            drive.step()
            trace.append(drive.get("p_piston", "p_rod", "force"))
        trace = np.array(trace)
    finally:
        drive.close()
    assert np.all(np.isfinite(trace))
    assert np.all(trace[:, :2] >= ld.tank_pressure_pa) and np.all(trace[:, :2] <= ld.relief_pressure_pa)
    fed = trace[-1, 0] if command > 0 else trace[-1, 1]
    # no leakage in the luff drive: the fed chamber reaches supply exactly
    assert fed == pytest.approx(ld.supply_pressure_pa, rel=1e-9)
    assert np.sign(trace[-1, 2]) == np.sign(command)


def test_luff_stroke_far_outside_range_is_an_error(unzipped, ds):
    s_max = stroke_max_m(ds)
    params = luff_parameters(ds, stroke_max_m=s_max, p_piston_start=1.0e7, p_rod_start=3.0e6)
    drive = open_drive(unzipped, "luff_drive", params)
    try:
        drive.set(stroke=1.5 * s_max)
        with pytest.raises(FMICallException):
            drive.step()
    finally:
        drive.close()
    assert any("stroke" in m and "stroke_max_m" in m for m in drive.messages), drive.messages


# --- parameters, inputs and the FMI contract ---------------------------------


def _sample_parameters(ds, name: str) -> dict:
    if name == "slew_drive":
        return slew_parameters(ds, p_a_start=1.0e7, p_b_start=1.0e7)
    return luff_parameters(ds, stroke_max_m=stroke_max_m(ds), p_piston_start=1.0e7, p_rod_start=3.0e6)


@pytest.mark.parametrize("name", ["slew_drive", "luff_drive"])
def test_zero_line_volume_fails_initialisation_by_name(unzipped, ds, name):
    params = _sample_parameters(ds, name)
    params["line_volume_m3"] = 0.0
    drive = instantiate(unzipped, name)
    try:
        drive.fmu.setupExperiment(startTime=0.0)
        drive.fmu.enterInitializationMode()
        drive.set(**params)
        with pytest.raises(FMICallException):
            drive.fmu.exitInitializationMode()
        with pytest.raises(FMICallException):  # no stepping of a failed instance
            drive.step()
    finally:
        drive.close()
    assert any("line_volume_m3" in m and "> 0" in m for m in drive.messages), drive.messages


def _parameter_cases():
    names = {
        "slew_drive": ["motors", *SLEW_REAL_PARAMETERS],
        "luff_drive": ["cylinders", *LUFF_REAL_PARAMETERS],
    }
    for fmu_name, params in names.items():
        for p in params:
            yield pytest.param(fmu_name, p, id=f"{fmu_name}-{p}")


SLEW_REAL_PARAMETERS = (
    "motor_displacement_m3", "gear_ratio", "mech_efficiency", "line_volume_m3", "bulk_modulus_pa",
    "leakage_m3_s_pa", "supply_pressure_pa", "tank_pressure_pa", "relief_pressure_pa",
    "valve_rated_flow_m3_s", "valve_rated_dp_pa", "valve_time_constant_s", "p_a_start", "p_b_start",
)
LUFF_REAL_PARAMETERS = (
    "piston_diameter_m", "rod_diameter_m", "line_volume_m3", "bulk_modulus_pa", "supply_pressure_pa",
    "tank_pressure_pa", "relief_pressure_pa", "valve_rated_flow_m3_s", "valve_rated_dp_pa",
    "valve_time_constant_s", "stroke_max_m", "p_piston_start", "p_rod_start",
)


@pytest.mark.parametrize("fmu_name,parameter", list(_parameter_cases()))
def test_every_parameter_is_checked_by_its_name(unzipped, ds, fmu_name, parameter):
    """Each parameter of modelDescription.xml, set invalid (0 for the counts,
    -1 for the reals: negative is wrong for every one of them), fails
    initialisation with a message naming exactly that parameter -- which
    also proves that the value references of the XML and the C tables
    agree."""
    md, _ = unzipped[fmu_name]
    assert parameter in {v.name for v in md.modelVariables if v.causality == "parameter"}
    params = _sample_parameters(ds, fmu_name)
    params[parameter] = 0 if parameter in ("motors", "cylinders") else -1.0
    drive = instantiate(unzipped, fmu_name)
    try:
        drive.fmu.setupExperiment(startTime=0.0)
        drive.fmu.enterInitializationMode()
        drive.set(**params)
        with pytest.raises(FMICallException):
            drive.fmu.exitInitializationMode()
    finally:
        drive.close()
    assert any(m.startswith(f"parameter {parameter} ") for m in drive.messages), drive.messages


@pytest.mark.parametrize("name", ["slew_drive", "luff_drive"])
def test_parameter_list_is_complete(unzipped, name):
    md, _ = unzipped[name]
    declared = {v.name for v in md.modelVariables if v.causality == "parameter"}
    expected = {"slew_drive": {"motors", *SLEW_REAL_PARAMETERS}, "luff_drive": {"cylinders", *LUFF_REAL_PARAMETERS}}
    assert declared == expected[name]


@pytest.mark.parametrize("name", ["slew_drive", "luff_drive"])
def test_start_values_of_binary_match_model_description(unzipped, name):
    """Right after instantiation the binary holds the start values the XML
    declares, and the outputs follow the start parameters."""
    md, _ = unzipped[name]
    drive = instantiate(unzipped, name)
    try:
        for v in md.modelVariables:
            if v.causality in ("parameter", "input"):
                if v.type == "Integer":
                    (value,) = drive.fmu.getInteger([v.valueReference])
                    assert value == int(v.start), v.name
                else:
                    (value,) = drive.fmu.getReal([v.valueReference])
                    assert value == float(v.start), v.name
        first, second = ("p_a", "p_b") if name == "slew_drive" else ("p_piston", "p_rod")
        assert drive.get(first, second, "spool") == [
            *drive.get(f"{first}_start", f"{second}_start"),
            0.0,
        ]
    finally:
        drive.close()


def test_non_finite_input_is_rejected_by_name(unzipped, ds):
    drive = open_drive(unzipped, "slew_drive", _sample_parameters(ds, "slew_drive"))
    try:
        with pytest.raises(FMICallException):
            drive.set(omega=math.nan)
    finally:
        drive.close()
    assert any("omega" in m and "not finite" in m for m in drive.messages), drive.messages


def test_parameters_are_fixed_after_initialisation(unzipped, ds):
    drive = open_drive(unzipped, "slew_drive", _sample_parameters(ds, "slew_drive"))
    try:
        with pytest.raises(FMICallException):
            drive.set(line_volume_m3=1.0e-3)
    finally:
        drive.close()
    assert any("line_volume_m3" in m and "fixed" in m for m in drive.messages), drive.messages


def test_start_pressure_outside_valve_range_is_rejected(unzipped, ds):
    params = _sample_parameters(ds, "luff_drive")
    params["p_rod_start"] = 1.1 * ds.luff_drive.relief_pressure_pa
    drive = instantiate(unzipped, "luff_drive")
    try:
        drive.fmu.setupExperiment(startTime=0.0)
        drive.fmu.enterInitializationMode()
        drive.set(**params)
        with pytest.raises(FMICallException):
            drive.fmu.exitInitializationMode()
    finally:
        drive.close()
    assert any(m.startswith("parameter p_rod_start ") and "relief_pressure_pa" in m for m in drive.messages)


def test_rod_not_thinner_than_piston_is_rejected(unzipped, ds):
    params = _sample_parameters(ds, "luff_drive")
    params["rod_diameter_m"] = params["piston_diameter_m"]
    drive = instantiate(unzipped, "luff_drive")
    try:
        drive.fmu.setupExperiment(startTime=0.0)
        drive.fmu.enterInitializationMode()
        drive.set(**params)
        with pytest.raises(FMICallException):
            drive.fmu.exitInitializationMode()
    finally:
        drive.close()
    assert any("rod_diameter_m" in m and "piston_diameter_m" in m for m in drive.messages)
