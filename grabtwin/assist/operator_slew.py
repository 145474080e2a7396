"""The slew the damping controller owes the operator: how far its own valve
action has moved the carriage from where the operator's command alone would
have taken it.

The slew valve is not pressure-compensated: the same opening moves a loaded
motor less than an idle one. The swing's pull on the carriage is part of
that load, so damping the swing changes what the operator's own command
does. Reckoned through the valve's law at the pressures measured (the
damped machine's), the operator's command went 2.0 deg further than on the
undamped machine at 40 m on the sample machine once the gains damped hard,
where the slew must end within 0.5 deg of the undamped machine's end
(tests/test_damping.py).

Here the slew drive is run twice as a model, side by side, from the same
measurements: once with the valve command actually sent (the damped
machine), once with the operator's alone (the undamped one). What the two
runs differ by is the controller's displacement; what the model gets wrong
about the drive is common to both and falls out of the difference. Each run
is the carriage on the valve, incompressible:

    Δp = J theta'' + F tanh(theta' / w_s) + c theta' + a x_t + rest,
    theta' = u g_0 sqrt(1 - sign(u) Δp / (p_s - p_t)),

(J, F, c, a: grabtwin.assist.estimator.SlewLoad; g_0 the idle motor's slew
rate per unit valve, the slew FMU's orifice law) where ``rest`` is what the
measured Δp holds beyond the model at the measured rate, acceleration and
swing, taken as the same for both runs. x_t is each run's own tangential
swing: the grab driven by that run's slew in the horizontal plane, as the
soft sensor carries it (grabtwin.assist.estimator.free_swing_step). Over a
90 deg slew the boom's plane turns under the swing: driven by the twin's
slew at 40 m this follows the twin's swing to 1.6 % RMS, where a planar
pendulum is 70 % off (tests/test_damping.py). The valve's law is solved
implicitly in the rate at each sample (a quadratic): with the inertia taken
at the last sample's acceleration the model ran away at 100 Hz.

At 40 m with gains that damp hard, the slew owed is within 8 % RMS of the
true difference between the damped and the undamped twin and 0.08 deg of it
at the end (tests/test_damping.py).
"""

from __future__ import annotations

import math

import numpy as np

from grabtwin.assist.estimator import SlewLoad, free_swing_step


def _tip(slew: float, rate: float, radius_m: float, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """The boom tip's position and velocity in the horizontal plane, scaled
    by the swing's participation, as the estimator has them."""
    c, s = math.cos(slew), math.sin(slew)
    return gamma * radius_m * np.array([c, s]), gamma * radius_m * rate * np.array([-s, c])


class _DriveRun:
    """One model run of the carriage on the slew valve, with its grab."""

    def __init__(self, slew: float, rate: float, radius_m: float, gamma: float):
        self.angle, self.rate = slew, rate
        self.z, self.zd = _tip(slew, rate, radius_m, gamma)  # the grab at rest under the tip, moving with it

    def swing_tangential(self, radius_m: float, gamma: float) -> float:
        tip, _ = _tip(self.angle, self.rate, radius_m, gamma)
        return float(np.array([-math.sin(self.angle), math.cos(self.angle)]) @ (self.z - tip))

    def swing_step(self, dt: float, radius_m: float, gamma: float, w_t: float, w_r: float) -> None:
        """The grab over the interval, under the tip where this run has put it."""
        tip, tip_rate = _tip(self.angle, self.rate, radius_m, gamma)
        self.z, self.zd = free_swing_step(self.z, self.zd, tip, tip_rate, self.angle, w_t, 0.0, w_r, 0.0, dt)

    def drive_step(self, dt: float, command: float, other_pa: float, supply_pa: float, idle_gain: float,
                   inertia_pa: float) -> None:
        """The rate over the interval from the valve's law at the load
        Δp = J (rate - rate0) / dt + other (other: everything but the
        inertia), solved for the rate; then the angle."""
        if command == 0.0:
            rate = 0.0  # a closed valve holds the motor
        else:
            s = 1.0 if command > 0.0 else -1.0
            # s Δp = P (1 - (r_s / (u g0))^2) with r_s = s rate >= 0:
            # A r_s^2 + B r_s - C = 0, the root in its cancellation-free form.
            a = supply_pa / (command * idle_gain) ** 2
            b = inertia_pa / dt
            c = inertia_pa * s * self.rate / dt + supply_pa - s * other_pa
            rate = s * 2.0 * c / (b + math.sqrt(b * b + 4.0 * a * c)) if c > 0.0 else 0.0
        self.rate = rate
        self.angle += rate * dt


class OperatorSlew:
    """``step`` once per machine sample; ``owed_rad`` is the slew the
    controller's own commands have added so far [rad] (see the module
    docstring)."""

    def __init__(self, load: SlewLoad, supply_pa: float, idle_gain_rad_s: float, gamma: float):
        """``supply_pa``: supply less tank pressure; ``idle_gain_rad_s``: the
        idle motor's slew rate per unit valve; ``gamma``: the swing's
        participation (grabtwin.assist.estimator.participation)."""
        self.load = load
        self._supply, self._idle, self._gamma = supply_pa, idle_gain_rad_s, gamma
        self._runs: tuple[_DriveRun, _DriveRun, _DriveRun] | None = None  # measured, damped, undamped
        self._rest = 0.0

    @property
    def owed_rad(self) -> float:
        if self._runs is None:
            return 0.0
        _, damped, undamped = self._runs
        return damped.angle - undamped.angle

    def step(self, dt: float | None, *, slew: float, rate: float, acceleration: float, pressure_pa: float,
             radius_m: float, operator: float, sent: float, w_t: float, w_r: float) -> float:
        """One sample: the measured slew angle, rate, acceleration and
        Δp_slew, the tip's radius, the operator's command and the one sent
        over the interval ``dt`` that has just ended (None at the first
        sample), the swing's angular frequencies. Returns ``owed_rad``."""
        gamma, load = self._gamma, self.load
        if self._runs is None:
            self._runs = tuple(_DriveRun(slew, rate, radius_m, gamma) for _ in range(3))
        elif dt is not None and dt > 0.0:
            measured, damped, undamped = self._runs
            for run, command in ((damped, sent), (undamped, operator)):
                other = self._rest + load.gain_pa_per_m * run.swing_tangential(radius_m, gamma) \
                    + load.drive_pa(run.rate, 0.0)
                run.drive_step(dt, command, other, self._supply, self._idle, load.inertia_pa_per_rad_s2)
            measured.angle, measured.rate = slew, rate
            for run in self._runs:
                run.swing_step(dt, radius_m, gamma, w_t, w_r)
        if math.isfinite(pressure_pa) and math.isfinite(acceleration):
            # The swing here is the kinematic model's under the measured slew,
            # not the soft sensor's estimate: what the model misses then stays
            # in the rest, common to both runs, and out of their difference.
            measured = self._runs[0]
            self._rest = (pressure_pa - load.drive_pa(rate, acceleration)
                          - load.gain_pa_per_m * measured.swing_tangential(radius_m, gamma))
        return self.owed_rad
