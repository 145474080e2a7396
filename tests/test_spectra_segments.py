"""Free-oscillation segments: synthetic rate profiles and the sample logs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from grabtwin.spectra import SpectraInputError, free_oscillation_segments, free_segments

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"
SAMPLES = sorted(p.name for p in SAMPLE_DIR.glob("sample-*.csv"))
ENCODER_NOISE_RAD_S = 2e-4  # rms, measured on the sample logs at rest


def load(name: str) -> dict[str, np.ndarray]:
    d = np.genfromtxt(SAMPLE_DIR / name, delimiter=",", names=True)
    return {k: np.asarray(d[k], dtype=float) for k in d.dtype.names}


def readme_motions() -> dict[str, list[tuple[str, float, float]]]:
    """log -> [(joint, total angle change deg, duration s)] from the README table."""
    out = {}
    for line in (SAMPLE_DIR / "README.md").read_text().splitlines():
        m = re.match(r"\| `(sample-[^`]+\.csv)` \| [^|]+\| ([^|]+)\|", line)
        if not m:
            continue
        moves = []
        for joint, a, b, dur in re.findall(r"(luff) down (\d+)->(\d+) deg in (\d+) s", m.group(2)):
            moves.append((joint, float(b) - float(a), float(dur)))
        for joint, a, dur in re.findall(r"(slew) \+(\d+) deg in (\d+) s", m.group(2)):
            moves.append((joint, float(a), float(dur)))
        out[m.group(1)] = moves
    return out


def trapezoid_rate(t, t0, t1, peak, ramp_s=2.0):
    """Rate that ramps up from t0, holds ``peak``, ramps down to 0 at t1."""
    up = np.clip((t - t0) / ramp_s, 0, 1)
    down = np.clip((t1 - t) / ramp_s, 0, 1)
    return peak * np.minimum(up, down)


def synthetic_log(seed=0, fs=100.0, duration=80.0, stop_s=23.0, rocking=1e-3):
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * fs)) / fs + rng.normal(0, 1.7e-4, int(duration * fs))
    slew = trapezoid_rate(t, 3.0, stop_s, 0.135)
    # The swinging grab rocks the carriage on the oil after the stop.
    slew = slew + np.where(t > stop_s, rocking * np.cos(2 * np.pi * 0.15 * t), 0.0)
    slew = slew + rng.normal(0, ENCODER_NOISE_RAD_S, t.size)
    luff = rng.normal(0, ENCODER_NOISE_RAD_S, t.size)
    return t, slew, luff


def test_segment_starts_after_stop_plus_settling():
    t, slew, luff = synthetic_log()
    segs = free_oscillation_segments(t, slew, luff)
    assert len(segs) == 1
    t0, t1 = segs[0]
    # The ramp passes the 2e-3 rad/s threshold 2 s * (2e-3/0.135) = 0.03 s
    # before the stop; with the 0.25 s half smoothing window and the 1 s
    # settling the start lies within [stop + 0.7, stop + 1.3] s.
    assert 23.0 + 0.7 <= t0 <= 23.0 + 1.3
    assert t1 == pytest.approx(t[-1])


def test_rocking_and_encoder_noise_do_not_break_the_segment():
    # Rocking up to 1.5e-3 rad/s (above the samples' 1.1e-3) plus noise.
    for seed in range(5):
        t, slew, luff = synthetic_log(seed=seed, rocking=1.5e-3)
        assert len(free_oscillation_segments(t, slew, luff)) == 1


def test_unsmoothed_noise_would_exceed_a_tight_threshold():
    # Why smoothing: raw encoder noise peaks at ~4.5 sigma = 9e-4 rad/s over
    # 5000 samples; with a 2e-4 threshold the smoothed rate (3e-5 rms) still
    # stays below, the raw one would not.
    t, slew, luff = synthetic_log(rocking=0.0)
    assert np.abs(luff).max() > 2e-4 * 3
    segs = free_oscillation_segments(t, slew, luff, rate_threshold_rad_s=2e-4)
    assert len(segs) == 1


def test_initial_rest_is_not_free_oscillation_unless_asked():
    t, _, luff = synthetic_log(duration=80.0)
    # At rest for 30 s, then a slew from 30 to 45 s.
    slew = trapezoid_rate(t, 30.0, 45.0, 0.1) + np.random.default_rng(1).normal(
        0, ENCODER_NOISE_RAD_S, t.size
    )
    segs = free_oscillation_segments(t, slew, luff)
    assert len(segs) == 1 and segs[0][0] > 45.0
    segs = free_oscillation_segments(t, slew, luff, include_initial_rest=True)
    assert len(segs) == 2 and segs[0][0] == pytest.approx(t[0])


def test_short_rest_is_dropped_and_luff_or_cable_motion_ends_a_segment():
    t, slew, luff = synthetic_log(duration=140.0)
    luff = luff + trapezoid_rate(t, 60.0, 70.0, -0.015, ramp_s=1.0)
    segs = free_oscillation_segments(t, slew, luff)
    assert len(segs) == 2
    assert segs[0][1] < 60.0 and segs[1][0] > 70.0
    # A rest of ~36 s between the stops is dropped when 40 s are required.
    assert len(free_oscillation_segments(t, slew, luff, min_duration_s=40.0)) == 1
    cable = trapezoid_rate(t, 100.0, 105.0, 0.3, ramp_s=0.5)
    segs = free_oscillation_segments(t, slew, luff, cable)
    assert len(segs) == 3 and segs[1][1] < 100.0 and segs[2][0] > 105.0


def test_recording_gap_splits_a_segment():
    t, slew, luff = synthetic_log(duration=100.0)
    keep = (t < 55.0) | (t > 56.0)
    segs = free_oscillation_segments(t[keep], slew[keep], luff[keep])
    assert len(segs) == 2
    assert segs[0][1] < 55.0 and segs[1][0] > 56.0


def test_bad_input_is_reported():
    t, slew, luff = synthetic_log()
    with pytest.raises(SpectraInputError, match="luff_rate: expected 8000 samples"):
        free_oscillation_segments(t, slew, luff[:-1])
    bad = slew.copy()
    bad[7] = np.nan
    with pytest.raises(SpectraInputError, match="slew_rate: value is not finite at sample 7"):
        free_oscillation_segments(t, bad, luff)
    with pytest.raises(SpectraInputError, match="rate_threshold_rad_s must be positive"):
        free_oscillation_segments(t, slew, luff, rate_threshold_rad_s=0.0)


@pytest.mark.parametrize("name", SAMPLES)
def test_sample_log_segment_follows_the_readme_motion(name):
    cols = load(name)
    t = cols["time"]
    motions = readme_motions()[name]
    assert motions, f"README has no motion for {name}"
    segs = free_segments(cols)
    assert len(segs) == 1
    t0, t1 = segs[0]
    # The motion starts with the first lever command and, by the README,
    # lasts the sum of the listed durations: the segment starts after that.
    valves = np.abs(cols["valve_slew"]) + np.abs(cols["valve_luff"])
    t_cmd0 = t[np.argmax(valves > 1e-3)]
    t_stop = t_cmd0 + sum(d for _, _, d in motions)
    assert t0 >= t_stop, (t0, t_stop)
    # ... and not much later than the operator's last lever correction.
    t_cmd1 = t[np.flatnonzero(valves > 1e-3)[-1]]
    assert t_cmd1 <= t0 <= t_cmd1 + 2.0
    assert t1 == pytest.approx(t[-1])
    # Over the segment the joints are where the README says they end up.
    seg = (t >= t0) & (t <= t1)
    slew_deg = np.degrees(cols["slew_angle"][seg])
    total_slew = sum(a for j, a, _ in motions if j == "slew")
    assert np.median(slew_deg) == pytest.approx(total_slew, abs=0.5)
    assert np.ptp(slew_deg) < 0.2
    luff_start = float(
        re.search(
            rf"`{re.escape(name)}` \|[^|]+\|[^|]+\|[^|]+\| (\d+) \|", (SAMPLE_DIR / "README.md").read_text()
        ).group(1)
    )
    luff_end = luff_start + sum(a for j, a, _ in motions if j == "luff")
    assert np.degrees(np.median(cols["luff_angle"][seg])) == pytest.approx(luff_end, abs=0.5)


@pytest.mark.parametrize("name", SAMPLES)
def test_sample_log_segment_with_derived_rates(name):
    # Rates absent: derived from the quantised angles, same segment to 0.1 s.
    cols = load(name)
    ref = free_segments(cols)
    for rate in ("slew_rate", "luff_rate", "cable_rate"):
        del cols[rate]
    segs = free_segments(cols)
    assert len(segs) == len(ref) == 1
    assert segs[0][0] == pytest.approx(ref[0][0], abs=0.1)
