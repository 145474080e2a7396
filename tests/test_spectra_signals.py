"""signal_components on the bundled sample logs and on synthetic columns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from grabtwin.spectra import (
    DEFAULT_SIGNALS,
    DropoutWarning,
    SpectraInputError,
    longest_free_segment,
    signal_components,
    spectrum,
)

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
SAMPLES = sorted(p.name for p in SAMPLE_DIR.glob("sample-*.csv"))


def load(name: str) -> dict[str, np.ndarray]:
    d = np.genfromtxt(SAMPLE_DIR / name, delimiter=",", names=True)
    return {k: np.asarray(d[k], dtype=float) for k in d.dtype.names}


@pytest.fixture(scope="module")
def logs():
    return {name: load(name) for name in SAMPLES}


def zero_crossing_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """Swing frequency by counting zero crossings: independent of ESPRIT.

    A damped sinusoid crosses zero every half damped period exactly. Encoder
    noise is removed by a 1 s centred moving average (zero phase: it shifts
    no crossing), crossings are located by linear interpolation, and the half
    period is the slope of crossing time against crossing number.
    """
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    k = round(1.0 / float(np.median(np.diff(t))))
    x = np.convolve(x, np.ones(k) / k, mode="same")[k:-k]
    t = t[k:-k]
    s = np.signbit(x)
    i = np.flatnonzero(s[1:] != s[:-1])
    tc = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    assert np.all(np.diff(tc) > 1.0), "noise crossings survived the smoothing"
    half_period = np.polyfit(np.arange(tc.size), tc, 1)[0]
    return 1.0 / (2.0 * half_period)


def grab_swing(cols, seg, direction):
    """Grab position across (tangential) or along (radial) the boom."""
    t = cols["time"]
    m = (t >= seg[0]) & (t <= seg[1])
    phi = np.median(cols["slew_angle"][m])
    x, y = cols["grab_x"][m], cols["grab_y"][m]
    u = -x * np.sin(phi) + y * np.cos(phi) if direction == "tangential" else x * np.cos(phi) + y * np.sin(phi)
    return t[m], u


@pytest.mark.parametrize("name", SAMPLES)
def test_slew_dp_swing_matches_grab_motion_within_1_percent(logs, name):
    # The slew drive holds the carriage against the tangentially swinging
    # grab; its pressure difference must oscillate at the frequency the
    # commissioning sensors see the grab swing across the boom. (The radial
    # swing differs by up to 1.8 % in these logs, so the check is sharp.)
    cols = logs[name]
    comps = signal_components(cols)
    seg = longest_free_segment(cols)
    f_tan = zero_crossing_frequency(*grab_swing(cols, seg, "tangential"))
    f_rad = zero_crossing_frequency(*grab_swing(cols, seg, "radial"))
    dominant = comps["slew_dp"][0]
    assert 0.1 <= dominant.frequency_hz <= 0.4
    assert dominant.frequency_hz == pytest.approx(f_tan, rel=0.01)
    # The luff piston carries the radial swing.
    assert comps["luff_piston"][0].frequency_hz == pytest.approx(f_rad, rel=0.01)
    # The grab channels themselves agree with the crossing count far better.
    assert comps["grab_tangential"][0].frequency_hz == pytest.approx(f_tan, rel=3e-3)
    assert comps["grab_radial"][0].frequency_hz == pytest.approx(f_rad, rel=3e-3)


def test_grab_signals_are_optional_pressure_signals_are_not(logs):
    cols = dict(logs[SAMPLES[0]])
    del cols["grab_x"]
    out = signal_components(cols)
    assert set(out) == {"slew_dp", "luff_piston"}
    del cols["p_slew_b"]
    with pytest.raises(SpectraInputError, match="column 'p_slew_b' is missing"):
        signal_components(cols)
    with pytest.raises(SpectraInputError, match="unknown signal 'slew_torque'"):
        signal_components(logs[SAMPLES[0]], ("slew_torque",))


def test_pressure_dropouts_are_bridged(logs):
    cols = dict(logs[SAMPLES[0]])
    ref = signal_components(cols, ("slew_dp",))["slew_dp"][0].frequency_hz
    p = cols["p_slew_a"].copy()
    p[3000:3010] = np.nan  # 0.1 s dropouts in the free segment
    p[5000:5020] = np.nan
    cols["p_slew_a"] = p
    with pytest.warns(DropoutWarning, match="slew_dp = p_slew_a - p_slew_b: bridged 30 dropout samples"):
        got = signal_components(cols, ("slew_dp",))["slew_dp"][0].frequency_hz
    assert got == pytest.approx(ref, rel=1e-3)
    p[6000:6100] = np.nan  # 1 s: not bridged
    with pytest.raises(SpectraInputError, match="slew_dp = p_slew_a - p_slew_b: sensor dropout"):
        signal_components(cols, ("slew_dp",))


def test_given_segment_is_used_and_validated(logs):
    cols = logs[SAMPLES[2]]
    seg = longest_free_segment(cols)
    late = (seg[0] + 20.0, seg[1])
    a = signal_components(cols, ("slew_dp",), segment=seg)["slew_dp"][0]
    b = signal_components(cols, ("slew_dp",), segment=late)["slew_dp"][0]
    # Same mode, amplitude decayed over the 20 s skipped.
    assert b.frequency_hz == pytest.approx(a.frequency_hz, rel=5e-3)
    assert b.amplitude < a.amplitude
    with pytest.raises(SpectraInputError, match="is empty"):
        signal_components(cols, segment=(50.0, 40.0))


def test_no_free_segment_is_an_error(logs):
    cols = dict(logs[SAMPLES[0]])
    cols["slew_rate"] = np.full_like(cols["time"], 0.1)
    with pytest.raises(SpectraInputError, match="no free-oscillation segment"):
        signal_components(cols)


def test_synthetic_columns_projection_and_units():
    # A grab swinging only across a boom at 30 deg: the tangential channel
    # carries the swing, the radial one nothing above the noise.
    fs, n = 100.0, 9000
    rng = np.random.default_rng(0)
    t = np.arange(n) / fs + rng.normal(0, 1.7e-4, n)
    phi = np.radians(30.0)
    rate = np.where(t < 20.0, 0.02, 0.0)
    slew = np.where(t < 20.0, 0.0, phi)
    swing = np.where(t > 20.0, 0.4 * np.exp(-0.01 * (t - 20.0)) * np.sin(2 * np.pi * 0.14 * (t - 20.0)), 0.0)
    r = 10.0
    cols = {
        "time": t,
        "slew_angle": slew,
        "slew_rate": rate,
        "luff_angle": np.full(n, 1.1),
        "luff_rate": np.zeros(n),
        "cable_length": np.full(n, 12.0),
        "p_slew_a": 2e6 + 1e6 * swing + rng.normal(0, 5e4, n),
        "p_slew_b": np.full(n, 2e6),
        "p_luff_piston": np.full(n, 1.7e7) + rng.normal(0, 5e4, n),
        "p_luff_rod": np.full(n, 2e6),
        "grab_x": r * np.cos(phi) - swing * np.sin(phi) + rng.normal(0, 0.005, n),
        "grab_y": r * np.sin(phi) + swing * np.cos(phi) + rng.normal(0, 0.005, n),
    }
    out = signal_components(cols)
    assert set(out) == set(DEFAULT_SIGNALS)
    assert out["grab_tangential"][0].frequency_hz == pytest.approx(0.14, rel=1e-3)
    assert out["grab_tangential"][0].amplitude == pytest.approx(0.4 * np.exp(-0.01 * 1.0), rel=0.03)
    assert out["grab_radial"] == []
    assert out["luff_piston"] == []
    assert out["slew_dp"][0].amplitude == pytest.approx(0.4e6 * np.exp(-0.01 * 1.0), rel=0.03)


def test_spectrum_shows_the_swing_peak(logs):
    cols = logs[SAMPLES[0]]
    seg = longest_free_segment(cols)
    t = cols["time"]
    m = (t >= seg[0]) & (t <= seg[1])
    f, a = spectrum(t[m], cols["p_slew_a"][m] - cols["p_slew_b"][m])
    comp = signal_components(cols, ("slew_dp",))["slew_dp"][0]
    # The Hann peak lies within a quarter Rayleigh bin of the ESPRIT
    # frequency; its height is below the start amplitude (the swing decays
    # over the record) but of the same order.
    assert abs(f[np.argmax(a)] - comp.frequency_hz) < 0.25 / (seg[1] - seg[0])
    assert 0.3 * comp.amplitude < a.max() < comp.amplitude
