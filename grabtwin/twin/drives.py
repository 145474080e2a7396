"""The two drives of the twin, ideal or hydraulic.

An ideal drive delivers whatever effort the tracking controller asks for;
its pressures are the equivalents of that effort (grabtwin.twin.pressures).
A hydraulic drive is an FMU behind the bridge: the controller acts at the
hydraulic level, commanding the valve, and the FMU returns the torque or
force and the chamber pressures. Switching a drive between the two changes
nothing else in the twin.

Co-simulation is staggered (Gauss-Seidel, mechanics first): over the physics
step [t, t + dt] the joint receives the FMU's effort at t (``__call__``, which
also sets the valve from the state at t); then the FMU is advanced from t to
t + dt with the joint's state at t + dt (``finish``). For the oil column this
is symplectic Euler — the velocity is updated from the old pressure, the
pressure from the new velocity — which conserves its energy. Feeding the FMU
the state at t instead (Jacobi, forward Euler for the exchange) adds a
negative damping of about omega dt / 2: zeta = -0.06 on the luff cylinders'
~10 Hz mode at 2 ms, enough to outweigh the valve loop's damping at low boom
angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from grabtwin.fmu_bridge import FmuCoupling, builtin_mapping_path, load_mapping
from grabtwin.io.datasheet import Datasheet, flat_values
from grabtwin.model.luff_geometry import LuffKinematics, stroke_max_m
from grabtwin.twin.controller import Pid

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


# Default damping ratio the valve controller gives the drive's hydraulic
# mode. A critically centred valve has no flow-pressure coefficient at null,
# so the oil column (slew ~1 Hz, luff ~9 Hz on the sample machine) would ring
# undamped and a position loop around it would oscillate. More damping makes
# the drive softer at the swing frequency (the carriage gives way to the
# grab's pull), so this is the hydraulic-level damping a commissioning
# engineer tunes: ReplayOptions.hydraulic_damping_ratio.
HYDRAULIC_DAMPING_RATIO = 0.5
# The pressure feedback is high-passed a factor below the hydraulic mode, so
# the static load (the boom's weight, slew friction) never reduces the
# position loop's stiffness.
PRESSURE_FEEDBACK_CORNER_FRACTION = 0.2


def _clip(u: float) -> float:
    return -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)


class ValveController:
    """The tracking controller at the hydraulic level, in units of the valve
    command (clipped to the lever's range):

        u = (qd_ref + w (q_ref - q)) / K_v  -  k_p HP(p_load)

    Rate feedforward and proportional position feedback through the valve's
    no-load gain K_v, and dynamic (high-passed) load-pressure feedback, which
    acts like a flow-pressure coefficient K_ce = k_p Q_u and damps the
    hydraulic mode (Merritt, sec. 6.3: zeta_h = (K_ce / D) sqrt(beta J / V_t)).
    A critically centred valve holds a static load with the spool at null, so
    no integrator is needed.

    The gains come from the datasheet's valve (its no-load flow gain) and
    this twin's FMU; a supplier's drive with another flow gain scales the
    loop gain by the ratio. With the position loop at 1 Hz the slew loop sits
    near the classical limit K_v < 2 zeta_h omega_h (Merritt, sec. 7.2) of a
    valve with no flow-pressure coefficient of its own; ours has one as soon
    as the spool opens."""

    __slots__ = ("_inv_kv", "_w", "_kp", "_alpha", "_low", "_low2")

    def __init__(self, *, displacement: float, inertia: float, volume_total_m3: float, bulk_modulus_pa: float,
                 flow_per_unit_m3_s: float, bandwidth_hz: float, dt: float, p_load0: float,
                 damping_ratio: float = HYDRAULIC_DAMPING_RATIO):
        self._inv_kv = displacement / flow_per_unit_m3_s
        k_ce = damping_ratio * displacement * math.sqrt(volume_total_m3 / (bulk_modulus_pa * inertia))
        self._kp = k_ce / flow_per_unit_m3_s
        omega_h = displacement * math.sqrt(4.0 * bulk_modulus_pa / (volume_total_m3 * inertia))
        self._w = 2.0 * math.pi * bandwidth_hz
        self._alpha = min(1.0, PRESSURE_FEEDBACK_CORNER_FRACTION * omega_h * dt)
        self._low = p_load0
        self._low2 = 0.0

    def __call__(self, q: float, q_ref: float, qd_ref: float, p_load: float) -> float:
        # Two first-order high-passes in cascade: the feedback falls off with
        # the square of frequency below the corner, so the drive stays stiff at
        # the swing frequencies, a factor ~5 below the oil column.
        self._low += self._alpha * (p_load - self._low)
        hp1 = p_load - self._low
        self._low2 += self._alpha * (hp1 - self._low2)
        return _clip((qd_ref + self._w * (q_ref - q)) * self._inv_kv - self._kp * (hp1 - self._low2))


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
    """Slew hydromotors as an FMU; the joint coordinate is the slew angle."""

    def __init__(self, ds: Datasheet, mapping, *, dt: float, t0: float, p_a0: float, p_b0: float,
                 inertia_kg_m2: float, bandwidth_hz: float, damping_ratio: float, cache_dir=None):
        d = ds.slew_drive
        displacement = d.motors * d.motor_displacement_m3 * d.gear_ratio / (2.0 * math.pi)
        self._ctrl = ValveController(
            displacement=displacement, inertia=inertia_kg_m2, volume_total_m3=2.0 * d.line_volume_m3,
            bulk_modulus_pa=d.bulk_modulus_pa, bandwidth_hz=bandwidth_hz, damping_ratio=damping_ratio,
            flow_per_unit_m3_s=flow_per_unit_command(d.valve_rated_flow_m3_s, d.valve_rated_dp_pa,
                                                     d.supply_pressure_pa, d.tank_pressure_pa),
            dt=dt, p_load0=p_a0 - p_b0)
        self._cpl = FmuCoupling(mapping, datasheet_values=flat_values(ds), step_size_s=dt,
                                twin_values={"p_slew_a": p_a0, "p_slew_b": p_b0},
                                start_time_s=t0, cache_dir=cache_dir)
        self._dt = dt
        _start_outputs(self, self._cpl, ("p_slew_a", "p_slew_b"))
        self.valve = 0.0

    def __call__(self, t, q, qd, q_ref, qd_ref) -> float:
        p = self._p
        self.valve = self._ctrl(q, q_ref, qd_ref, p[self._i0] - p[self._i1])
        return self._effort

    def finish(self, t, q, qd) -> None:
        """Advance the FMU over [t, t + dt] with the joint's state at t + dt."""
        self._effort = self._cpl.advance(t, self._dt, position=q, rate=qd, valve=self.valve)
        self._p = self._cpl.pressure_values


class LuffFmuDrive(_FmuDriveBase):
    """Mast cylinders as an FMU; the FMU works in cylinder stroke, the joint
    in luff angle: stroke rate = lever * luff rate, torque = force * lever.
    The valve controller works in stroke: its position error is the luff
    error times the lever arm."""

    def __init__(self, ds: Datasheet, mapping, *, dt: float, t0: float, p_piston0: float, p_rod0: float,
                 inertia_kg_m2: float, luff0: float, bandwidth_hz: float, damping_ratio: float,
                 cache_dir=None):
        d = ds.luff_drive
        self._kin = LuffKinematics(ds)
        a_p = 0.25 * math.pi * d.piston_diameter_m**2
        self._ratio = (a_p - 0.25 * math.pi * d.rod_diameter_m**2) / a_p
        stroke_max = stroke_max_m(ds)
        _, lever0 = self._kin(luff0)
        self._ctrl = ValveController(
            displacement=d.cylinders * a_p, inertia=inertia_kg_m2 / lever0**2,
            volume_total_m3=2.0 * d.line_volume_m3 + d.cylinders * a_p * stroke_max,
            bulk_modulus_pa=d.bulk_modulus_pa, bandwidth_hz=bandwidth_hz, damping_ratio=damping_ratio,
            flow_per_unit_m3_s=flow_per_unit_command(d.valve_rated_flow_m3_s, d.valve_rated_dp_pa,
                                                     d.supply_pressure_pa, d.tank_pressure_pa),
            dt=dt, p_load0=p_piston0 - self._ratio * p_rod0)
        self._cpl = FmuCoupling(mapping, datasheet_values=flat_values(ds), step_size_s=dt,
                                twin_values={"luff_stroke_max_m": stroke_max,
                                             "p_luff_piston": p_piston0, "p_luff_rod": p_rod0},
                                start_time_s=t0, cache_dir=cache_dir)
        self._dt = dt
        _start_outputs(self, self._cpl, ("p_luff_piston", "p_luff_rod"))
        self.valve = 0.0

    def __call__(self, t, q, qd, q_ref, qd_ref) -> float:
        _, lever = self._kin(q)
        p = self._p
        p_load = p[self._i0] - self._ratio * p[self._i1]
        # In stroke: position error lever * (q_ref - q), reference rate lever * qd_ref.
        self.valve = self._ctrl(0.0, lever * (q_ref - q), lever * qd_ref, p_load)
        return self._effort * lever

    def finish(self, t, q, qd) -> None:
        """Advance the FMU over [t, t + dt] with the joint's state at t + dt."""
        stroke, lever = self._kin(q)
        self._effort = self._cpl.advance(t, self._dt, position=stroke, rate=lever * qd, valve=self.valve)
        self._p = self._cpl.pressure_values
