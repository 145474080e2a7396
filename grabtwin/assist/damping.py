"""Swing damping at the hydraulic level: the slew valve as the actuator,
the pressures (through the soft sensor) as the sensor.

The machine measures no swing; the soft sensor (grabtwin.assist.estimator)
reads the tangential swing x and its rate v from the joints and the
pressures, Δp_slew read through the slew drive's load so that it corrects
the swing while the controller itself moves the slew (CONTROLLER_SENSING).
The controller adds to the operator's slew valve command what makes the
grab's swing decay, and takes back, once the swing is gone, the slew it
added, so that the slew ends where the operator's command sends it.

The design model, per plane (tangential), in the estimator's coordinates:
the grab swings about the boom tip with angular frequency w, participation
gamma (grabtwin.assist.estimator.participation), and the tip moves by the
operator's command plus D, the tip displacement [m] the controller itself
has commanded (its own integral, D' = u). With y = x + gamma D the swing
measured from where the operator alone would have put the tip,

    y'' = -w^2 y + w^2 gamma D - gamma a_operator,      D' = u,

and the state feedback u = -(k1 y + k2 y' + k3 D) places the three poles of
(y, y', D) at a swing pair of damping ratio zeta and frequency W = r_f w and
a real pole a = r_a w, which brings D back to zero:

    s^3 + k3 s^2 + w^2 (1 + gamma k2) s + w^2 (k3 + gamma k1)
        = (s + a)(s^2 + 2 zeta W s + W^2).

y' = v + gamma u holds u itself, so u = -(k1 y + k2 v + k3 D) / (1 + gamma k2).
The tip velocity u becomes a slew rate u / r (r the tip's radius) and a
valve command at the valve's no-load flow gain. D is the slew the
controller owes the operator (grabtwin.assist.operator_slew): the slew
drive run as a model twice from the same measurements, with the command
sent and with the operator's alone, D their difference at the tip. The
valve is not pressure-compensated, so damping the swing changes what the
operator's own command does; integrating the operator's part through the
valve's law at the measured (damped) pressures instead left the slew's end
1.2-1.9 deg off at 40 m once the gains damped hard. Closing D on the
measured slew directly let the drive's own dynamics into the loop: the
valve saturated at 5 m.

The gains are scheduled over the cable length (DampingGains at a few
lengths, interpolated, held beyond the ends): the frequency w itself comes
from the soft sensor, which follows the cable length through its frequency
map. ``grabtwin tune`` (grabtwin.assist.tune) finds the gains in the full
twin; what the controller achieves there is measured by
grabtwin.assist.closed_loop and stated in BENCHMARKS.md.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from grabtwin.assist.estimator import (
    EstimatorSettings,
    SwingEstimator,
    followed_load,
    slew_load,
    slew_pressure_pa,
)
from grabtwin.assist.operator_slew import OperatorSlew
from grabtwin.io.datasheet import Datasheet, load_datasheet
from grabtwin.model.parameters import tip_position_m

FILE_FORMAT = 1
# What the controller computes from its gains and samples: raised with every
# change that moves its commands, so that a tune's run store (grabtwin.assist.
# tune) never resumes with runs of an older controller. 2: the slew owed
# measured against the undamped machine's model (operator_slew).
CONTROLLER_VERSION = 2
# The soft sensor as the controller runs it: Δp_slew read through the slew
# drive's load (estimator.SlewLoad), so that the pressure keeps correcting
# the swing while the controller itself moves the slew. Read from the model
# alone, the swing the controller damps is the model's: told a frequency
# 15 % low, it left 50-64 % of the sample machine's swing at 15 m, the model's
# own swing gone (BENCHMARKS.md). The map's frequency is not widened: the
# filter let free to pull it 10 % settled no closer and did worse at 15 m.
CONTROLLER_SENSING = EstimatorSettings(slew_load_model=True)
GAIN_KEYS = ("cable_length", "damping_ratio", "frequency_ratio", "pole_ratio")
# The bounds a gain must lie in: outside them the closed loop is not the one
# the design describes (a negative damping ratio pumps the swing, a pole
# ratio of zero never gives the slew back).
GAIN_BOUNDS = {"damping_ratio": (0.05, 2.0), "frequency_ratio": (0.5, 2.0), "pole_ratio": (0.05, 4.0)}


class DampingFileError(ValueError):
    """A damping file that cannot be used; the message names the file, the
    field and the problem."""


@dataclass(frozen=True)
class DampingGains:
    """The closed loop's poles at one cable length (see the module docstring)."""

    cable_length_m: float
    damping_ratio: float  # zeta of the closed-loop swing pair
    frequency_ratio: float  # W / w
    pole_ratio: float  # a / w: how fast the controller gives back its slew

    def feedback(self, w: float, gamma: float) -> tuple[float, float, float]:
        """(k1, k2, k3) of u = -(k1 y + k2 y' + k3 D) at swing frequency w [rad/s]."""
        big_w, a = self.frequency_ratio * w, self.pole_ratio * w
        k3 = a + 2.0 * self.damping_ratio * big_w
        k2 = ((big_w * big_w + 2.0 * self.damping_ratio * big_w * a) / (w * w) - 1.0) / gamma
        k1 = (a * big_w * big_w / (w * w) - k3) / gamma
        return k1, k2, k3


@dataclass(frozen=True)
class DampingSettings:
    """What ``from_file`` reads: the gains over cable length (increasing
    lengths) and the valve's range the sum may use."""

    schedule: tuple[DampingGains, ...]
    valve_limit: float = 1.0

    def __post_init__(self):
        lengths = [g.cable_length_m for g in self.schedule]
        if not lengths:
            raise ValueError("the schedule has no gains")
        if any(b <= a for a, b in zip(lengths, lengths[1:])):
            raise ValueError(f"the schedule's cable lengths must increase: {lengths}")
        if not 0.0 < self.valve_limit <= 1.0:
            raise ValueError(f"valve_limit {self.valve_limit!r} is not in (0, 1]")

    def at(self, cable_length_m: float) -> DampingGains:
        """The gains at this cable length: linear between the schedule's
        lengths, the nearest end's beyond them."""
        s = self.schedule
        lengths = [g.cable_length_m for g in s]
        values = [np.interp(cable_length_m, lengths, [getattr(g, k) for g in s])
                  for k in ("damping_ratio", "frequency_ratio", "pole_ratio")]
        return DampingGains(float(cable_length_m), *(float(v) for v in values))


def valve_flow_gain_rad_s(datasheet: Datasheet, p_a: float, p_b: float, command: float) -> float:
    """Slew rate per unit valve command [rad/s] at these line pressures: the
    slew FMU's orifice law, Q = Q_rated x sqrt(dp / dp_rated) on each
    metering edge, the two edges in series across supply - tank less the
    load (grabtwin/fmus/slew_drive), divided by the motors' displacement per
    slew radian."""
    from grabtwin.twin.drives import slew_displacement_m3_per_rad

    d = datasheet.slew_drive
    load = p_a - p_b if command >= 0.0 else p_b - p_a
    drop = d.supply_pressure_pa - d.tank_pressure_pa - load
    if not math.isfinite(drop):  # a pressure dropout: the idle motor's gain
        drop = d.supply_pressure_pa - d.tank_pressure_pa
    flow = d.valve_rated_flow_m3_s * math.sqrt(max(drop, 0.0) / (2.0 * d.valve_rated_dp_pa))
    return flow / slew_displacement_m3_per_rad(d)


class DampingController:
    """``step(time_s, sample) -> dict`` once per machine sample: ``sample``
    holds machine-log column names in SI (the joints, ``cable_length``, the
    four pressures, the operator's ``valve_slew``); the result's
    ``valve_slew`` is the command for the slew valve, the operator's plus the
    damping, within the valve's range. Never reads grab_x/y/z."""

    def __init__(self, datasheet: Datasheet, settings: DampingSettings, *, frequency_map=None,
                 estimator_settings: EstimatorSettings = CONTROLLER_SENSING, commissioning=None):
        """``commissioning``: the soft sensor's, on a machine
        (grabtwin.assist.sensor_commissioning; in the twin, none: its map is
        the twin's own)."""
        self.datasheet = datasheet
        self.settings = settings
        self._estimator = SwingEstimator(datasheet, frequency_map, estimator_settings, commissioning=commissioning)
        # The command that gives a tip velocity is set at no load: a constant of the machine.
        self._idle_gain = valve_flow_gain_rad_s(datasheet, 0.0, 0.0, 1.0)
        self.reset()

    @classmethod
    def from_file(cls, path: str | Path, **kwargs) -> "DampingController":
        """The controller a damping file describes (``grabtwin tune`` writes
        one: DIR/damping.toml beside the datasheet it was tuned for)."""
        datasheet, settings = read_damping_file(path)
        return cls(datasheet, settings, **kwargs)

    def reset(self) -> None:
        """Forget the swing and the slew owed; the next sample starts again
        with the grab at rest under the tip."""
        self._estimator.reset()
        self._owed: OperatorSlew | None = None
        self._last: tuple[float, float, float, float] | None = None  # (time, slew rate, operator's, sent)

    def _operator_slew(self, luff: float, cable: float) -> OperatorSlew:
        """The slew owed, its load following the rope's length as the soft sensor's does."""
        model = self._estimator.model
        if self._owed is None:
            d = self.datasheet.slew_drive
            self._owed = OperatorSlew(slew_load(self.datasheet, model, luff, cable),
                                      d.supply_pressure_pa - d.tank_pressure_pa, self._idle_gain,
                                      self._estimator.participation)
        else:
            self._owed.load = followed_load(self._owed.load, self.datasheet, model, luff, cable)
        return self._owed

    def step(self, time_s: float, sample: Mapping[str, float]) -> dict[str, float]:
        operator = sample.get("valve_slew")
        if operator is None or not math.isfinite(operator):
            raise ValueError(f"t = {time_s:g} s: the damping controller needs the operator's valve_slew "
                             f"in every sample, got {operator!r}")
        estimate = self._estimator.step(time_s, sample)
        slew = self._estimator.last_value(sample, "slew_angle")
        rate = self._estimator.last_value(sample, "slew_rate")
        luff = self._estimator.last_value(sample, "luff_angle")
        cable = self._estimator.last_value(sample, "cable_length")
        radius = tip_position_m(self._estimator.model, luff)[0]
        w = 2.0 * math.pi * estimate.freq_tangential
        owed = self._operator_slew(luff, cable)
        if self._last is None:
            dt, acceleration, last_operator, last_sent = None, math.nan, operator, operator
        else:  # the interval just ended, over which the last commands were held
            t_last, rate_last, last_operator, last_sent = self._last
            dt = time_s - t_last
            acceleration = (rate - rate_last) / dt if dt > 0.0 else math.nan
        d = radius * owed.step(dt, slew=slew, rate=rate, acceleration=acceleration,
                               pressure_pa=slew_pressure_pa(sample),
                               radius_m=radius, operator=last_operator, sent=last_sent, w_t=w,
                               w_r=2.0 * math.pi * estimate.freq_radial)
        gamma = self._estimator.participation
        k1, k2, k3 = self.settings.at(cable).feedback(w, gamma)
        x, v = estimate.swing_tangential, estimate.rate_tangential
        u = -(k1 * (x + gamma * d) + k2 * v + k3 * d) / (1.0 + gamma * k2)  # tip velocity [m/s]
        limit = self.settings.valve_limit
        # The command that gives u at no load: the load's share is in D.
        valve = min(max(operator + u / (radius * self._idle_gain), -limit), limit)
        self._last = (time_s, rate, operator, valve)
        return {"valve_slew": valve, "damping_valve": valve - operator, "controller_displacement_m": d,
                **estimate.as_dict()}


# -- the damping file -----------------------------------------------------------

def _number(path: Path, where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DampingFileError(f"{path}: {where}: {value!r} is not a finite number")
    return float(value)


def read_damping_file(path: str | Path) -> tuple[Datasheet, DampingSettings]:
    """The datasheet and the settings of a damping file:

        [damping]
        format = 1
        datasheet = "datasheet.toml"   # relative to this file
        valve_limit = 1.0
        [[damping.gains]]
        cable_length = 5.0             # m
        damping_ratio = 0.7
        frequency_ratio = 1.0
        pole_ratio = 1.0
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DampingFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise DampingFileError(f"{path}: not TOML: {exc}") from None
    table = doc.get("damping")
    if not isinstance(table, dict):
        raise DampingFileError(f"{path}: [damping]: missing")
    unknown = sorted(set(table) - {"format", "datasheet", "valve_limit", "gains"})
    if unknown:
        raise DampingFileError(f"{path}: [damping]: unknown key(s) {', '.join(unknown)}")
    if table.get("format") != FILE_FORMAT:
        raise DampingFileError(f"{path}: damping.format: {table.get('format')!r}, this grabtwin reads "
                               f"format {FILE_FORMAT}")
    sheet = table.get("datasheet")
    if not isinstance(sheet, str) or not sheet:
        raise DampingFileError(f"{path}: damping.datasheet: missing (the datasheet the gains were tuned for)")
    sheet_path = (path.parent / sheet).resolve()
    try:
        datasheet = load_datasheet(sheet_path)
    except FileNotFoundError:
        raise DampingFileError(f"{path}: damping.datasheet: {sheet_path} does not exist") from None
    limit = _number(path, "damping.valve_limit", table.get("valve_limit", 1.0))
    rows = table.get("gains")
    if not isinstance(rows, list) or not rows:
        raise DampingFileError(f"{path}: [[damping.gains]]: missing (one table per cable length)")
    gains = []
    for k, row in enumerate(rows):
        where = f"damping.gains[{k}]"
        if not isinstance(row, dict):
            raise DampingFileError(f"{path}: {where}: not a table")
        missing = [key for key in GAIN_KEYS if key not in row]
        extra = sorted(set(row) - set(GAIN_KEYS))
        problems = ([f"missing {', '.join(missing)}"] if missing else []) + \
            ([f"unknown {', '.join(extra)}"] if extra else [])
        if problems:
            raise DampingFileError(f"{path}: {where}: {'; '.join(problems)}")
        values = {key: _number(path, f"{where}.{key}", row[key]) for key in GAIN_KEYS}
        if values["cable_length"] <= 0.0:
            raise DampingFileError(f"{path}: {where}.cable_length: {values['cable_length']:g} m is not positive")
        for key, (lo, hi) in GAIN_BOUNDS.items():
            if not lo <= values[key] <= hi:
                raise DampingFileError(f"{path}: {where}.{key}: {values[key]:g} is outside [{lo:g}, {hi:g}]")
        gains.append(DampingGains(values["cable_length"], values["damping_ratio"], values["frequency_ratio"],
                                  values["pole_ratio"]))
    try:
        settings = DampingSettings(tuple(gains), valve_limit=limit)
    except ValueError as exc:
        raise DampingFileError(f"{path}: damping: {exc}") from None
    return datasheet, settings


def write_damping_file(path: str | Path, datasheet_path: str | Path, settings: DampingSettings) -> Path:
    """Write what ``read_damping_file`` reads; the datasheet is referred to
    relative to the file."""
    import os

    import tomli_w

    path = Path(path)
    rel = os.path.relpath(Path(datasheet_path).resolve(), path.parent.resolve())
    doc = {"damping": {"format": FILE_FORMAT, "datasheet": rel, "valve_limit": settings.valve_limit,
                       "gains": [{"cable_length": g.cable_length_m, "damping_ratio": g.damping_ratio,
                                  "frequency_ratio": g.frequency_ratio, "pole_ratio": g.pole_ratio}
                                 for g in settings.schedule]}}
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return path
