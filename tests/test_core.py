"""The stepping core and its references (grabtwin.twin.core, grabtwin.twin.references)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import sample
from grabtwin.twin.core import Actuator, SteppingCore
from grabtwin.twin.drives import TorqueDrive
from grabtwin.twin.machine import Twin
from grabtwin.twin.references import CausalReference, ZeroPhaseReference, _butterworth_foh
from grabtwin.twin.replay import ReplayOptions, open_drives, replay
from grabtwin.validation.rig import PdHold

NAME = "sample-01-slew90-L05"


def test_the_drives_are_actuators():
    from grabtwin.twin.controller import Pid, PidGains

    # The FMU drives are stepped through the core by every hydraulic test.
    assert isinstance(TorqueDrive(Pid(PidGains(1.0, 0.0, 1.0), 2e-3)), Actuator)
    assert isinstance(PdHold(1.0, 1.0), Actuator)


def test_butterworth_step_matches_the_continuous_filter():
    # Unit step into y'' = w^2 (u - y) - sqrt(2) w y': y = 1 - e^{-a t}(cos(a t) + sin(a t)), a = w / sqrt(2).
    cutoff, dt = 1.0, 2e-3
    phi, g0, g1 = _butterworth_foh(cutoff, dt)
    x = np.zeros(2)
    a = 2 * math.pi * cutoff / math.sqrt(2)
    worst = 0.0
    for i in range(1, 2000):
        x = phi @ x + g0 * 1.0  # input held at 1: no slope
        t = i * dt
        exact = 1 - math.exp(-a * t) * (math.cos(a * t) + math.sin(a * t))
        worst = max(worst, abs(x[0] - exact))
    # Exact discretisation: only rounding remains (measured 2e-15).
    assert worst < 1e-12


def test_causal_reference_follows_a_ramp_with_the_filters_delay():
    # A ramp u = v t through the Butterworth settles to y = v (t - sqrt(2)/w), y' = v.
    dt, cutoff, v = 2e-3, 1.0, 0.05
    ref = CausalReference(t0=0.0, dt=dt, cutoff_hz=cutoff)
    ref.push(0.0, 0.0, 0.3, 5.0, slew_rate=v)
    out, i = [], 0
    for k in range(1, 1001):  # 10 s of samples at 100 Hz
        t = 0.01 * k
        ref.push(t, v * t, 0.3, 5.0)
        i_next = int(round(t / dt)) + 1
        out.append(ref.steps(i, i_next))
        i = i_next
    table = np.concatenate(out)
    t_grid = dt * np.arange(len(table))
    late = t_grid > 8.0
    delay = math.sqrt(2) / (2 * math.pi * cutoff)
    # Linear between samples: the filter sees the ramp exactly (FOH), so the
    # settled error is the decaying transient, e^{-a t} at t = 8 s: 3e-11 of v.
    assert np.max(np.abs(table[late, 0] - v * (t_grid[late] - delay))) < 1e-9
    assert np.max(np.abs(table[late, 1] - v)) < 1e-9
    assert np.all(table[:, 2] == 0.3) and np.all(table[:, 4] == 5.0)


def _fed(log, n, *, change_after=None, dt=2e-3):
    """A causal reference fed the log's first n samples as live feeds them:
    each sample pushed, then the steps up to its nearest one asked for."""
    t, s, lf, c = (log[name][:n] for name in ("time", "slew_angle", "luff_angle", "cable_length"))
    ref = CausalReference(t0=t[0], dt=dt, cutoff_hz=1.0)
    out, i = [], 0
    for k in range(n):
        bump = 0.1 if change_after is not None and k > change_after else 0.0
        ref.push(t[k], s[k] + bump, lf[k], c[k])
        i_next = int(round((t[k] - t[0]) / dt)) + 1
        out.append(ref.steps(i, i_next))
        i = i_next
    return out


def test_causal_reference_never_looks_ahead():
    # What the twin has simulated up to sample k depends on samples <= k only.
    ds, log = sample(NAME)
    a = _fed(log, 400)
    b = _fed(log, 400, change_after=200)
    for k in range(201):
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a[201], b[201])  # and the change is seen as soon as it comes


def test_zero_phase_reference_holds_the_last_values_past_the_log():
    ds, log = sample(NAME)
    ref = ZeroPhaseReference(log, dt=2e-3, cutoff_hz=1.0)
    past = ref.steps(ref.n_steps - 2, ref.n_steps + 3)
    np.testing.assert_array_equal(past[1:], np.repeat(past[1:2], 4, axis=0))


def _core(backend: str, ds, log, observers=()):
    options = ReplayOptions(backend=backend)
    reference = ZeroPhaseReference(log, dt=options.timestep_s, cutoff_hz=options.tracking_bandwidth_hz)
    twin = Twin(ds, float(log["cable_length"][0]), backend=backend)
    s0, sr0, l0, lr0 = reference.start()
    twin.place(s0, l0, slew_rate=sr0, luff_rate=lr0)
    slew, luff = open_drives(ds, twin.model, options, l0, float(log.time[0]), pressures={})
    return SteppingCore(twin, slew, luff, reference, t0=float(log.time[0]), observers=observers)


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_advancing_sample_by_sample_equals_one_advance(backend):
    # The live runtime advances one sample at a time, the replay many at
    # once: the same steps in the same order, so the same bits.
    ds, log = sample(NAME)
    times = log.time[:600]
    seen = []
    one = _core(backend, ds, log, observers=[seen.append])
    many = _core(backend, ds, log)
    try:
        whole = one.advance(times)
        parts = [many.advance(times[k:k + 1]) for k in range(len(times))]
        assert len(seen) == 1 and seen[0] is whole
        for name, values in whole.columns.items():
            np.testing.assert_array_equal(values, np.concatenate([p.columns[name] for p in parts]), err_msg=name)
        # Each sample is taken at its nearest step, and the twin has simulated through it.
        np.testing.assert_allclose(whole.step_time, times, atol=1e-3 + 1e-12)
        assert many.time == pytest.approx(whole.step_time[-1] + one.dt, abs=1e-12)
    finally:
        for core in (one, many):
            core.close()
            core.twin.close()


def test_a_sample_behind_the_twin_is_taken_at_the_present_step():
    ds, log = sample(NAME)
    core = _core("mujoco", ds, log)
    try:
        core.advance(log.time[:10])
        late = core.advance([log.time[5]])
        assert late.step_time[0] == pytest.approx(core.time - core.dt)
    finally:
        core.close()
        core.twin.close()


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_causal_replay_swings_like_the_zero_phase_one(backend):
    # The causal filter delays the motion by sqrt(2)/w (0.225 s) and leaves
    # the swing alike: |H| >= 0.9996 below 0.5 Hz.
    from grabtwin.spectra.signals import longest_free_segment, signal_components

    ds, log = sample(NAME)
    segment = longest_free_segment(log.columns)
    zp = replay(ds, log, ReplayOptions(backend=backend)).columns
    ca = replay(ds, log, ReplayOptions(backend=backend, reference="causal")).columns
    fz = signal_components(zp, ["grab_tangential"], segment=segment)["grab_tangential"]
    fc = signal_components(ca, ["grab_tangential"], segment=segment)["grab_tangential"]
    f0z, f0c = max(fz, key=lambda c: c.amplitude), max(fc, key=lambda c: c.amplitude)
    # Measured on both engines: frequency 4e-6, amplitude 0.3 % apart.
    assert f0c.frequency_hz == pytest.approx(f0z.frequency_hz, rel=4e-5)
    assert f0c.amplitude == pytest.approx(f0z.amplitude, rel=0.01)


@pytest.mark.parametrize("name", ["sample-01-slew90-L05", "sample-03-luff-slew-L08"])
def test_both_engines_put_the_grab_at_the_same_place(name):
    # Each engine's grab is read at the state of its joints (MuJoCo's body
    # poses are brought up to date after mj_step): on a slewing log they agree
    # to 6e-12 m (measured), 2 ms of swing apart (~2.5 mm) when one lags.
    from conftest import replayed

    a, b = replayed(name, "pybullet").columns, replayed(name, "mujoco").columns
    for axis in ("grab_x", "grab_y", "grab_z"):
        np.testing.assert_allclose(a[axis], b[axis], rtol=0, atol=5e-11, err_msg=axis)
