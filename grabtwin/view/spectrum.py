"""The amplitude spectrum of the last window of a trace, for the view.

The samples of a live view come at the publish rate with jitter, so the
window is first put on a uniform grid (linear interpolation), its straight
line removed (a slew's slow drift of the swing is no oscillation), Hann-windowed and zero-padded four times (a smoother curve for the
eye; the resolution stays 1/window). Amplitudes are single-sided, scaled so
that a sine of amplitude A over the whole window peaks near A.

The view draws it on a fixed frequency axis (FREQ_GRID: 0 ... MAX_HZ), so
the plot's x axis never moves between updates: ``on_grid``.
"""

from __future__ import annotations

import numpy as np

MIN_SAMPLES = 16
MAX_HZ = 1.0
FREQ_GRID = np.linspace(0.0, MAX_HZ, 201)  # 0.005 Hz apart: finer than 1/window for any window under 200 s


def window_spectrum(time, values, *, window_s: float, max_hz: float = MAX_HZ,
                    points: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """(frequency [Hz], amplitude) over the last window_s of (time, values),
    up to max_hz; empty arrays when there are too few finite samples."""
    t = np.asarray(time, dtype=float)
    x = np.asarray(values, dtype=float)
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    if len(t) < MIN_SAMPLES:
        return np.zeros(0), np.zeros(0)
    keep = t > t[-1] - window_s
    t, x = t[keep], x[keep]
    span = t[-1] - t[0]
    if len(t) < MIN_SAMPLES or span <= 0.0:
        return np.zeros(0), np.zeros(0)
    n = min(max(len(t), MIN_SAMPLES), 4096)
    grid = np.linspace(t[0], t[-1], n)
    y = np.interp(grid, t, x)
    y = (y - np.polyval(np.polyfit(grid - grid[0], y, 1), grid - grid[0])) * np.hanning(n)
    dt = span / (n - 1)
    spec = np.abs(np.fft.rfft(y, 4 * n)) * 2.0 / (0.5 * n)
    freq = np.fft.rfftfreq(4 * n, dt)
    band = freq <= max_hz
    freq, spec = freq[band], spec[band]
    if len(freq) > points:
        step = len(freq) // points
        freq, spec = freq[::step], spec[::step]
    return freq, spec


def on_grid(time, values, *, window_s: float, grid: np.ndarray = FREQ_GRID) -> np.ndarray | None:
    """The window's spectrum at the frequencies of `grid` (linear between
    the FFT's bins; 0 above its last), None when there are too few samples."""
    f, a = window_spectrum(time, values, window_s=window_s, max_hz=float(grid[-1]) * 1.05, points=4096)
    if len(f) < 4:
        return None
    return np.interp(grid, f, a, right=0.0)
