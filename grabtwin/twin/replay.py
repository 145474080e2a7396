"""Simulation master: replays a recorded machine log on the twin.

The twin is stepped by the one stepping core (grabtwin.twin.core). The logged
slew and luff angles, smoothed (grabtwin.twin.references: zero-phase by
default, or causal as the live runtime has them), are the reference a
tracking controller follows; the grab swings freely on its ropes.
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
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from grabtwin.io.datasheet import Datasheet
from grabtwin.io.machine_log import MachineLog
from grabtwin.model.luff_geometry import lever_arm_m
from grabtwin.model.parameters import MechanicalModel, ModelOptions, static_luff_torque_nm
from grabtwin.twin.controller import Pid
from grabtwin.twin.drives import (
    HYDRAULICS,
    FmuMappings,
    LuffFmuDrive,
    SlewFmuDrive,
    TorqueDrive,
    ValveSlewDrive,
    tracking_gains_for,
)
from grabtwin.twin.core import SteppingCore
from grabtwin.twin.machine import Twin
from grabtwin.twin.pressures import annulus_area_m2, piston_area_m2
from grabtwin.twin.references import REFERENCES, CausalReference, ZeroPhaseReference
from grabtwin.twin.simulated_log import simulated_columns


@dataclass(frozen=True)
class ReplayOptions:
    backend: str = "pybullet"
    timestep_s: float = 2e-3
    model: ModelOptions = field(default_factory=ModelOptions)
    tracking_bandwidth_hz: float = 1.0
    hydraulics: str = "none"  # none | slew | full: which drives are FMUs
    fmus: FmuMappings = field(default_factory=FmuMappings)
    fmu_cache_dir: Path | None = None
    reference: str = "zero-phase"  # zero-phase | causal (as live): grabtwin.twin.references

    def __post_init__(self) -> None:
        if self.hydraulics not in HYDRAULICS:
            raise ValueError(f"hydraulics: {self.hydraulics!r} is not one of {', '.join(HYDRAULICS)}")
        if self.reference not in REFERENCES:
            raise ValueError(f"reference: {self.reference!r} is not one of {', '.join(REFERENCES)}")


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


def _check_log_fits_machine(ds: Datasheet, log: MachineLog, options: ReplayOptions) -> None:
    """A log outside the machine's ranges means the wrong datasheet or a bad
    recording: say which column leaves which range, and where.

    A log longer than 24 h of machine time is refused too: the replay steps
    (and keeps references for) every time step of the span, so a two-row log
    over 1e12 s would ask for 5e14 steps and run out of memory instead of
    saying why. A real recording is a shift at most."""
    max_duration_s = 24 * 3600.0
    t_log = log.time
    span = float(t_log[-1]) - float(t_log[0])
    if not span <= max_duration_s:
        raise ValueError(
            f"{log.source}: column 'time': the log spans {span:.6g} s (t = {float(t_log[0])!r} ... "
            f"{float(t_log[-1])!r} s), {span / options.timestep_s:.3g} replay steps of {options.timestep_s:g} s; "
            f"a replay takes at most {max_duration_s:g} s (24 h) of machine time"
        )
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
    reference = log_reference(log, options)

    with Twin(
        datasheet, float(log["cable_length"][0]), backend=options.backend, timestep_s=dt, options=options.model
    ) as twin:
        slew0, slew_rate0, luff0, luff_rate0 = reference.start()
        twin.place(slew0, luff0, slew_rate=slew_rate0, luff_rate=luff_rate0)
        slew_drive, luff_drive = open_drives(datasheet, twin.model, options, luff0, float(t_log[0]),
                                             pressures=initial_pressures(log))
        core = SteppingCore(twin, slew_drive, luff_drive, reference, t0=float(t_log[0]))
        try:
            start = _time.perf_counter()
            if isinstance(reference, CausalReference):
                frames = _advance_causal(core, reference, log)
            else:
                frames = [core.advance(chunk) for chunk in _chunks(t_log)]
            wall = _time.perf_counter() - start
            core.check()
        finally:
            core.close()
    rows = {name: np.concatenate([f.columns[name] for f in frames]) for name in frames[0].columns}
    out = simulated_columns(datasheet, rows, slew_hydraulic=slew_drive.hydraulic, luff_hydraulic=luff_drive.hydraulic)
    hoisting = bool(np.ptp(log["cable_length"]) > 0.0)
    # Rope paid out by the winch, as a winch encoder reports it.
    out["cable_rate"] = np.gradient(out["cable_length"], t_log) if hoisting else np.zeros(len(t_log))
    columns = {"time": t_log.copy(), **out}
    return ReplayResult(
        columns=columns, backend=options.backend, timestep_s=dt, segments=twin.model.segments,
        wall_time_s=wall, simulated_time_s=float(core.time - dt - t_log[0]),
    )


# What a replay's drives follow; the rest of the log is what they are scored against.
_REFERENCE_JOINTS = (("slew_angle", "slew_rate"), ("luff_angle", "luff_rate"))


def hold_at_rest(log: MachineLog, segment: tuple[float, float]) -> MachineLog:
    """The log with its slew and luff angles held at their values at the
    start of ``segment`` (t0, t1) [s] over it, their rates zero there; every
    other column, the pressures and the grab sensors among them, as recorded.

    While the machine stands after a slew the recorded carriage still turns
    by a fraction of a milliradian under the swing's pull (its ring's
    friction loops, benchmarks/slew_stiction.py). A replay that follows that
    motion is driven by the real swing's phase, so the decay it shows is
    partly the log's; replayed on this log, the swing over the segment is
    the twin's own (benchmarks/swing_at_rest.py)."""
    t0, t1 = (float(v) for v in segment)
    t = log.time
    if not (math.isfinite(t0) and math.isfinite(t1) and t[0] <= t0 < t1 <= t[-1]):
        raise ValueError(f"{log.source}: segment {segment!r} is not a time span inside the log "
                         f"({t[0]:g} ... {t[-1]:g} s)")
    inside = (t >= t0) & (t <= t1)
    first = int(np.argmax(inside))
    columns = dict(log.columns)
    for angle, rate in _REFERENCE_JOINTS:
        for name, value in ((angle, log[angle][first]), (rate, 0.0)):
            if name in columns:
                held = np.array(columns[name], dtype=float)
                held[inside] = value
                held.setflags(write=False)
                columns[name] = held
    return replace(log, columns=columns)


def log_reference(log: MachineLog, options: ReplayOptions):
    """The drives' references for a log, as ``options.reference`` says:
    zero-phase (the whole log known), or causal with its first sample
    pushed (the others are pushed as the replay reaches them)."""
    dt = options.timestep_s
    if options.reference == "zero-phase":
        return ZeroPhaseReference(log, dt=dt, cutoff_hz=options.tracking_bandwidth_hz)
    reference = CausalReference(t0=float(log.time[0]), dt=dt, cutoff_hz=options.tracking_bandwidth_hz)
    reference.push(float(log.time[0]), *(float(log[c][0]) for c in ("slew_angle", "luff_angle", "cable_length")))
    return reference


# Samples per advance of the core: the divergence check runs between them,
# so a diverged replay stops within this many samples, not at the log's end.
CHUNK_SAMPLES = 1000


def _chunks(times: np.ndarray) -> list[np.ndarray]:
    return [times[k:k + CHUNK_SAMPLES] for k in range(0, len(times), CHUNK_SAMPLES)]


def _advance_causal(core: SteppingCore, reference: CausalReference, log: MachineLog) -> list:
    """A recorded log as the live runtime sees it: each sample pushed to the
    reference just before the twin is advanced to it."""
    slew, luff, cable = (log[c].tolist() for c in ("slew_angle", "luff_angle", "cable_length"))
    frames = []
    for k, t in enumerate(log.time.tolist()):
        if k:  # the first sample started the reference
            reference.push(t, slew[k], luff[k], cable[k])
        frames.append(core.advance((t,)))
        if k % CHUNK_SAMPLES == 0:
            core.check()
    return frames


def initial_pressures(log: MachineLog) -> dict[str, float]:
    """The recorded line pressures at the start of the log: the first
    finite value of each pressure column the log has."""
    found = {}
    for column in ("p_slew_a", "p_slew_b", "p_luff_piston", "p_luff_rod"):
        if log.has(column):
            values = log[column][np.isfinite(log[column])]
            if len(values):
                found[column] = float(values[0])
    return found


def open_drives(ds: Datasheet, model: MechanicalModel, options: ReplayOptions, luff0: float, t0: float, *,
                pressures: Mapping[str, float], slew_valve: bool = False):
    """Slew and luff drives of a twin. Hydraulic drives start from the
    machine's line pressures at t0 where they are known (``pressures``, by
    machine-log column); the piston pressure is the one that holds the boom
    at rest, so that the twin starts in equilibrium. ``slew_valve``: the
    slew FMU takes its valve command from outside (ValveSlewDrive), not
    from the tracking loop."""
    if slew_valve and options.hydraulics not in ("slew", "full"):
        raise ValueError(f"a commanded slew valve needs the slew FMU (hydraulics slew or full), "
                         f"not {options.hydraulics!r}")
    dt = options.timestep_s
    slew_gains, luff_gains = tracking_gains_for(ds, model, luff0, options.tracking_bandwidth_hz, options.hydraulics)
    slew, luff = TorqueDrive(Pid(slew_gains, dt)), TorqueDrive(Pid(luff_gains, dt))
    try:
        if options.hydraulics in ("slew", "full"):
            sd = ds.slew_drive
            mean = 0.5 * (sd.supply_pressure_pa + sd.tank_pressure_pa)
            p_a0, p_b0 = pressures.get("p_slew_a", mean), pressures.get("p_slew_b", mean)
            if slew_valve:
                slew = ValveSlewDrive(ds, options.fmus.slew_mapping(), dt=dt, t0=t0, p_a0=p_a0, p_b0=p_b0,
                                      cache_dir=options.fmu_cache_dir)
            else:
                slew = SlewFmuDrive(ds, options.fmus.slew_mapping(), pid=Pid(slew_gains, dt), dt=dt, t0=t0,
                                    p_a0=p_a0, p_b0=p_b0, cache_dir=options.fmu_cache_dir)
        if options.hydraulics == "full":
            ld = ds.luff_drive
            p_rod = pressures.get("p_luff_rod", ld.tank_pressure_pa)
            force = static_luff_torque_nm(model, luff0) / float(lever_arm_m(ds, luff0))
            p_piston = (force / ld.cylinders + p_rod * annulus_area_m2(ld)) / piston_area_m2(ld)
            luff = LuffFmuDrive(ds, options.fmus.luff_mapping(), pid=Pid(luff_gains, dt), dt=dt, t0=t0,
                                p_piston0=p_piston, p_rod0=p_rod, cache_dir=options.fmu_cache_dir)
    except BaseException:
        slew.close()
        luff.close()
        raise
    return slew, luff
