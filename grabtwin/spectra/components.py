"""Oscillation components of a free decay: frequency, amplitude, damping.

Why not FFT peaks
-----------------
A 40 s record has 0.025 Hz bins: a sixth of a 0.15 Hz swing. Zero padding
interpolates but does not resolve -- two swing modes 20 % apart (0.20 and
0.24 Hz) merge into one Hann lobe -- and a damped peak is broadened and
pulled by its neighbours' sidelobes. Calibration needs the swing frequency to
a few tenths of a percent, so the components come from a parametric,
high-resolution estimator instead.

Pipeline (:func:`oscillation_components`)
-----------------------------------------
1. :func:`grabtwin.spectra.preprocess.prepare`: short dropouts bridged,
   jittered timestamps resampled to a uniform grid, linear detrend,
   zero-phase low-pass at 1.3 f_max and decimation to >= 3.25 f_max.
2. Zero-padded Hann spectrum (:mod:`grabtwin.spectra.spectrum`); its clear
   peaks (>= ``min_snr_db`` above the local floor) over the whole decimated
   band set the lowest model order tried: two poles per peak.
3. TLS-ESPRIT with BIC model-order selection (:mod:`grabtwin.spectra.esprit`)
   gives poles z = exp(s / fs), s = -zeta w_n + i w_d; amplitudes by linear
   least squares.
4. Spurious poles are rejected:
   * outside [f_min, f_max], or fewer than ``min_cycles`` cycles in the record
     (indistinguishable from a trend);
   * growing by more than a factor 2 over the record (a free oscillation
     decays; a slightly negative damping estimate of a nearly undamped mode is
     within noise and kept);
   * damping ratio above ``max_damping_ratio`` (gone within a cycle or two:
     the stop transient or noise modelling, not a mode worth calibrating);
   * SNR below ``min_snr_db``: the component's own peak in the windowed
     spectrum against the median of the fit residual's spectrum within half an
     octave;
   * within one Rayleigh resolution 1/T of a stronger component: ESPRIT
     models an envelope that is not exactly exponential (amplitude-dependent
     damping, beats with an unresolved mode) by satellite poles next to the
     main one; they are not separate modes.
5. Cross-check: the fitted model (all poles, before rejection) must
   reproduce at least half the height of the highest clear spectral peak in
   the band, compared in the windowed spectrum. If it does not, the
   parametric fit has failed there (model order too low, poles drawn off by
   a strong trend), and the spectral peak is reported as a component with
   ``damping_ratio=None``. A peak the fit explains but step 4 rejected
   (growing, over-damped) stays rejected.
6. The ``max_components`` strongest by rms over the record, strongest first.

Reported quantities: ``frequency_hz`` is the damped frequency w_d / 2 pi (what
a zero-crossing count would measure; it differs from the natural frequency by
a factor sqrt(1 - zeta^2), 2e-4 at zeta = 0.02). ``amplitude`` is the
amplitude at the start of the analysed record, in the unit of the signal,
corrected for the anti-alias filter's gain.

Accuracy and limits (measured by tests/test_spectra_components.py)
-----------------------------------------------------------------
* One damped component at 0.1-0.3 Hz, zeta 0.01-0.02, exactly 5 cycles,
  10 dB SNR (white noise at the 100 Hz log rate), jittered timestamps:
  worst frequency error over 80 records 0.14 %; rms error 1.1-1.2 times the
  Cramer-Rao bound (0.05-0.09 %, 100 records per case), i.e. close to
  efficient; damping ratio within +-0.002 absolute (CRB 5e-4 - 9e-4),
  mean bias < 3e-4.
* Two components 20 % apart (0.20 and 0.24 Hz, 1.0 and 0.7) in 40 s
  (1.6 Rayleigh bins, one Hann lobe) are separated, each to 0.25 %.
* Timestamp jitter of the sample logs' size (0.17 ms rms), and 10x it,
  moves a noise-free estimate by < 1e-5 relative.
* Cost: ~20-35 ms for a 30-90 s record at 100 Hz (one core).
* Components closer than 1/T are reported as one. A signal that is a
  nonlinear function of the swing (e.g. slew pressure difference with
  friction) shows its harmonics (3 f, 5 f, ...) as further components.
* The model is a sum of exponentially damped sinusoids; strongly nonlinear
  decays (dry friction) are fitted by a main pole plus satellites that step 4
  discards, so the damping ratio is then an average over the record.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

try:  # optional: only speed depends on it
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - without it BLAS keeps its own threads
    threadpool_limits = None

from .esprit import esprit
from .preprocess import SpectraInputError, UniformRecord, filter_gain, prepare
from .spectrum import find_peaks, floor_at, noise_floor, record_spectrum


@dataclass(frozen=True)
class Component:
    """One oscillation component of a signal.

    frequency_hz: damped frequency.
    amplitude: at the start of the analysed record, unit of the signal.
    damping_ratio: zeta; None when the component is a spectral peak that the
        parametric fit did not confirm (no damping estimate).
    snr_db: peak height over the local noise floor of the windowed spectrum.
    """

    frequency_hz: float
    amplitude: float
    damping_ratio: float | None
    snr_db: float


@dataclass(frozen=True, eq=False)
class _Candidate:
    component: Component
    rms: float  # over the record, ranks the components
    term: np.ndarray | None  # the component's samples on the record's grid


def _check_options(
    name: str, f_min_hz: float, f_max_hz: float, max_components: int, **positive: float
) -> None:
    if not (np.isfinite(f_min_hz) and np.isfinite(f_max_hz) and 0.0 < f_min_hz < f_max_hz):
        raise SpectraInputError(
            f"{name}: need 0 < f_min_hz < f_max_hz, got f_min_hz={f_min_hz!r}, f_max_hz={f_max_hz!r}"
        )
    if int(max_components) < 1:
        raise SpectraInputError(f"{name}: max_components must be >= 1, got {max_components!r}")
    if int(positive.get("max_order", 2)) < 2:
        raise SpectraInputError(
            f"{name}: max_order must be >= 2 (one conjugate pole pair), got {positive['max_order']!r}"
        )
    for key, value in positive.items():
        if not (np.isfinite(value) and value > 0):
            raise SpectraInputError(f"{name}: {key} must be positive and finite, got {value!r}")


def _pole_candidates(
    rec: UniformRecord,
    poles: np.ndarray,
    amps: np.ndarray,
    residual: np.ndarray,
    *,
    f_min_hz: float,
    f_max_hz: float,
    min_cycles: float,
    max_damping_ratio: float,
    min_snr_db: float,
) -> list[_Candidate]:
    fs, n = rec.fs_hz, rec.samples.size
    record_s = n / fs
    freq, res_amp = record_spectrum(rec, samples=residual)
    knots = noise_floor(freq, res_amp, record_s)
    w = np.hanning(n + 2)[1:-1]
    k = np.arange(n)
    out = []
    for z, c in zip(poles, amps):
        if z.imag <= 0.0 or z == 0.0:
            continue
        s = np.log(z) * fs
        f = s.imag / (2.0 * np.pi)
        zeta = float(-s.real / abs(s))
        if not (f_min_hz <= f <= f_max_hz) or f * record_s < min_cycles:
            continue
        if zeta > max_damping_ratio or s.real * record_s > np.log(2.0):
            continue
        term = (c * z**k).real
        peak = abs(np.sum(w * term * np.exp(-2j * np.pi * f * k / fs))) * 2.0 / w.sum()
        floor = float(floor_at(knots, f))
        snr_db = float(20.0 * np.log10(peak / floor)) if floor > 0.0 else float("inf")
        if snr_db < min_snr_db:
            continue
        gain = float(filter_gain(f, rec.cutoff_hz))
        comp = Component(
            frequency_hz=float(f), amplitude=float(abs(c) / gain), damping_ratio=zeta, snr_db=snr_db
        )
        out.append(_Candidate(comp, rms=float(np.sqrt(np.mean(term**2))) / gain, term=term))
    return out


def _drop_satellites(cands: list[_Candidate], resolution_hz: float) -> list[_Candidate]:
    kept: list[_Candidate] = []
    for cand in sorted(cands, key=lambda c: -c.rms):
        if all(abs(cand.component.frequency_hz - k.component.frequency_hz) >= resolution_hz for k in kept):
            kept.append(cand)
    return kept


def _explains(rec: UniformRecord, model: np.ndarray, peak) -> bool:
    """Whether the fitted model reproduces at least half of ``peak``.

    Compared in the windowed spectrum rather than by pole frequency, because
    two resolved components under one merged Hann lobe explain a peak that
    lies between them.
    """
    freq, amp = record_spectrum(rec, samples=model)
    return bool(np.interp(peak.frequency_hz, freq, amp) >= 0.5 * peak.amplitude)


def _single_threaded_blas():
    # The matrices here are small (a few hundred rows); on a shared machine
    # OpenBLAS worker threads cost more in hand-over than they gain, measured
    # 8x slower per call with 2 threads on 2 busy cores. Calibration runs many
    # logs in parallel anyway.
    if threadpool_limits is None:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def oscillation_components(
    time,
    signal,
    *,
    f_min_hz: float = 0.05,
    f_max_hz: float = 5.0,
    max_components: int = 4,
    max_order: int = 24,
    min_snr_db: float = 12.0,
    max_damping_ratio: float = 0.25,
    min_cycles: float = 2.0,
    max_dropout_s: float = 0.25,
    max_hankel_rows: int = 360,
    name: str = "signal",
) -> list[Component]:
    """Damped oscillation components of ``signal`` in [f_min_hz, f_max_hz].

    ``time`` in s (may jitter; strictly increasing, no gap > 5 periods),
    ``signal`` in any unit (NaN dropouts up to ``max_dropout_s`` bridged).
    Returns at most ``max_components`` components, strongest (rms over the
    record) first; an empty list when nothing clears the rejection rules.
    Method, rejection rules and measured limits: module docstring.
    ``max_order`` caps the number of complex poles of the model,
    ``max_hankel_rows`` the subspace dimension (cost ~ rows^3).
    ``name`` labels error messages (e.g. the column).
    """
    _check_options(
        name,
        f_min_hz,
        f_max_hz,
        max_components,
        max_order=max_order,
        min_cycles=min_cycles,
        max_damping_ratio=max_damping_ratio,
        max_dropout_s=max_dropout_s,
        max_hankel_rows=max_hankel_rows,
    )
    with _single_threaded_blas():
        return _components(
            time,
            signal,
            f_min_hz=f_min_hz,
            f_max_hz=f_max_hz,
            max_components=max_components,
            max_order=max_order,
            min_snr_db=min_snr_db,
            max_damping_ratio=max_damping_ratio,
            min_cycles=min_cycles,
            max_dropout_s=max_dropout_s,
            max_hankel_rows=max_hankel_rows,
            name=name,
        )


def _components(
    time,
    signal,
    *,
    f_min_hz,
    f_max_hz,
    max_components,
    max_order,
    min_snr_db,
    max_damping_ratio,
    min_cycles,
    max_dropout_s,
    max_hankel_rows,
    name,
) -> list[Component]:
    rec = prepare(time, signal, f_max_hz=f_max_hz, max_dropout_s=max_dropout_s, name=name)
    x = rec.samples
    if not np.any(x):
        return []
    record_s = x.size / rec.fs_hz
    freq, amp = record_spectrum(rec)
    nyquist = 0.5 * rec.fs_hz
    band_top = nyquist if rec.cutoff_hz is None else min(rec.cutoff_hz, nyquist)
    all_peaks = find_peaks(
        freq, amp, f_min_hz=0.0, f_max_hz=band_top, record_s=record_s, min_snr_db=min_snr_db
    )
    fit = esprit(
        x,
        min_order=2 * len(all_peaks),
        max_order=int(max_order),
        max_rows=int(max_hankel_rows),
        band_fraction=band_top / nyquist,
    )
    cands = _pole_candidates(
        rec,
        fit.poles,
        fit.amplitudes,
        fit.residual,
        f_min_hz=f_min_hz,
        f_max_hz=f_max_hz,
        min_cycles=min_cycles,
        max_damping_ratio=max_damping_ratio,
        min_snr_db=min_snr_db,
    )
    kept = _drop_satellites(cands, 1.0 / record_s)
    band_peaks = [
        p
        for p in all_peaks
        if f_min_hz <= p.frequency_hz <= f_max_hz and p.frequency_hz * record_s >= min_cycles
    ]
    if band_peaks and not _explains(rec, x - fit.residual, band_peaks[0]):
        top = band_peaks[0]
        gain = float(filter_gain(top.frequency_hz, rec.cutoff_hz))
        comp = Component(
            frequency_hz=top.frequency_hz,
            amplitude=top.amplitude / gain,
            damping_ratio=None,
            snr_db=float(20.0 * np.log10(top.amplitude / top.floor)),
        )
        # Ranked as an undamped sinusoid whose Hann peak height is its amplitude.
        kept = _drop_satellites(
            kept + [_Candidate(comp, rms=top.amplitude / gain / np.sqrt(2.0), term=None)], 1.0 / record_s
        )
    kept = sorted(kept, key=lambda c: -c.rms)[: int(max_components)]
    return [c.component for c in kept]
