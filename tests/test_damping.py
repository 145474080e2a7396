"""The swing damping at the hydraulic level (grabtwin.assist.damping) and
its baselines (grabtwin.assist.shaping), in the full twin
(grabtwin.assist.closed_loop): both FMUs, 2 bar of pressure noise, the
soft sensor in the loop, no grab sensor."""

from __future__ import annotations

import cmath
import math
from pathlib import Path

import numpy as np
import pytest

from grabtwin.assist.closed_loop import FED_COLUMNS, cable_length_for_frequency_error, run_closed_loop, slew_figures
from grabtwin.assist.damping import DampingController, DampingFileError, read_damping_file
from grabtwin.assist.shaping import InputShaper, shaper_impulses
from grabtwin.io.datasheet import load_datasheet

FIXTURES = Path(__file__).parent / "fixtures"
GAINS = FIXTURES / "damping-sample.toml"
CABLE_M = 15.0


@pytest.fixture(scope="module")
def sample_machine():
    datasheet, _ = read_damping_file(GAINS)
    return datasheet


@pytest.fixture(scope="module")
def uncontrolled(sample_machine):
    return run_closed_loop(sample_machine, CABLE_M)


@pytest.fixture(scope="module")
def damped(sample_machine):
    return run_closed_loop(sample_machine, CABLE_M, DampingController.from_file(GAINS))


def test_the_controller_damps_the_swing_in_the_full_twin(sample_machine, uncontrolled, damped):
    """A 90 deg slew-and-stop at 15 m: 10 s after the stop the swing is a
    small fraction of the uncontrolled one, and the slew ends where the
    operator's command alone takes it."""
    figures = slew_figures(sample_machine, damped, uncontrolled)
    # Uncontrolled the grab still swings 1.5 m 10 s after the stop (its own
    # damping is ~1e-3); measured with the hand-set gains: 0.55 % of it.
    assert _residual_m(uncontrolled) > 1.0
    assert figures.residual_ratio < 0.02
    # Measured -0.07 deg: the controller gives back the slew it added.
    assert abs(figures.end_error_deg) < 0.3
    assert figures.within_pressures
    assert -1.0 <= figures.valve_min and figures.valve_max <= 1.0
    # What it was fed is what a machine measures.
    assert not any(name.startswith("grab_") for name in FED_COLUMNS)
    assert set(FED_COLUMNS) <= set(damped.fed)


def _residual_m(run) -> float:
    t = run.columns["time"]
    start = run.stop_s + 10.0
    return float(np.max(np.abs(run.columns["swing_tangential"][(t >= start) & (t < start + run.period_s)])))


def test_the_controller_object_reproduces_the_twins_closed_loop(damped):
    """A fresh controller from the same file, driven through its Python
    interface with the samples the twin fed it, gives the very commands
    the twin's closed loop sent: bit for bit."""
    controller = DampingController.from_file(GAINS)
    controller.reset()
    names = list(damped.fed)
    rows = np.column_stack([damped.fed[n] for n in names])
    sent = np.array([controller.step(float(t), dict(zip(names, row)))["valve_slew"]
                     for t, row in zip(damped.columns["time"].tolist(), rows.tolist())])
    np.testing.assert_array_equal(sent, damped.columns["valve_slew"])
    # And the damping did act: the command is not the operator's.
    assert np.max(np.abs(sent - damped.columns["valve_operator"])) > 0.05


class _NoisyRate:
    """A controller fed the slew rate with white noise added: the sample
    logs' slew_rate scatters 2.9e-4 rad/s from one 100 Hz sample to the
    next, which the slew load's finite-difference acceleration turns into
    34 bar of Δp_slew per sample."""

    def __init__(self, controller, sigma_rad_s: float):
        self.controller, self.sigma = controller, sigma_rad_s

    def reset(self):
        self.controller.reset()
        self.rng = np.random.default_rng(1)

    def step(self, time_s, sample):
        noisy = {**sample, "slew_rate": sample["slew_rate"] + self.sigma * self.rng.standard_normal()}
        return self.controller.step(time_s, noisy)


@pytest.mark.parametrize("error, told_m, rate_noise", [(0.15, 10.4, 0.0), (-0.15, 22.2, 0.0), (-0.15, 22.2, 3e-4)])
def test_a_wrong_cable_length_is_read_back_from_the_pressures(sample_machine, uncontrolled, error, told_m,
                                                               rate_noise):
    """The cable length entered wrong, so that the controller's map swings
    15 % fast (10.4 m told for 15 m) or slow (22.2 m): the soft sensor's
    pendulum runs off the grab's, but Δp_slew, read through the slew
    drive's load, keeps pulling it back while the controller moves the
    slew. 10 s after the stop the swing is within the issue's nominal 10 %
    of the uncontrolled one (its bound for this case is 30 %), and the slew
    still ends at its target. Read from the model alone (the pressure
    ignored while the slew moved) it was 27 % and 60 % (BENCHMARKS.md)."""
    told = cable_length_for_frequency_error(sample_machine, CABLE_M, error)
    assert told == pytest.approx(told_m, abs=0.05)
    controller = DampingController.from_file(GAINS)
    if rate_noise:
        controller = _NoisyRate(controller, rate_noise)
    wrong = run_closed_loop(sample_machine, CABLE_M, controller, fed_cable_length_m=told)
    figures = slew_figures(sample_machine, wrong, uncontrolled)
    # Measured: 7.4 % and 6.3 % (0.55 % with the right length), ends -0.23
    # and -0.22 deg; with the rate's noise 6.5 % and -0.22 deg (the filter's
    # bandwidth, 0.8 of the swing frequency, averages the noise down).
    assert figures.residual_ratio < 0.10
    assert abs(figures.end_error_deg) < 0.3
    assert figures.within_pressures


def test_the_slew_load_explains_the_pressure_the_swing_does_not(sample_machine, damped):
    """SlewLoad's torque balance on the carriage, from the twin's linear
    model alone: through the damped run after the stop (the controller
    moving the slew), Δp_slew less the carriage's inertia and friction at
    the measured rate and less the first mode's pressure for the true swing
    leaves what the model leaves out (the grab's second mode, the oil
    column): measured 1.53 bar RMS of a 20.9 bar signal, mean -0.02 bar."""
    from grabtwin.assist.estimator import slew_load
    from grabtwin.model.parameters import mechanical_model

    load = slew_load(sample_machine, mechanical_model(sample_machine, CABLE_M), damped.luff_rad, CABLE_M)
    t = damped.columns["time"]
    rate = damped.fed["slew_rate"]
    acceleration = np.r_[np.nan, np.diff(rate) / np.diff(t)]
    dp = damped.columns["p_slew_a"] - damped.columns["p_slew_b"]
    swing = load.gain_pa_per_m * damped.columns["swing_tangential"]
    left = dp - swing - np.array([load.drive_pa(r, a) for r, a in zip(rate, acceleration)])
    after = t > damped.stop_s + 0.5
    assert np.std(dp[after]) > 15e5
    assert np.std(left[after]) < 2.0e5
    assert abs(np.mean(left[after])) < 0.1e5


@pytest.fixture(scope="module")
def uncontrolled_40m(sample_machine):
    return run_closed_loop(sample_machine, 40.0)


def test_the_grab_swings_in_the_turning_boom_plane(sample_machine, uncontrolled_40m):
    """The swing the slew owed is reckoned with (grabtwin.assist.
    operator_slew) is the grab in the horizontal plane under the tip, as the
    soft sensor carries it: driven by the twin's own slew at 40 m it
    follows the twin's tangential swing. A planar pendulum, the tip moving
    on a line, does not: over a 90 deg slew the boom's plane turns under
    the swing."""
    from grabtwin.assist.estimator import free_swing_step, participation
    from grabtwin.model.parameters import mechanical_model, tip_position_m

    run = uncontrolled_40m
    model = mechanical_model(sample_machine, 40.0)
    gamma = participation(sample_machine, model, run.luff_rad, 40.0)
    radius = gamma * tip_position_m(model, run.luff_rad)[0]
    w = 2.0 * math.pi / run.period_s
    t, slew, rate = run.columns["time"], run.fed["slew_angle"], run.fed["slew_rate"]
    truth = run.columns["swing_tangential"]

    def swing(turning: bool) -> np.ndarray:
        out = np.zeros_like(t)
        z = zd = None
        for k in range(len(t)):
            if turning:  # the tip on its circle, the boom's plane turning with it
                plane = slew[k]
                tip = radius * np.array([math.cos(plane), math.sin(plane)])
            else:  # the tip on a line, the plane fixed
                plane = 0.0
                tip = radius * np.array([1.0, slew[k]])
            tangent = np.array([-math.sin(plane), math.cos(plane)])
            tip_rate = radius * rate[k] * tangent
            if z is None:
                z, zd = tip.copy(), tip_rate.copy()
            else:
                z, zd = free_swing_step(z, zd, tip, tip_rate, plane, w, 0.0, w, 0.0, t[k] - t[k - 1])
            out[k] = float(tangent @ (z - tip))
        return out

    after = t > run.stop_s
    rms = float(np.sqrt(np.mean(truth**2)))
    turning, planar = swing(True), swing(False)
    # Measured: 0.032 m RMS off of 2.07 m in the turning plane, 1.44 m
    # planar; after the stop 3.27 m and 2.07 m of amplitude against the
    # twin's 3.25 m.
    assert np.sqrt(np.mean((turning - truth) ** 2)) < 0.025 * rms
    assert np.sqrt(np.mean((planar - truth) ** 2)) > 0.5 * rms
    assert np.max(np.abs(turning[after])) == pytest.approx(np.max(np.abs(truth[after])), rel=0.01)
    assert np.max(np.abs(planar[after])) < 0.7 * np.max(np.abs(truth[after]))


def test_the_slew_owed_is_what_the_controller_moved_the_carriage(sample_machine, uncontrolled_40m):
    """At 40 m with gains that damp hard, the slew the controller owes the
    operator (grabtwin.assist.operator_slew) against the truth: the damped
    run's slew less the uncontrolled run's, both under the same operator
    command. The operator's command alone, through the valve's law at the
    damped machine's pressures, goes 2.0 deg further than at the undamped
    machine's: damping the swing changes what the operator's command does,
    and that is the part the controller must give back too. The slew then
    ends at its target and within one swing period."""
    from grabtwin.assist.damping import DampingGains, DampingSettings, valve_flow_gain_rad_s
    from grabtwin.model.parameters import mechanical_model, tip_position_m

    length = 40.0
    settings = DampingSettings((DampingGains(length, 0.6, 1.2, 1.5),))
    uncontrolled = uncontrolled_40m
    damped = run_closed_loop(sample_machine, length, DampingController(sample_machine, settings))
    t = damped.columns["time"]
    dt = t[1] - t[0]

    def operator_part_deg(run) -> float:
        c = run.columns
        gain = [valve_flow_gain_rad_s(sample_machine, a, b, u)
                for a, b, u in zip(c["p_slew_a"], c["p_slew_b"], c["valve_operator"])]
        return math.degrees(float(np.sum(c["valve_operator"] * np.asarray(gain)) * dt))

    # Measured: 2.03 deg.
    assert operator_part_deg(damped) - operator_part_deg(uncontrolled) > 1.5
    radius = tip_position_m(mechanical_model(sample_machine, length), damped.luff_rad)[0]
    truth = radius * (damped.columns["slew_angle"] - uncontrolled.columns["slew_angle"])
    owed = damped.outputs["controller_displacement_m"]
    error = owed - truth
    # Measured: 0.041 m RMS of 0.499 m (8 %), the largest 0.145 m, 0.013 m
    # at the end (0.08 deg at the tip's 9.4 m).
    assert np.sqrt(np.mean(truth**2)) > 0.4
    assert np.sqrt(np.mean(error**2)) < 0.1 * np.sqrt(np.mean(truth**2))
    assert abs(error[-1]) < 0.03
    figures = slew_figures(sample_machine, damped, uncontrolled)
    # Measured: ends -0.20 deg off, 0.78 periods added, 2.1 % left.
    assert abs(figures.end_error_deg) < 0.3
    assert figures.added_periods < 1.0
    assert figures.residual_ratio < 0.05
    assert figures.within_pressures


def test_the_standard_stop_is_one_the_machines_drive_can_brake():
    """The manoeuvre's ramp is the machine's (SlewManoeuvre.for_machine):
    2.3 s on the sample machine, 5.2 s on the spec's example machine, whose
    carriage is three times the sample's on a drive of the same size. With
    the sample's 2 s the example machine's uncontrolled stop blows its
    relief valve (320 bar); with its own ramp it stays clear."""
    from grabtwin.assist.closed_loop import SlewManoeuvre, default_luff_rad

    sample = load_datasheet(FIXTURES.parent.parent / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml")
    example = load_datasheet(FIXTURES / "example-machine.toml")
    assert SlewManoeuvre().for_machine(sample, default_luff_rad(sample)).ramp_s == pytest.approx(2.3)
    assert SlewManoeuvre().for_machine(example, default_luff_rad(example)).ramp_s == pytest.approx(5.2)
    assert SlewManoeuvre(ramp_s=2.0).for_machine(example, 1.0).ramp_s == 2.0
    relief = example.slew_drive.relief_pressure_pa
    fixed = run_closed_loop(example, 5.0, None, SlewManoeuvre(ramp_s=2.0))
    own = run_closed_loop(example, 5.0, None, SlewManoeuvre())
    # Measured: 320.0 bar (the relief) at 2 s, 258.5 bar at 5.2 s.
    assert not slew_figures(example, fixed, fixed).within_pressures
    assert max(fixed.columns["p_slew_a"].max(), fixed.columns["p_slew_b"].max()) >= relief - 1e5
    assert slew_figures(example, own, own).within_pressures
    assert max(own.columns["p_slew_a"].max(), own.columns["p_slew_b"].max()) < relief - 50e5


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_shapers_cancel_their_frequency_and_sum_to_one(kind):
    """Singer & Seering: the impulses' residual vibration
    |sum A_i exp(j w t_i)| vanishes at the shaper's frequency (ZVD: with its
    derivative), the amplitudes sum to 1; at a 15 % frequency error ZV
    leaves |cos(pi/2 * 1.15)| = 0.233 and ZVD its square, 0.054."""
    f = 0.12
    impulses = shaper_impulses(kind, f)
    assert sum(a for _, a in impulses) == pytest.approx(1.0, abs=1e-15)

    def residual(w):
        return abs(sum(a * cmath.exp(1j * w * t) for t, a in impulses))

    w = 2 * math.pi * f
    assert residual(w) < 1e-12
    expected = abs(math.cos(math.pi / 2 * 1.15)) ** (1 if kind == "zv" else 2)
    assert residual(1.15 * w) == pytest.approx(expected, rel=1e-9)
    if kind == "zvd":
        derivative = abs(sum(a * t * cmath.exp(1j * w * t) for t, a in impulses))
        assert derivative < 1e-12


def test_the_shaper_delays_the_command_by_its_impulses(sample_machine):
    """A step of the operator's command comes out as the shaper's staircase."""
    shaper = InputShaper(sample_machine, "zv")
    sample = {"cable_length": CABLE_M, "luff_angle": 1.1, "valve_slew": 0.5}
    out = [shaper.step(k * 0.01, sample) for k in range(1000)]
    half = 0.5 / out[0]["shaper_frequency_hz"]
    t = np.arange(1000) * 0.01
    valve = np.array([o["valve_slew"] for o in out])
    assert np.all(valve[t < half - 0.01] == pytest.approx(0.25))
    assert np.all(valve[t > half + 0.01] == pytest.approx(0.5))


def test_damping_files_refuse_what_they_cannot_use(tmp_path):
    def write(text):
        path = tmp_path / "damping.toml"
        path.write_text(text)
        return path

    sheet = (FIXTURES / GAINS).parent.joinpath("../../grabtwin/data/sample/sample-01-slew90-L05.toml").resolve()
    good = (f'[damping]\nformat = 1\ndatasheet = "{sheet}"\n'
            '[[damping.gains]]\ncable_length = 5.0\ndamping_ratio = 0.7\nfrequency_ratio = 1.0\npole_ratio = 1.0\n')
    read_damping_file(write(good))
    cases = {
        good.replace("format = 1", "format = 2"): "damping.format",
        good.replace("damping_ratio = 0.7", "damping_ratio = -0.1"): "damping.gains[0].damping_ratio",
        good.replace("pole_ratio = 1.0\n", ""): "missing pole_ratio",
        good.replace("pole_ratio = 1.0", 'pole_ratio = "fast"'): "damping.gains[0].pole_ratio",
        good.replace(str(sheet), str(tmp_path / "nowhere.toml")): "does not exist",
        good + "[[damping.gains]]\ncable_length = 4.0\ndamping_ratio = 0.7\nfrequency_ratio = 1.0\npole_ratio = 1.0\n":
            "must increase",
        good.replace("[damping]", "[damping]\nspeed = 3"): "unknown key(s) speed",
    }
    for text, message in cases.items():
        path = write(text)
        with pytest.raises(DampingFileError) as info:
            read_damping_file(path)
        assert str(path) in str(info.value) and message in str(info.value), str(info.value)
    with pytest.raises(ValueError, match="valve_slew"):
        DampingController.from_file(write(good)).step(0.0, {"slew_angle": 0.0, "luff_angle": 1.1,
                                                            "cable_length": 5.0})


def test_simulate_with_damping_replays_the_log_through_the_controller(tmp_path):
    """``grabtwin simulate --hydraulics full --damping FILE``: the log's
    valve_slew as the operator's intent, the controller on the slew valve.
    10 s after the operator's command is back at zero the twin's grab
    swings a small fraction of what the machine's grab swung then (the log's
    own grab sensors, no damping on the machine); without the full twin the
    option is refused."""
    import subprocess
    import sys

    from grabtwin.io.machine_log import read_log
    from grabtwin.model.parameters import mechanical_model
    from grabtwin.twin.simulated_log import swing_components

    sheet = FIXTURES.parent.parent / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"
    log = sheet.with_suffix(".csv")
    cli = [sys.executable, "-m", "grabtwin.cli", "simulate", str(sheet), str(log)]
    out = tmp_path / "damped.csv"
    done = subprocess.run([*cli, "--out", str(out), "--hydraulics", "full", "--damping", str(GAINS)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    damped, recorded = read_log(out), read_log(log)
    stop = float(recorded.time[np.nonzero(np.abs(recorded["valve_slew"]) > 1e-3)[0][-1]])
    model = mechanical_model(load_datasheet(sheet), float(recorded["cable_length"][0]))

    def swing(run):
        t = run.time
        tangential, _ = swing_components(model, run["slew_angle"], run["luff_angle"], run["grab_x"], run["grab_y"])
        window = (t >= stop + 10.0) & (t < stop + 16.0)  # one swing period at 5 m
        return float(np.max(np.abs(tangential[window])))

    # Measured: 0.004 m damped; the machine's grab 0.416 m (the undamped
    # full twin tracking the logged slew: 0.246 m).
    assert swing(recorded) > 0.3
    assert swing(damped) < 0.03 * swing(recorded)
    # The valve written is the command sent: the operator's plus the damping.
    assert np.max(np.abs(damped["valve_slew"] - recorded["valve_slew"])) > 0.02
    refused = subprocess.run([*cli, "--out", str(tmp_path / "x.csv"), "--damping", str(GAINS)],
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "--hydraulics full" in refused.stderr
