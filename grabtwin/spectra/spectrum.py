"""Zero-padded, Hann-windowed amplitude spectrum and its interpolated peaks.

For plots and as the cross-check of the subspace estimator in
:mod:`grabtwin.spectra.components`. The amplitude is scaled by the window's
coherent gain, so an undamped sinusoid of amplitude A (signal units) that is
centred on a bin shows a peak of height A. Zero padding only interpolates the
spectrum -- the resolution stays ~2/T for the Hann main lobe (half width)
-- and the peak frequency is refined further by a parabola through the log
amplitudes of the three highest padded bins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft as spfft

from .preprocess import UniformRecord, filter_gain, prepare

# Padded FFT length relative to the record; 8 puts padded bins at 1/(8T),
# where the parabolic peak refinement is unbiased to well below 1e-3 bins.
DEFAULT_ZERO_PAD = 8


@dataclass(frozen=True)
class SpectralPeak:
    frequency_hz: float
    amplitude: float  # peak height, signal units
    floor: float  # local noise floor of the same spectrum, signal units


def record_spectrum(
    rec: UniformRecord, *, zero_pad: int = DEFAULT_ZERO_PAD, samples: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum of ``samples`` (default: the record's), one-sided."""
    x = rec.samples if samples is None else samples
    w = np.hanning(x.size + 2)[1:-1]  # no zero end points: all samples count
    nfft = spfft.next_fast_len(int(zero_pad) * x.size)
    amp = np.abs(spfft.rfft(x * w, nfft)) * (2.0 / w.sum())
    freq = np.fft.rfftfreq(nfft, 1.0 / rec.fs_hz)
    return freq, amp


def noise_floor(freq: np.ndarray, amp: np.ndarray, record_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Local noise floor of an amplitude spectrum as (centre_hz, floor) knots.

    The floor at f is the median amplitude within half an octave either side
    of f (at least +-5 Rayleigh bins 1/T, so low frequencies still get a
    sample); the median ignores the few bins a peak occupies. It is evaluated
    at 12 knots per octave and interpolated (:func:`floor_at`), which is far
    cheaper than a median per bin and smooth enough for a 1/2-octave window.
    """
    # Zero-padded bins are interpolations; one per Rayleigh bin carries the
    # same floor information at a fraction of the sorting cost.
    stride = max(round(1.0 / (record_s * (freq[1] - freq[0]))), 1)
    freq, amp = freq[::stride], amp[::stride]
    f_lo = 1.0 / record_s
    f_hi = float(freq[-1])
    n_knots = int(np.ceil(12 * np.log2(max(f_hi / f_lo, 2.0)))) + 1
    centres = np.geomspace(f_lo, f_hi, n_knots)
    floors = np.empty_like(centres)
    for i, f in enumerate(centres):
        half = max(f * (np.sqrt(2.0) - 1.0), 5.0 / record_s)
        lo, hi = np.searchsorted(freq, [max(f - half, 0.0), f + half])
        floors[i] = np.median(amp[lo : max(hi, lo + 1)])
    return centres, floors


def floor_at(knots: tuple[np.ndarray, np.ndarray], f_hz):
    centres, floors = knots
    return np.interp(np.log(np.maximum(f_hz, centres[0])), np.log(centres), floors)


def find_peaks(
    freq: np.ndarray, amp: np.ndarray, *, f_min_hz: float, f_max_hz: float, record_s: float, min_snr_db: float
) -> list[SpectralPeak]:
    """Local maxima in [f_min, f_max] standing ``min_snr_db`` above the floor.

    Frequency and height refined by a parabola through the log amplitudes of
    the three highest bins. Sorted by height, highest first.
    """
    knots = noise_floor(freq, amp, record_s)
    k = np.flatnonzero((amp[1:-1] > amp[:-2]) & (amp[1:-1] >= amp[2:])) + 1
    k = k[amp[k] >= floor_at(knots, freq[k]) * 10.0 ** (min_snr_db / 20.0)]
    la, lb, lc = (np.log(amp[k + d] + 1e-300) for d in (-1, 0, 1))
    denom = la - 2.0 * lb + lc
    shift = np.where(denom < 0.0, 0.5 * (la - lc) / np.where(denom < 0.0, denom, -1.0), 0.0)
    f = freq[k] + shift * (freq[1] - freq[0])
    height = np.exp(lb - 0.25 * (la - lc) * shift)
    floor = floor_at(knots, f)
    keep = (f >= f_min_hz) & (f <= f_max_hz) & (height >= floor * 10.0 ** (min_snr_db / 20.0))
    peaks = [
        SpectralPeak(frequency_hz=float(a), amplitude=float(b), floor=float(c))
        for a, b, c in zip(f[keep], height[keep], floor[keep])
    ]
    return sorted(peaks, key=lambda p: -p.amplitude)


def spectrum(
    time,
    signal,
    *,
    f_max_hz: float = 5.0,
    zero_pad: int = DEFAULT_ZERO_PAD,
    max_dropout_s: float = 0.25,
    name: str = "signal",
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum for plots: (freq_hz, amplitude in signal units).

    Same preprocessing as :func:`grabtwin.spectra.components.oscillation_components`
    (dropouts, uniform grid, detrend, band limit; see
    :mod:`grabtwin.spectra.preprocess`), Hann window, zero padding by
    ``zero_pad``; the anti-alias filter's gain is divided out. Frequencies
    from 0 to ``f_max_hz``.
    """
    if int(zero_pad) < 1:
        raise ValueError(f"{name}: zero_pad must be >= 1, got {zero_pad!r}")
    rec = prepare(time, signal, f_max_hz=f_max_hz, max_dropout_s=max_dropout_s, name=name)
    freq, amp = record_spectrum(rec, zero_pad=zero_pad)
    keep = freq <= f_max_hz
    return freq[keep], amp[keep] / filter_gain(freq[keep], rec.cutoff_hz)
