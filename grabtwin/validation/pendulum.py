"""Closed-form swing modes of a heavy rope carrying a rigid grab.

The reference every backend is held against. The rope is a continuous,
perfectly flexible string of mass per length ``mu`` hanging from a fixed
sheave, with tension growing upwards, T(s) = g (M + mu (L - s)); a rigid body
of mass M and inertia I about its centre of mass hangs from its lower end by a
point ``c`` above the centre of mass.

Small transverse motion u(s) e^{i w t} of the string obeys (T u')' + mu w^2 u = 0,
whose solutions with the linear tension are Bessel functions of
z = (2 w / g) sqrt(T / mu) (the heavy-chain problem, D. Bernoulli 1732; e.g.
Meirovitch, *Fundamentals of Vibrations*, sec. 8.6):  u = A J0(z) + B Y0(z).
The boundary conditions are u(0) = 0 at the sheave and, at the grab, the
rigid body's translation and rotation driven by the rope's pull:

    M (u_L + c phi)'' = -T_L u'_L
    I phi''           =  c T_L u'_L - M g c phi

The natural frequencies are the roots of the 2x2 determinant in (A, B); with
mu -> 0 they reduce to the double pendulum of a massless rope and a compound
body, and with I -> 0 as well to the simple pendulum of length L + c.

Which body inertia applies depends on the plane of swing: tangential swing
(across the boom, after a slew) turns the grab about the radial axis x, radial
swing about the tangential axis y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special


@dataclass(frozen=True)
class HangingGrab:
    rope_length_m: float  # free length, sheave to attachment (stretched, as it hangs)
    rope_mass_per_m: float  # all ropes together [kg/m]
    grab_mass_kg: float
    com_below_attachment_m: float
    grab_inertia_kg_m2: float  # about the CoM, about the axis normal to the swing plane
    gravity_m_s2: float = 9.81


def _boundary_residual(model: HangingGrab, omega: float) -> float:
    g, L, mu = model.gravity_m_s2, model.rope_length_m, model.rope_mass_per_m
    M, c, I = model.grab_mass_kg, model.com_below_attachment_m, model.grab_inertia_kg_m2
    t_top = g * (M + mu * L)
    t_bot = g * M

    def z(t):
        return 2.0 * omega / g * math.sqrt(t / mu)

    z0, zl = z(t_top), z(t_bot)
    dz_ds = -omega * math.sqrt(mu / t_bot)  # dz/ds at the grab
    # Columns: the J0 and Y0 solutions; rows: sheave condition, grab condition.
    j0_0, y0_0 = special.j0(z0), special.y0(z0)
    u_j, u_y = special.j0(zl), special.y0(zl)
    du_j, du_y = -special.j1(zl) * dz_ds, -special.y1(zl) * dz_ds
    # Grab condition w^2 u_L + u'_L (w^2 c^2 M g / (M g c - w^2 I) - g) = 0,
    # multiplied through by (M g c - w^2 I) to keep it finite at the pole.
    w2 = omega * omega
    den = M * g * c - w2 * I
    a = w2 * den
    b = w2 * c * c * M * g - g * den
    row_j = a * u_j + b * du_j
    row_y = a * u_y + b * du_y
    det = j0_0 * row_y - y0_0 * row_j
    # Scale out the Bessel functions' decay so the root finder sees O(1) values.
    return det / (abs(j0_0) + abs(y0_0)) / (abs(row_j) + abs(row_y) + 1e-300)


def _massless_modes(model: HangingGrab) -> list[float]:
    """Double pendulum: massless rope of length L, compound body (c, I)."""
    g, L = model.gravity_m_s2, model.rope_length_m
    M, c, I = model.grab_mass_kg, model.com_below_attachment_m, model.grab_inertia_kg_m2
    if I == 0.0:  # a point mass: rope and grab swing as one simple pendulum
        return [math.sqrt(g / (L + c)) / (2.0 * math.pi)]
    # Linearised equations in (theta rope, phi body); eigenvalues of K w.r.t. Mass.
    mass = np.array([[M * L * L, M * L * c], [M * L * c, M * c * c + I]])
    stiff = np.array([[M * g * L, 0.0], [0.0, M * g * c]])
    w2 = np.sort(np.real(np.linalg.eigvals(np.linalg.solve(mass, stiff))))
    return [math.sqrt(x) / (2.0 * math.pi) for x in w2]


def swing_frequencies_hz(model: HangingGrab, n_modes: int = 2) -> list[float]:
    """The lowest ``n_modes`` swing frequencies [Hz]."""
    if model.rope_mass_per_m <= 0.0:
        return _massless_modes(model)[:n_modes]
    guesses = _massless_modes(model)
    # Bracket each root on a fine grid in omega around and above the massless
    # estimates; the rope's own string modes lie far above.
    w_lo = 0.5 * 2 * math.pi * guesses[0]
    w_hi = 4.0 * 2 * math.pi * guesses[-1]
    grid = np.linspace(w_lo, w_hi, 4000)
    vals = np.array([_boundary_residual(model, w) for w in grid])
    roots = []
    for i in range(len(grid) - 1):
        if np.sign(vals[i]) != np.sign(vals[i + 1]) and np.isfinite(vals[i]) and np.isfinite(vals[i + 1]):
            r = optimize.brentq(lambda w: _boundary_residual(model, w), grid[i], grid[i + 1], xtol=1e-14)
            # A sign change through a pole of the scaled residual is not a root.
            if abs(_boundary_residual(model, r)) < 1e-6:
                roots.append(r / (2.0 * math.pi))
        if len(roots) == n_modes:
            break
    if len(roots) < n_modes:
        raise RuntimeError(f"found {len(roots)} of {n_modes} swing modes for {model}")
    return roots
