"""The grab's swing estimated from what the machine measures: the soft sensor.

The grab carries no sensor. What the machine measures is its joints (slew
and luff angle and rate, cable length, the operator's valve commands) and
its drives' pressures. The estimator reads the swing from both, causally,
one sample at a time, as it runs live:

1. **The swing the boom tip's motion excites** (where the amplitude comes
   from). The grab hangs from the boom-tip sheave; in the horizontal plane
   it is a pendulum whose suspension point moves as the measured joints move
   it. In inertial coordinates, with X the grab's displacement from the
   vertical through the tip P(t),

       X'' + C X' + K X = -gamma P''

   K and C are diag(w_r^2, w_t^2) and diag(2 zeta_r w_r, 2 zeta_t w_t)
   turned with the slew angle (radial along the boom, tangential across
   it), gamma the first mode's participation (``participation``).
   Substituting Z = X + gamma P gives Z'' = -K (Z - gamma P) - C (Z' -
   gamma P'), which takes the tip's position and velocity (the measured
   angles and rates through the boom geometry) and never differentiates a
   measured signal. The frequencies are the twin's at the present cable
   length and luff with the joints locked (the measured motion is the
   input, so the drives' yield is in it): a map built from the datasheet,
   or one given; commissioned on a log of the machine, each plane's
   frequency is the twin's with the length the machine's swing adds to its
   pendulum (grabtwin.assist.sensor_commissioning). The amplitude thus
   comes from the machine's kinematics and the twin's geometry, not from a
   pressure gain: the twin's gain is 1.3-4x the machine's.

2. **The pressures correct it** (where the free swing's phase and decay come
   from). Per plane an extended Kalman filter carries the swing (x, v), its
   angular frequency w and the pressure's slow drift d, with the pressure
   y = a x + b v / w0 + d: Δp_slew tangentially, the luff piston pressure
   radially, each high-passed at a fraction of the swing frequency. The
   coefficients (a, b) are learned by least squares over the first settled
   swing periods after the joints stop, the kinematic model trusted then,
   and held: the machine's own gain and the phase lag of Δp_slew behind the
   swing (12-18 degrees on the samples: slew-ring friction) are learned, not
   assumed. The luff piston pressure follows the radial swing with no lag
   (within 1.3 degrees on the samples): only its magnitude is learned, so
   the radial frequency error of the twin (0.7-1.5 % on the samples) does
   not leak into the coefficients, and the phase the model has gathered by
   then is turned out of the swing the pressure takes over.

While a joint moves, the pressure carries the drive's own load (inertia,
friction) far above the swing's part: the estimate in a slew is the
kinematic one.

3. **Read through the slew's load** (``EstimatorSettings.slew_load_model``,
   what the damping controller runs, grabtwin.assist.damping). The
   controller moves the slew itself and damps the swing before any period
   of it could be learned from, and a pendulum run from the model alone
   damped is the model's swing, not the grab's. So the carriage's own load,
   its inertia at the measured acceleration and its friction at the measured
   rate (``SlewLoad``, from the twin's linear model), is taken out of
   Δp_slew, and what is left is read with the twin's pressure per metre of
   swing, from the first sample on and whenever the operator's lever is
   centred, the controller's slew or not. The filter follows it with a
   bandwidth of ``load_observer_bandwidth`` times the swing frequency. The
   gain is the twin's: exact in the twin, 1.6-2.3x the recorded one on the
   samples, so on a machine the swing is read proportionally small and the
   damping acts proportionally softer.

A sample without a pressure (a dropout, NaN) is a prediction
only. What it achieves, and where it does not yet meet its issue's
tolerances, is measured by grabtwin.assist.estimate and stated in the
README ("Reading the swing from the pressures").
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
import scipy.linalg

from grabtwin.assist.sensor_commissioning import SensorCommissioning
from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import MechanicalModel, mechanical_model
from grabtwin.twin.forces import slew_resistance_nm
from grabtwin.twin.swing_modes import SwingFrequencyMap, ideal_drives, linear_swing_modes, plane_system

PLANES = ("tangential", "radial")
TWO_PI = 2.0 * math.pi
# Which way each plane's pressure moves with the swing (the twin's linear
# model, grabtwin.twin.swing_modes): Δp_slew = p_a - p_b falls as the grab
# swings towards increasing slew angle (the drive holds the carriage
# against its pull), the luff piston pressure rises as it swings out.
PRESSURE_SIGN = {"tangential": -1.0, "radial": 1.0}


@dataclass(frozen=True)
class EstimatorSettings:
    """The estimator's tuning, each figure with its reason.

    Noise levels are standard deviations (the filter's Q and R are their
    squares per second or per sample)."""

    # What the high-passed pressure departs from a linear function of the
    # swing, per sample [Pa]: the sensors' noise is ~0.3 bar at 100 Hz, but
    # Δp_slew's loop against the swing is some bars wide (slew-ring
    # friction), and 3 bar leaves room for 2 bar of added white noise.
    pressure_noise_pa: float = 3.0e5
    # Unmodelled forcing of the swing [m/s^2 per sqrt(s)]: wind, the rope's
    # own modes. Small: between corrections the kinematic model is trusted.
    swing_noise_m_s2: float = 5.0e-4
    # How fast the swing frequency may wander [rad/s per sqrt(s)]: a slow
    # hoist moves it by a few per cent per minute; the map follows the cable
    # length, this covers what the map gets wrong.
    frequency_noise_rad_s: float = 3.0e-4
    # The map's frequency error at the start, as a fraction (1 sigma): a
    # calibrated twin is within ~1 %, a ballpark datasheet within ~5 %.
    frequency_prior: float = 0.01
    # High-pass corner as a fraction of the swing frequency: drops offsets and
    # the slow load drift, keeps the swing (its phase lead is learned with
    # the coefficients).
    highpass_fraction: float = 0.35
    # A joint rate above this means the joint is moving [rad/s] and its
    # pressure carries the drive's load rather than the swing.
    moving_rate_rad_s: float = 2.0e-3
    # After a joint stops, the high-pass and the drive settle for this many
    # swing periods before its pressure is trusted again.
    settle_periods: float = 0.5
    # How fast the pressure's slow part may drift once learned [Pa per
    # swing period per sqrt(s)]: the drive's integrator unwinding, the
    # load's thermal drift.
    drift_pa_per_s: float = 2.0e4
    # The radial plane's pressure taken in phase with the swing (only its
    # magnitude learned).
    radial_in_phase: bool = True
    # Swing periods over which the pressure coefficients are learned.
    learn_periods: float = 2.0
    # Learning starts once the model swings this much [m]: on the sample
    # machine 5 cm of radial swing makes 0.6 bar of luff piston pressure by
    # the twin's gain, which over two periods of 100 Hz samples gives the
    # coefficients to a few per cent through 3 bar of noise.
    learn_amplitude_m: float = 0.05
    # The swing's uncertainty when the pressure takes over, as a fraction of
    # its amplitude: the kinematic model's error on the samples (3-6 %).
    learned_state_sigma: float = 0.05
    # An operator's valve command above this means the joint is being moved.
    moving_valve: float = 0.01
    # Read Δp_slew through the slew drive's load (see ``SlewLoad``): the
    # carriage's inertia and slew-ring friction taken out of it and the
    # twin's pressure per metre of swing taken as its gain, so that the
    # pressure corrects the tangential swing from the first sample on and
    # while the slew moves. What a damping controller needs (it moves the
    # slew itself, and there is no free swing to learn from while it damps
    # one); exact in the twin, and on a machine as good as the twin's gain
    # (1.6-2.3x the recorded one on the samples), so the soft sensor on a
    # log learns its coefficients instead.
    slew_load_model: bool = False
    # Read through the slew's load, how fast the pressure pulls the swing's
    # phase and amplitude, as a fraction of the swing frequency: fast enough
    # to follow a swing the map's frequency is 15 % off for, slow enough
    # that the grab's second mode (0.58 Hz at 5 m on the sample machine,
    # 3.4x the swing's), which the load leaves in the pressure, stays out.
    load_observer_bandwidth: float = 0.8


@dataclass(frozen=True)
class SwingEstimate:
    """One sample's estimate: displacement [m] per spec/live-stream.md, the
    present swing frequency [Hz] and amplitude [m] per plane."""

    swing_tangential: float
    swing_radial: float
    freq_tangential: float
    freq_radial: float
    amplitude_tangential: float
    amplitude_radial: float
    # The swing's rate [m/s] per plane: what a damping controller feeds back
    # (grabtwin.assist.damping); not among the estimate's written columns.
    rate_tangential: float = math.nan
    rate_radial: float = math.nan

    def as_dict(self) -> dict[str, float]:
        return {
            "est_swing_tangential": self.swing_tangential,
            "est_swing_radial": self.swing_radial,
            "est_freq_tangential": self.freq_tangential,
            "est_freq_radial": self.freq_radial,
            "est_amplitude_tangential": self.amplitude_tangential,
            "est_amplitude_radial": self.amplitude_radial,
        }


ESTIMATE_COLUMNS = tuple(SwingEstimate(0, 0, 0, 0, 0, 0).as_dict())


def participation(datasheet: Datasheet, model: MechanicalModel, luff_rad: float, cable_length_m: float) -> float:
    """How much of the boom tip's acceleration drives the first swing mode,
    as seen at the grab's centre of mass: 1 for a point mass on a massless
    rope, less for a grab hanging by its top with inertia of its own (0.93
    for the sample machine at 5 m, 0.98 at 12 m). Modal participation
    (Chopra, *Dynamics of Structures*, sec. 13.1) of the twin's linear
    model, the mean of both planes (they differ by < 1e-2; one figure keeps
    the substitution Z = X + gamma P exact while the boom slews)."""
    drives = ideal_drives(datasheet, model, luff_rad)
    out = []
    for plane in PLANES:
        system = plane_system(model, plane, luff_rad, cable_length_m, drives=drives)
        swing = [i for i, kind in enumerate(system.kinds) if kind == "swing"]
        mass = system.mass[np.ix_(swing, swing)]
        stiffness = system.stiffness[np.ix_(swing, swing)]
        _, shapes = scipy.linalg.eigh(stiffness, mass)
        shape = shapes[:, 0]
        tip = system.grab_row[system.drive_index]  # the tip's displacement per unit joint angle
        coupling = system.mass[swing, system.drive_index]
        out.append(float((system.grab_row[swing] @ shape) * (shape @ coupling) / (shape @ mass @ shape) / tip))
    return abs(sum(out) / len(out))


# The rope's relative change past which the slew load is rebuilt (followed_load).
LOAD_FOLLOWS_CABLE = 0.02


@dataclass(frozen=True)
class SlewLoad:
    """Δp_slew as the twin's linear model has it, for a swing x [m] of the
    grab's centre of mass in the first tangential mode and the carriage's
    measured rate and acceleration. Torque balance on the carriage, the
    hanging load's coordinates s in the locked-joint modes q_k
    (mass-normalised, participation G_k in the slew):

        D_m eta Δp = M_00 theta'' + sum_k G_k q_k'' + F tanh(theta' / w_s) + c theta',
        q_k'' = -w_k^2 q_k - G_k theta''.

    The first mode is the swing the estimator carries: its term is
    -G_1 w_1^2 q_1 = D_m eta a x. The higher modes (the grab pitching on its
    rope: 0.58 Hz at 5 m on the sample machine, 3.4x the swing) follow the
    slew's acceleration quasi-statically in the swing's band, q_k = -G_k
    theta'' / w_k^2, so their terms join the carriage's inertia: J = M_00 -
    G_1^2. F and c are the slew ring's friction and viscous damping as the
    twin applies them (grabtwin.twin.forces). On the sample machine at 15 m:
    J / (D_m eta) 1179 bar per rad/s^2, F 11.7 bar, a -52.8 bar/m, where a
    least-squares fit to the full twin's Δp_slew through a damped slew and
    stop gives 1184, 10.3 and -47.6 (1.7 bar RMS left); at 5 m 1229 and
    -110.6 against 1344 and -98.6 (5.5 bar left: the second mode's own
    swing, which this leaves out)."""

    cable_length_m: float
    inertia_pa_per_rad_s2: float  # J / (D_m eta)
    friction_nm: float
    damping_nm_s: float
    torque_per_pa: float  # D_m eta
    gain_pa_per_m: float  # a

    def drive_pa(self, rate_rad_s: float, acceleration_rad_s2: float) -> float:
        """The part of Δp_slew that moves the carriage, not the swing."""
        resistance = slew_resistance_nm(rate_rad_s, self.friction_nm, self.damping_nm_s)
        return self.inertia_pa_per_rad_s2 * acceleration_rad_s2 - resistance / self.torque_per_pa


def slew_load(datasheet: Datasheet, model: MechanicalModel, luff_rad: float, cable_length_m: float) -> SlewLoad:
    """The slew drive's load at this luff and cable length (see SlewLoad)."""
    from grabtwin.twin.pressures import slew_displacement_m3_per_rad

    drives = ideal_drives(datasheet, model, luff_rad)
    system = plane_system(model, "tangential", luff_rad, cable_length_m, drives=drives)
    j = system.drive_index
    rest = [i for i in range(len(system.kinds)) if i != j]
    stiffness, mass = system.stiffness[np.ix_(rest, rest)], system.mass[np.ix_(rest, rest)]
    eigenvalues, shapes = scipy.linalg.eigh(stiffness, mass)  # mass-normalised shapes
    participation_1 = float(shapes[:, 0] @ system.mass[rest, j])
    grab_per_q1 = float(system.grab_row[rest] @ shapes[:, 0])
    d = datasheet.slew_drive
    torque_per_pa = slew_displacement_m3_per_rad(d) * d.mech_efficiency
    inertia = float(system.mass[j, j]) - participation_1**2
    gain = -participation_1 * float(eigenvalues[0]) / grab_per_q1 / torque_per_pa
    return SlewLoad(float(cable_length_m), inertia / torque_per_pa, model.slew_friction_nm, model.slew_damping_nm_s,
                    torque_per_pa, gain)


def followed_load(load: SlewLoad, datasheet: Datasheet, model: MechanicalModel, luff_rad: float,
                  cable_length_m: float) -> SlewLoad:
    """``load``, or the load rebuilt at this cable length once the rope has
    been hoisted or lowered LOAD_FOLLOWS_CABLE from where it was built (its
    gain goes as 1 / length)."""
    if abs(cable_length_m / load.cable_length_m - 1.0) > LOAD_FOLLOWS_CABLE:
        return slew_load(datasheet, model, luff_rad, cable_length_m)
    return load


@dataclass(frozen=True)
class _Geometry:
    pivot_radius_m: float
    boom_length_m: float


class _Highpass:
    """Second-order Butterworth high-pass, bilinear, its corner re-set when
    the swing frequency moves (coefficients recomputed, state kept)."""

    def __init__(self):
        self.corner_hz = None
        self.dt = None
        self.x1 = self.x2 = self.y1 = self.y2 = 0.0
        self.primed = False

    def phase_rad(self, w: float) -> float:
        """The filter's phase at angular frequency w (continuous-time: the
        bilinear warp at the swing frequency is below 1e-3 rad)."""
        wc = TWO_PI * self.corner_hz
        return math.pi - math.atan2(math.sqrt(2.0) * wc * w, wc * wc - w * w)

    def _design(self, corner_hz: float, dt: float) -> None:
        k = math.tan(math.pi * corner_hz * dt)
        norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
        self.b0, self.b1, self.b2 = norm, -2.0 * norm, norm
        self.a1 = 2.0 * (k * k - 1.0) * norm
        self.a2 = (1.0 - math.sqrt(2.0) * k + k * k) * norm
        self.corner_hz, self.dt = corner_hz, dt

    def __call__(self, x: float, corner_hz: float, dt: float) -> float:
        if self.corner_hz is None or abs(corner_hz / self.corner_hz - 1.0) > 0.02 or abs(dt / self.dt - 1.0) > 0.2:
            self._design(corner_hz, dt)
        if not self.primed:
            # Start from the first value as a steady level: no step transient.
            self.x1 = self.x2 = x
            self.y1 = self.y2 = 0.0
            self.primed = True
        y = self.b0 * x + self.b1 * self.x1 + self.b2 * self.x2 - self.a1 * self.y1 - self.a2 * self.y2
        self.x2, self.x1, self.y2, self.y1 = self.x1, x, self.y1, y
        return y


class _PlaneFilter:
    """One plane: an extended Kalman filter on the swing (x, v), its angular
    frequency w and the pressure's slow drift d, and the pressure
    coefficients (a, b) of y = a x + b v / w0 + d, learned by least squares
    (with an offset and a trend beside them) over the first settled swing
    periods after the swing was excited, the kinematic model trusted for
    the amplitude; then held."""

    def __init__(self, w0: float, zeta: float, settings: EstimatorSettings, pressure_phase_rad: float | None = None):
        self.settings = settings
        self.pressure_phase_rad = pressure_phase_rad
        self.w0 = w0
        self.zeta = zeta
        self.s = np.array([0.0, 0.0, w0, 0.0])
        self.P = np.diag([1e-6, 1e-6, (settings.frequency_prior * w0) ** 2, 0.0])
        self.coefficients: tuple[float, float] | None = None
        self._normal = np.zeros((4, 4))
        self._rhs = np.zeros(4)
        self._learn_start: float | None = None
        self.highpass = _Highpass()
        self.quiet_since = -math.inf
        # The pressure read through a known load (SlewLoad): its coefficients
        # given, no high-pass, the drift started at the first reading.
        self.load: SlewLoad | None = None
        self._drift_started = False

    def read_through(self, load: SlewLoad) -> None:
        """Take the pressure's coefficients from ``load`` from now on."""
        self.load = load
        self.coefficients = (load.gain_pa_per_m, 0.0)

    def read_load_free(self, y: float, noise_pa: float, correct: bool) -> None:
        """One pressure with the load taken out: the drift started at the
        first (what the swing does not explain then is the drive's static
        load: a slope, wind), an EKF update where ``correct``."""
        if not self._drift_started:
            self.s[3] = y - self.load.gain_pa_per_m * self.s[0]
            self.P[3, 3] = noise_pa**2
            self._drift_started = True
        if correct:
            self.update(y, noise_pa)

    def covariance_step(self, dt: float, x: float, v: float) -> None:
        w = self.s[2]
        F = np.eye(4)
        F[0, 1] = dt
        F[1, 0] = -w * w * dt
        F[1, 1] = 1.0 - 2.0 * self.zeta * w * dt
        F[1, 2] = -(2.0 * w * x + 2.0 * self.zeta * v) * dt
        st = self.settings
        drift = st.drift_pa_per_s * self.w0 / TWO_PI  # per swing period
        swing = st.swing_noise_m_s2**2
        if self.load is not None:
            # Read through a known load the pressure is the swing's own
            # measurement (sigma_x = the pressure noise over the gain), and
            # the swing's noise is set so that the filter follows it with the
            # bandwidth asked, as a fraction of its frequency: for a double
            # integrator measured with noise density r = sigma_x^2 dt the
            # steady Kalman filter's bandwidth is (q / r)^(1/4).
            sigma_x = st.pressure_noise_pa / abs(self.load.gain_pa_per_m)
            swing = (st.load_observer_bandwidth * w) ** 4 * sigma_x**2 * dt
        q = np.array([0.0, swing, st.frequency_noise_rad_s**2, drift**2]) * dt
        self.P = F @ self.P @ F.T + np.diag(q)

    def learn(self, y: float, time_s: float) -> None:
        """Accumulate y ~ Re(kappa X) + c + e tau over the window (X = x - j v
        / w0 the model's swing phasor, kappa = a + j b, an offset and a trend
        in tau, the time in periods since the window opened); at its end,
        hold kappa and hand the swing to the pressure."""
        x, v = self.s[0], self.s[1] / self.w0
        if self._learn_start is None:
            if math.hypot(x, v) < self.settings.learn_amplitude_m:
                return
            self._learn_start = time_s
        period = TWO_PI / self.s[2]
        tau = (time_s - self._learn_start) / period
        row = np.array([x, v, 1.0, tau])
        self._normal += np.outer(row, row)
        self._rhs += row * y
        if tau < self.settings.learn_periods:
            return
        a, b, c, e = np.linalg.lstsq(self._normal, self._rhs, rcond=None)[0]
        kappa = complex(a, b)
        if self.pressure_phase_rad is not None:
            # The pressure's phase against the swing is known (the luff
            # piston pressure has none of its own: within 1.3 degrees of the
            # swing's on the samples), so only its magnitude is learned, which
            # the model's phase error does not touch; the phase is the known
            # one plus the high-pass's lead. What the fit's phase differs by
            # is the model's phase error over the window: turned out of the
            # swing the pressure takes over.
            known = cmath.rect(abs(kappa), self.pressure_phase_rad + self.highpass.phase_rad(self.s[2]))
            swing = complex(x, -v) * (kappa / known)
            x, v = swing.real, -swing.imag
            self.s[0], self.s[1] = x, v * self.w0
            kappa = known
        self.coefficients = (kappa.real, kappa.imag)
        # From here the pressure corrects the swing: start it from the
        # model's state, a few per cent of the amplitude uncertain (its
        # covariance grew unchecked while the model ran alone), and the
        # drift where the fit's offset and trend leave it.
        sigma = self.settings.learned_state_sigma * math.hypot(x, v)
        self.s[3] = float(c + e * tau)
        self.P = np.diag([sigma**2, (sigma * self.s[2]) ** 2, self.P[2, 2], self.settings.pressure_noise_pa**2])

    def abandon_learning(self) -> None:
        """The joint moved: what was gathered no longer belongs to one free swing."""
        if self.coefficients is None and self._learn_start is not None:
            self._normal[:] = 0.0
            self._rhs[:] = 0.0
            self._learn_start = None

    def update(self, y: float, noise_pa: float) -> None:
        """EKF update of (x, v, w, d) with the learned coefficients."""
        a, b = self.coefficients
        x, v, _, d = self.s
        h = np.array([a, b / self.w0, 0.0, 1.0])
        innovation = y - (a * x + b * v / self.w0 + d)
        ph = self.P @ h
        k = ph / (float(h @ ph) + noise_pa * noise_pa)
        self.s = self.s + k * innovation
        self.P = self.P - np.outer(k, ph)
        self.P = 0.5 * (self.P + self.P.T)
        # The frequency stays physical whatever a burst of noise says.
        self.s[2] = min(max(self.s[2], 0.5 * self.w0), 2.0 * self.w0)


def free_swing_step(z: np.ndarray, zd: np.ndarray, tip: np.ndarray, tip_rate: np.ndarray, slew_rad: float,
                    w_t: float, zeta_t: float, w_r: float, zeta_r: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The grab's swing over one sample, in the horizontal plane and the
    inertial frame: Z = X + gamma P (X the grab, P the boom tip, both scaled
    as in ``participation``) pulled back under the tip in each of the boom's
    planes at that plane's frequency and damping, the planes turning with
    the slew. Returns the new (Z, Z')."""
    c, s = math.cos(slew_rad), math.sin(slew_rad)
    er, et = np.array([c, s]), np.array([-s, c])
    x, xd = z - tip, zd - tip_rate
    xt, xr, vt, vr = float(et @ x), float(er @ x), float(et @ xd), float(er @ xd)
    acc = -(w_r * w_r * xr + 2.0 * zeta_r * w_r * vr) * er - (w_t * w_t * xt + 2.0 * zeta_t * w_t * vt) * et
    # Semi-implicit Euler: symplectic, its frequency error (w dt)^2/24 is
    # 2e-6 at 100 Hz.
    zd = zd + dt * acc
    return z + dt * zd, zd


def sensor_map(datasheet: Datasheet, model: MechanicalModel) -> SwingFrequencyMap:
    """The frequency map the estimator runs on when it is given none. The
    joints' measured motion is the model's input, so its frequencies are the
    swing's with the tip moved as measured: the joints locked (the drives'
    yield shows in the angles)."""
    cable = datasheet.cable
    return SwingFrequencyMap.build(model, None, cable_range_m=(cable.length_min_m, cable.length_max_m))


def is_moving(settings: EstimatorSettings, slew_rate: float, luff_rate: float, valve_slew: float = math.nan,
              valve_luff: float = math.nan) -> bool:
    """Whether the joints are being moved: a rate above the threshold, or an
    operator's lever off centre (a missing lever counts as centred)."""
    levers = [abs(v) for v in (valve_slew, valve_luff) if math.isfinite(v)]
    return (abs(slew_rate) > settings.moving_rate_rad_s or abs(luff_rate) > settings.moving_rate_rad_s
            or (bool(levers) and max(levers) > settings.moving_valve))


class SwingEstimator:
    """The soft sensor: ``step(time_s, sample) -> SwingEstimate`` once per
    machine sample, ``sample`` a mapping of machine-log column names in SI
    (slew_angle, slew_rate, luff_angle, luff_rate, cable_length, p_slew_a,
    p_slew_b, p_luff_piston; rates and pressures may be missing or NaN).
    Never reads grab_x/y/z."""

    def __init__(self, datasheet: Datasheet, frequency_map: SwingFrequencyMap | None = None,
                 settings: EstimatorSettings = EstimatorSettings(), *, cable_length_m: float | None = None,
                 luff_rad: float | None = None, commissioning: SensorCommissioning | None = None):
        self.datasheet = datasheet
        self.settings = settings
        self.commissioning = commissioning
        self._map = frequency_map
        self._cable0 = cable_length_m
        self._luff0 = luff_rad
        self.reset()

    # -- set-up -------------------------------------------------------------

    def reset(self) -> None:
        """Forget the swing and what was learned; the next sample starts it
        (the grab taken at rest under the tip)."""
        self._model: MechanicalModel | None = None
        self._filters: dict[str, _PlaneFilter] = {}
        self._z = self._zd = None
        self._last_t = None
        self._last_slew_rate = math.nan
        self._last: dict[str, float] = {}

    def _open(self, cable_m: float, luff: float) -> None:
        ds = self.datasheet
        # A map loaded from a survey (grabtwin modes) holds no model: the
        # geometry is the datasheet's at the first sample's length.
        given = None if self._map is None else self._map.model
        model = mechanical_model(ds, cable_m) if given is None else given
        self._model = model
        self._geometry = _Geometry(model.pivot_radius_m, model.boom_length_m)
        if self._map is None:
            self._map = sensor_map(ds, model)
        drives = ideal_drives(ds, model, luff)
        modes = linear_swing_modes(model, luff, cable_m, drives=drives)
        self._gamma = participation(ds, model, luff, cable_m)
        f_t, f_r = self._map.at(cable_m, luff)
        commissioning = self.commissioning
        if commissioning is not None:
            f_t, f_r = commissioning.frequencies_hz(f_t, f_r)
        for plane, f in zip(PLANES, (f_t, f_r)):
            zeta = max(modes.first(plane).damping_ratio, 0.0)
            phase = None
            if plane == "radial" and self.settings.radial_in_phase:
                phase = 0.0 if PRESSURE_SIGN[plane] > 0 else math.pi
            self._filters[plane] = _PlaneFilter(TWO_PI * f, zeta, self.settings, phase)
        if self.settings.slew_load_model:
            self._filters["tangential"].read_through(slew_load(ds, model, luff, cable_m))

    @property
    def model(self) -> MechanicalModel | None:
        """The model the estimator's geometry is from (None before the first sample)."""
        return self._model

    @property
    def participation(self) -> float:
        """gamma of the swing's first mode (see ``participation``), from the first sample on."""
        return self._gamma

    def last_value(self, sample: Mapping[str, float], name: str) -> float:
        """The sample's value of ``name``, or the last good one where it is missing."""
        return self._value(sample, name)

    # -- the step -------------------------------------------------------------

    def _value(self, sample: Mapping[str, float], name: str) -> float:
        """The sample's value, the last good one where it is missing."""
        value = sample.get(name)
        if value is None or not math.isfinite(value):
            return self._last.get(name, math.nan)
        self._last[name] = float(value)
        return float(value)

    def step(self, time_s: float, sample: Mapping[str, float]) -> SwingEstimate:
        slew = self._value(sample, "slew_angle")
        luff = self._value(sample, "luff_angle")
        cable = self._value(sample, "cable_length")
        if not (math.isfinite(slew) and math.isfinite(luff) and math.isfinite(cable)):
            raise ValueError(f"t = {time_s:g} s: the estimator needs slew_angle, luff_angle and cable_length "
                             "at its first sample")
        dt = None if self._last_t is None else time_s - self._last_t
        slew_rate = self._rate(sample, "slew_rate", slew, dt)
        luff_rate = self._rate(sample, "luff_rate", luff, dt)
        self._last_t = time_s
        if self._model is None:
            self._open(cable, luff)
        g = self._geometry
        radius = g.pivot_radius_m + g.boom_length_m * math.cos(luff)
        radius_rate = -g.boom_length_m * math.sin(luff) * luff_rate
        c, s = math.cos(slew), math.sin(slew)
        # The tip's position and velocity, scaled by the swing's participation
        # (see participation): Z = X + gamma P.
        gamma = self._gamma
        p = gamma * np.array([radius * c, radius * s])
        pd = gamma * np.array([radius_rate * c - radius * s * slew_rate, radius_rate * s + radius * c * slew_rate])
        er, et = np.array([c, s]), np.array([-s, c])
        ft, fr = self._filters["tangential"], self._filters["radial"]
        if self._z is None or dt is None or dt <= 0.0:
            if self._z is None:
                self._z, self._zd = p.copy(), pd.copy()
        else:
            x, xd = self._z - p, self._zd - pd
            xt, xr, vt, vr = float(et @ x), float(er @ x), float(et @ xd), float(er @ xd)
            self._z, self._zd = free_swing_step(self._z, self._zd, p, pd, slew, ft.s[2], ft.zeta, fr.s[2], fr.zeta,
                                                dt)
            ft.covariance_step(dt, xt, vt)
            fr.covariance_step(dt, xr, vr)
            x, xd = self._z - p, self._zd - pd
            ft.s[0], ft.s[1] = float(et @ x), float(et @ xd)
            fr.s[0], fr.s[1] = float(er @ x), float(er @ xd)
            lever = self._value(sample, "valve_slew")
            moving = is_moving(self.settings, slew_rate, luff_rate, lever, self._value(sample, "valve_luff"))
            if ft.load is not None:
                self._follow_cable(ft, luff, cable)
                acceleration = (slew_rate - self._last_slew_rate) / dt
                operating = math.isfinite(lever) and abs(lever) > self.settings.moving_valve
                self._correct_through_load(ft, slew_pressure_pa(sample), slew_rate, acceleration, operating)
            else:
                self._correct(ft, slew_pressure_pa(sample), time_s, dt, moving)
            self._correct(fr, self._pressure_r(sample), time_s, dt, moving)
            # The corrected plane states back into the inertial ones.
            self._z = p + ft.s[0] * et + fr.s[0] * er
            self._zd = pd + ft.s[1] * et + fr.s[1] * er
        self._last_slew_rate = slew_rate
        x = self._z - p
        xd = self._zd - pd
        xt, xr = float(et @ x), float(er @ x)
        vt, vr = float(et @ xd), float(er @ xd)
        wt, wr = ft.s[2], fr.s[2]
        return SwingEstimate(xt, xr, wt / TWO_PI, wr / TWO_PI, math.hypot(xt, vt / wt), math.hypot(xr, vr / wr),
                             vt, vr)

    def _follow_cable(self, f: _PlaneFilter, luff: float, cable: float) -> None:
        load = followed_load(f.load, self.datasheet, self._model, luff, cable)
        if load is not f.load:
            f.read_through(load)

    def _rate(self, sample, name: str, angle: float, dt: float | None) -> float:
        value = sample.get(name)
        if value is not None and math.isfinite(value):
            self._last[name + "#angle"] = angle
            self._last[name] = float(value)
            return float(value)
        previous = self._last.get(name + "#angle")
        self._last[name + "#angle"] = angle
        if previous is None or not dt:
            return self._last.get(name, 0.0)
        rate = (angle - previous) / dt
        self._last[name] = rate
        return rate

    @staticmethod
    def _pressure_r(sample) -> float:
        return _number(sample.get("p_luff_piston"))

    def _correct_through_load(self, f: _PlaneFilter, pressure: float, rate: float, acceleration: float,
                              operating: bool) -> None:
        """Δp_slew with the carriage's own load taken out, into the filter
        (SlewLoad), whenever the operator's lever is centred. While it is
        not, the operator's motion is measured and the kinematic model runs
        alone, as it does without the load: reading the pressure then as
        well moved the sample machine's residuals at 15 m (right cable
        length, 15 % fast, 15 % slow) from 0.6 / 7.0 / 7.2 % to 0.8 / 8.3 /
        6.8 %, no better."""
        if not (math.isfinite(pressure) and math.isfinite(acceleration)):
            return
        f.read_load_free(pressure - f.load.drive_pa(rate, acceleration), self.settings.pressure_noise_pa,
                         correct=not operating)

    def _correct(self, f: _PlaneFilter, pressure: float, time_s: float, dt: float, moving: bool) -> None:
        """One plane's pressure into its filter: learned from once the joints
        have stood still for the settling time, then corrected by."""
        if moving:
            f.quiet_since = math.inf
            f.abandon_learning()
        elif f.quiet_since == math.inf or f.quiet_since == -math.inf:
            f.quiet_since = time_s
        if not math.isfinite(pressure):
            return
        w = f.s[2]
        y = f.highpass(pressure, self.settings.highpass_fraction * w / TWO_PI, dt)
        if moving or time_s - f.quiet_since < self.settings.settle_periods * TWO_PI / w:
            return
        if f.coefficients is None:
            f.learn(y, time_s)
        else:
            f.update(y, self.settings.pressure_noise_pa)


def slew_pressure_pa(sample: Mapping[str, float]) -> float:
    """The sample's Δp_slew = p_slew_a - p_slew_b [Pa]; NaN where either is missing."""
    return _number(sample.get("p_slew_a")) - _number(sample.get("p_slew_b"))


def _number(value) -> float:
    """A sample's value as a float; a missing one (None: a dropout) as NaN."""
    return math.nan if value is None else float(value)
