"""Closed-form references of the validation suite, each with its source.

Pure functions of plain numbers (SI, frequencies in Hz). The heavy rope with
a rigid grab is in :mod:`grabtwin.validation.pendulum`; the twin's own
discretised rope in :mod:`grabtwin.validation.chain`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

TWO_PI = 2.0 * math.pi


def simple_pendulum_hz(length_m: float, gravity_m_s2: float) -> float:
    """Point mass on a massless string, small oscillations: w^2 = g / l
    (Thornton & Marion, *Classical Dynamics of Particles and Systems*,
    sec. 4.4)."""
    return math.sqrt(gravity_m_s2 / length_m) / TWO_PI


def pendulum_amplitude_shift(amplitude_rad: float) -> float:
    """Relative frequency change of a simple pendulum swinging at a finite
    amplitude theta_0: the period grows by theta_0^2 / 16 to leading order
    (ibid., the elliptic-integral period expanded)."""
    return -amplitude_rad**2 / 16.0



def pendulum_on_hinged_boom_hz(boom_inertia_kg_m2: float, hinge_stiffness_nm_rad: float, boom_length_m: float,
                               mass_kg: float, length_m: float, gravity_m_s2: float) -> tuple[float, float]:
    """Point mass m on a massless string of length l hung from the tip of a
    boom that turns sideways on a hinge (inertia J about it, torsion spring
    K, the tip a = boom length from it): the swing and the boom's own mode.

    With the hinge angle phi (the tip moves a phi) and the string angle
    theta from the vertical, the linearised Lagrange equations are

        (J + m a^2) phi'' + m a l theta'' + K phi     = 0
        m a l phi''       + m l^2 theta'' + m g l theta = 0

    and the frequency equation, quadratic in w^2,

        J l w^4 - (K l + g (J + m a^2)) w^2 + K g = 0

    (with J -> 0 the swing is the pendulum on a spring of K / a^2 in series,
    1 / w^2 = l / g + m a^2 / K; K -> inf the simple pendulum). K is the
    hinge's whole stiffness, gravity's part on the tilted boom included."""
    j, k, a, m, l, g = boom_inertia_kg_m2, hinge_stiffness_nm_rad, boom_length_m, mass_kg, length_m, gravity_m_s2
    qa = j * l
    qb = k * l + g * (j + m * a * a)
    qc = k * g
    disc = math.sqrt(qb * qb - 4.0 * qa * qc)
    w1_sq = 2.0 * qc / (qb + disc)  # the smaller root without cancellation
    w2_sq = (qb + disc) / (2.0 * qa)
    return math.sqrt(w1_sq) / TWO_PI, math.sqrt(w2_sq) / TWO_PI

def string_and_body_hz(string_m: float, mass_kg: float, com_below_m: float, inertia_kg_m2: float,
                       gravity_m_s2: float) -> tuple[float, float]:
    """Rigid body (mass M, inertia I about its CoM, CoM c below the hook) on
    a massless string of length L: the two modes of this double pendulum.

    Linearised Lagrange equations in the string angle theta and the body
    angle phi (both from the vertical; the double pendulum of two-degree-
    of-freedom vibration theory, e.g. Meirovitch, *Fundamentals of
    Vibrations*, 2001):

        M L^2 theta'' + M L c phi''        + M g L theta = 0
        M L c theta'' + (M c^2 + I) phi''  + M g c phi   = 0

    whose frequency equation is quadratic in w^2:

        L I w^4 - g (I + M c^2 + M L c) w^2 + M g^2 c = 0.

    L -> 0 leaves the compound pendulum w^2 = M g c / (I + M c^2); I -> 0 the
    simple pendulum of length L + c."""
    big_l, m, c, i, g = string_m, mass_kg, com_below_m, inertia_kg_m2, gravity_m_s2
    a = big_l * i
    b = g * (i + m * c * c + m * big_l * c)
    k = m * g * g * c
    disc = math.sqrt(b * b - 4.0 * a * k)
    # The smaller root in the cancellation-free form.
    w1_sq = 2.0 * k / (b + disc)
    w2_sq = (b + disc) / (2.0 * a)
    return math.sqrt(w1_sq) / TWO_PI, math.sqrt(w2_sq) / TWO_PI


def bar_with_end_mass_hz(stiffness_n_m: float, bar_mass_kg: float, end_mass_kg: float) -> float:
    """Fundamental longitudinal mode of a uniform elastic bar (static
    stiffness k = EA / L, mass m) fixed at one end and carrying a mass M at
    the other: beta tan beta = m / M, w = beta sqrt(k / m) (longitudinal
    vibration of a prismatic bar with a load at its end: Timoshenko, Young
    & Weaver, *Vibration Problems in Engineering*; Rayleigh's approximation
    is w^2 = k / (M + m / 3))."""
    ratio = bar_mass_kg / end_mass_kg
    beta = optimize.brentq(lambda b: b * math.tan(b) - ratio, 1e-12, 0.5 * math.pi - 1e-12, xtol=1e-15)
    return beta * math.sqrt(stiffness_n_m / bar_mass_kg) / TWO_PI


def series_support_factor(*, spring_n_m: float, mass_kg: float, support_mass_kg: float,
                          support_stiffness_n_m: float, support_damping_n_s: float) -> float:
    """How much a compliant support lowers a mass-spring frequency.

    The mass on its spring hangs from a support that is itself a mass on a
    spring and damper (a two-degree-of-freedom system, Den Hartog,
    *Mechanical Vibrations*, ch. 3). Returns the damped frequency of the
    lower mode over sqrt(k / m) of the rigidly supported mass."""
    mass = np.diag([support_mass_kg, mass_kg])
    damp = np.diag([support_damping_n_s, 0.0])
    k, ks = spring_n_m, support_stiffness_n_m
    stiff = np.array([[ks + k, -k], [-k, k]])
    inv = np.linalg.inv(mass)
    state = np.block([[np.zeros((2, 2)), np.eye(2)], [-inv @ stiff, -inv @ damp]])
    eig = np.linalg.eigvals(state)
    eig = eig[eig.imag > 0.0]
    lower = eig[np.argmin(np.abs(eig))]
    return float(lower.imag) / math.sqrt(k / mass_kg)


def hydraulic_stiffness_nm_rad(*, displacement_m3_rad: float, bulk_modulus_pa: float, line_volume_m3: float,
                               mech_efficiency: float = 1.0) -> float:
    """Torsional stiffness of a motor between two closed lines of volume V
    each: k_h = 2 beta D_m^2 / V, i.e. 4 beta D_m^2 / V_t with V_t = 2 V
    (Merritt, *Hydraulic Control Systems*, 1967, ch. 6: the hydraulic spring
    of a valve-controlled motor with the valve centred), times the
    mechanical efficiency where the torque is eta D_m (p_a - p_b)."""
    return 2.0 * bulk_modulus_pa * displacement_m3_rad**2 * mech_efficiency / line_volume_m3


def merritt_hz(stiffness_nm_rad: float, inertia_kg_m2: float) -> float:
    """omega_h = sqrt(k_h / J_t) (Merritt, ch. 6)."""
    return math.sqrt(stiffness_nm_rad / inertia_kg_m2) / TWO_PI


def staggered_coupling_shift(omega_rad_s: float, dt_s: float) -> float:
    """Relative frequency error the twin's staggered co-simulation gives an
    oil-column mode: the joint receives the pressure of the start of the step,
    the FMU integrates the pressure with the rate at its end, so inertia and
    oil spring are advanced by symplectic Euler: 2 sin(w_d dt / 2) = w dt,
    w_d / w - 1 ~ +(w dt)^2 / 24, and no numerical damping."""
    x = omega_rad_s * dt_s
    return 2.0 * math.asin(0.5 * x) / x - 1.0


def rotating_pendulum(length_m: float, radius_m: float, slew_rate_rad_s: float,
                      gravity_m_s2: float) -> tuple[float, float, float]:
    """Point mass on a massless string of length l hung at radius R from a
    vertical axis that turns at Omega (the grab under a slewing boom).

    Returns (alpha [rad], f_slow [Hz], f_fast [Hz]): the outward deflection of
    the relative equilibrium (a conical pendulum, tan alpha = Omega^2 (R + l
    sin alpha) / g) and the two frequencies of small oscillations about it,
    seen from the turning boom.

    Derivation (linearised Lagrange equations in the rotating frame; the
    centrifugal potential -m Omega^2 r^2 / 2 and the gyroscopic term
    m Omega (x y' - y x')): with x radial, y tangential displacements of the
    mass from the suspension point and c = cos alpha,

        (m / c^2) x'' - 2 m Omega y' + m (g / (l c^3) - Omega^2) x = 0
        m y''         + 2 m Omega x' + m (g / (l c)   - Omega^2) y = 0

    so  w^4 / c^2 - (k_x + k_y / c^2 + 4 Omega^2) w^2 + k_x k_y = 0  with
    k_x = g / (l c^3) - Omega^2, k_y = g / (l c) - Omega^2. At R = 0 and to
    first order in Omega it is the Foucault splitting w = sqrt(g / l) +- Omega
    (Thornton & Marion, ch. 10, the Foucault pendulum at the pole). A rigid
    grab with rotational inertia on a heavy rope has no such closed form;
    the suite checks the point-like grab only."""
    g, big_l, r, om = gravity_m_s2, length_m, radius_m, slew_rate_rad_s
    if om == 0.0:
        alpha = 0.0
    else:
        alpha = optimize.brentq(lambda a: math.tan(a) - om * om * (r + big_l * math.sin(a)) / g,
                                0.0, 0.5 * math.pi - 1e-9, xtol=1e-15)
    c = math.cos(alpha)
    kx = g / (big_l * c**3) - om * om
    ky = g / (big_l * c) - om * om
    a = 1.0 / (c * c)
    b = kx + a * ky + 4.0 * om * om
    disc = math.sqrt(b * b - 4.0 * a * kx * ky)
    slow = math.sqrt(2.0 * kx * ky / (b + disc))
    fast = math.sqrt((b + disc) / (2.0 * a))
    return alpha, slow / TWO_PI, fast / TWO_PI


def dahl_deflection_rad(torque_nm: float, breakaway_nm: float, stiffness_nm_rad: float) -> float:
    """How far a Dahl contact, loaded from rest by a torque rising
    monotonically to ``torque_nm`` (< the breakaway), has turned once the
    body stands: F(theta) = F_c (1 - exp(-sigma theta / F_c)) = T, so
    theta = -(F_c / sigma) ln(1 - T / F_c) (Dahl 1968; Olsson et al. 1998).
    The torque's rise rate does not enter: the law depends on the
    path, not on the time."""
    return -(breakaway_nm / stiffness_nm_rad) * math.log(1.0 - torque_nm / breakaway_nm)


def dahl_presliding_hz(stiffness_nm_rad: float, inertia_kg_m2: float) -> float:
    """A body on a Dahl contact, swinging so little (|theta| << F_c / sigma)
    that the contact acts as its tangent spring at rest, sigma."""
    return math.sqrt(stiffness_nm_rad / inertia_kg_m2) / (2.0 * math.pi)


def piston_pressure_pa(*, force_n: float, cylinders: int, piston_area_m2: float, annulus_area_m2: float,
                       rod_pressure_pa: float) -> float:
    """Piston-side pressure that balances a cylinder force F shared by n
    cylinders with the rod side at p_rod: p_piston A_p - p_rod A_r = F / n
    (force balance on the piston)."""
    return (force_n / cylinders + rod_pressure_pa * annulus_area_m2) / piston_area_m2


def hanging_apparent_mass_kg(rope_length_m: float, rope_mass_per_m: float, grab_mass_kg: float,
                             com_below_attachment_m: float, grab_inertia_kg_m2: float, gravity_m_s2: float,
                             omega_rad_s: float) -> float:
    """Apparent mass of a heavy rope carrying a rigid grab, hung from a
    support that moves horizontally as Y e^{i w t}: the rope's horizontal
    pull on the support is F = m_app w^2 Y (m_app -> the whole hanging mass
    as w -> 0; negative above the swing modes, where the grab lags in
    antiphase: the pendulum absorber, Den Hartog, *Mechanical Vibrations*,
    ch. 3).

    The continuum of grabtwin.validation.pendulum with the sheave condition
    u(0) = Y instead of 0: (T u')' + mu w^2 u = 0, T(s) = g (M + mu (L - s))
    from the sheave (s = 0) down, u = A J0(z) + B Y0(z), z = (2 w / g)
    sqrt(T / mu); at the grab the rigid body's translation and rotation
    (M (u_L + c phi)'' = -T_L u'_L, I phi'' = c T_L u'_L - M g c phi); the
    pull on the support is T(0) u'(0). A massless rope (mu = 0) is the
    string and body of :func:`string_and_body_hz` driven at its top."""
    from scipy import special

    g, big_l, mu, w = gravity_m_s2, rope_length_m, rope_mass_per_m, omega_rad_s
    m, c, i = grab_mass_kg, com_below_attachment_m, grab_inertia_kg_m2
    w2 = w * w
    den = m * g * c - w2 * i
    # Grab condition w^2 u_L + u'_L (w^2 c^2 M g / (M g c - w^2 I) - g) = 0, times den.
    a = w2 * den
    b = w2 * c * c * m * g - g * den
    t_top, t_bot = g * (m + mu * big_l), g * m
    if mu <= 0.0:
        # u linear in s: u = Y + u' s, u'_L = u'; the pull is T u'.
        slope = -a / (a * big_l + b)  # per unit Y
        return t_top * slope / w2
    z0 = 2.0 * w / g * math.sqrt(t_top / mu)
    zl = 2.0 * w / g * math.sqrt(t_bot / mu)
    dz0, dzl = -w * math.sqrt(mu / t_top), -w * math.sqrt(mu / t_bot)
    rows = np.array([
        [special.j0(z0), special.y0(z0)],
        [a * special.j0(zl) - b * special.j1(zl) * dzl, a * special.y0(zl) - b * special.y1(zl) * dzl],
    ])
    coef = np.linalg.solve(rows, np.array([1.0, 0.0]))
    slope = -(coef[0] * special.j1(z0) + coef[1] * special.y1(z0)) * dz0
    return t_top * float(slope) / w2


def merritt_with_hanging_load_hz(stiffness_nm_rad: float, inertia_kg_m2: float, radius_m: float,
                                 apparent_mass_kg, guess_hz: float, bracket: float = 0.05) -> float:
    """Merritt's omega_h^2 = k_h / J_t with the hanging load's apparent mass
    at the tip radius R in J_t = J + R^2 m_app(omega_h), solved for omega_h
    near ``guess_hz`` (``apparent_mass_kg(omega)`` as above)."""
    def residual(f):
        w = TWO_PI * f
        return w * w * (inertia_kg_m2 + radius_m**2 * apparent_mass_kg(w)) - stiffness_nm_rad

    return optimize.brentq(residual, (1.0 - bracket) * guess_hz, (1.0 + bracket) * guess_hz, xtol=1e-15)
