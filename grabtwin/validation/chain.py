"""Linearised planar model of the twin's own rope discretisation.

The closed forms in :mod:`grabtwin.validation.pendulum` describe the
continuum (a perfectly flexible heavy rope). The twin discretises the rope
into rigid links on spherical joints; in one vertical plane and for small
angles that is a chain of compound pendulums whose linear modes follow from
Lagrange's equations with absolute link angles theta_j (e.g. Meirovitch,
*Fundamentals of Vibrations*, sec. 6.2, the multiple pendulum):

    y_b = y_support + sum_{i<j} l_i theta_i + d_b theta_j    (body b on link j)
    T = 1/2 sum_b (m_b y_b'^2 + I_b theta_j'^2)
    V = 1/2 sum_j theta_j^2 g (sum_{b on j} m_b d_b + l_j m_below(j))

The difference between its modes and the continuum's is the rope
discretisation error, which the validation cases quantify instead of
hiding in a tolerance. The chain also gives the fastest mode of a
configuration (the timestep limit) and, hung from the slewing carriage,
the apparent inertia the slew drive sees (:func:`carriage_modes_hz`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from grabtwin.model.parameters import MechanicalModel


@dataclass(frozen=True)
class ChainBody:
    mass_kg: float
    depth_m: float  # of the CoM below the top joint of its link, along the link
    inertia_kg_m2: float  # about the CoM, normal to the plane


@dataclass(frozen=True)
class ChainLink:
    length_m: float  # top joint to the next link's top joint
    bodies: tuple[ChainBody, ...]


def twin_chain(model: MechanicalModel, plane: str, stretch_m: float | None = None) -> tuple[ChainLink, ...]:
    """The twin's rope and grab as a planar chain, ropes at ``stretch_m``
    (default: the static stretch). ``plane`` 'tangential' swings about the
    grab's x axis, 'radial' about y (as in free_swing.hanging_grab)."""
    if plane not in ("tangential", "radial"):
        raise ValueError(f"plane must be 'tangential' or 'radial' (got {plane!r})")
    s = model.static_stretch_m() if stretch_m is None else stretch_m
    seg, half, l = model.segment, model.rope_half, model.segment_length_m
    links = [
        ChainLink(l, (ChainBody(seg.mass_kg, -seg.com_m[2], seg.inertia.ixx),))
        for _ in range(model.segments - 1)
    ]
    # The lowest segment: two halves either side of the stretch joint,
    # rigid with each other in bending.
    upper = ChainBody(half.mass_kg, -half.com_m[2], half.inertia.ixx)
    lower = ChainBody(half.mass_kg, 0.5 * l + s - half.com_m[2], half.inertia.ixx)
    links.append(ChainLink(l + s, (upper, lower)))
    g = model.grab
    inertia = g.inertia.ixx if plane == "tangential" else g.inertia.iyy
    links.append(ChainLink(0.0, (ChainBody(g.mass_kg, -g.com_m[2], inertia),)))
    return tuple(links)


def chain_matrices(links: tuple[ChainLink, ...], gravity_m_s2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, K, b): mass and stiffness matrices in the link angles, and the
    coupling vector b = dT/d(y_support' theta') (M b-rows: sum_b m_b a_b),
    so that the support's horizontal motion enters as M_full = [[m_tot, b^T], [b, M]]."""
    n = len(links)
    mass = np.zeros((n, n))
    stiff = np.zeros((n, n))
    couple = np.zeros(n)
    below = np.cumsum([sum(b.mass_kg for b in link.bodies) for link in links][::-1])[::-1]
    for j, link in enumerate(links):
        for body in link.bodies:
            a = np.zeros(n)
            a[:j] = [links[i].length_m for i in range(j)]
            a[j] = body.depth_m
            mass += body.mass_kg * np.outer(a, a)
            mass[j, j] += body.inertia_kg_m2
            couple += body.mass_kg * a
        m_below = below[j + 1] if j + 1 < n else 0.0
        stiff[j, j] = gravity_m_s2 * (sum(b.mass_kg * b.depth_m for b in link.bodies) + link.length_m * m_below)
    return mass, stiff, couple


def chain_modes_hz(links: tuple[ChainLink, ...], gravity_m_s2: float) -> np.ndarray:
    """Swing frequencies of the chain hung from a fixed point, ascending [Hz]."""
    mass, stiff, _ = chain_matrices(links, gravity_m_s2)
    w2 = linalg.eigh(stiff, mass, eigvals_only=True)
    return np.sqrt(np.maximum(w2, 0.0)) / (2.0 * math.pi)


def carriage_modes_hz(
    links: tuple[ChainLink, ...], gravity_m_s2: float, *, inertia_kg_m2: float, stiffness_nm_rad: float,
    radius_m: float,
) -> np.ndarray:
    """Modes of a carriage (inertia J, torsional spring k about the slew axis)
    carrying the chain at radius R, tangential plane, ascending [Hz].

    The support moves tangentially by R psi; the hanging bodies add their
    masses through the coupling row (a pendulum absorber on a torsional
    system, Den Hartog, *Mechanical Vibrations*, sec. 3.2 and 3.3)."""
    mass, stiff, couple = chain_matrices(links, gravity_m_s2)
    n = len(links)
    m_tot = sum(b.mass_kg for link in links for b in link.bodies)
    full_m = np.zeros((n + 1, n + 1))
    full_k = np.zeros((n + 1, n + 1))
    full_m[0, 0] = inertia_kg_m2 + m_tot * radius_m**2
    full_m[0, 1:] = full_m[1:, 0] = radius_m * couple
    full_m[1:, 1:] = mass
    full_k[0, 0] = stiffness_nm_rad
    full_k[1:, 1:] = stiff
    w2 = linalg.eigh(full_k, full_m, eigvals_only=True)
    return np.sqrt(np.maximum(w2, 0.0)) / (2.0 * math.pi)
