"""Simulation master: replays a recorded machine log on the twin.

A fixed-step loop. The logged slew and luff angles (with their rates) are the
reference a tracking controller follows; the grab swings freely on its ropes.
The winch is taken as ideal: the logged ``cable_length`` is the unstretched
rope paid out, and the ropes' elasticity connects it to the grab (see
``Twin.set_paid_out_length``) — so a hoisting log changes the rope's rest
length and stiffness step by step while the model keeps its bodies (see the
README, "Cable length changes").

The simulated log holds, at the recorded sample times, the joint states, the
grab's centre of mass and the pressure equivalents of the drive efforts
(grabtwin.twin.pressures). Each recorded sample takes the state of the
nearest simulation step: at 2 ms steps that is within 1 ms of the recorded
time, a phase error of 0.05 deg on a 0.15 Hz swing.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from grabtwin.io.datasheet import Datasheet
from grabtwin.io.machine_log import MachineLog
from grabtwin.model.parameters import (
    ModelOptions,
    luff_inertia_about_pivot_kg_m2,
    slew_inertia_about_axis_kg_m2,
    static_luff_torque_nm,
)
from grabtwin.twin.controller import Pid, pole_placement_gains
from grabtwin.twin.machine import Twin
from grabtwin.twin.pressures import luff_pressures_pa, slew_pressures_pa


@dataclass(frozen=True)
class ReplayOptions:
    backend: str = "pybullet"
    timestep_s: float = 2e-3
    model: ModelOptions = field(default_factory=ModelOptions)
    tracking_bandwidth_hz: float = 1.0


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


def replay(datasheet: Datasheet, log: MachineLog, options: ReplayOptions = ReplayOptions()) -> ReplayResult:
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
        "slew_angle", "slew_rate", "luff_angle", "luff_rate", "cable_length", "cable_rate",
        "slew_torque", "luff_torque", "grab_x", "grab_y", "grab_z",
    )}

    with Twin(
        datasheet, float(cable[0]), backend=options.backend, timestep_s=dt, options=options.model
    ) as twin:
        model = twin.model
        twin.place(float(slew_ref[0]), float(luff_ref[0]),
                   slew_rate=float(slew_rate_ref[0]), luff_rate=float(luff_rate_ref[0]))
        bw = options.tracking_bandwidth_hz
        slew_pid = Pid(pole_placement_gains(slew_inertia_about_axis_kg_m2(model, luff_ref[0]), bw), dt)
        luff_pid = Pid(
            pole_placement_gains(luff_inertia_about_pivot_kg_m2(model), bw), dt,
            initial_effort=static_luff_torque_nm(model, float(luff_ref[0])),
        )
        i_slew, i_luff = twin.i_slew, twin.i_luff
        check = twin.backend.check
        k = 0
        start = _time.perf_counter()
        for i in range(n_steps):
            state = twin.read()
            q, qd = state.q, state.qd
            tau_slew = slew_pid(q[i_slew], qd[i_slew], slew_ref[i], slew_rate_ref[i])
            tau_luff = luff_pid(q[i_luff], qd[i_luff], luff_ref[i], luff_rate_ref[i])
            while k < n and sample_step[k] == i:
                # The state before this step is the state at t_grid[i].
                out["slew_angle"][k], out["slew_rate"][k] = q[i_slew], qd[i_slew]
                out["luff_angle"][k], out["luff_rate"][k] = q[i_luff], qd[i_luff]
                out["cable_length"][k] = cable_ref[i]
                out["slew_torque"][k], out["luff_torque"][k] = tau_slew, tau_luff
                out["grab_x"][k], out["grab_y"][k], out["grab_z"][k] = twin.grab_com()
                if k % 10 == 0:
                    check()
                k += 1
            if hoisting:
                twin.set_paid_out_length(cable_ref[i])
            twin.step(state, tau_slew, tau_luff)
        wall = _time.perf_counter() - start
        check()

    # Rope paid out by the winch, as a winch encoder reports it.
    out["cable_rate"] = np.gradient(out["cable_length"], t_log) if hoisting else np.zeros(n)
    p_a, p_b = slew_pressures_pa(datasheet.slew_drive, out["slew_torque"])
    p_piston, p_rod = luff_pressures_pa(datasheet, out["luff_torque"], out["luff_angle"])
    columns = {"time": t_log.copy(), **out,
               "p_slew_a": p_a, "p_slew_b": p_b, "p_luff_piston": p_piston, "p_luff_rod": p_rod}
    return ReplayResult(
        columns=columns, backend=options.backend, timestep_s=dt, segments=model.segments,
        wall_time_s=wall, simulated_time_s=float(t_grid[-1] - t_grid[0]),
    )
