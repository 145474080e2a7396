"""The soft sensor commissioned on logs of its machine: per plane the length
the machine's swing adds to the twin's pendulum.

The estimator's phase follows the swing frequency it is given (the twin's,
from the frequency map): a frequency 2-4 % off turns into a phase error of
15-30 degrees by the time the swing is read from the pressures, and the
estimator learns that error into what it takes the pressure's phase to be.
What the twin misses is close to a constant length per plane on the
samples: the recorded swing goes as the twin's would with a pendulum longer
by the same amount at 5, 8 and 12 m of rope (against the ballpark
datasheet, which is 8.7, 6.9 and 5.1 % fast there tangentially: +1.604,
+1.673 and +1.632 m tangentially, +1.261, +1.278 and +1.293 m radially;
the calibration has one set of parameters for both planes and cannot give
two such lengths). As a length, what one log at one rope length shows
carries to the others: per plane

    1 / omega_machine^2 = 1 / omega_twin^2 + dL / g,

dL measured on the free swing after the log's last motion, on the grab
sensors where the log has them, else on the pressure (Δp_slew tangentially,
the luff piston pressure radially: on the samples their free-swing
frequency is the grab's within 0.08-0.21 % and 0.06 %, so no grab sensor is
needed).

The pressure's phase against the swing is not commissioned: Δp_slew lags
the swing by 11.6-17.5 degrees (slew-ring friction) and the lag differs
from log to log by more than what the estimator learns on the machine gets
wrong (BENCHMARKS.md, the soft sensor).
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from grabtwin.calibrate.swing_fidelity import swing_figures
from grabtwin.io.machine_log import MachineLog
from grabtwin.model.parameters import mechanical_model
from grabtwin.spectra import longest_free_segment, signal_components
from grabtwin.twin.swing_modes import PLANES, TWO_PI, SwingFrequencyMap


@dataclass(frozen=True)
class LogSwing:
    """One commissioning log's free swing in one plane."""

    log: str
    plane: str
    source: str  # the signal its frequency was read from
    cable_length_m: float
    luff_rad: float
    recorded_hz: float
    map_hz: float  # the twin's at that length and luff (see commission_sensor)
    extra_length_m: float


@dataclass(frozen=True)
class SensorCommissioning:
    """What the soft sensor learned from commissioning logs: per plane the
    length [m] added to the twin's pendulum (None: no log showed that
    plane's swing, and the twin's frequency stands), and what each was
    measured on."""

    tangential_length_m: float | None = None
    radial_length_m: float | None = None
    gravity_m_s2: float = 9.81
    measured: tuple[LogSwing, ...] = field(default=(), compare=False)

    def length_m(self, plane: str) -> float | None:
        return getattr(self, f"{plane}_length_m")

    def frequencies_hz(self, tangential_hz: float, radial_hz: float) -> tuple[float, float]:
        """The machine's swing frequencies for the twin's (tangential, radial)."""
        return (self._one(tangential_hz, self.tangential_length_m), self._one(radial_hz, self.radial_length_m))

    def _one(self, twin_hz: float, extra_m: float | None) -> float:
        if not extra_m:
            return twin_hz
        r = 1.0 / (TWO_PI * twin_hz) ** 2 + extra_m / self.gravity_m_s2
        if r <= 0.0:
            raise ValueError(f"commissioned swing length {extra_m:+.3g} m is more than the twin's whole "
                             f"pendulum at {twin_hz:.4g} Hz ({self.gravity_m_s2 / (TWO_PI * twin_hz) ** 2:.3g} m)")
        return 1.0 / (TWO_PI * math.sqrt(r))

    def summary(self) -> str:
        """One line for the CLI."""
        def one(length):
            return "not measured" if length is None else f"{length:+.3f} m"

        return "swing length " + ", ".join(f"{plane} {one(self.length_m(plane))}" for plane in PLANES)

    def as_dict(self) -> dict:
        return {
            "tangential_length_m": self.tangential_length_m,
            "radial_length_m": self.radial_length_m,
            "gravity_m_s2": self.gravity_m_s2,
            "measured": [vars(m).copy() for m in self.measured],
        }


def _free_swing_point(log: MachineLog, inside: np.ndarray) -> tuple[float, float]:
    return (float(np.median(np.asarray(log["cable_length"])[inside])),
            float(np.median(np.asarray(log["luff_angle"])[inside])))


def measure(datasheet, log: MachineLog, frequency_map) -> list[LogSwing]:
    """What one log's free swing shows against ``frequency_map`` (which
    map: commission_sensor), per plane it shows. A log with no free swing is
    an error naming it."""
    columns = dict(log.columns)
    try:
        segment = longest_free_segment(columns)
        figures = swing_figures(signal_components(columns, segment=segment))
    except ValueError as exc:
        raise ValueError(f"{log.source}: no free swing to commission the soft sensor on: {exc}") from None
    if not figures:
        raise ValueError(f"{log.source}: no free swing to commission the soft sensor on: its free segment "
                         f"{segment[0]:g}-{segment[1]:g} s shows no oscillation")
    t = np.asarray(log.time, dtype=float)
    inside = (t >= segment[0]) & (t <= segment[1])
    cable, luff = _free_swing_point(log, inside)
    lengths = frequency_map.cable_lengths_m
    if not lengths[0] <= cable <= lengths[-1]:
        # The map clamps outside its grid (the live path needs it to); a
        # length measured against the clamped figure would be wrong.
        raise ValueError(f"{log.source}: its free swing at {cable:g} m of rope lies outside the frequency map's "
                         f"cable lengths {lengths[0]:g}-{lengths[-1]:g} m")
    twin = dict(zip(PLANES, frequency_map.at(cable, luff)))
    g = datasheet.machine.gravity_m_s2
    out = []
    for plane in PLANES:
        figure = figures.get(plane)
        if figure is None:
            continue
        extra = g * (1.0 / (TWO_PI * figure.freq_hz) ** 2 - 1.0 / (TWO_PI * twin[plane]) ** 2)
        out.append(LogSwing(str(log.source), plane, figure.source, cable, luff, float(figure.freq_hz),
                            float(twin[plane]), float(extra)))
    return out


def commission_sensor(datasheet, logs: Iterable[MachineLog], frequency_map=None) -> SensorCommissioning:
    """The soft sensor commissioned on ``logs`` of this machine: the mean
    over them per plane.

    Against ``frequency_map`` where the estimator is to run on one
    (``grabtwin estimate --modes``). Else against the twin's free swing
    with its drives holding the joints (SwingFrequencyMap.for_twin, built
    at each log's first sample as a replay builds it), not against the
    locked joints the estimator's own map has: the estimator gets the
    drives' yield from the measured joint angles, and a length measured
    against the locked joints would count it twice (on the sample machine
    at 5 m the yield lowers the swing by 9e-4 tangentially and 3.5e-3
    radially, grabtwin.twin.swing_modes)."""
    from grabtwin.twin.replay import ReplayOptions

    logs = list(logs)
    if not logs:
        raise ValueError("no commissioning log given")
    measured = []
    for log in logs:
        fmap = frequency_map
        if fmap is None:
            model = mechanical_model(datasheet, float(log["cable_length"][0]))
            fmap = SwingFrequencyMap.for_twin(datasheet, model, float(log["luff_angle"][0]), ReplayOptions())
        measured += measure(datasheet, log, fmap)
    lengths = {}
    for plane in PLANES:
        mine = [m.extra_length_m for m in measured if m.plane == plane]
        lengths[f"{plane}_length_m"] = statistics.fmean(mine) if mine else None
    return SensorCommissioning(**lengths, gravity_m_s2=datasheet.machine.gravity_m_s2, measured=tuple(measured))
