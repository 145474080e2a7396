"""What the drives follow: the references of the stepping core (grabtwin.twin.core).

Encoder quantisation (1e-4 rad steps) fed straight into a stiff tracking loop
would become torque noise of tens of bar, so the logged angles are low-passed
at the tracking controller's bandwidth: that keeps all the motion the machine
really made (slews, the carriage's reaction to the swing) and drops what no
drive could follow. The rate reference is the derivative of the same smooth
signal, so angle and rate agree. The winch's paid-out length is followed as
logged (linear between samples).

Two filters, one purpose:

* ``ZeroPhaseReference`` — offline, a whole log known in advance: a
  2nd-order Butterworth run forwards and backwards (no phase lag). The
  calibration and ``grabtwin simulate`` use it by default.
* ``CausalReference`` — live, fed each sample as it is accepted: the same
  Butterworth run forwards only, on the samples known so far (linear between
  them and for at most 1.5 steps past the last): no look-ahead, a group delay of
  sqrt(2)/omega_c (0.23 s at 1 Hz), which shifts the motion in time and
  leaves the swing it excites alike (|H| >= 0.9996 at the swing's < 0.5 Hz).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import linalg, signal

from grabtwin.io.machine_log import MachineLog
from grabtwin.twin.core import REFERENCE_WIDTH

REFERENCES = ("zero-phase", "causal")


class ZeroPhaseReference:
    """References of a whole log on the step grid t0 + i dt, computed once.
    Steps past the log's end hold its last values."""

    def __init__(self, log: MachineLog, *, dt: float, cutoff_hz: float):
        t_log = log.time
        n_steps = int(math.ceil((t_log[-1] - t_log[0]) / dt)) + 1
        t_grid = t_log[0] + dt * np.arange(n_steps)
        table = np.empty((n_steps, REFERENCE_WIDTH))
        b, a = signal.butter(2, cutoff_hz, fs=1.0 / dt)
        rest = signal.lfilter_zi(b, a)
        for col, name in ((0, "slew_angle"), (2, "luff_angle")):
            angle = np.interp(t_grid, t_log, log[name])
            # Forwards, then backwards, each pass starting at rest at its end
            # value: the log starts and ends at rest. (Gustafsson's start,
            # scipy's method="gust", differs by less than the encoder's
            # 1e-4 rad step, 3e-5 rad at most on the samples, and costs 15x.)
            forwards, _ = signal.lfilter(b, a, angle, zi=rest * angle[0])
            backwards, _ = signal.lfilter(b, a, forwards[::-1], zi=rest * forwards[-1])
            smooth = backwards[::-1]
            table[:, col], table[:, col + 1] = smooth, np.gradient(smooth, dt)
        table[:, 4] = np.interp(t_grid, t_log, log["cable_length"])
        self.t0, self.n_steps = float(t_log[0]), n_steps
        self._table = table

    def start(self) -> tuple[float, float, float, float]:
        """Slew angle and rate, luff angle and rate at the first step."""
        return tuple(float(v) for v in self._table[0, :4])

    def steps(self, i0: int, i1: int) -> np.ndarray:
        if i1 <= self.n_steps:
            return self._table[i0:i1]
        return self._table[np.minimum(np.arange(i0, i1), self.n_steps - 1)]


def _butterworth_foh(cutoff_hz: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 2nd-order Butterworth low-pass y'' = w^2 (u - y) - sqrt(2) w y',
    state (y, y'), discretised exactly for an input linear over each step
    (first-order hold): x+ = Phi x + G0 u_i + G1 (u_{i+1} - u_i) / dt."""
    w = 2.0 * math.pi * cutoff_hz
    m = np.zeros((4, 4))
    m[0, 1] = 1.0
    m[1, 0], m[1, 1], m[1, 2] = -w * w, -math.sqrt(2.0) * w, w * w
    m[2, 3] = 1.0  # u' = the constant slope over the step
    e = linalg.expm(m * dt)
    return e[:2, :2], e[:2, 2], e[:2, 3]


class CausalReference:
    """References from samples as they arrive (``push``), never ahead of the
    last one. The filter starts at the first sample, at rest there unless
    the sample carries the joint's rate."""

    def __init__(self, *, t0: float, dt: float, cutoff_hz: float):
        self.t0, self.dt = float(t0), float(dt)
        self._phi, self._g0, self._g1 = _butterworth_foh(cutoff_hz, dt)
        self._samples: list[tuple[float, float, float, float]] = []  # (t, slew, luff, cable), the last two
        self._x: list[list[float]] | None = None  # (angle, rate) of slew and of luff at step self._i
        self._u: list[float] | None = None  # filter inputs (slew, luff) at step self._i
        self._i = 0

    def push(self, t: float, slew: float, luff: float, cable: float, *,
             slew_rate: float = math.nan, luff_rate: float = math.nan) -> None:
        """An accepted sample (machine time increasing)."""
        if self._x is None:
            self._x = [[float(slew), float(slew_rate) if math.isfinite(slew_rate) else 0.0],
                       [float(luff), float(luff_rate) if math.isfinite(luff_rate) else 0.0]]
            self._u = [float(slew), float(luff)]
        self._samples = [*self._samples[-1:], (float(t), float(slew), float(luff), float(cable))]

    def start(self) -> tuple[float, float, float, float]:
        """Slew angle and rate, luff angle and rate at the first sample."""
        if self._x is None:
            raise RuntimeError("CausalReference: no sample pushed yet")
        (s, sr), (l, lr) = self._x
        return s, sr, l, lr

    def _input(self, t: float) -> tuple[float, float, float]:
        """Slew, luff and cable at machine time t: linear between the last two
        samples (the older ones are behind every step still to come). The core
        steps through the step nearest the last sample, up to 1.5 dt past it:
        that far the line through the last two samples goes on (a ramp stays
        a ramp), and beyond it the last sample is held."""
        s = self._samples
        if len(s) == 1:
            return s[-1][1:]
        (ta, a0, a1, a2), (tb, b0, b1, b2) = s
        f = max(0.0, min((t - ta) / (tb - ta), 1.0 + 1.5 * self.dt / (tb - ta)))
        return a0 + f * (b0 - a0), a1 + f * (b1 - a1), a2 + f * (b2 - a2)

    def steps(self, i0: int, i1: int) -> np.ndarray:
        if self._x is None:
            raise RuntimeError("CausalReference: no sample pushed yet")
        if i0 != self._i:
            raise ValueError(f"CausalReference: steps asked from {i0}, the filter is at step {self._i}")
        # Plain floats: a live sample takes a few steps, where numpy's
        # per-call cost would outweigh the arithmetic tenfold.
        (p00, p01), (p10, p11) = self._phi.tolist()
        g00, g01 = self._g0.tolist()
        g10, g11 = self._g1.tolist()
        dt, t0 = self.dt, self.t0
        (sy, sv), (ly, lv) = self._x
        su, lu = self._u
        rows = []
        cable = self._input(t0 + i0 * dt)[2]
        for i in range(i0, i1):
            su_next, lu_next, cable_next = self._input(t0 + (i + 1) * dt)
            rows.append((sy, sv, ly, lv, cable))
            sd, ld = (su_next - su) / dt, (lu_next - lu) / dt
            sy, sv = p00 * sy + p01 * sv + g00 * su + g10 * sd, p10 * sy + p11 * sv + g01 * su + g11 * sd
            ly, lv = p00 * ly + p01 * lv + g00 * lu + g10 * ld, p10 * ly + p11 * lv + g01 * lu + g11 * ld
            su, lu, cable = su_next, lu_next, cable_next
        self._x, self._u, self._i = [[sy, sv], [ly, lv]], [su, lu], i1
        return np.array(rows, dtype=float).reshape(-1, REFERENCE_WIDTH)
