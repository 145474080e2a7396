"""Input shaping of the operator's slew command: the baseline the swing
damping is held against (Singer and Seering, 1990).

The command is convolved with impulses that cancel the swing they excite
at the swing's frequency: ZV, two impulses half a damped period apart;
ZVD, three, a whole period in all, which tolerates a frequency error
several times larger for twice the delay. The frequency is the soft
sensor's map at the present cable length (the same map the damping
controller schedules with), the command's history kept sample by sample:
causal, as it runs on a machine. Nothing is fed back: what the shaper gets
wrong stays in the swing.
"""

from __future__ import annotations

import bisect
import math
from typing import Mapping

from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import mechanical_model
from grabtwin.twin.swing_modes import SwingFrequencyMap

SHAPERS = ("zv", "zvd")


def locked_frequency_map(datasheet: Datasheet, cable_length_m: float) -> SwingFrequencyMap:
    """The swing frequencies with the joints locked over the datasheet's
    cable range (the soft sensor's map): what a baseline that needs only
    the swing frequency schedules itself with."""
    return SwingFrequencyMap.build(mechanical_model(datasheet, cable_length_m), None,
                                   cable_range_m=(datasheet.cable.length_min_m, datasheet.cable.length_max_m))


def shaper_impulses(kind: str, freq_hz: float, damping_ratio: float = 0.0) -> tuple[tuple[float, float], ...]:
    """((delay_s, amplitude), ...) of a ZV or ZVD shaper at this damped
    frequency; the amplitudes sum to 1, so the slew's end is the command's."""
    if kind not in SHAPERS:
        raise ValueError(f"shaper {kind!r} is not one of {', '.join(SHAPERS)}")
    if not freq_hz > 0.0:
        raise ValueError(f"shaper frequency {freq_hz!r} Hz is not positive")
    k = math.exp(-damping_ratio * math.pi / math.sqrt(1.0 - damping_ratio * damping_ratio))
    half = 0.5 / freq_hz
    if kind == "zv":
        weights = (1.0, k)
    else:
        weights = (1.0, 2.0 * k, k * k)
    total = sum(weights)
    return tuple((i * half, w / total) for i, w in enumerate(weights))


class InputShaper:
    """``step(time_s, sample) -> {"valve_slew": ...}``: the operator's
    ``valve_slew`` shaped at the swing frequency of the sample's cable
    length (the locked-joint map of the soft sensor, or one given)."""

    def __init__(self, datasheet: Datasheet, kind: str = "zvd", *, frequency_map=None):
        if kind not in SHAPERS:
            raise ValueError(f"shaper {kind!r} is not one of {', '.join(SHAPERS)}")
        self.datasheet, self.kind = datasheet, kind
        self._map = frequency_map
        self.reset()

    def reset(self) -> None:
        self._times: list[float] = []
        self._commands: list[float] = []

    def _frequency_hz(self, cable_length_m: float, luff_rad: float) -> float:
        if self._map is None:
            self._map = locked_frequency_map(self.datasheet, cable_length_m)
        return self._map.at(cable_length_m, luff_rad)[0]

    def _command_at(self, t: float) -> float:
        """The operator's command held at time t (zero before the first sample)."""
        i = bisect.bisect_right(self._times, t + 1e-9) - 1
        return self._commands[i] if i >= 0 else 0.0

    def step(self, time_s: float, sample: Mapping[str, float]) -> dict[str, float]:
        operator = sample.get("valve_slew")
        if operator is None or not math.isfinite(operator):
            raise ValueError(f"t = {time_s:g} s: the shaper needs the operator's valve_slew in every sample, "
                             f"got {operator!r}")
        self._times.append(float(time_s))
        self._commands.append(float(operator))
        freq = self._frequency_hz(sample["cable_length"], sample["luff_angle"])
        impulses = shaper_impulses(self.kind, freq)
        shaped = sum(a * self._command_at(time_s - delay) for delay, a in impulses)
        # The history a shaper still needs: its longest delay.
        horizon = time_s - impulses[-1][0] - 1.0
        cut = bisect.bisect_left(self._times, horizon)
        if cut > 1000:
            del self._times[:cut], self._commands[:cut]
        return {"valve_slew": min(max(shaped, -1.0), 1.0), "shaper_frequency_hz": freq}
