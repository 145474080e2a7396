"""Where in a log the joints are at rest and the grab swings freely.

A free-oscillation segment starts once the commanded slew, luff and hoist
motion has stopped and lasts until the next motion (or the end of the log).
Only there is the swing a free decay whose frequencies belong to the machine,
not to the operator's lever.

Detection, and why the defaults are what they are (numbers from the bundled
sample logs, which follow the machine-log contract):

* **Smoothing.** Encoder noise on the logged rates is ~2e-4 rad/s rms per
  sample at 100 Hz, and a rate derived from a quantised angle (encoder steps
  of ~9e-5 rad) by differencing spikes to ~4e-3 rad/s. The rates are averaged
  over ``smoothing_s`` = 0.5 s, computed as the angle change over the window
  (difference of the time integral of the rate), which is exact for jittered
  timestamps and any sampling rate: the noise drops to ~3e-5 rad/s, a
  quantisation step to < 2e-4 rad/s. 0.5 s is short against a swing period
  (2.5-10 s), so the stop is still located to a fraction of a second.
* **Rate threshold** ``rate_threshold_rad_s`` = 2e-3 rad/s (0.11 deg/s).
  After the stop the carriage is not perfectly still: the swinging grab
  rocks it on the compressible oil (and the boom on the mast cylinders) by up
  to ~1.1e-3 rad/s (smoothed) in the samples. Commanded motion runs at
  1.5e-2 (luff) to 1.4e-1 rad/s (slew). 2e-3 rad/s sits 1.8x above the
  rocking and 60x above the smoothed noise, and the ramps through it within
  ~0.3 s of the valve closing. A harder swing rocks the carriage harder;
  raise the threshold for such logs.
* **Cable rate threshold** ``cable_rate_threshold_m_s`` = 1e-2 m/s: hoisting
  runs at 0.1-1 m/s, a 1 mm length quantisation step smoothed over 0.5 s is
  2e-3 m/s.
* **End.** A segment that ends in a new motion ends half a smoothing window
  before the smoothed rate crosses the threshold, i.e. before the motion's
  onset, not during its first ramp.
* **Settling** ``settle_s`` = 1.0 s is skipped after the motion ends: the
  valve closes (time constant ~0.05 s) and the hydraulic transients of a few
  Hz with damping ratios 0.1-0.3 decay with time constants 1/(zeta w) of
  0.1-0.5 s; what is left is the free swing.
* **Minimum duration** ``min_duration_s`` = 20 s: two periods of the slowest
  swing (0.1 Hz), the least from which the frequency estimator reports a
  component; calibration-grade estimates want five or more.
* A rest at the very start of a log, before any motion, is not free
  oscillation (nothing has excited the swing) and is skipped unless
  ``include_initial_rest``. A recording gap longer than 5 sample periods
  ends a segment: the estimator must not bridge it.
"""

from __future__ import annotations

import numpy as np

from .preprocess import MAX_GAP_PERIODS, SpectraInputError

DEFAULT_RATE_THRESHOLD_RAD_S = 2e-3
DEFAULT_CABLE_RATE_THRESHOLD_M_S = 1e-2
DEFAULT_SMOOTHING_S = 0.5
DEFAULT_SETTLE_S = 1.0
DEFAULT_MIN_DURATION_S = 20.0


def _column(values, n: int, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.shape != (n,):
        raise SpectraInputError(f"{name}: expected {n} samples like time, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a))[0])
        raise SpectraInputError(f"{name}: value is not finite at sample {bad}")
    return a


def window_mean(time: np.ndarray, rate: np.ndarray, window_s: float) -> np.ndarray:
    """Mean of ``rate`` over [t - w/2, t + w/2] (clipped at the ends).

    The integral of the rate by the trapezoid rule, differenced across the
    window: exact for non-uniform samples.
    """
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(time))])
    lo = np.maximum(time - 0.5 * window_s, time[0])
    hi = np.minimum(time + 0.5 * window_s, time[-1])
    span = hi - lo
    return np.where(
        span > 0.0,
        (np.interp(hi, time, integral) - np.interp(lo, time, integral)) / np.where(span > 0.0, span, 1.0),
        rate,
    )


def free_oscillation_segments(
    time,
    slew_rate,
    luff_rate,
    cable_rate=None,
    *,
    rate_threshold_rad_s: float = DEFAULT_RATE_THRESHOLD_RAD_S,
    cable_rate_threshold_m_s: float = DEFAULT_CABLE_RATE_THRESHOLD_M_S,
    smoothing_s: float = DEFAULT_SMOOTHING_S,
    settle_s: float = DEFAULT_SETTLE_S,
    min_duration_s: float = DEFAULT_MIN_DURATION_S,
    include_initial_rest: bool = False,
) -> list[tuple[float, float]]:
    """Time intervals (t_start_s, t_end_s) of free oscillation, in time order.

    ``slew_rate``, ``luff_rate`` in rad/s, ``cable_rate`` in m/s (None when
    the rope length is constant or not logged). Thresholds and their reasons:
    module docstring.
    """
    t = np.asarray(time, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise SpectraInputError(f"time: expected a 1-D array of >= 2 samples, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise SpectraInputError(
            f"time: value is not finite at sample {int(np.flatnonzero(~np.isfinite(t))[0])}"
        )
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        bad = int(np.flatnonzero(dt <= 0.0)[0]) + 1
        raise SpectraInputError(f"time: not strictly increasing at sample {bad} (t = {t[bad]!r} s)")
    for key, value in (
        ("rate_threshold_rad_s", rate_threshold_rad_s),
        ("cable_rate_threshold_m_s", cable_rate_threshold_m_s),
        ("smoothing_s", smoothing_s),
    ):
        if not (np.isfinite(value) and value > 0.0):
            raise SpectraInputError(f"{key} must be positive and finite, got {value!r}")
    for key, value in (("settle_s", settle_s), ("min_duration_s", min_duration_s)):
        if not (np.isfinite(value) and value >= 0.0):
            raise SpectraInputError(f"{key} must be >= 0 and finite, got {value!r}")
    n = t.size
    moving = np.zeros(n, dtype=bool)
    signals = [(slew_rate, "slew_rate", rate_threshold_rad_s), (luff_rate, "luff_rate", rate_threshold_rad_s)]
    if cable_rate is not None:
        signals.append((cable_rate, "cable_rate", cable_rate_threshold_m_s))
    # Smoothing must not reach across a recording gap; each gap-free piece
    # is treated on its own.
    period = float(np.median(dt))
    breaks = np.flatnonzero(dt > MAX_GAP_PERIODS * period) + 1
    pieces = np.split(np.arange(n), breaks)
    for values, name, threshold in signals:
        rate = _column(values, n, name)
        for idx in pieces:
            if idx.size > 1:
                moving[idx] |= np.abs(window_mean(t[idx], rate[idx], smoothing_s)) > threshold
            else:
                moving[idx] |= np.abs(rate[idx]) > threshold
    segments: list[tuple[float, float]] = []
    moved_before = False  # any motion earlier in the log
    for idx in pieces:
        m = moving[idx]
        edges = np.diff(np.concatenate([[1], m.astype(np.int8), [1]]))
        rest_starts = np.flatnonzero(edges == -1)
        rest_ends = np.flatnonzero(edges == 1) - 1  # inclusive
        for s, e in zip(rest_starts, rest_ends):
            moved = moved_before or bool(m[:s].any())
            if not moved and not include_initial_rest:
                continue
            # A rest that opens a piece after a gap may follow a stop hidden in
            # the gap: it gets the settling time too.
            t0 = float(t[idx[s]]) + (settle_s if moved else 0.0)
            t1 = float(t[idx[e]])
            if e < m.size - 1:
                # The window mean crosses the threshold only after a motion
                # has begun ramping; half a window back is before its onset.
                t1 -= 0.5 * smoothing_s
            if t1 - t0 >= min_duration_s:
                segments.append((t0, t1))
        moved_before = moved_before or bool(m.any())
    return segments
