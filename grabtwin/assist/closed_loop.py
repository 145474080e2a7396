"""A slew controller in the full twin: the operator's standard slew-and-stop
on the slew valve, the controller between the machine's samples and the
valve, the grab's swing measured where the machine cannot (the twin's own
grab), and the figures a commissioning engineer judges it by.

The twin runs through the one stepping core, one machine sample at a time,
as the live runtime runs it: at each sample the controller gets what the
machine would measure (the joints, the cable length, the four pressures
with white noise, the operator's valve command) and its valve command is
held by the slew FMU until the next sample (grabtwin.twin.drives.
ValveSlewDrive). Nothing closes a loop on the slew angle but the
controller: the operator's command goes to the valve as on the machine.
The luff drive holds the boom (its FMU and tracking loop, as in a replay).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Mapping, Protocol

import numpy as np

from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import mechanical_model
from grabtwin.twin.core import REF_CABLE, REF_LUFF, REFERENCE_WIDTH, SteppingCore
from grabtwin.twin.machine import Twin
from grabtwin.twin.replay import ReplayOptions, open_drives
from grabtwin.twin.simulated_log import swing_components

PRESSURES = ("p_slew_a", "p_slew_b", "p_luff_piston", "p_luff_rod")
# What the controller is fed each sample, in machine-log names: the columns a
# test replays through the controller's Python interface.
FED_COLUMNS = ("slew_angle", "slew_rate", "luff_angle", "luff_rate", "cable_length", *PRESSURES,
               "valve_slew", "valve_luff")
RESIDUAL_AFTER_S = 10.0  # the residual swing is judged this long after the slew stops
END_TOLERANCE_DEG = 0.5  # the slew has ended once it stays this close to its target


class SlewController(Protocol):
    """What run_closed_loop drives: grabtwin.assist.DampingController and
    the baselines have this interface."""

    def reset(self) -> None: ...

    def step(self, time_s: float, sample: Mapping[str, float]) -> dict: ...


@dataclass(frozen=True)
class SlewManoeuvre:
    """The operator's standard slew-and-stop: the valve ramped up to the
    opening at which an idle motor (the valve's no-load flow) slews at
    ``rate_deg_s``, held, ramped back to zero, sized so that the idle motor
    would turn ``angle_deg``; then the grab left to swing for
    RESIDUAL_AFTER_S and ``after_stop_periods`` swing periods more (the
    slew's end is judged over the last). A loaded motor turns less: the
    target is where the command takes the twin without a controller. The
    rate is the sample machine's (8 deg/s at 65 % valve); machines whose
    valves are larger for their motors open them less.

    ``ramp_s`` None: the machine's own (``for_machine``), the shortest
    ramp, at least MIN_RAMP_S, over which the drive stops the machine with
    at most BRAKING_SHARE of its supply pressure. A fixed 2 s stopped the
    spec's example machine (three times the sample's carriage inertia) at
    the relief valve and cavitated its other line even without a
    controller, a stop no operator of that machine can make."""

    angle_deg: float = 90.0
    rate_deg_s: float = 8.0
    ramp_s: float | None = None
    start_s: float = 1.0
    after_stop_periods: float = 4.0

    def for_machine(self, datasheet: Datasheet, luff_rad: float) -> "SlewManoeuvre":
        """This manoeuvre with its ramp resolved for the machine (see the class docstring)."""
        if self.ramp_s is not None:
            return self
        from grabtwin.assist.damping import valve_flow_gain_rad_s

        rate = self.held_rate_rad_s(valve_flow_gain_rad_s(datasheet, 0.0, 0.0, 1.0))
        return dataclasses.replace(self, ramp_s=braking_ramp_s(datasheet, rate, luff_rad))

    def valve(self, idle_rate_per_valve: float) -> float:
        """The opening held, at most fully open."""
        return min(1.0, math.radians(self.rate_deg_s) / idle_rate_per_valve)

    def held_rate_rad_s(self, idle_rate_per_valve: float) -> float:
        """The idle motor's slew rate at the opening held."""
        return self.valve(idle_rate_per_valve) * idle_rate_per_valve

    def _ramp(self) -> float:
        if self.ramp_s is None:
            raise ValueError("the manoeuvre's ramp is the machine's: resolve it with for_machine(datasheet, luff)")
        return self.ramp_s

    def hold_s(self, idle_rate_per_valve: float) -> float:
        rate = self.held_rate_rad_s(idle_rate_per_valve)
        hold = math.radians(self.angle_deg) / rate - self._ramp()
        if hold < 0.0:
            raise ValueError(f"a {self.angle_deg:g} deg slew at {math.degrees(rate):g} deg/s is shorter than "
                             f"its {self._ramp():g} s ramps")
        return hold

    def stop_s(self, idle_rate_per_valve: float) -> float:
        """When the operator's command is back at zero."""
        return self.start_s + 2.0 * self._ramp() + self.hold_s(idle_rate_per_valve)

    def command(self, t: float, idle_rate_per_valve: float) -> float:
        a = t - self.start_s
        hold = self.hold_s(idle_rate_per_valve)
        valve = self.valve(idle_rate_per_valve)
        if a <= 0.0 or a >= 2.0 * self._ramp() + hold:
            return 0.0
        if a < self._ramp():
            return valve * a / self._ramp()
        if a < self._ramp() + hold:
            return valve
        return valve * (2.0 * self._ramp() + hold - a) / self._ramp()


MIN_RAMP_S = 2.0
# The share of the supply-to-tank pressure the stop's braking of the rigid
# machine may take: the rest is the swing's (its rope pull reaches 160 bar
# per metre at 5 m on the example machine) and the damping's.
BRAKING_SHARE = 0.5


def default_luff_rad(datasheet: Datasheet) -> float:
    """Where the manoeuvre holds the boom unless told: mid-way in its range."""
    b = datasheet.boom
    return math.radians(0.5 * (b.luff_min_deg + b.luff_max_deg))


def braking_ramp_s(datasheet: Datasheet, rate_rad_s: float, luff_rad: float) -> float:
    """The shortest ramp (0.1 s steps, at least MIN_RAMP_S) over which
    stopping the carriage, the boom and the hanging load as one rigid body
    from ``rate_rad_s`` takes at most BRAKING_SHARE of the slew drive's
    supply-to-tank pressure: 2.3 s for the sample machine, 5.2 s for the
    spec's example machine (tests/test_damping.py)."""
    from grabtwin.twin.pressures import slew_displacement_m3_per_rad
    from grabtwin.twin.swing_modes import ideal_drives, plane_system

    cable = datasheet.cable.length_min_m
    model = mechanical_model(datasheet, cable)
    system = plane_system(model, "tangential", luff_rad, cable, drives=ideal_drives(datasheet, model, luff_rad))
    inertia = float(system.mass[system.drive_index, system.drive_index])
    d = datasheet.slew_drive
    torque = BRAKING_SHARE * (d.supply_pressure_pa - d.tank_pressure_pa) * slew_displacement_m3_per_rad(d) \
        * d.mech_efficiency
    return max(MIN_RAMP_S, math.ceil(10.0 * inertia * abs(rate_rad_s) / torque - 1e-9) / 10.0)


class _HoldReference:
    """The luff held where it is and the rope at one length; the slew's
    reference is not used (the slew valve is commanded)."""

    def __init__(self, luff_rad: float, cable_length_m: float):
        self._luff, self._cable = luff_rad, cable_length_m

    def start(self):
        return 0.0, 0.0, self._luff, 0.0

    def steps(self, i0: int, i1: int) -> np.ndarray:
        refs = np.zeros((i1 - i0, REFERENCE_WIDTH))
        refs[:, REF_LUFF] = self._luff
        refs[:, REF_CABLE] = self._cable
        return refs


@dataclass
class ClosedLoopRun:
    """One manoeuvre in the twin: columns at the machine's samples (``time``,
    the twin's ``slew_angle`` and true ``swing_tangential``/``swing_radial``
    [m], ``valve_operator``, the ``valve_slew`` sent, the true pressures),
    what the controller was fed (``fed``, FED_COLUMNS) and what it returned
    (``outputs``, its dict's keys as columns)."""

    cable_length_m: float
    luff_rad: float
    stop_s: float
    period_s: float  # the twin's first tangential swing period at this length (locked joints)
    columns: dict[str, np.ndarray]
    fed: dict[str, np.ndarray]
    outputs: dict[str, np.ndarray] = field(default_factory=dict)


def controlled_step(core: SteppingCore, slew, controller: SlewController | None, t: float, operator: float,
                    cable_length_m: float, noise_pa, outputs: dict[str, list[float]]):
    """One machine sample of a controlled twin: advance the core to t, give
    the controller what the machine measures there (the pressures with
    ``noise_pa`` added, the cable length it is told, the operator's
    command), hold its command on the slew valve until the next sample.
    Returns the twin's row at t, the sample fed and the command sent; the
    controller's outputs are appended to ``outputs``."""
    row = {name: float(v[0]) for name, v in core.advance((t,)).columns.items()}
    sample = {"slew_angle": row["slew_angle"], "slew_rate": row["slew_rate"], "luff_angle": row["luff_angle"],
              "luff_rate": row["luff_rate"], "cable_length": cable_length_m,
              **{p: row[p] + float(noise_pa[j]) for j, p in enumerate(PRESSURES)},
              "valve_slew": operator, "valve_luff": 0.0}
    command = operator
    if controller is not None:
        out = controller.step(t, sample)
        command = out["valve_slew"]
        for key, value in out.items():
            outputs.setdefault(key, []).append(float(value))
    slew.command = command
    return row, sample, command


def run_closed_loop(datasheet: Datasheet, cable_length_m: float, controller: SlewController | None = None,
                    manoeuvre: SlewManoeuvre = SlewManoeuvre(), *, luff_deg: float | None = None,
                    noise_pa: float = 2.0e5, seed: int = 0, backend: str = "pybullet",
                    sample_period_s: float = 0.01, fed_cable_length_m: float | None = None,
                    options: ReplayOptions | None = None) -> ClosedLoopRun:
    """The manoeuvre in the full twin (both FMUs) with ``controller``
    between the samples and the slew valve (None: the operator's command
    alone). ``noise_pa``: white noise on each pressure the controller reads
    (standard deviation; seeded). ``fed_cable_length_m``: the cable length
    the controller is told, where it differs from the twin's (a length
    entered wrong at commissioning)."""
    from grabtwin.assist.damping import valve_flow_gain_rad_s
    from grabtwin.twin.swing_modes import first_swing_frequencies_hz

    options = options or ReplayOptions(hydraulics="full", backend=backend)
    if options.hydraulics != "full":
        raise ValueError(f"the closed loop runs in the full twin (hydraulics full), not {options.hydraulics!r}")
    luff = default_luff_rad(datasheet) if luff_deg is None else math.radians(luff_deg)
    manoeuvre = manoeuvre.for_machine(datasheet, luff)
    idle = valve_flow_gain_rad_s(datasheet, 0.0, 0.0, 1.0)
    stop = manoeuvre.stop_s(idle)
    model0 = mechanical_model(datasheet, cable_length_m, options.model)
    period = 1.0 / first_swing_frequencies_hz(model0, luff, cable_length_m, drives=None)[0]
    n = int(round((stop + RESIDUAL_AFTER_S + manoeuvre.after_stop_periods * period) / sample_period_s)) + 1
    told = cable_length_m if fed_cable_length_m is None else float(fed_cable_length_m)
    rng = np.random.default_rng(seed)
    noise = noise_pa * rng.standard_normal((n, len(PRESSURES)))
    dt = options.timestep_s
    cols = {k: np.empty(n) for k in ("time", "slew_angle", "swing_tangential", "swing_radial", "valve_operator",
                                     "valve_slew", *PRESSURES)}
    fed = {k: np.empty(n) for k in FED_COLUMNS}
    outputs: dict[str, list[float]] = {}
    if controller is not None:
        controller.reset()
    with Twin(datasheet, cable_length_m, backend=options.backend, timestep_s=dt, options=options.model) as twin:
        model = twin.model
        twin.place(0.0, luff)
        slew, luff_drive = open_drives(datasheet, model, options, luff, 0.0, pressures={}, slew_valve=True)
        core = SteppingCore(twin, slew, luff_drive, _HoldReference(luff, cable_length_m), t0=0.0)
        try:
            for k in range(n):
                t = k * sample_period_s
                operator = manoeuvre.command(t, idle)
                row, sample, command = controlled_step(core, slew, controller, t, operator, told, noise[k], outputs)
                tangential, radial = swing_components(model, row["slew_angle"], row["luff_angle"], row["grab_x"],
                                                      row["grab_y"])
                for key, value in (("time", t), ("slew_angle", row["slew_angle"]),
                                   ("swing_tangential", float(tangential)), ("swing_radial", float(radial)),
                                   ("valve_operator", operator), ("valve_slew", command),
                                   *((p, row[p]) for p in PRESSURES)):
                    cols[key][k] = value
                for key in FED_COLUMNS:
                    fed[key][k] = sample[key]
                if k % 1000 == 0:
                    core.check()
            core.check()
        finally:
            core.close()
    return ClosedLoopRun(cable_length_m, luff, stop, period, cols, fed,
                         {key: np.asarray(v) for key, v in outputs.items()})


@dataclass(frozen=True)
class SlewFigures:
    """What a run achieved against the same manoeuvre without a controller."""

    residual_amplitude_m: float  # largest |swing_tangential| over one period from RESIDUAL_AFTER_S after the stop
    residual_ratio: float  # against the uncontrolled run's
    target_deg: float  # where the uncontrolled run ends (its mean over its last period)
    end_error_deg: float  # this run's end (mean over its last period) less the target
    overshoot_deg: float  # furthest past the target in the slew's direction
    added_time_s: float  # when it stays within END_TOLERANCE_DEG of the target, less the uncontrolled run's
    added_periods: float  # added_time_s in swing periods
    pressure_min_pa: float
    pressure_max_pa: float
    within_pressures: bool  # no line at relief, no slew line at tank, throughout
    valve_min: float
    valve_max: float


def _residual(run: ClosedLoopRun) -> float:
    t = run.columns["time"]
    start = run.stop_s + RESIDUAL_AFTER_S
    window = (t >= start) & (t < start + run.period_s)
    if not window.any():
        raise ValueError(f"the run ends at {t[-1]:g} s, before one swing period after {start:g} s")
    return float(np.max(np.abs(run.columns["swing_tangential"][window])))


def _end_deg(run: ClosedLoopRun) -> float:
    t = run.columns["time"]
    return float(np.degrees(np.mean(run.columns["slew_angle"][t >= t[-1] - run.period_s])))


def _settled_s(run: ClosedLoopRun, target_deg: float) -> float:
    angle = np.degrees(run.columns["slew_angle"])
    out = np.nonzero(np.abs(angle - target_deg) > END_TOLERANCE_DEG)[0]
    return float(run.columns["time"][out[-1]]) if len(out) else 0.0


def slew_figures(datasheet: Datasheet, run: ClosedLoopRun, uncontrolled: ClosedLoopRun) -> SlewFigures:
    target = _end_deg(uncontrolled)
    angle = np.degrees(run.columns["slew_angle"])
    added = _settled_s(run, target) - _settled_s(uncontrolled, target)
    p = np.concatenate([run.columns[name] for name in PRESSURES])
    # A slew line at tank has cavitated (its make-up valve opened) and one at
    # relief has blown off: both strictly inside, 1 bar clear. The luff's rod
    # line sits at tank while the boom is held, which is its normal state.
    slew_lines = np.concatenate([run.columns[name] for name in PRESSURES[:2]])
    luff_lines = np.concatenate([run.columns[name] for name in PRESSURES[2:]])
    sd, ld = datasheet.slew_drive, datasheet.luff_drive
    within = bool(slew_lines.min() > sd.tank_pressure_pa + 1e5 and slew_lines.max() < sd.relief_pressure_pa - 1e5
                  and luff_lines.min() >= ld.tank_pressure_pa - 1.0 and luff_lines.max() < ld.relief_pressure_pa - 1e5)
    residual = _residual(run)
    return SlewFigures(
        residual_amplitude_m=residual, residual_ratio=residual / _residual(uncontrolled), target_deg=target,
        end_error_deg=_end_deg(run) - target, overshoot_deg=float(np.max(angle) - target), added_time_s=added,
        added_periods=added / run.period_s, pressure_min_pa=float(p.min()), pressure_max_pa=float(p.max()),
        within_pressures=within, valve_min=float(run.columns["valve_slew"].min()),
        valve_max=float(run.columns["valve_slew"].max()))


def cable_length_for_frequency_error(datasheet: Datasheet, cable_length_m: float, error: float, *,
                                     luff_deg: float | None = None) -> float:
    """The cable length whose first tangential swing frequency (locked
    joints) is (1 + error) times the one at ``cable_length_m``: what a
    controller told that length believes (a length entered wrong)."""
    from scipy.optimize import brentq

    from grabtwin.twin.swing_modes import first_swing_frequencies_hz

    luff = default_luff_rad(datasheet) if luff_deg is None else math.radians(luff_deg)
    lo, hi = datasheet.cable.length_min_m, datasheet.cable.length_max_m

    def freq(length: float) -> float:
        return first_swing_frequencies_hz(mechanical_model(datasheet, length), luff, length, drives=None)[0]

    target = (1.0 + error) * freq(cable_length_m)
    if not min(freq(lo), freq(hi)) <= target <= max(freq(lo), freq(hi)):
        raise ValueError(f"no cable length in [{lo:g}, {hi:g}] m swings {error:+.0%} off the one at "
                         f"{cable_length_m:g} m")
    return float(brentq(lambda length: freq(length) - target, lo, hi, xtol=1e-6))


def replay_controlled(datasheet: Datasheet, log, controller: SlewController | None,
                      options: ReplayOptions = ReplayOptions(hydraulics="full")):
    """A recorded log replayed on the full twin with ``controller`` on the
    slew valve (``grabtwin simulate --damping``): the log's ``valve_slew``
    is the operator's intent and goes to the valve through the controller;
    the luff and the rope follow the log as in a replay. The controller is
    fed the twin's own samples at the log's times. ``controller`` None: the
    operator's command alone goes to the valve, so the carriage's slew, its
    stop and its small turns under the swing afterwards are the twin's own
    (a replay's follow the log's). Returns the replay's result, its
    ``valve_slew`` the commands sent."""
    import time as _time

    from grabtwin.twin.references import CausalReference
    from grabtwin.twin.replay import ReplayResult, _check_log_fits_machine, initial_pressures, log_reference
    from grabtwin.twin.simulated_log import simulated_columns

    if options.hydraulics != "full":
        raise ValueError(f"a controlled replay runs the full twin (--hydraulics full), not {options.hydraulics!r}")
    if "valve_slew" not in log.columns or not np.all(np.isfinite(log["valve_slew"])):
        raise ValueError(f"{log.source}: valve_slew: the operator's slew command is needed "
                         "in every sample (it is what the controller adds its damping to)")
    _check_log_fits_machine(datasheet, log, options)
    t_log = log.time
    dt = options.timestep_s
    reference = log_reference(log, options)
    if controller is not None:
        controller.reset()
    operator = log["valve_slew"].tolist()
    cables = log["cable_length"].tolist()
    no_noise = np.zeros(len(PRESSURES))
    outputs: dict[str, list[float]] = {}
    frames = []
    with Twin(datasheet, float(cables[0]), backend=options.backend, timestep_s=dt, options=options.model) as twin:
        slew0, slew_rate0, luff0, luff_rate0 = reference.start()
        twin.place(slew0, luff0, slew_rate=slew_rate0, luff_rate=luff_rate0)
        slew, luff = open_drives(datasheet, twin.model, options, luff0, float(t_log[0]),
                                 pressures=initial_pressures(log), slew_valve=True)
        core = SteppingCore(twin, slew, luff, reference, t0=float(t_log[0]))
        core.observers.append(frames.append)
        start = _time.perf_counter()
        try:
            for k, t in enumerate(t_log.tolist()):
                if k and isinstance(reference, CausalReference):
                    reference.push(t, *(float(log[c][k]) for c in ("slew_angle", "luff_angle", "cable_length")))
                controlled_step(core, slew, controller, t, operator[k], cables[k], no_noise, outputs)
                if k % 1000 == 0:
                    core.check()
            core.check()
        finally:
            core.close()
        wall = _time.perf_counter() - start
    rows = {name: np.concatenate([f.columns[name] for f in frames]) for name in frames[0].columns}
    out = simulated_columns(datasheet, rows, slew_hydraulic=True, luff_hydraulic=True)
    hoisting = bool(np.ptp(log["cable_length"]) > 0.0)
    out["cable_rate"] = np.gradient(out["cable_length"], t_log) if hoisting else np.zeros(len(t_log))
    # The command that went to the valve at each sample (the core records the
    # valve of the step it was taken at, which is the previous sample's).
    out["valve_slew"] = np.asarray(outputs["valve_slew"] if controller is not None else operator)
    return ReplayResult(columns={"time": t_log.copy(), **out}, backend=options.backend, timestep_s=dt,
                        segments=twin.model.segments, wall_time_s=wall,
                        simulated_time_s=float(core.time - dt - t_log[0]))
