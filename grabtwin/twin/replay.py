"""Simulation master: replays a recorded machine log on the twin.

A fixed-step loop. The logged slew and luff angles (with their rates) are the
reference a tracking controller follows; the grab swings freely on its ropes.
The winch is taken as ideal: the logged ``cable_length`` is the unstretched
rope paid out, and the ropes' elasticity connects it to the grab (see
``Twin.set_paid_out_length``) — so a hoisting log changes the rope's rest
length and stiffness step by step while the model keeps its bodies (see the
README, "Cable length changes").

The simulated log holds, at the recorded sample times, the joint states, the
grab's centre of mass, the drive efforts and the pressures: those of the
FMUs for drives that are FMUs (``hydraulics``), with their valve commands,
else the pressure equivalents of the efforts (grabtwin.twin.pressures). Each recorded sample takes the state of the
nearest simulation step: at 2 ms steps that is within 1 ms of the recorded
time, a phase error of 0.05 deg on a 0.15 Hz swing.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal

from grabtwin.io.datasheet import Datasheet
from grabtwin.io.machine_log import MachineLog
from grabtwin.model.luff_geometry import lever_arm_m
from grabtwin.model.parameters import (
    MechanicalModel,
    ModelOptions,
    luff_inertia_about_pivot_kg_m2,
    slew_inertia_about_axis_kg_m2,
    static_luff_torque_nm,
)
from grabtwin.twin.controller import Pid, pole_placement_gains
from grabtwin.twin.drives import (
    HYDRAULICS,
    FmuMappings,
    LuffFmuDrive,
    SlewFmuDrive,
    TorqueDrive,
    hydraulic_tracking_pid,
)
from grabtwin.twin.machine import Twin
from grabtwin.twin.pressures import (
    annulus_area_m2,
    luff_pressures_pa,
    piston_area_m2,
    slew_pressures_pa,
)


@dataclass(frozen=True)
class ReplayOptions:
    backend: str = "pybullet"
    timestep_s: float = 2e-3
    model: ModelOptions = field(default_factory=ModelOptions)
    tracking_bandwidth_hz: float = 1.0
    hydraulics: str = "none"  # none | slew | full: which drives are FMUs
    fmus: FmuMappings = field(default_factory=FmuMappings)
    fmu_cache_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.hydraulics not in HYDRAULICS:
            raise ValueError(f"hydraulics: {self.hydraulics!r} is not one of {', '.join(HYDRAULICS)}")


@dataclass(frozen=True)
class ReplayResult:
    columns: dict[str, np.ndarray]  # simulated log, SI, at the recorded sample times
    backend: str
    timestep_s: float
    segments: int
    wall_time_s: float
    simulated_time_s: float

    @property
    def real_time_factor(self) -> float:
        """Wall time per simulated time (< 1 is faster than real time)."""
        return self.wall_time_s / self.simulated_time_s


def _reference(log: MachineLog, t_grid: np.ndarray, column: str, cutoff_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Smooth reference angle and rate on the step grid.

    Encoder quantisation (1e-4 rad steps) fed straight into a stiff tracking
    loop would become torque noise of tens of bar; a zero-phase low-pass at
    the controller's bandwidth keeps all the motion the machine really made
    (slews, the carriage's reaction to the swing) and drops what no drive
    could follow. The rate is the derivative of the same smooth signal, so
    angle and rate references agree.
    """
    angle = np.interp(t_grid, log.time, log[column])
    dt = t_grid[1] - t_grid[0]
    b, a = signal.butter(2, cutoff_hz, fs=1.0 / dt)
    # Pad with the end values: the log starts and ends at rest.
    smooth = signal.filtfilt(b, a, angle, padtype="constant", method="gust")
    return smooth, np.gradient(smooth, dt)


def _check_log_fits_machine(ds: Datasheet, log: MachineLog, options: ReplayOptions) -> None:
    """A log outside the machine's ranges means the wrong datasheet or a bad
    recording: say which column leaves which range, and where."""
    checks = [("cable_length", ds.cable.length_min_m, ds.cable.length_max_m, "[cable] length_min_m..length_max_m")]
    if options.hydraulics == "full":
        # The mast cylinders cannot stroke beyond their ends.
        checks.append(("luff_angle", math.radians(ds.boom.luff_min_deg), math.radians(ds.boom.luff_max_deg),
                       "[boom] luff_min_deg..luff_max_deg"))
    for column, low, high, keys in checks:
        values = log[column]
        bad = np.nonzero((values < low) | (values > high))[0]
        if len(bad):
            raise ValueError(
                f"{log.source}: column '{column}' row {bad[0] + 1}: {values[bad[0]]:g} is outside the "
                f"datasheet's {keys} = {low:g}..{high:g} ({ds.source})"
            )


def replay(datasheet: Datasheet, log: MachineLog, options: ReplayOptions = ReplayOptions()) -> ReplayResult:
    _check_log_fits_machine(datasheet, log, options)
    t_log = log.time
    dt = options.timestep_s
    n_steps = int(math.ceil((t_log[-1] - t_log[0]) / dt)) + 1
    t_grid = t_log[0] + dt * np.arange(n_steps)
    cutoff = options.tracking_bandwidth_hz
    slew_ref, slew_rate_ref = _reference(log, t_grid, "slew_angle", cutoff)
    luff_ref, luff_rate_ref = _reference(log, t_grid, "luff_angle", cutoff)
    cable = log["cable_length"]
    cable_ref = np.interp(t_grid, t_log, cable)
    hoisting = bool(np.ptp(cable) > 0.0)
    # Sample k of the log is taken at step sample_step[k] (nearest step).
    sample_step = np.clip(np.rint((t_log - t_log[0]) / dt).astype(int), 0, n_steps - 1)

    n = len(t_log)
    out = {name: np.empty(n) for name in (
        "slew_angle", "slew_rate", "luff_angle", "luff_rate", "cable_length",
        "slew_torque", "luff_torque", "grab_x", "grab_y", "grab_z",
        "valve_slew", "valve_luff", "p_slew_a", "p_slew_b", "p_luff_piston", "p_luff_rod",
    )}

    with Twin(
        datasheet, float(cable[0]), backend=options.backend, timestep_s=dt, options=options.model
    ) as twin:
        model = twin.model
        twin.place(float(slew_ref[0]), float(luff_ref[0]),
                   slew_rate=float(slew_rate_ref[0]), luff_rate=float(luff_rate_ref[0]))
        slew_drive, luff_drive = _open_drives(datasheet, log, model, options, float(luff_ref[0]), t_grid[0])
        try:
            i_slew, i_luff = twin.i_slew, twin.i_luff
            check = twin.backend.check
            # Python floats: the loop indexes single values, where numpy
            # scalars cost several times more per operation.
            times, sr, srr, lr, lrr = (a.tolist() for a in (t_grid, slew_ref, slew_rate_ref, luff_ref, luff_rate_ref))
            k = 0
            start = _time.perf_counter()
            state = twin.read()
            for i in range(n_steps):
                q, qd = state.q, state.qd
                t = times[i]
                tau_slew = slew_drive(t, q[i_slew], qd[i_slew], sr[i], srr[i])
                tau_luff = luff_drive(t, q[i_luff], qd[i_luff], lr[i], lrr[i])
                while k < n and sample_step[k] == i:
                    # The state before this step is the state at t_grid[i].
                    out["slew_angle"][k], out["slew_rate"][k] = q[i_slew], qd[i_slew]
                    out["luff_angle"][k], out["luff_rate"][k] = q[i_luff], qd[i_luff]
                    out["cable_length"][k] = cable_ref[i]
                    out["slew_torque"][k], out["luff_torque"][k] = tau_slew, tau_luff
                    out["grab_x"][k], out["grab_y"][k], out["grab_z"][k] = twin.grab_com()
                    out["valve_slew"][k], out["valve_luff"][k] = slew_drive.valve, luff_drive.valve
                    for name, value in slew_drive.pressures.items():
                        out[name][k] = value
                    for name, value in luff_drive.pressures.items():
                        out[name][k] = value
                    if k % 10 == 0:
                        check()
                    k += 1
                if hoisting:
                    twin.set_paid_out_length(cable_ref[i])
                twin.step(state, tau_slew, tau_luff)
                state = twin.read()
                q, qd = state.q, state.qd
                slew_drive.finish(t, q[i_slew], qd[i_slew])
                luff_drive.finish(t, q[i_luff], qd[i_luff])
            wall = _time.perf_counter() - start
            check()
        finally:
            slew_drive.close()
            luff_drive.close()

    # Rope paid out by the winch, as a winch encoder reports it.
    out["cable_rate"] = np.gradient(out["cable_length"], t_log) if hoisting else np.zeros(n)
    if not slew_drive.hydraulic:
        out["p_slew_a"], out["p_slew_b"] = slew_pressures_pa(datasheet.slew_drive, out["slew_torque"])
        del out["valve_slew"]
    if not luff_drive.hydraulic:
        out["p_luff_piston"], out["p_luff_rod"] = luff_pressures_pa(datasheet, out["luff_torque"], out["luff_angle"])
        del out["valve_luff"]
    columns = {"time": t_log.copy(), **out}
    return ReplayResult(
        columns=columns, backend=options.backend, timestep_s=dt, segments=model.segments,
        wall_time_s=wall, simulated_time_s=float(t_grid[-1] - t_grid[0]),
    )


def _first_pressure(log: MachineLog, column: str) -> float | None:
    """The recorded pressure at the start of the log, where there is one."""
    if not log.has(column):
        return None
    values = log[column][np.isfinite(log[column])]
    return float(values[0]) if len(values) else None


def _open_drives(ds: Datasheet, log: MachineLog, model: MechanicalModel, options: ReplayOptions,
                 luff0: float, t0: float):
    """Slew and luff drives for this replay. Hydraulic drives start from the
    recorded line pressures where the log has them (the machine's own
    state at t0); the piston pressure is the one that holds the boom at rest,
    so that the replay starts in equilibrium."""
    dt, bw = options.timestep_s, options.tracking_bandwidth_hz
    static_luff = static_luff_torque_nm(model, luff0)
    slew_inertia = slew_inertia_about_axis_kg_m2(model, luff0)
    luff_inertia = luff_inertia_about_pivot_kg_m2(model)
    slew = TorqueDrive(Pid(pole_placement_gains(slew_inertia, bw), dt))
    luff = TorqueDrive(Pid(pole_placement_gains(luff_inertia, bw), dt, initial_effort=static_luff))
    try:
        if options.hydraulics in ("slew", "full"):
            sd = ds.slew_drive
            mean = 0.5 * (sd.supply_pressure_pa + sd.tank_pressure_pa)
            p_a = _first_pressure(log, "p_slew_a")
            p_b = _first_pressure(log, "p_slew_b")
            pid = hydraulic_tracking_pid(slew_inertia, bw, sd.valve_time_constant_s, dt)
            slew = SlewFmuDrive(ds, options.fmus.slew_mapping(), pid=pid, dt=dt, t0=t0,
                                p_a0=mean if p_a is None else p_a, p_b0=mean if p_b is None else p_b,
                                cache_dir=options.fmu_cache_dir)
        if options.hydraulics == "full":
            ld = ds.luff_drive
            p_rod = _first_pressure(log, "p_luff_rod")
            p_rod = ld.tank_pressure_pa if p_rod is None else p_rod
            force = static_luff / float(lever_arm_m(ds, luff0))
            p_piston = (force / ld.cylinders + p_rod * annulus_area_m2(ld)) / piston_area_m2(ld)
            pid = hydraulic_tracking_pid(luff_inertia, bw, ld.valve_time_constant_s, dt, initial_effort=static_luff)
            luff = LuffFmuDrive(ds, options.fmus.luff_mapping(), pid=pid, dt=dt, t0=t0, p_piston0=p_piston,
                                p_rod0=p_rod, cache_dir=options.fmu_cache_dir)
    except BaseException:
        slew.close()
        luff.close()
        raise
    return slew, luff
