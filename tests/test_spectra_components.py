"""Accuracy of the high-resolution oscillation components on synthetic decays.

References are analytic: the synthetic signals' own parameters, and the
Cramer-Rao bound (CRB) of a damped sinusoid in white noise, computed from the
Fisher information J = S^T S / sigma^2 with S the sensitivities of the
samples to (amplitude, phase, frequency, decay rate).
"""

from __future__ import annotations


import numpy as np
import pytest

from grabtwin.spectra import (
    Component,
    DropoutWarning,
    SpectraInputError,
    oscillation_components,
    spectrum,
)

FS_HZ = 100.0
# Timestamp jitter of the bundled sample logs (rms deviation of the sample
# times from the nominal grid, measured on all three: 0.17 ms).
SAMPLE_JITTER_S = 1.7e-4


def damped(t, f_hz, zeta, amp=1.0, phase=0.3):
    """x(t) = A exp(-zeta w_n t) cos(w_d t + phase), f_hz the damped frequency."""
    wd = 2 * np.pi * f_hz
    sigma = zeta * wd / np.sqrt(1 - zeta**2)
    return amp * np.exp(-sigma * t) * np.cos(wd * t + phase)


def record(components, duration_s, snr_db, seed, jitter_s=SAMPLE_JITTER_S):
    """Jittered 100 Hz record of ``components`` [(f, zeta, amp)] in white noise.

    SNR = mean square of the clean signal over the noise variance, both at the
    100 Hz log rate.
    """
    rng = np.random.default_rng(seed)
    n = round(duration_s * FS_HZ)
    t = np.arange(n) / FS_HZ + rng.normal(0.0, jitter_s, n)
    clean = sum(damped(t, f, z, a, rng.uniform(0, 2 * np.pi)) for f, z, a in components)
    sigma = np.sqrt(np.mean(clean**2) / 10 ** (snr_db / 10))
    return t, clean + rng.normal(0.0, sigma, n), sigma


def crb_std(f_hz, zeta, duration_s, sigma, amp=1.0):
    """CRB standard deviations of (f_hz, zeta) for one damped sinusoid."""
    t = np.arange(round(duration_s * FS_HZ)) / FS_HZ
    wd = 2 * np.pi * f_hz
    s = zeta * wd / np.sqrt(1 - zeta**2)
    env = np.exp(-s * t)
    ph = wd * t + 0.3
    sens = np.stack(
        [
            env * np.cos(ph),
            -amp * env * np.sin(ph),
            -amp * env * np.sin(ph) * 2 * np.pi * t,
            -amp * t * env * np.cos(ph),
        ],
        axis=1,
    )
    cov = np.linalg.inv(sens.T @ sens / sigma**2)
    std_f = np.sqrt(cov[2, 2])
    # zeta = s / sqrt(s^2 + wd^2): propagate (f, s) to zeta.
    wn2 = s**2 + wd**2
    g = np.array([0.0, 0.0, -s * wd / wn2**1.5 * 2 * np.pi, wd**2 / wn2**1.5])
    return std_f, np.sqrt(g @ cov @ g)


SWING_CASES = [(f, z) for f in (0.10, 0.15, 0.20, 0.30) for z in (0.01, 0.02)]
SEEDS = range(10)


@pytest.fixture(scope="module")
def swing_trials():
    """80 records: 4 frequencies x 2 damping ratios x 10 noise seeds, 5 cycles each, 10 dB."""
    rows = []
    for f, zeta in SWING_CASES:
        duration = 5.0 / f  # exactly five cycles: the hardest case allowed
        for seed in SEEDS:
            t, x, sigma = record([(f, zeta, 1.0)], duration, 10.0, seed)
            comps = oscillation_components(t, x)
            rows.append((f, zeta, duration, sigma, comps))
    return rows


def test_swing_frequency_worst_case_within_0p3_percent(swing_trials):
    # The CRB (undamped to zeta 0.02, five cycles, 10 dB) is 0.03-0.09 % rms;
    # the worst of 80 draws of an efficient estimator lands near 2.5 sigma,
    # ~0.2 %. An FFT peak of a 5-cycle record has bins of 20 % of f.
    errors = []
    for f, zeta, duration, sigma, comps in swing_trials:
        assert comps, f"no component found for f={f}, zeta={zeta}"
        errors.append(abs(comps[0].frequency_hz / f - 1.0))
    assert max(errors) <= 3e-3, f"worst relative frequency error {max(errors):.4%}"


def test_swing_frequency_rms_error_near_cramer_rao_bound(swing_trials):
    # Per case, rms error over 10 seeds vs the CRB: an rms estimate from 10
    # draws scatters by +-25 %, so 2x the CRB separates "near efficient" from
    # a biased or lossy estimator (e.g. a plain periodogram peak, ~10x).
    for f, zeta in SWING_CASES:
        rows = [r for r in swing_trials if r[0] == f and r[1] == zeta]
        err = np.array([r[4][0].frequency_hz - f for r in rows])
        crb_f, _ = crb_std(f, zeta, rows[0][2], np.mean([r[3] for r in rows]))
        assert np.sqrt(np.mean(err**2)) <= 2.0 * crb_f, (f, zeta, np.sqrt(np.mean(err**2)), crb_f)


def test_damping_ratio_within_stated_tolerance(swing_trials):
    # Stated tolerance +-0.003 absolute on zeta (15-30 % of 0.01-0.02). The
    # CRB of zeta for these records is 3e-4 - 1.1e-3 rms; 0.003 is >= 2.7
    # sigma of the worst case, and the mean must be unbiased to 1e-3.
    for f, zeta in SWING_CASES:
        rows = [r for r in swing_trials if r[0] == f and r[1] == zeta]
        est = np.array([r[4][0].damping_ratio for r in rows])
        assert np.all(np.abs(est - zeta) <= 3e-3), (f, zeta, est)
        assert abs(est.mean() - zeta) <= 1e-3, (f, zeta, est.mean())
        _, crb_z = crb_std(f, zeta, rows[0][2], np.mean([r[3] for r in rows]))
        assert crb_z < 3e-3 / 2.5


def test_single_component_reports_nothing_spurious(swing_trials):
    # One damped tone in white noise: whatever else is reported must be a
    # weak noise artefact, at least 20 dB below the tone.
    for _, _, _, _, comps in swing_trials:
        for extra in comps[1:]:
            assert extra.amplitude < 0.1 * comps[0].amplitude, comps


def test_two_components_20_percent_apart_are_both_found():
    # 0.20 and 0.24 Hz in 40 s are 1.6 Rayleigh bins apart: one Hann lobe
    # (checked below), but two poles for ESPRIT.
    for seed in range(6):
        t, x, _ = record([(0.20, 0.01, 1.0), (0.24, 0.01, 0.7)], 40.0, 10.0, seed)
        comps = oscillation_components(t, x)
        freqs = sorted(c.frequency_hz for c in comps[:2])
        assert len(comps) >= 2, comps
        assert abs(freqs[0] / 0.20 - 1) < 5e-3 and abs(freqs[1] / 0.24 - 1) < 5e-3, freqs
        # Amplitudes keep their order and size (each from a 1.6-bin-apart fit).
        by_f = sorted(comps[:2], key=lambda c: c.frequency_hz)
        assert by_f[0].amplitude == pytest.approx(1.0, rel=0.1)
        assert by_f[1].amplitude == pytest.approx(0.7, rel=0.15)
    f, a = spectrum(t, x, f_max_hz=5.0)
    band = (f > 0.15) & (f < 0.30)
    interior = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:])) + 1
    lobes = [k for k in interior if band[k] and a[k] > 0.3 * a[band].max()]
    assert len(lobes) == 1, "the Hann spectrum should not resolve the pair"


def test_jittered_timestamps_do_not_bias_the_frequency():
    # Same noise-free decay on a uniform and on jittered time axes. Jitter of
    # the sample logs' size, and 10x it, must move the frequency by < 1e-5
    # relative (the resampling error of linear interpolation at 0.15 Hz and
    # 100 Hz is ~(pi f dt)^2/6 = 4e-7).
    f, zeta = 0.15, 0.015
    base = None
    for jitter in (0.0, SAMPLE_JITTER_S, 10 * SAMPLE_JITTER_S):
        rng = np.random.default_rng(7)
        t = np.arange(4000) / FS_HZ + rng.normal(0.0, jitter, 4000)
        comps = oscillation_components(t, damped(t, f, zeta))
        assert abs(comps[0].frequency_hz / f - 1) < 1e-5
        assert comps[0].damping_ratio == pytest.approx(zeta, abs=1e-5)
        base = base or comps[0].frequency_hz
    # With noise, the jittered and the uniform record give the same error
    # statistics: mean error over seeds is within its own standard error.
    diffs = []
    for seed in range(10):
        est = []
        for jitter in (0.0, SAMPLE_JITTER_S):
            t, x, _ = record([(f, zeta, 1.0)], 40.0, 10.0, seed, jitter_s=jitter)
            est.append(oscillation_components(t, x)[0].frequency_hz)
        diffs.append(est[1] - est[0])
    diffs = np.array(diffs)
    assert abs(diffs.mean()) <= 3 * diffs.std(ddof=1) / np.sqrt(diffs.size) + 1e-7


def test_amplitude_in_signal_units_and_scale_invariance():
    t, x, _ = record([(0.15, 0.01, 1.0)], 40.0, 30.0, 3)
    a = oscillation_components(t, x)
    b = oscillation_components(t, 2.5e6 * x)  # e.g. Pa
    assert a[0].amplitude == pytest.approx(1.0, rel=0.02)
    assert b[0].amplitude == pytest.approx(2.5e6 * a[0].amplitude, rel=1e-9)
    assert b[0].frequency_hz == pytest.approx(a[0].frequency_hz, rel=1e-12)


def test_high_frequency_component_amplitude_corrected_for_filter():
    # 4.5 Hz sits where the anti-alias filter attenuates by ~5 %.
    rng = np.random.default_rng(0)
    t = np.arange(3000) / FS_HZ + rng.normal(0, SAMPLE_JITTER_S, 3000)
    x = damped(t, 0.15, 0.01, 1.0) + damped(t, 4.5, 0.02, 0.2)
    comps = oscillation_components(t, x + rng.normal(0, 0.01, t.size))
    hi = [c for c in comps if abs(c.frequency_hz - 4.5) < 0.05]
    assert hi and hi[0].amplitude == pytest.approx(0.2, rel=0.02)
    assert hi[0].damping_ratio == pytest.approx(0.02, abs=2e-3)


def test_white_noise_alone_gives_no_components():
    # With 12 dB over the local floor required, a false peak in ~200
    # independent bins has probability ~200 * 2^-16 per record.
    for seed in range(5):
        rng = np.random.default_rng(100 + seed)
        t = np.arange(4000) / FS_HZ
        assert oscillation_components(t, rng.normal(0, 1, t.size)) == []


def test_out_of_band_and_growing_components_are_rejected():
    t = np.arange(6000) / FS_HZ
    rng = np.random.default_rng(1)
    noise = rng.normal(0, 0.01, t.size)
    slow = damped(t, 0.03, 0.01)  # below f_min = 0.05 Hz
    comps = oscillation_components(t, slow + damped(t, 0.2, 0.01, 0.5) + noise)
    assert all(c.frequency_hz >= 0.05 for c in comps)
    assert any(abs(c.frequency_hz - 0.2) < 1e-3 for c in comps)
    growing = 0.5 * np.exp(0.03 * t) * np.cos(2 * np.pi * 0.25 * t)  # x6 over 60 s
    comps = oscillation_components(t, growing + damped(t, 0.15, 0.01) + noise)
    assert all(abs(c.frequency_hz - 0.25) > 0.01 for c in comps), comps
    assert abs(comps[0].frequency_hz - 0.15) < 1e-3


def test_fewer_than_two_cycles_are_not_a_component():
    t = np.arange(3000) / FS_HZ  # 30 s: 0.06 Hz makes 1.8 cycles
    comps = oscillation_components(t, damped(t, 0.06, 0.0) + damped(t, 0.3, 0.01, 0.5))
    assert [round(c.frequency_hz, 3) for c in comps] == [0.3]


def test_dominant_spectral_peak_is_reported_when_the_fit_misses_it():
    # Two poles cannot model both a strong slow bump (a quadratic drift left
    # over by the linear detrend) and the 0.5 Hz tone: the fit spends them on
    # the bump, the cross-check finds the tone's clear spectral peak
    # unexplained and reports it, without a damping estimate.
    t = np.arange(4000) / FS_HZ
    x = 50.0 * (t / t[-1]) ** 2 + damped(t, 0.5, 0.0) + np.random.default_rng(2).normal(0, 0.01, t.size)
    comps = oscillation_components(t, x, max_order=2)
    assert len(comps) == 1 and comps[0].damping_ratio is None
    assert comps[0].frequency_hz == pytest.approx(0.5, rel=2e-3)
    assert comps[0].amplitude == pytest.approx(1.0, rel=0.05)
    # With its default order the fit has poles to spare and models the tone.
    full = oscillation_components(t, x)
    assert full[0].damping_ratio is not None and full[0].frequency_hz == pytest.approx(0.5, rel=1e-4)


def test_results_are_sorted_strongest_first_and_capped():
    t = np.arange(6000) / FS_HZ
    x = sum(damped(t, f, 0.005, a) for f, a in ((0.15, 0.3), (0.45, 1.0), (0.9, 0.6), (1.7, 0.2), (2.9, 0.1)))
    x = x + np.random.default_rng(4).normal(0, 0.01, t.size)
    comps = oscillation_components(t, x, max_components=3)
    assert [round(c.frequency_hz, 2) for c in comps] == [0.45, 0.9, 0.15]
    assert all(isinstance(c, Component) and c.snr_db > 12 for c in comps)


def test_short_dropouts_are_bridged_long_ones_are_an_error():
    t, x, _ = record([(0.15, 0.01, 1.0)], 40.0, 20.0, 5)
    ref = oscillation_components(t, x)[0].frequency_hz
    y = x.copy()
    y[1000:1015] = np.nan  # 0.15 s
    y[2500:2520] = np.nan
    with pytest.warns(DropoutWarning, match=r"p_test: bridged 35 dropout samples in 2 runs"):
        assert oscillation_components(t, y, name="p_test")[0].frequency_hz == pytest.approx(ref, rel=5e-4)
    y[:5] = np.nan  # leading NaN is trimmed
    with pytest.warns(DropoutWarning):
        assert oscillation_components(t, y)[0].frequency_hz == pytest.approx(ref, rel=5e-4)
    y[3000:3060] = np.nan  # 0.6 s
    with pytest.raises(SpectraInputError, match=r"p_test.*dropout of 0\.6"):
        oscillation_components(t, y, name="p_test")


def test_bad_input_is_reported():
    t = np.arange(1000) / FS_HZ
    x = np.sin(t)
    with pytest.raises(SpectraInputError, match="sig: time has 1000 samples but the signal has 999"):
        oscillation_components(t, x[:-1], name="sig")
    bad_t = t.copy()
    bad_t[10] = bad_t[9]
    with pytest.raises(SpectraInputError, match="not strictly increasing at sample 10"):
        oscillation_components(bad_t, x)
    gap_t = np.concatenate([t[:500], t[500:] + 1.0])
    with pytest.raises(SpectraInputError, match="recording gap of 1.01 s"):
        oscillation_components(gap_t, x)
    with pytest.raises(SpectraInputError, match="Nyquist"):
        oscillation_components(t, x, f_max_hz=60.0)
    with pytest.raises(SpectraInputError, match="f_min_hz < f_max_hz"):
        oscillation_components(t, x, f_min_hz=1.0, f_max_hz=0.5)
    x_inf = x.copy()
    x_inf[3] = np.inf
    with pytest.raises(SpectraInputError, match="infinite at sample 3"):
        oscillation_components(t, x_inf)
