"""Turn a logged signal into a clean, uniform, band-limited record.

Every estimator in :mod:`grabtwin.spectra` works on the output of
:func:`prepare`, so the plotted spectrum and the fitted components see the same
samples:

1. **Dropouts.** Pressure columns may hold NaN (sensor dropouts, see
   ``spec/machine-log.md``). A run of NaN no longer than ``max_dropout_s`` is
   bridged by linear interpolation between its valid neighbours; a longer run
   is an error, because bridging it would invent a large part of a cycle of a
   few-Hz component. NaN at the very start or end of the record cannot be
   interpolated and is trimmed off instead (the record gets shorter). Bridged
   dropouts are announced by a :class:`DropoutWarning` naming the signal,
   the count and the first position.
2. **Uniform grid.** Recorders jitter (the sample logs by ~0.17 ms rms at
   100 Hz). Treating jittered samples as uniform turns timing error into
   amplitude noise; at 0.2 Hz that is negligible, at a few Hz it is not, and it
   costs nothing to do right: the signal is linearly interpolated onto a grid
   with the median sampling period. Linear interpolation attenuates a
   frequency f by about 1 - (pi f dt)^2 / 6 -- 1e-5 at 5 Hz and 100 Hz.
   A gap longer than 5 median periods is an error (the log contract says such
   gaps are reported, never silently bridged).
3. **Detrend.** A least-squares straight line is removed, so a slow pressure
   drift (leakage, temperature) does not leak into the lowest bins.
4. **Band limit and decimate.** The swing lies at 0.1-0.4 Hz while the logs
   are sampled at 100 Hz to 1 kHz; the subspace estimator's cost grows with
   the cube of the samples per record, so the record is low-pass filtered
   (Butterworth, order 8, run forward and backward so it has no phase lag)
   at 1.3 f_max and kept at an integer fraction of the rate, at least
   3.25 f_max. The filter's amplitude gain at f is 1 / (1 + (f/f_c)^16):
   0.985 at f_max, corrected for by :func:`filter_gain`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import signal as sps

# A gap between two samples longer than this many median periods is a gap in
# the recording (spec/machine-log.md), not jitter.
MAX_GAP_PERIODS = 5.0
# Anti-alias cut-off relative to the band's upper edge, and the decimated rate
# relative to it: f_max sits at 77 % of the cut-off (gain 0.985 there) and the
# decimated Nyquist frequency at >= 1.25 cut-offs (gain <= 0.03 there, so
# noise folding back from just above Nyquist is attenuated by > 30 dB).
CUTOFF_OVER_FMAX = 1.3
RATE_OVER_FMAX = 3.25
FILTER_ORDER = 8


class SpectraInputError(ValueError):
    """A signal handed to the spectral analysis cannot be analysed as given."""


class DropoutWarning(UserWarning):
    """Sensor dropouts (NaN) were bridged by interpolation before analysis."""


@dataclass(frozen=True, eq=False)
class UniformRecord:
    """A signal on a uniform grid, detrended and band-limited.

    ``samples[k]`` is the value at ``t0_s + k / fs_hz``.
    """

    t0_s: float
    fs_hz: float
    samples: np.ndarray
    cutoff_hz: float | None  # anti-alias cut-off applied, None if not filtered
    dropouts_filled: int  # NaN samples bridged by interpolation

    @property
    def duration_s(self) -> float:
        return (len(self.samples) - 1) / self.fs_hz


def as_time_and_signal(time, signal, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Check shapes and the time axis; return float arrays."""
    t = np.asarray(time, dtype=float)
    x = np.asarray(signal, dtype=float)
    if t.ndim != 1 or x.ndim != 1:
        raise SpectraInputError(
            f"{name}: time and signal must be 1-D arrays, got shapes {t.shape} and {x.shape}"
        )
    if t.shape != x.shape:
        raise SpectraInputError(f"{name}: time has {t.size} samples but the signal has {x.size}")
    if t.size < 16:
        raise SpectraInputError(f"{name}: {t.size} samples are too few for a spectral estimate (need >= 16)")
    if not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise SpectraInputError(f"{name}: time is not finite at sample {bad}")
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        bad = int(np.flatnonzero(dt <= 0.0)[0]) + 1
        raise SpectraInputError(f"{name}: time is not strictly increasing at sample {bad} (t = {t[bad]!r} s)")
    if np.any(np.isinf(x)):
        bad = int(np.flatnonzero(np.isinf(x))[0])
        raise SpectraInputError(f"{name}: signal is infinite at sample {bad} (t = {t[bad]:.6g} s)")
    return t, x


def fill_dropouts(
    t: np.ndarray, x: np.ndarray, *, max_dropout_s: float, name: str
) -> tuple[np.ndarray, np.ndarray, int]:
    """Bridge short NaN runs by linear interpolation; trim NaN at the ends.

    Returns (time, signal, number of samples filled). A run is "short" when
    the time between its valid neighbours is at most ``max_dropout_s``.
    """
    bad = np.isnan(x)
    if not bad.any():
        return t, x, 0
    good = np.flatnonzero(~bad)
    if good.size < 16:
        raise SpectraInputError(
            f"{name}: only {good.size} of {x.size} samples are valid (the rest are dropouts)"
        )
    t, x = t[good[0] : good[-1] + 1], x[good[0] : good[-1] + 1]
    bad = np.isnan(x)
    if not bad.any():
        return t, x, 0
    # Runs of NaN: starts where bad switches on, ends where it switches off.
    edges = np.diff(bad.astype(np.int8))
    starts = np.flatnonzero(edges == 1) + 1
    ends = np.flatnonzero(edges == -1) + 1  # exclusive
    span_s = t[ends] - t[starts - 1]
    if np.any(span_s > max_dropout_s):
        k = int(np.argmax(span_s > max_dropout_s))
        raise SpectraInputError(
            f"{name}: sensor dropout of {span_s[k]:.3g} s from t = {t[starts[k]]:.6g} s is longer than "
            f"max_dropout_s = {max_dropout_s:g} s and is not bridged; analyse a segment without it"
        )
    x = x.copy()
    x[bad] = np.interp(t[bad], t[~bad], x[~bad])
    warnings.warn(
        f"{name}: bridged {int(bad.sum())} dropout samples in {starts.size} runs (longest {span_s.max():.3g} s, "
        f"first at t = {t[starts[0]]:.6g} s) by linear interpolation",
        DropoutWarning,
        stacklevel=4,
    )
    return t, x, int(bad.sum())


def filter_gain(freq_hz, cutoff_hz: float | None):
    """Amplitude gain of :func:`prepare`'s zero-phase low-pass at ``freq_hz``."""
    f = np.asarray(freq_hz, dtype=float)
    if cutoff_hz is None:
        return np.ones_like(f)
    # Forward-backward filtering squares the Butterworth magnitude.
    return 1.0 / (1.0 + (f / cutoff_hz) ** (2 * FILTER_ORDER))


def prepare(
    time, signal, *, f_max_hz: float, max_dropout_s: float = 0.25, name: str = "signal"
) -> UniformRecord:
    """Dropouts, uniform resampling, detrending and decimation (module docstring)."""
    t, x = as_time_and_signal(time, signal, name)
    if not (np.isfinite(f_max_hz) and f_max_hz > 0.0):
        raise SpectraInputError(f"{name}: f_max_hz must be positive and finite, got {f_max_hz!r}")
    t, x, filled = fill_dropouts(t, x, max_dropout_s=max_dropout_s, name=name)
    dt = np.diff(t)
    period_s = float(np.median(dt))
    if dt.max() > MAX_GAP_PERIODS * period_s:
        k = int(np.argmax(dt))
        raise SpectraInputError(
            f"{name}: recording gap of {dt[k]:.3g} s after t = {t[k]:.6g} s (more than {MAX_GAP_PERIODS:g} "
            f"sample periods of {period_s:.3g} s); analyse the parts before and after it separately"
        )
    fs0 = 1.0 / period_s
    if f_max_hz >= 0.5 * fs0:
        raise SpectraInputError(
            f"{name}: f_max_hz = {f_max_hz:g} Hz is not below the Nyquist frequency {0.5 * fs0:g} Hz"
        )
    n = int(np.floor((t[-1] - t[0]) / period_s + 1e-9)) + 1
    grid = t[0] + np.arange(n) * period_s
    xu = sps.detrend(np.interp(grid, t, x), type="linear")
    q = int(np.floor(fs0 / (RATE_OVER_FMAX * f_max_hz)))
    cutoff = None
    if q > 1:
        cutoff = CUTOFF_OVER_FMAX * f_max_hz
        sos = sps.butter(FILTER_ORDER, cutoff, fs=fs0, output="sos")
        xu = sps.sosfiltfilt(sos, xu)[::q]
    else:
        q = 1
    return UniformRecord(
        t0_s=float(t[0]), fs_hz=fs0 / q, samples=xu, cutoff_hz=cutoff, dropouts_filled=filled
    )
