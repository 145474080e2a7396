"""The source design's baseline: a PID on the pressure oscillation.

The swing shows in the slew drive's load pressure Δp_slew = p_slew_a -
p_slew_b; the oscillating part of it (band-passed around the swing
frequency of the map at the present cable length) goes through a PID whose
output is added to the operator's valve command. It needs no model of the
swing, only its frequency for the band; it cannot tell a swing from the
drive's own load while the operator slews (the band-pass lets the ramps
through), and what it adds to the slew it never gives back.
"""

from __future__ import annotations

import math
from typing import Mapping

from grabtwin.assist.shaping import locked_frequency_map
from grabtwin.io.datasheet import Datasheet

MPA = 1e6


class PressurePid:
    """``step(time_s, sample) -> {"valve_slew": ...}``: the operator's
    command less ``kp e + ki int(e) + kd de/dt``, with e the band-passed
    Δp_slew in MPa (gains in valve per MPa, per MPa s, per MPa/s), within
    the valve's range."""

    def __init__(self, datasheet: Datasheet, *, kp: float, ki: float = 0.0, kd: float = 0.0,
                 band: tuple[float, float] = (0.5, 2.0), frequency_map=None):
        if not 0.0 < band[0] < 1.0 < band[1]:
            raise ValueError(f"band {band!r}: (low, high) as fractions of the swing frequency, low < 1 < high")
        self.datasheet = datasheet
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.band = band
        self._map = frequency_map
        self.reset()

    def reset(self) -> None:
        self._last_t: float | None = None
        self._hp_in = self._hp_out = self._lp = 0.0
        self._integral = 0.0
        self._last_e = 0.0
        self._dp = 0.0

    def _frequency_hz(self, cable_length_m: float, luff_rad: float) -> float:
        if self._map is None:
            self._map = locked_frequency_map(self.datasheet, cable_length_m)
        return self._map.at(cable_length_m, luff_rad)[0]

    def step(self, time_s: float, sample: Mapping[str, float]) -> dict[str, float]:
        operator = sample.get("valve_slew")
        if operator is None or not math.isfinite(operator):
            raise ValueError(f"t = {time_s:g} s: the PID needs the operator's valve_slew in every sample, "
                             f"got {operator!r}")
        dp = sample.get("p_slew_a", math.nan) - sample.get("p_slew_b", math.nan)
        if not math.isfinite(dp):
            dp = self._dp  # a dropout: the last pressure held
        self._dp = dp
        f = self._frequency_hz(sample["cable_length"], sample["luff_angle"])
        if self._last_t is None:  # start the filters at the first pressure: no step into the band
            self._hp_in, self._last_t = dp / MPA, time_s
            return {"valve_slew": min(max(operator, -1.0), 1.0), "pid_error_mpa": 0.0}
        dt = time_s - self._last_t
        self._last_t = time_s
        # First-order high-pass then low-pass (the band), backward Euler.
        w_lo, w_hi = 2 * math.pi * f * self.band[0], 2 * math.pi * f * self.band[1]
        x = dp / MPA
        a = 1.0 / (1.0 + w_lo * dt)
        self._hp_out = a * (self._hp_out + x - self._hp_in)
        self._hp_in = x
        b = w_hi * dt / (1.0 + w_hi * dt)
        self._lp += b * (self._hp_out - self._lp)
        e = self._lp
        self._integral += e * dt
        de = (e - self._last_e) / dt if dt > 0.0 else 0.0
        self._last_e = e
        added = -(self.kp * e + self.ki * self._integral + self.kd * de)
        return {"valve_slew": min(max(operator + added, -1.0), 1.0), "pid_error_mpa": e}
