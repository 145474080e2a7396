"""Test rig for the validation cases: the twin with its joints held or driven.

The loop behind :func:`grabtwin.validation.free_swing.free_swing` (both
joints held) and the cases that need more than a fixed pose: a slew reference turning at a
constant rate, a stiffer hold (the axial bounce sees the hold's vertical
compliance at the boom tip), an initial rope stretch offset, and drives
other than the hold (the slew FMU with its valve centred, the hydraulic
drives of grabtwin.twin.drives). Every actuator is a
grabtwin.twin.core.Actuator, and the rig steps the twin through the same
core as the replay and the live runtime, with references of its own.

The PD hold is critically damped at ``bandwidth_hz`` on the joint's own
rigid inertia, effort = ff + J (w^2 (q_ref - q) + 2 w (qd_ref - qd)). It is
explicit: semi-implicit Euler keeps it stable for w dt < 2, and the cases
keep w dt <= 0.32.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import (
    MechanicalModel,
    ModelOptions,
    luff_inertia_about_pivot_kg_m2,
    slew_inertia_about_axis_kg_m2,
    static_luff_torque_nm,
)
from grabtwin.model.urdf import HOOK, STRETCH
from grabtwin.twin.core import Actuator, SteppingCore
from grabtwin.twin.machine import Twin

UNDAMPED = ModelOptions(bending_damping_ratio=0.0, boom_damping_ratio=0.0)


def _quat_xy(about_x: float, about_y: float) -> tuple[float, float, float, float]:
    """Rotation about x, then about the rotated y, as (w, x, y, z); the
    composition Twin.place uses for the swing deflection."""
    cx, sx = math.cos(0.5 * about_x), math.sin(0.5 * about_x)
    cy, sy = math.cos(0.5 * about_y), math.sin(0.5 * about_y)
    return (cx * cy, sx * cy, cx * sy, sx * sy)


class PdHold:
    """Critically damped PD hold on one joint (see the module docstring)."""

    hydraulic = False
    valve = math.nan

    def __init__(self, inertia_kg_m2: float, bandwidth_hz: float, feedforward: float = 0.0):
        w = 2.0 * math.pi * bandwidth_hz
        self._kp, self._kd, self._ff = inertia_kg_m2 * w * w, 2.0 * inertia_kg_m2 * w, feedforward
        self.pressures: dict[str, float] = {}  # a hold has none

    def __call__(self, t, q, qd, q_ref, qd_ref) -> float:
        return self._ff + self._kp * (q_ref - q) + self._kd * (qd_ref - qd)

    def finish(self, t, q, qd) -> None:
        pass

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class Pose:
    """Initial state and joint references. The slew reference turns at
    ``slew_rate_rad_s`` from 0 (the carriage starts at that rate)."""

    luff_rad: float
    slew_rate_rad_s: float = 0.0
    swing_rad: tuple[float, float] = (0.0, 0.0)  # about radial x, about tangential y
    stretch_offset_m: float = 0.0  # added to the static stretch at the start
    # The grab turned at the hook relative to the rope (about x, about y):
    # with swing_rad it sets how much of the grab-rocking mode is excited.
    hook_rad: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class RigRecord:
    time_s: np.ndarray
    grab_com_m: np.ndarray  # (n, 3), world frame
    slew_rad: np.ndarray
    luff_rad: np.ndarray
    stretch_m: np.ndarray
    pressures: dict[str, np.ndarray]
    model: MechanicalModel = field(repr=False)


# Builds an actuator once the twin (and so the model) exists.
ActuatorFactory = Callable[[Twin], Actuator]


def slew_hold(bandwidth_hz: float) -> ActuatorFactory:
    def make(twin: Twin):
        # The carriage and boom only: the stiffness is what the engine's
        # step must carry, and the hanging mass decouples at 20 Hz and more.
        luff = float(twin.backend.read().q[twin.i_luff])
        return PdHold(slew_inertia_about_axis_kg_m2(twin.model, luff), bandwidth_hz)
    return make


def luff_hold(bandwidth_hz: float) -> ActuatorFactory:
    def make(twin: Twin):
        luff = float(twin.backend.read().q[twin.i_luff])
        return PdHold(luff_inertia_about_pivot_kg_m2(twin.model), bandwidth_hz,
                      feedforward=static_luff_torque_nm(twin.model, luff))
    return make


def run_rig(
    datasheet: Datasheet,
    cable_length_m: float,
    pose: Pose,
    *,
    backend: str,
    duration_s: float,
    timestep_s: float,
    options: ModelOptions = UNDAMPED,
    slew: ActuatorFactory | None = None,
    luff: ActuatorFactory | None = None,
    sample_every: int = 5,
) -> RigRecord:
    """Run the twin from ``pose`` for ``duration_s`` with these actuators
    (default: both joints held at 20 Hz, as free_swing does); the state is
    sampled every ``sample_every`` steps (before each step)."""
    slew = slew_hold(20.0) if slew is None else slew
    luff = luff_hold(20.0) if luff is None else luff
    with Twin(datasheet, cable_length_m, backend=backend, timestep_s=timestep_s, options=options) as twin:
        twin.place(0.0, pose.luff_rad, slew_rate=pose.slew_rate_rad_s, swing_rad=pose.swing_rad)
        if pose.stretch_offset_m:
            stretch = twin.stretch_rest_m + twin.model.static_stretch_m() + pose.stretch_offset_m
            twin.backend.set_state({STRETCH: stretch})
        if any(pose.hook_rad):
            twin.backend.set_state({}, None, {HOOK: _quat_xy(*pose.hook_rad)})
        slew_act, luff_act = slew(twin), luff(twin)
        try:
            return _loop(twin, pose, slew_act, luff_act, duration_s, timestep_s, sample_every)
        finally:
            slew_act.close()
            luff_act.close()


class RigReference:
    """The rig's references: the slew turning at a constant rate from 0, the
    luff held, the rope as built."""

    def __init__(self, pose: Pose, dt: float, cable_length_m: float):
        self._rate, self._luff, self._dt, self._cable = pose.slew_rate_rad_s, pose.luff_rad, dt, cable_length_m

    def start(self) -> tuple[float, float, float, float]:
        return 0.0, self._rate, self._luff, 0.0

    def steps(self, i0: int, i1: int) -> np.ndarray:
        t = np.arange(i0, i1) * self._dt
        return np.column_stack([self._rate * t, np.full_like(t, self._rate), np.full_like(t, self._luff),
                                np.zeros_like(t), np.full_like(t, self._cable)])


# Samples per advance of the core, between two divergence checks.
CHECK_EVERY_SAMPLES = 100


def _loop(twin: Twin, pose: Pose, slew_act, luff_act, duration_s, dt, sample_every) -> RigRecord:
    n = round(duration_s / dt)
    core = SteppingCore(twin, slew_act, luff_act, RigReference(pose, dt, twin.model.cable_length_m))
    sample_times = np.arange(0, n + 1, sample_every) * dt
    frames = []
    for k in range(0, len(sample_times), CHECK_EVERY_SAMPLES):
        frames.append(core.advance(sample_times[k:k + CHECK_EVERY_SAMPLES]))
        core.check()
    col = {name: np.concatenate([f.columns[name] for f in frames]) for name in frames[0].columns}
    names = [*slew_act.pressures, *luff_act.pressures]
    return RigRecord(
        sample_times, np.column_stack([col["grab_x"], col["grab_y"], col["grab_z"]]), col["slew_angle"],
        col["luff_angle"], col["rope_stretch"], {k: col[k] for k in names}, twin.model,
    )


class CentredSlewFmu:
    """The slew drive FMU with its valve held centred (no controller): the
    carriage rides on the oil columns of the two lines. Same staggered
    coupling as grabtwin.twin.drives.SlewFmuDrive: the joint receives the
    FMU's torque at t, then the FMU is advanced from t to t + dt with the
    carriage's rate at t + dt."""

    hydraulic = True
    valve = 0.0  # held centred

    def __init__(self, datasheet: Datasheet, *, dt: float, p_a0: float, p_b0: float, cache_dir=None):
        from grabtwin.fmu_bridge import FmuCoupling
        from grabtwin.io.datasheet import flat_values
        from grabtwin.twin.drives import FmuMappings

        self._cpl = FmuCoupling(FmuMappings().slew_mapping(), datasheet_values=flat_values(datasheet),
                                step_size_s=dt, twin_values={"p_slew_a": p_a0, "p_slew_b": p_b0},
                                start_time_s=0.0, cache_dir=cache_dir)
        self._dt = dt
        self._effort = self._cpl.initial.effort
        self._columns = self._cpl.pressure_columns
        self._p = list(self._cpl.pressure_values)

    @property
    def pressures(self) -> dict[str, float]:
        return dict(zip(self._columns, self._p))

    def __call__(self, t, q, qd, q_ref, qd_ref) -> float:
        return self._effort

    def finish(self, t, q, qd) -> None:
        self._effort = self._cpl.advance(t, self._dt, position=q, rate=qd, valve=0.0)
        self._p = self._cpl.pressure_values

    def close(self) -> None:
        self._cpl.close()


def centred_slew_fmu(p_a0: float, p_b0: float, cache_dir=None) -> ActuatorFactory:
    def make(twin: Twin):
        return CentredSlewFmu(twin.datasheet, dt=twin.timestep_s, p_a0=p_a0, p_b0=p_b0, cache_dir=cache_dir)
    return make
