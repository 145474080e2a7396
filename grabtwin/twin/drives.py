"""The two drives of the twin, ideal or hydraulic.

An ideal drive delivers whatever effort the tracking controller asks for;
its pressures are the equivalents of that effort (grabtwin.twin.pressures).
A hydraulic drive is an FMU behind the bridge: the controller acts at the
hydraulic level, commanding the valve (the same tracking PID asks for an
effort, an effort loop on the load pressure sets the valve: EffortLoop), and
the FMU returns the torque or force and the chamber pressures. Switching a
drive between the two changes nothing else in the twin.

Co-simulation is staggered (Gauss-Seidel, mechanics first): over the physics
step [t, t + dt] the joint receives the FMU's effort at t (``__call__``, which
also sets the valve from the state at t); then the FMU is advanced from t to
t + dt with the joint's state at t + dt (``finish``). For the oil column this
is symplectic Euler — the velocity is updated from the old pressure, the
pressure from the new velocity — which conserves its energy. Feeding the FMU
the state at t instead (Jacobi, forward Euler for the exchange) adds a
negative damping of about omega dt / 2: zeta = -0.06 on the luff cylinders'
~10 Hz mode at 2 ms, which destabilised the luff drive at low boom angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from grabtwin.fmu_bridge import FmuCoupling, builtin_mapping_path, load_mapping
from grabtwin.io.datasheet import Datasheet, flat_values
from grabtwin.model.luff_geometry import LuffKinematics, stroke_max_m
from grabtwin.model.parameters import (
    MechanicalModel,
    luff_gravity_moment_nm,
    luff_inertia_about_pivot_kg_m2,
    slew_inertia_about_axis_kg_m2,
    slowest_swing_rad_s,
)
from grabtwin.twin.controller import HOLD_TO_TRACKING_BANDWIDTH, Pid, PidGains, tracking_gains
from grabtwin.twin.pressures import (
    annulus_area_m2,
    piston_area_m2,
    slew_displacement_m3_per_rad,
)

HYDRAULICS = ("none", "slew", "full")


@dataclass(frozen=True)
class FmuMappings:
    """Which FMU drives which joint (default: ours)."""

    slew: Path | None = None
    luff: Path | None = None

    def slew_mapping(self):
        return load_mapping(self.slew or builtin_mapping_path("slew_drive"))

    def luff_mapping(self):
        return load_mapping(self.luff or builtin_mapping_path("luff_drive"))


class TorqueDrive:
    """Ideal drive: the tracking controller's effort is applied as it is."""

    hydraulic = False
    valve = math.nan
    pressures: dict[str, float] = {}

    def __init__(self, pid: Pid):
        self._pid = pid

    def __call__(self, t, q, qd, q_ref, qd_ref) -> float:
        return self._pid(q, qd, q_ref, qd_ref)

    def finish(self, t, q, qd) -> None:
        pass

    def close(self) -> None:
        pass


def flow_per_unit_command(rated_flow_m3_s: float, rated_dp_pa: float, supply_pa: float, tank_pa: float) -> float:
    """Valve flow per unit command with no load: each metering edge sees half
    the supply-to-tank drop, Q = Q_rated sqrt(dp_edge / dp_rated) (Merritt,
    sec. 5.2)."""
    return rated_flow_m3_s * math.sqrt(0.5 * (supply_pa - tank_pa) / rated_dp_pa)


# The effort loop's bandwidth is the spool's: omega_e = 1 / tau_spool gives
# the loop omega_e / (s (tau s + 1)) a phase margin of 52 deg whatever the
# machine. The tracking PID around it must be slower by this factor: its
# triple pole at omega_c puts its own crossover near 3 omega_c, where the
# effort loop's lag has to stay small. Linearised closed loop (carriage on
# its oil column, spool lag, grab as a pendulum; sample machine and the
# datasheet spec's example machine, whose oil column is at 0.99 and 0.53 Hz):
# at 4.5 the least damped drive mode (2.7 Hz) keeps a damping ratio of 0.099
# and 0.076; at 3.2 (1 Hz tracking with a 0.05 s spool) it is unstable.
EFFORT_TO_TRACKING_BANDWIDTH = 4.5


def hydraulic_tracking_bandwidth_hz(requested_hz: float, valve_time_constant_s: float) -> float:
    """The tracking bandwidth a hydraulic drive can carry: the requested one,
    or less where the valve is too slow for it (EFFORT_TO_TRACKING_BANDWIDTH)."""
    return min(requested_hz, 1.0 / (2.0 * math.pi * EFFORT_TO_TRACKING_BANDWIDTH * valve_time_constant_s))


def tracking_gains_for(ds: Datasheet, model: MechanicalModel, luff0_rad: float, bandwidth_hz: float,
                       hydraulics: str) -> tuple[PidGains, PidGains]:
    """The slew and luff tracking controllers' gains of a twin whose drives
    open at luff angle ``luff0_rad`` (the slew inertia is taken there): at
    HOLD_TO_TRACKING_BANDWIDTH times the references' ``bandwidth_hz``, or at
    the bandwidth its valve can carry for a drive
    that is an FMU (``hydraulics``); the integrators kept passive down to the
    machine's slowest swing; the luff's weight fed forward. One place for the
    replay, the live runtime, the validation suite and the swing-mode
    linearisation (grabtwin.twin.swing_modes)."""
    slew_bw = luff_bw = hold_bw = HOLD_TO_TRACKING_BANDWIDTH * bandwidth_hz
    if hydraulics in ("slew", "full"):
        slew_bw = hydraulic_tracking_bandwidth_hz(hold_bw, ds.slew_drive.valve_time_constant_s)
    if hydraulics == "full":
        luff_bw = hydraulic_tracking_bandwidth_hz(hold_bw, ds.luff_drive.valve_time_constant_s)
    slowest = slowest_swing_rad_s(model, ds.cable.length_max_m)
    return (
        tracking_gains(slew_inertia_about_axis_kg_m2(model, luff0_rad), slew_bw, slowest),
        tracking_gains(luff_inertia_about_pivot_kg_m2(model), luff_bw, slowest,
                       gravity_nm=luff_gravity_moment_nm(model)),
    )


class EffortLoop:
    """The valve command that makes a valve-controlled drive deliver the
    effort the tracking controller asks for (the inner loop of a cascade;
    clipped to the lever's range):

        u = (A v) / Q_u  +  k (p_ref - p_load),   p_ref = effort / (effective area)

    The first term is the flow the actuator's own motion consumes (rate
    feedforward through the valve's no-load flow gain Q_u), so the pressure
    loop only has to supply the compression flow; the second closes the loop
    on the load pressure, dp_load/dt = G Q_u u, with k = omega_e / (G Q_u).
    Whatever the machine's oil-column frequency, the drive is then an effort
    source of bandwidth omega_e (the spool's) for the tracking PID, which
    holds position, static loads and any mismatch of a supplier's FMU (its
    integrator). Driving the valve from a position error directly instead
    bounds the loop gain by the oil column (K_v < 2 zeta_h omega_h, Merritt
    sec. 7.2): on the datasheet spec's example machine (heavy carriage,
    small motors, oil column at 0.53 Hz) a 1 Hz position loop limit-cycled at
    0.4 Hz with 233 bar standard deviation of the load pressure."""

    __slots__ = ("_ff", "_k", "_p_per_effort")

    def __init__(self, *, flow_per_rate: float, flow_per_unit_m3_s: float, pressure_rate_per_flow: float,
                 pressure_per_effort: float, bandwidth_rad_s: float):
        self._ff = flow_per_rate / flow_per_unit_m3_s
        self._k = bandwidth_rad_s / (pressure_rate_per_flow * flow_per_unit_m3_s)
        self._p_per_effort = pressure_per_effort

    def __call__(self, effort: float, rate: float, p_load: float) -> float:
        u = self._ff * rate + self._k * (effort * self._p_per_effort - p_load)
        return -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)  # the lever's range


def _start_outputs(drive, coupling: FmuCoupling, columns: tuple[str, str]) -> None:
    """The drive's view of the FMU outputs at the start: effort, pressure
    values, and where its two chamber pressures sit among them (a mapping
    must deliver both)."""
    names = coupling.pressure_columns
    missing = [c for c in columns if c not in names]
    if missing:
        raise ValueError(f"{coupling.mapping.source}: [outputs.pressures] must map {', '.join(missing)}")
    drive._i0, drive._i1 = names.index(columns[0]), names.index(columns[1])
    drive._effort = coupling.initial.effort
    drive._p = list(coupling.pressure_values)
    drive._columns = names


class _FmuDriveBase:
    hydraulic = True

    @property
    def pressures(self) -> dict[str, float]:
        """Chamber pressures at the time of the state of the last call."""
        return dict(zip(self._columns, self._p))

    def close(self) -> None:
        self._cpl.close()


class SlewFmuDrive(_FmuDriveBase):
    """Slew hydromotors as an FMU; the joint coordinate is the slew angle.
    The tracking PID asks for a torque, the effort loop sets the valve."""

    def __init__(self, ds: Datasheet, mapping, *, pid: Pid, dt: float, t0: float, p_a0: float, p_b0: float,
                 cache_dir=None):
        d = ds.slew_drive
        displacement = slew_displacement_m3_per_rad(d)
        self._pid = pid
        self._loop = EffortLoop(
            flow_per_rate=displacement, pressure_rate_per_flow=4.0 * d.bulk_modulus_pa / (2.0 * d.line_volume_m3),
            pressure_per_effort=1.0 / (d.mech_efficiency * displacement),
            flow_per_unit_m3_s=flow_per_unit_command(d.valve_rated_flow_m3_s, d.valve_rated_dp_pa,
                                                     d.supply_pressure_pa, d.tank_pressure_pa),
            bandwidth_rad_s=1.0 / d.valve_time_constant_s)
        self._cpl = FmuCoupling(mapping, datasheet_values=flat_values(ds), step_size_s=dt, joint="rotational",
                                twin_values={"p_slew_a": p_a0, "p_slew_b": p_b0},
                                start_time_s=t0, cache_dir=cache_dir)
        self._dt = dt
        _start_outputs(self, self._cpl, ("p_slew_a", "p_slew_b"))
        self.valve = 0.0

    def __call__(self, t, q, qd, q_ref, qd_ref) -> float:
        p = self._p
        self.valve = self._loop(self._pid(q, qd, q_ref, qd_ref), qd, p[self._i0] - p[self._i1])
        return self._effort

    def finish(self, t, q, qd) -> None:
        """Advance the FMU over [t, t + dt] with the joint's state at t + dt."""
        self._effort = self._cpl.advance(t, self._dt, position=q, rate=qd, valve=self.valve)
        self._p = self._cpl.pressure_values


class ValveSlewDrive(SlewFmuDrive):
    """The slew FMU driven by a valve command set from outside (``command``,
    held until it is set again): the operator's lever plus whatever a swing
    damping controller adds (grabtwin.assist.damping), as on the machine,
    where nothing closes a loop on the slew angle. The tracking loop is not
    there, so nothing in the twin fights the command."""

    def __init__(self, ds: Datasheet, mapping, *, dt: float, t0: float, p_a0: float, p_b0: float, cache_dir=None):
        super().__init__(ds, mapping, pid=None, dt=dt, t0=t0, p_a0=p_a0, p_b0=p_b0, cache_dir=cache_dir)
        self.command = 0.0

    def __call__(self, t, q, qd, q_ref, qd_ref) -> float:
        c = self.command
        self.valve = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)  # the lever's range
        return self._effort


class LuffFmuDrive(_FmuDriveBase):
    """Mast cylinders as an FMU; the FMU works in cylinder stroke, the joint
    in luff angle: stroke rate = lever * luff rate, torque = force * lever.
    The tracking PID asks for a luff torque (the static one fed forward),
    the effort loop sets the valve for the cylinder force."""

    def __init__(self, ds: Datasheet, mapping, *, pid: Pid, dt: float, t0: float, p_piston0: float,
                 p_rod0: float, cache_dir=None):
        d = ds.luff_drive
        self._kin = LuffKinematics(ds)
        a_p, a_r = piston_area_m2(d), annulus_area_m2(d)
        self._ratio = a_r / a_p
        stroke_max = stroke_max_m(ds)
        # p_load = p_piston - ratio p_rod, so force = cylinders a_p p_load; its
        # rate per valve flow with the chambers at mid-stroke (the loop's gain
        # varies with stroke by the chamber volumes; the PID absorbs it).
        v_piston = d.line_volume_m3 + d.cylinders * a_p * 0.5 * stroke_max
        v_rod = d.line_volume_m3 + d.cylinders * a_r * 0.5 * stroke_max
        self._pid = pid
        self._loop = EffortLoop(
            flow_per_rate=d.cylinders * a_p,
            pressure_rate_per_flow=d.bulk_modulus_pa * (1.0 / v_piston + self._ratio / v_rod),
            pressure_per_effort=1.0 / (d.cylinders * a_p),
            flow_per_unit_m3_s=flow_per_unit_command(d.valve_rated_flow_m3_s, d.valve_rated_dp_pa,
                                                     d.supply_pressure_pa, d.tank_pressure_pa),
            bandwidth_rad_s=1.0 / d.valve_time_constant_s)
        self._cpl = FmuCoupling(mapping, datasheet_values=flat_values(ds), step_size_s=dt, joint="linear",
                                twin_values={"luff_stroke_max_m": stroke_max,
                                             "p_luff_piston": p_piston0, "p_luff_rod": p_rod0},
                                start_time_s=t0, cache_dir=cache_dir)
        self._dt = dt
        _start_outputs(self, self._cpl, ("p_luff_piston", "p_luff_rod"))
        self.valve = 0.0
        self._q = self._lever = math.nan  # kinematics of the last finish(); NaN equals nothing

    def __call__(self, t, q, qd, q_ref, qd_ref) -> float:
        # The state at t is the one finish() just had at the end of the last step.
        lever = self._lever if q == self._q else self._kin(q)[1]
        p = self._p
        torque = self._pid(q, qd, q_ref, qd_ref)
        self.valve = self._loop(torque / lever, lever * qd, p[self._i0] - self._ratio * p[self._i1])
        return self._effort * lever

    def finish(self, t, q, qd) -> None:
        """Advance the FMU over [t, t + dt] with the joint's state at t + dt."""
        stroke, lever = self._kin(q)
        self._q, self._lever = q, lever
        self._effort = self._cpl.advance(t, self._dt, position=stroke, rate=lever * qd, valve=self.valve)
        self._p = self._cpl.pressure_values
