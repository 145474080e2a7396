"""Swing modes of the twin from its own linearised model: frequency, damping
ratio and mode shape of every oscillation of the hanging grab, without
simulating, what the first and second swing modes of each plane show in the
logged pressures, and the map of those modes over paid-out cable length and
luff angle (``SwingFrequencyMap``: the live runtime publishes its first-mode
frequencies; ``grabtwin modes`` writes one measured on the free swing).

Which configuration
-------------------
The frequencies are those of the twin as the replay and the live runtime run
it with ideal drives (``hydraulics none``), standing still after a motion:
slew and luff each held at a fixed reference by the tracking controller of
grabtwin.twin.controller with the gains grabtwin.twin.drives.tracking_gains_for
gives it (fixed when the drives open: :func:`ideal_drives`), plus the
twin's passive laws (grabtwin.twin.forces): the slew ring's Coulomb
friction, linearised at zero rate as the viscous damper
F / FRICTION_SMOOTHING_RAD_S of its tanh (a sticking ring: as its
pre-sliding spring), and its viscous damping; the ropes' axial spring; the
bending damping between rope segments.

Closed loop, because the drives are compliant at the swing frequencies: the
boom tip yields to the grab's pull. Against a locked carriage and boom the
sample machine's swing at 5 m is slower by about 9e-4 tangential and 3.5e-3
radial (more than the 0.05 % the figure is good for), so the carriage's
inertia, the tip's radius, the controller (stiffness, damping, its slow
integrator) and the friction are all in the model; the integrator is slow
enough that every swing mode stays damped (tests/test_passivity.py).
``drives=None`` gives the rigidly held tip instead (joints locked: the rope
chain's own modes, grabtwin.validation.chain).

The model is the one the twin was built with: at a paid-out length other
than the built one only the stretch joint's rest length and the ropes'
stiffness move (``Twin.set_paid_out_length``), the rope segments keep the
built lengths and masses, and so they do here.

Frequencies are damped ones (the imaginary part of the eigenvalue, what a
fit or ESPRIT of the free swing measures); they differ from the undamped
ones by < 3e-5.

The linear model
----------------
For small motion about the still machine with the grab hanging plumb, the
swing across the boom (tangential: in the y-z plane, each link turning about
its x axis) and along it (radial: x-z plane, about y) decouple, and each
rope link's twist about its own axis (spherical joints, no twist stiffness
or damping) is free and decoupled from both. Per plane the coordinates are
(Lagrange's equations with absolute link angles as in
grabtwin.validation.chain; Meirovitch, *Fundamentals of Vibrations*,
sec. 6.2):

* tangential: the slew angle psi, which moves the boom tip sideways by
  R_tip psi, and the absolute angle of each rope link and of the grab;
* radial: the luff angle beta, which moves the tip by
  L_boom (-sin beta, cos beta) dbeta, the link angles, and the stretch
  joint, which carries the grab bouncing on the ropes (the luff couples it
  in through the tip's vertical motion).

M q'' + C q' + K q = e tau with the drive's effort tau = -kp q_j - kd q_j' + I
and its integrator I' = -ki q_j, solved as one first-order eigenproblem.
Everything comes from ``MechanicalModel`` and numpy/scipy; no engine is
loaded (onboard deployments carry only PyBullet), and nothing here runs in
the per-step loop.
"""

from __future__ import annotations

import bisect
import csv
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from grabtwin.model.parameters import (
    MechanicalModel,
    luff_inertia_about_pivot_kg_m2,
    tip_position_m,
)
from grabtwin.twin.controller import PidGains
from grabtwin.twin.forces import FRICTION_SMOOTHING_RAD_S

PLANES = ("tangential", "radial")
TWO_PI = 2.0 * math.pi


# -- drives -------------------------------------------------------------------

@dataclass(frozen=True)
class IdealDrives:
    """The tracking PIDs holding slew and luff (grabtwin.twin.controller.Pid)."""

    slew: PidGains
    luff: PidGains


def ideal_drives(datasheet, model: MechanicalModel, luff0_rad: float, bandwidth_hz: float = 1.0,
                 hydraulics: str = "none") -> IdealDrives:
    """The gains the replay and the live runtime give their drives
    (grabtwin.twin.drives.tracking_gains_for): fixed when the drives open,
    the slew gains scaled by the slew inertia at the first sample's luff
    ``luff0_rad``; a frequency map is built for one such set and stays
    valid while the boom luffs. (The luff's gravity feedforward acts on the
    reference only and has no part in the linear dynamics.)"""
    from grabtwin.twin.drives import tracking_gains_for

    return IdealDrives(*tracking_gains_for(datasheet, model, luff0_rad, bandwidth_hz, hydraulics))


# -- the linear system ----------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PlaneSystem:
    """M q'' + C q' + K q = e tau in one plane, tau from the drive's PID on
    coordinate ``drive_index`` (none when the joints are locked)."""

    plane: str
    coordinates: tuple[str, ...]
    mass: np.ndarray = field(repr=False)
    damping: np.ndarray = field(repr=False)
    stiffness: np.ndarray = field(repr=False)
    drive_index: int | None
    drive: PidGains | None
    # Horizontal displacement of the grab's centre of mass per unit of each
    # coordinate (in the plane): normalises the mode shapes.
    grab_row: np.ndarray = field(repr=False)
    kinds: tuple[str, ...]  # per coordinate: 'drive', 'swing', 'bounce' or 'boom'


@dataclass(frozen=True, eq=False)
class _Hanging:
    """The rope links and the grab as a planar chain of absolute angles,
    one entry per body."""

    lengths: np.ndarray  # (n links,) top joint to the next link's top joint
    link: np.ndarray  # (n bodies,) the link each body rides on
    mass: np.ndarray
    depth: np.ndarray  # of its CoM below its link's top joint
    inertia: np.ndarray  # about its CoM, normal to the plane
    below_stretch: np.ndarray  # bool: moves with the stretch joint


def stretch_at_rest_m(model: MechanicalModel, cable_length_m: float | None = None) -> float:
    """The stretch joint's position with the grab hanging still at paid-out
    length ``cable_length_m`` (Twin.set_paid_out_length's rest length plus
    the static elongation at that length's stiffness)."""
    length = model.cable_length_m if cable_length_m is None else cable_length_m
    return (length - model.cable_length_m) + model.static_stretch_m(length)


def shortest_paid_out_m(model: MechanicalModel) -> float:
    """The shortest paid-out length the built model hangs at (its lowest
    link shrunk to nothing); zero or less for a single-segment rope."""
    return model.cable_length_m - model.segment_length_m


def _hanging(model: MechanicalModel, plane: str, stretch_m: float) -> _Hanging:
    seg, half, l = model.segment, model.rope_half, model.segment_length_m
    low = model.segments - 1
    g = model.grab
    n_full = model.segments - 1
    # Rope bodies are rods: the same transverse moment in either plane. The
    # lowest link carries the rope_{N-1} half above the stretch joint and the
    # rope_end half below it, rigid with each other in bending.
    link = [*range(n_full), low, low, low + 1]
    mass = [seg.mass_kg] * n_full + [half.mass_kg, half.mass_kg, g.mass_kg]
    depth = [-seg.com_m[2]] * n_full + [-half.com_m[2], 0.5 * l + stretch_m - half.com_m[2], -g.com_m[2]]
    inertia = [seg.inertia.ixx] * n_full + [half.inertia.ixx, half.inertia.ixx,
                                             g.inertia.ixx if plane == "tangential" else g.inertia.iyy]
    below = [False] * (n_full + 1) + [True, True]
    lengths = np.full(model.segments + 1, l)
    lengths[low] = l + stretch_m
    lengths[low + 1] = 0.0
    return _Hanging(lengths, np.array(link), np.array(mass), np.array(depth), np.array(inertia), np.array(below))


def plane_system(model: MechanicalModel, plane: str, luff_rad: float, cable_length_m: float | None = None,
                 *, drives: IdealDrives | None) -> PlaneSystem:
    """The linearised twin in one plane at this luff angle and paid-out
    length (default: the built one), its joint held by ``drives`` (None:
    locked, and left out of the coordinates)."""
    if plane not in PLANES:
        raise ValueError(f"plane must be one of {', '.join(PLANES)} (got {plane!r})")
    grav = model.gravity_m_s2
    length = model.cable_length_m if cable_length_m is None else float(cable_length_m)
    stretch = stretch_at_rest_m(model, length)
    if model.segment_length_m + stretch <= 0.0:
        raise ValueError(
            f"paid-out length {length:g} m: the model built at {model.cable_length_m:g} m keeps its "
            f"{model.segment_length_m:g} m segments, and hauling in below {shortest_paid_out_m(model):g} m "
            "folds its lowest rope link upwards (no hanging equilibrium; rebuild the twin at this length)")
    ch = _hanging(model, plane, stretch)
    n = len(ch.lengths)
    radial = plane == "radial"
    lateral = not radial and model.boom_lateral_stiffness_nm_rad is not None
    # Coordinates: the joint, the link angles, and (radial) the stretch joint
    # or (tangential, a compliant boom) the boom's lateral hinge.
    dim = 1 + n + (1 if radial or lateral else 0)
    # Tip displacement per unit joint angle, horizontal in the plane and vertical.
    if radial:
        hx, hz = -model.boom_length_m * math.sin(luff_rad), model.boom_length_m * math.cos(luff_rad)
    else:
        hx, hz = tip_position_m(model, luff_rad)[0], 0.0
    # Velocity of each body's CoM per coordinate rate, horizontal (h) and
    # vertical (v): to first order the angles move the bodies horizontally
    # only, the joint moves them with the tip, the stretch joint (axis down
    # the rope) lowers what hangs below it.
    nb = len(ch.mass)
    h = np.zeros((nb, dim))
    h[:, 0] = hx
    above = np.arange(n)[None, :] < ch.link[:, None]
    h[:, 1:1 + n] = np.where(above, ch.lengths[None, :], 0.0)
    h[np.arange(nb), 1 + ch.link] = ch.depth
    if lateral:
        h[:, -1] = model.boom_length_m  # the hinge moves the tip across the boom
    v = np.zeros((nb, dim))
    v[:, 0] = hz
    if radial:
        v[:, -1] = np.where(ch.below_stretch, -1.0, 0.0)
    mass = h.T @ (ch.mass[:, None] * h) + v.T @ (ch.mass[:, None] * v)
    np.add.at(mass, (1 + ch.link, 1 + ch.link), ch.inertia)
    # Gravity on the link angles (as in validation.chain): each link's own
    # bodies at their depth, everything below it at the link's length.
    stiff = np.zeros((dim, dim))
    own = np.zeros(n)
    np.add.at(own, ch.link, ch.mass * ch.depth)
    per_link = np.zeros(n)
    np.add.at(per_link, ch.link, ch.mass)
    below = np.concatenate([np.cumsum(per_link[::-1])[::-1][1:], [0.0]])
    stiff[1 + np.arange(n), 1 + np.arange(n)] = grav * (own + ch.lengths * below)
    damp = np.zeros((dim, dim))
    b = model.boom
    m_hang = float(ch.mass.sum())
    if radial:
        mass[0, 0] += luff_inertia_about_pivot_kg_m2(model)
        # The luff joint's gravity stiffness is negative: the boom's and the
        # hanging load's moments about the pivot fall as the boom rises.
        stiff[0, 0] = -grav * math.sin(luff_rad) * (b.mass_kg * b.com_m[0] + m_hang * model.boom_length_m)
        stiff[-1, -1] = model.axial_stiffness_at(length)
    else:
        c, s = math.cos(luff_rad), math.sin(luff_rad)
        r_com = model.pivot_radius_m + b.com_m[0] * c
        # Exact moment of the tilted boom about the slew axis (its axial
        # moment included, which the gain-scaling inertia leaves out).
        mass[0, 0] += (model.upper_carriage.inertia.izz + b.inertia.izz * c * c + b.inertia.ixx * s * s
                       + b.mass_kg * r_com**2)
        if model.slew_friction_stiffness_nm_rad is None:
            # tanh(w / w_s) ~ w / w_s: the carriage's rate during a swing of a
            # few centimetres is ~1e-4 rad/s, inside the regularisation band.
            damp[0, 0] = model.slew_damping_nm_s + model.slew_friction_nm / FRICTION_SMOOTHING_RAD_S
        else:
            # A sticking ring, turned a little from rest: its pre-sliding
            # spring (forces.dahl_friction_nm).
            damp[0, 0] = model.slew_damping_nm_s
            stiff[0, 0] += model.slew_friction_stiffness_nm_rad
        if lateral:
            # The boom turning about its own z axis (across the luff plane)
            # while the carriage slews: its CoM moves sideways by r_com dpsi
            # + x_com dphi, and its angular velocity about z_b is cos(beta)
            # dpsi + dphi.
            x_com = b.com_m[0]
            mass[0, -1] += b.mass_kg * r_com * x_com + b.inertia.izz * c
            mass[-1, 0] = mass[0, -1]
            mass[-1, -1] += model.boom_lateral_inertia_kg_m2
            # The spring less gravity: turning about the tilted z_b lowers the
            # boom's CoM and the tip (with all it carries) by x s phi^2 / 2.
            stiff[-1, -1] = model.boom_lateral_stiffness_nm_rad - grav * s * (
                b.mass_kg * x_com + m_hang * model.boom_length_m)
            damp[-1, -1] = model.boom_lateral_damping_nm_s
    # Bending damping acts on the relative rate of consecutive rope links
    # (joints rope_1 .. rope_{N-1}); not at the sheave, not at the hook.
    for j in range(1, model.segments):
        i0, i1 = j, j + 1  # coordinates of links j-1 and j
        damp[np.ix_((i0, i1), (i0, i1))] += model.bending_damping_nm_s * np.array([[1.0, -1.0], [-1.0, 1.0]])
    joint = "luff" if radial else "slew"
    extra = ["rope_stretch"] if radial else (["boom_lateral"] if lateral else [])
    names = [joint] + [f"rope_{j}" for j in range(n - 1)] + ["grab"] + extra
    kinds = ["drive"] + ["swing"] * n + (["bounce"] if radial else (["boom"] if lateral else []))
    if drives is None:
        keep = slice(1, None)
        return PlaneSystem(plane, tuple(names[keep]), mass[keep, keep], damp[keep, keep], stiff[keep, keep],
                           None, None, h[-1, keep].copy(), tuple(kinds[keep]))
    return PlaneSystem(plane, tuple(names), mass, damp, stiff, 0, drives.luff if radial else drives.slew,
                       h[-1].copy(), tuple(kinds))


# -- modes ------------------------------------------------------------------------

KINDS = ("drive", "swing", "bounce", "boom")


@dataclass(frozen=True)
class SwingMode:
    """One oscillatory mode of one plane.

    ``kind`` says where the mode's potential energy sits: 'swing' (gravity on
    the rope and grab: the pendulum modes, the rope's string modes above
    them), 'drive' (the PID and the joint), 'bounce' (the ropes' axial
    spring) or 'boom' (the boom's lateral spring, where it has one).
    ``order`` counts the modes of one kind and plane from 1, by
    frequency. ``shape`` holds the complex amplitude of each coordinate (rad,
    m for the stretch joint) for 1 m of the grab CoM's horizontal swing (the
    grab's displacement is then real: phases are relative to it);
    ``effort_per_m`` is the drive's effort for it [N.m per m of swing], the
    part that shows in the pressures (0 with locked joints)."""

    plane: str
    kind: str
    order: int
    freq_hz: float  # damped: Im(lambda) / 2 pi
    natural_freq_hz: float  # |lambda| / 2 pi
    damping_ratio: float  # -Re(lambda) / |lambda|; < 0 grows
    coordinates: tuple[str, ...]
    shape: tuple[complex, ...]
    effort_per_m: complex


@dataclass(frozen=True)
class SwingModes:
    """All oscillatory modes of both planes, each by increasing frequency."""

    tangential: tuple[SwingMode, ...]
    radial: tuple[SwingMode, ...]

    def of(self, plane: str, kind: str = "swing") -> tuple[SwingMode, ...]:
        return tuple(m for m in getattr(self, plane) if m.kind == kind)

    def first(self, plane: str) -> SwingMode:
        """The first swing mode (the grab swinging on its ropes)."""
        return self.of(plane)[0]


def _state_matrix(system: PlaneSystem) -> np.ndarray:
    """x = (q, q', I) with the PID's integrator I (held as effort, as Pid
    holds it): tau = -kp q_j - kd q_j' + I, I' = -ki q_j about the reference."""
    n = len(system.coordinates)
    k, c = system.stiffness.copy(), system.damping.copy()
    has_drive = system.drive is not None
    if has_drive:
        j = system.drive_index
        k[j, j] += system.drive.kp
        c[j, j] += system.drive.kd
    m_inv = np.linalg.inv(system.mass)
    dim = 2 * n + (1 if has_drive else 0)
    a = np.zeros((dim, dim))
    a[:n, n:2 * n] = np.eye(n)
    a[n:2 * n, :n] = -m_inv @ k
    a[n:2 * n, n:2 * n] = -m_inv @ c
    if has_drive:
        a[n:2 * n, 2 * n] = m_inv[:, j]
        a[2 * n, j] = -system.drive.ki
    return a


def _eigen(system: PlaneSystem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The oscillatory eigenvalues (Im > 0; overdamped drive poles left out)
    by increasing frequency, their displacement shapes (n, k) and kinds (k,)
    as indices into KINDS."""
    n = len(system.coordinates)
    lam, vec = np.linalg.eig(_state_matrix(system))
    osc = np.nonzero(lam.imag > 1e-9 * np.abs(lam))[0]
    osc = osc[np.argsort(lam.imag[osc])]
    lam, x = lam[osc], vec[:n, osc]
    k = system.stiffness.copy()
    if system.drive is not None:
        k[system.drive_index, system.drive_index] += system.drive.kp
    # Potential energy by kind: K has no cross terms between the joint, the
    # chain and the stretch joint, so the split is exact.
    energy = np.real(np.conj(x) * (k @ x))
    masks = np.array([[kind == mine for mine in system.kinds] for kind in KINDS], dtype=float)
    return lam, x, np.argmax(masks @ energy, axis=0)


def plane_modes(system: PlaneSystem) -> tuple[SwingMode, ...]:
    """Every oscillatory mode of one plane, by increasing frequency."""
    lam, x, kinds = _eigen(system)
    grab = system.grab_row @ x
    # Per metre of the grab's swing; a mode that leaves the grab still (none
    # does in the coupled system, but a locked one might) by its largest entry.
    tiny = np.abs(grab) <= 1e-12 * np.linalg.norm(x, axis=0)
    scale = np.where(tiny, x[np.argmax(np.abs(x), axis=0), np.arange(x.shape[1])], grab)
    x = x / scale[None, :]
    if system.drive is not None:
        g = system.drive
        effort = -(g.kp + g.kd * lam + g.ki / lam) * x[system.drive_index]
    else:
        effort = np.zeros(len(lam), complex)
    counts = dict.fromkeys(KINDS, 0)
    modes = []
    for i, lam_i in enumerate(lam):
        kind = KINDS[kinds[i]]
        counts[kind] += 1
        mag = abs(lam_i)
        modes.append(SwingMode(system.plane, kind, counts[kind], float(lam_i.imag) / TWO_PI, mag / TWO_PI,
                               float(-lam_i.real / mag), system.coordinates,
                               tuple(complex(c) for c in x[:, i]), complex(effort[i])))
    return tuple(modes)


def _systems(model, luff_rad, cable_length_m, drives):
    return (plane_system(model, plane, luff_rad, cable_length_m, drives=drives) for plane in PLANES)


def linear_swing_modes(model: MechanicalModel, luff_rad: float, cable_length_m: float | None = None, *,
                       drives: IdealDrives | None) -> SwingModes:
    """Every oscillatory mode of the twin standing still at this luff angle
    with ``cable_length_m`` paid out (default: the length the model was built
    at), held by ``drives`` (None: joints locked, the boom tip fixed)."""
    tangential, radial = (plane_modes(s) for s in _systems(model, luff_rad, cable_length_m, drives))
    return SwingModes(tangential, radial)


def first_swing_frequencies_hz(model: MechanicalModel, luff_rad: float, cable_length_m: float | None = None, *,
                               drives: IdealDrives | None) -> tuple[float, float]:
    """(tangential, radial) damped frequency of the first swing mode [Hz]:
    ``linear_swing_modes(...).first(plane).freq_hz`` without building the
    mode objects."""
    out = []
    for system in _systems(model, luff_rad, cable_length_m, drives):
        lam, _, kinds = _eigen(system)
        out.append(float(lam[np.nonzero(kinds == KINDS.index("swing"))[0][0]].imag) / TWO_PI)
    return out[0], out[1]


# -- what a mode shows in the pressures ------------------------------------------

# The four modes a map holds, by name (the ``mode`` column of modes.csv).
MODES = ("tangential_1", "radial_1", "tangential_2", "radial_2")
# What a map holds of each mode (the columns of modes.csv after ``mode``).
QUANTITIES = ("freq_hz", "damping_ratio", "dp_slew_pa_per_m", "p_luff_piston_pa_per_m")


def mode_plane_order(name: str) -> tuple[str, int]:
    """('tangential', 1) for 'tangential_1'."""
    if name not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)} (got {name!r})")
    plane, order = name.rsplit("_", 1)
    return plane, int(order)


def in_plane_gain(name: str) -> str:
    """The pressure a mode of this name shows in: Δp_slew for a tangential
    mode, the luff piston pressure for a radial one. For small motion the
    other pressure does not see it at all: the machine is mirror-symmetric
    about the boom's vertical plane, the tangential swing is odd in that
    mirror and the luff pressure even (Δp_slew the other way round), so the
    coupling starts at second order (at twice the frequency, or static)."""
    return "dp_slew_pa_per_m" if mode_plane_order(name)[0] == "tangential" else "p_luff_piston_pa_per_m"


@dataclass(frozen=True)
class ModeValues:
    """One mode at one point of the operating range: its damped frequency,
    damping ratio, and the amplitude of Δp_slew (p_slew_a - p_slew_b) and of
    the luff piston pressure per metre of the grab CoM's horizontal swing
    amplitude [Pa/m]."""

    freq_hz: float
    damping_ratio: float
    dp_slew_pa_per_m: float
    p_luff_piston_pa_per_m: float

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.freq_hz, self.damping_ratio, self.dp_slew_pa_per_m, self.p_luff_piston_pa_per_m)


def _lever_slope(datasheet, luff_rad: float, h: float = 1e-6) -> float:
    from grabtwin.model.luff_geometry import lever_arm_m

    # Central difference: the lever's curvature over 1e-6 rad is below
    # rounding.
    return float(lever_arm_m(datasheet, luff_rad + h) - lever_arm_m(datasheet, luff_rad - h)) / (2.0 * h)


def pressure_gains_pa_per_m(datasheet, drives: IdealDrives | None, mode: SwingMode,
                            luff_rad: float) -> tuple[float, float]:
    """(Δp_slew, p_luff_piston) amplitude per metre of grab swing in this
    mode, converted from its ``effort_per_m`` exactly as the twin converts
    an ideal drive's effort (grabtwin.twin.pressures, as simulated_columns
    applies it): Δp_slew = tau / (D_m eta), linear; p_piston =
    (tau / r(luff) / n + p_t A_rod) / A_piston at the luff angle of the
    moment, so that the lever arm r moving with the boom adds
    -tau_0 r' / r^2 per radian of luff to the effort's own part (tau_0 the
    holding torque the feedforward gives; 5e-4 of the gain on the sample
    machine). The other plane's pressure: 0 (``in_plane_gain``)."""
    from grabtwin.model.luff_geometry import lever_arm_m
    from grabtwin.twin.pressures import piston_area_m2, slew_displacement_m3_per_rad

    if drives is None:
        return 0.0, 0.0
    if mode.plane == "tangential":
        d = datasheet.slew_drive
        return abs(mode.effort_per_m) / (slew_displacement_m3_per_rad(d) * d.mech_efficiency), 0.0
    ld = datasheet.luff_drive
    lever = float(lever_arm_m(datasheet, luff_rad))
    tau0 = drives.luff.gravity * math.cos(luff_rad)
    per_nm = 1.0 / (lever * ld.cylinders * piston_area_m2(ld))
    luff_per_m = mode.shape[mode.coordinates.index("luff")]
    return 0.0, abs(per_nm * (mode.effort_per_m - tau0 * _lever_slope(datasheet, luff_rad) / lever * luff_per_m))


def mode_values(datasheet, model: MechanicalModel, luff_rad: float, cable_length_m: float | None = None, *,
                drives: IdealDrives | None, modes: SwingModes | None = None) -> dict[str, ModeValues]:
    """The four modes of ``MODES`` from the linear model (``modes``, if the
    caller has them already, must be ``linear_swing_modes`` of the same
    arguments): the first and second 'swing' modes of each plane."""
    modes = linear_swing_modes(model, luff_rad, cable_length_m, drives=drives) if modes is None else modes
    out = {}
    for name in MODES:
        plane, order = mode_plane_order(name)
        m = modes.of(plane)[order - 1]
        out[name] = ModeValues(m.freq_hz, m.damping_ratio, *pressure_gains_pa_per_m(datasheet, drives, m, luff_rad))
    return out


def _values_array(values: dict[str, ModeValues]) -> np.ndarray:
    return np.array([values[name].as_tuple() for name in MODES])


# -- the map ------------------------------------------------------------------------

def _hermite_patches(u: np.ndarray, v: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(nu-1, nv-1, ..., 16) coefficients a[4 p + q] of t^p s^q per cell, t
    and s the cell's local coordinates in [0, 1]: the bicubic tensor-product
    not-a-knot spline through ``values`` (nu, nv, ...), as Hermite patches
    built from its node derivatives (a tensor-product spline restricted to a
    grid line is the 1-D spline of that line's data, so the node slopes and
    cross slopes come from 1-D splines). Three nodes on an axis give a
    parabola along it, two a straight line."""
    du = CubicSpline(u, values, axis=0).derivative()(u)
    dv = CubicSpline(v, values, axis=1).derivative()(v)
    duv = CubicSpline(v, du, axis=1).derivative()(v)
    extra = (None,) * (values.ndim - 2)
    hu, hv = np.diff(u)[(slice(None), None, *extra)], np.diff(v)[(None, slice(None), *extra)]
    f = np.empty((len(u) - 1, len(v) - 1, *values.shape[2:], 4, 4))
    for a, sl_u in enumerate((slice(None, -1), slice(1, None))):
        for b, sl_v in enumerate((slice(None, -1), slice(1, None))):
            f[..., a, b] = values[sl_u, sl_v]
            f[..., a, 2 + b] = dv[sl_u, sl_v] * hv
            f[..., 2 + a, b] = du[sl_u, sl_v] * hu
            f[..., 2 + a, 2 + b] = duv[sl_u, sl_v] * hu * hv
    h = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [-3.0, 3.0, -2.0, -1.0], [2.0, -2.0, 1.0, 1.0]])
    return np.einsum("pa,...ab,qb->...pq", h, f, h).reshape(*f.shape[:-2], 16)


# Default grid: the equivalent pendulum length 1 / omega^2 is near-linear in
# L, and bends most at the shortest ropes (where the grab's rocking couples
# in), so it is interpolated over log L, which packs the grid there; the
# luff angle moves it only through the drives' compliance at the tip (a few
# 1e-3 over the range), so a few angles carry it. Over log L, 32 x 7 keeps
# the interpolation error of the first modes below 7e-6 relative on the
# sample machine and the spec's example machine, models built at 1 to 120 m
# (24 x 5: 2e-5; over L itself 32 x 5: 6e-4); tests/test_swing_modes.py
# holds it to the 1e-4 bound.
DEFAULT_LENGTHS = 32
DEFAULT_LUFFS = 7

# How each quantity is interpolated: frequencies as 1 / omega^2 (the
# equivalent pendulum length, near-linear in L); the radial modes' luff
# piston gain by its logarithm (~ m omega^2 sin(luff) / r(luff), a product of
# powers); everything else as it is: Δp_slew per metre goes with the tip's
# radius, near-linear in cos(luff) (by its logarithm it was 100x worse at the
# top luff), the damping ratio is of any sign and near zero, and the other
# plane's gain is zero (linear model) or a rounding-level figure (free
# swing). Measured on the default grid, sample machine built at 5 m: the
# luff gain by its logarithm 2.5e-5, as it is 1e-4; Δp_slew as it is 8e-6,
# by its logarithm 8e-4.
_PENDULUM, _LOG, _LINEAR = range(3)


def _transforms(values: np.ndarray) -> np.ndarray:
    """(modes, quantities) transform codes for a (nL, nA, modes, quantities) table."""
    codes = np.full(values.shape[2:], _LINEAR)
    codes[:, QUANTITIES.index("freq_hz")] = _PENDULUM
    q = QUANTITIES.index("p_luff_piston_pa_per_m")
    for m, name in enumerate(MODES):
        if mode_plane_order(name)[0] == "radial" and np.all(values[:, :, m, q] > 0.0):
            codes[m, q] = _LOG
    return codes


def _forward(values: np.ndarray, codes: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(codes == _PENDULUM, 1.0 / (TWO_PI * values) ** 2,
                        np.where(codes == _LOG, np.log(np.abs(values)), values))


def _inverse(values: np.ndarray, codes: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.where(codes == _PENDULUM, 1.0 / (TWO_PI * np.sqrt(values)),
                        np.where(codes == _LOG, np.exp(values), values))


def _nodes(axis: tuple[float, ...]) -> np.ndarray:
    """Spline nodes of a map axis: a single point is given a dummy second
    node one unit on (its cell is then flat, and the clamp keeps every
    answer at the point itself)."""
    x = np.asarray(axis, dtype=float)
    return np.array([x[0], x[0] + 1.0]) if len(x) == 1 else x


@dataclass(frozen=True)
class MapOrigin:
    """What a map's values are of.

    ``values``: 'linear' (the twin's linear model, this module) or 'free
    swing' (the twin's own free swing on ``backend``, fitted:
    grabtwin.assist.mode_survey). ``built_m``: the twin was built at this
    length and hoisted to the others (``Twin.set_paid_out_length``, as the
    live runtime's twin is), or None: built at each grid length (as a replay
    of a log starting there builds it). ``luff0_rad``: the drives' gains were
    set at this luff angle (grabtwin.twin.drives.tracking_gains_for), or
    None: at each grid angle."""

    values: str = "linear"
    backend: str | None = None
    hydraulics: str = "none"
    built_m: float | None = None
    luff0_rad: float | None = None


@dataclass(frozen=True, eq=False)
class SwingFrequencyMap:
    """The swing modes of the twin over paid-out cable length x luff angle:
    for each of ``MODES`` (tangential and radial, first and second swing
    mode) its ``QUANTITIES`` (frequency, damping ratio, pressure gains), on
    a grid, interpolated in between (bicubic spline over (log L, luff),
    frequencies as 1 / omega^2, in-plane pressure gains by their logarithm).

    One class for every source of the values (``origin``): the linear model
    of one built twin (``build``, ``for_twin``: what the live runtime
    publishes), of the twin built at each grid point (``for_datasheet``), or
    a map written by ``grabtwin modes`` (``load``: the engines' free swing).

    It is a cache: ``model`` and ``drives`` are what a map of one built twin
    was built from (``built_from`` tells whether it answers for another
    pair; None for the others); nothing is kept between calls outside the
    object.

    ``at`` and ``values_at`` clamp to the grid instead of raising: ``at``
    runs in the live publish path, where a luff angle a fraction of a degree
    past an end stop (encoder noise, tracking overshoot) must still get its
    figure, and the clamped one is off by ~5e-5 per degree past the end. A
    map of one built twin spans the datasheet's luff range and its cable
    range, floored at the shortest length the built rope can hang at
    (``shortest_paid_out_m``): below it the twin's own chain folds and has
    no swing frequency; ``covers`` tells a caller whether a point lies
    inside.

    ``interpolation_error``, where measured (``measure_interpolation_error``;
    a loaded map has it from modes.json), is per mode and quantity the
    largest error at the cell centres against the direct linearisation:
    relative for the frequencies and in-plane gains, absolute for the
    damping ratio."""

    cable_lengths_m: tuple[float, ...]
    luffs_rad: tuple[float, ...]
    values: np.ndarray = field(repr=False)  # (lengths, luffs, MODES, QUANTITIES)
    origin: MapOrigin = MapOrigin()
    model: MechanicalModel | None = field(default=None, repr=False)
    drives: IdealDrives | None = None
    interpolation_error: dict[str, dict[str, float]] | None = field(default=None, repr=False)
    _log_lengths: tuple[float, ...] = field(init=False, repr=False)
    _luff_nodes: tuple[float, ...] = field(init=False, repr=False)
    _codes: np.ndarray = field(init=False, repr=False)
    _patches: np.ndarray = field(init=False, repr=False)  # (cells, MODES, QUANTITIES, 16)
    # Per cell (row-major over length then luff): the 16 coefficients of the
    # first tangential, then the first radial frequency, as Python floats
    # because ``at`` evaluates them one at a time (numpy scalars cost
    # several times more per operation).
    _first: tuple[tuple[float, ...], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        values = np.array(self.values, dtype=float)
        shape = (len(self.cable_lengths_m), len(self.luffs_rad), len(MODES), len(QUANTITIES))
        if values.shape != shape:
            raise ValueError(f"values: expected shape {shape} (got {values.shape})")
        if not (np.all(np.diff(self.cable_lengths_m) > 0) and np.all(np.diff(self.luffs_rad) > 0)
                and self.cable_lengths_m[0] > 0):
            raise ValueError("the grid's lengths (> 0) and luff angles must increase")
        values.setflags(write=False)
        codes = _transforms(values)
        u = _nodes(tuple(math.log(x) for x in self.cable_lengths_m))
        v = _nodes(self.luffs_rad)
        table = _forward(values, codes)
        if len(self.cable_lengths_m) == 1:
            table = np.repeat(table, 2, axis=0)
        if len(self.luffs_rad) == 1:
            table = np.repeat(table, 2, axis=1)
        # A quantity missing anywhere (pressure gains of a map built
        # without drive data) is missing everywhere.
        missing = ~np.isfinite(table).all(axis=(0, 1))
        table[:, :, missing] = 0.0
        patches = _hermite_patches(u, v, table).reshape(-1, len(MODES), len(QUANTITIES), 16)
        patches[:, missing, :] = np.nan
        f = QUANTITIES.index("freq_hz")
        first = patches[:, [MODES.index("tangential_1"), MODES.index("radial_1")], f, :].reshape(-1, 32)
        for name, value in (("values", values), ("_log_lengths", tuple(u.tolist())),
                            ("_luff_nodes", tuple(v.tolist())), ("_codes", codes), ("_patches", patches),
                            ("_first", tuple(tuple(row) for row in first.tolist()))):
            object.__setattr__(self, name, value)

    # -- building --------------------------------------------------------------
    @classmethod
    def build(cls, model: MechanicalModel, drives: IdealDrives | None, *, cable_range_m: tuple[float, float],
              luff_range_rad: tuple[float, float] | None = None, lengths: int = DEFAULT_LENGTHS,
              luffs: int = DEFAULT_LUFFS, datasheet=None, hydraulics: str = "none",
              luff0_rad: float | None = None) -> SwingFrequencyMap:
        """The linear model of this built twin held by ``drives``, tabulated
        over ``cable_range_m`` (floored at the built rope's shortest length)
        x ``luff_range_rad`` (default: the model's luff range), ``lengths``
        log-spaced lengths by ``luffs`` angles. The pressure gains need the
        drive data of ``datasheet`` (NaN without it); ``hydraulics`` and
        ``luff0_rad`` are recorded in the origin."""
        if lengths < 1 or luffs < 1:
            raise ValueError(f"a map needs >= 1 point per axis (got {lengths} x {luffs})")
        low, high = cable_range_m
        # The floor is kept a hair above the fold so that its row is a
        # (barely) hanging chain.
        low = max(low, shortest_paid_out_m(model) + 1e-3 * model.segment_length_m)
        if not 0.0 < low < high:
            raise ValueError(f"cable range {cable_range_m} m: the built model hangs only above {low:.4g} m")
        lo_luff, hi_luff = (model.luff_min_rad, model.luff_max_rad) if luff_range_rad is None else luff_range_rad
        if not lo_luff < hi_luff:
            raise ValueError(f"luff range {luff_range_rad} rad is empty")
        u = np.linspace(math.log(low), math.log(high), lengths)
        v = np.linspace(lo_luff, hi_luff, luffs)
        table = np.empty((lengths, luffs, len(MODES), len(QUANTITIES)))
        for i, log_length in enumerate(u):
            for j, luff in enumerate(v):
                table[i, j] = _linear_point(datasheet, model, float(luff), math.exp(log_length), drives)
        origin = MapOrigin("linear", None, hydraulics, model.cable_length_m, luff0_rad)
        return cls(tuple(np.exp(u).tolist()), tuple(v.tolist()), table, origin, model, drives)

    @classmethod
    def for_twin(cls, datasheet, model: MechanicalModel, luff0_rad: float, options) -> SwingFrequencyMap:
        """The map of a twin opened by the replay or the live runtime:
        ``model`` as built at the first sample, the drives' gains as
        grabtwin.twin.replay.open_drives sets them at ``luff0_rad`` for
        ``options`` (a ReplayOptions: its tracking bandwidth and hydraulics).

        With FMU drives (hydraulics slew or full) the PID runs at the
        bandwidth its valve can carry (hydraulic_tracking_bandwidth_hz), and
        that is the PID taken here, as if it drove an ideal actuator: the
        effort loop, the spool and the oil columns are not modelled, and the
        figures are approximate. Measured against the free swing with the
        FMU drives (hydraulics full, luff 64 deg): -8.7e-5 tangential and
        -1.7e-3 radial at 5 m, -3.3e-5 and -5.1e-4 at 15 m; a first-order
        effort lag at the spool's time constant halves the radial error
        only, the mast cylinders' oil column and load-dependent valve gain
        make the rest. The second modes and the pressure gains are further
        off (grabtwin.assist.mode_survey measures them: ``grabtwin modes
        --hydraulics full``)."""
        drives = ideal_drives(datasheet, model, luff0_rad, options.tracking_bandwidth_hz, options.hydraulics)
        cable = datasheet.cable
        return cls.build(model, drives, cable_range_m=(cable.length_min_m, cable.length_max_m),
                         datasheet=datasheet, hydraulics=options.hydraulics, luff0_rad=luff0_rad)

    @classmethod
    def for_datasheet(cls, datasheet, cable_lengths_m, luffs_rad, *, hydraulics: str = "none",
                      tracking_bandwidth_hz: float = 1.0, model_options=None) -> SwingFrequencyMap:
        """The linear model of the twin as a replay starting still at each
        grid point opens it: built at that length (default rope
        discretisation, or ``model_options``), its drives' gains set at that
        luff angle. What ``grabtwin modes`` checks the free swing against."""
        lengths, luffs = tuple(float(x) for x in cable_lengths_m), tuple(float(x) for x in luffs_rad)
        table = np.empty((len(lengths), len(luffs), len(MODES), len(QUANTITIES)))
        for i, length in enumerate(lengths):
            for j, luff in enumerate(luffs):
                table[i, j] = _values_array(rebuilt_mode_values(datasheet, length, luff, hydraulics=hydraulics,
                                                                tracking_bandwidth_hz=tracking_bandwidth_hz,
                                                                model_options=model_options))
        return cls(lengths, luffs, table, MapOrigin("linear", None, hydraulics, None, None))

    @classmethod
    def load(cls, directory, backend: str = "pybullet") -> SwingFrequencyMap:
        """The map ``grabtwin modes`` wrote to ``directory`` (modes.parquet,
        else modes.csv, with modes.json beside it), one backend's rows."""
        return _read_map(cls, Path(directory), backend)

    def with_interpolation_error(self, errors: dict[str, dict[str, float]]) -> SwingFrequencyMap:
        return replace(self, interpolation_error=errors)

    # -- answering ---------------------------------------------------------------
    def built_from(self, model: MechanicalModel, drives: IdealDrives | None) -> bool:
        return self.model is not None and self.model == model and self.drives == drives

    def covers(self, cable_length_m: float, luff_rad: float) -> bool:
        return (self.cable_lengths_m[0] <= cable_length_m <= self.cable_lengths_m[-1]
                and self.luffs_rad[0] <= luff_rad <= self.luffs_rad[-1])

    def _cell(self, cable_length_m: float, luff_rad: float) -> tuple[int, float, float]:
        us, vs = self._log_lengths, self._luff_nodes
        u = math.log(min(max(cable_length_m, self.cable_lengths_m[0]), self.cable_lengths_m[-1]))
        v = min(max(luff_rad, self.luffs_rad[0]), self.luffs_rad[-1])
        i = min(max(bisect.bisect_right(us, u) - 1, 0), len(us) - 2)
        j = min(max(bisect.bisect_right(vs, v) - 1, 0), len(vs) - 2)
        t = (u - us[i]) / (us[i + 1] - us[i])
        s = (v - vs[j]) / (vs[j + 1] - vs[j])
        return i * (len(vs) - 1) + j, t, s

    def at(self, cable_length_m: float, luff_rad: float) -> tuple[float, float]:
        """(tangential, radial) first-mode swing frequency [Hz], clamped to the grid."""
        cell, t, s = self._cell(cable_length_m, luff_rad)
        a = self._first[cell]
        out = []
        for o in (0, 16):
            r0 = ((a[o + 3] * s + a[o + 2]) * s + a[o + 1]) * s + a[o]
            r1 = ((a[o + 7] * s + a[o + 6]) * s + a[o + 5]) * s + a[o + 4]
            r2 = ((a[o + 11] * s + a[o + 10]) * s + a[o + 9]) * s + a[o + 8]
            r3 = ((a[o + 15] * s + a[o + 14]) * s + a[o + 13]) * s + a[o + 12]
            out.append(1.0 / (TWO_PI * math.sqrt(((r3 * t + r2) * t + r1) * t + r0)))
        return out[0], out[1]

    def table_at(self, cable_length_m: float, luff_rad: float) -> np.ndarray:
        """(MODES, QUANTITIES) values at this point, clamped to the grid."""
        cell, t, s = self._cell(cable_length_m, luff_rad)
        basis = np.outer([1.0, t, t * t, t * t * t], [1.0, s, s * s, s * s * s]).ravel()
        return _inverse(self._patches[cell] @ basis, self._codes)

    def values_at(self, cable_length_m: float, luff_rad: float) -> dict[str, ModeValues]:
        """Every mode of ``MODES`` at this point, clamped to the grid."""
        table = self.table_at(cable_length_m, luff_rad)
        return {name: ModeValues(*map(float, table[k])) for k, name in enumerate(MODES)}

    def value(self, mode: str, quantity: str, cable_length_m: float, luff_rad: float) -> float:
        """One quantity of one mode at this point, clamped to the grid."""
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be one of {', '.join(QUANTITIES)} (got {quantity!r})")
        mode_plane_order(mode)
        return float(self.table_at(cable_length_m, luff_rad)[MODES.index(mode), QUANTITIES.index(quantity)])

    def rows(self, backend: str | None = None) -> list[dict]:
        """The grid as the rows of modes.csv (``backend`` column: this
        argument, else the origin's, else 'linear')."""
        label = backend or self.origin.backend or "linear"
        out = []
        for i, length in enumerate(self.cable_lengths_m):
            for j, luff in enumerate(self.luffs_rad):
                for k, name in enumerate(MODES):
                    out.append({"backend": label, "cable_length": length, "luff_angle": luff, "mode": name,
                                **dict(zip(QUANTITIES, self.values[i, j, k].tolist()))})
        return out


def _linear_point(datasheet, model, luff_rad, cable_length_m, drives) -> np.ndarray:
    if datasheet is not None:
        return _values_array(mode_values(datasheet, model, luff_rad, cable_length_m, drives=drives))
    modes = linear_swing_modes(model, luff_rad, cable_length_m, drives=drives)
    out = np.full((len(MODES), len(QUANTITIES)), np.nan)
    for k, name in enumerate(MODES):
        plane, order = mode_plane_order(name)
        m = modes.of(plane)[order - 1]
        out[k, :2] = m.freq_hz, m.damping_ratio
    return out


def rebuilt_mode_values(datasheet, cable_length_m: float, luff_rad: float, *, hydraulics: str = "none",
                        tracking_bandwidth_hz: float = 1.0, model_options=None,
                        modes_out: list | None = None) -> dict[str, ModeValues]:
    """``mode_values`` of the twin built at ``cable_length_m`` with its
    drives' gains set at ``luff_rad`` (``SwingFrequencyMap.for_datasheet``).
    ``modes_out``, if given, receives (model, drives, SwingModes)."""
    from grabtwin.model.parameters import ModelOptions, mechanical_model

    model = mechanical_model(datasheet, cable_length_m, model_options or ModelOptions())
    drives = ideal_drives(datasheet, model, luff_rad, tracking_bandwidth_hz, hydraulics)
    modes = linear_swing_modes(model, luff_rad, cable_length_m, drives=drives)
    if modes_out is not None:
        modes_out.append((model, drives, modes))
    return mode_values(datasheet, model, luff_rad, cable_length_m, drives=drives, modes=modes)


def cell_centres(fmap: SwingFrequencyMap) -> list[tuple[float, float]]:
    """The centres of the map's cells in (log L, luff): where a bicubic
    spline is furthest from its nodes."""
    lengths, luffs = np.array(fmap.cable_lengths_m), np.array(fmap.luffs_rad)
    mid_l = np.sqrt(lengths[1:] * lengths[:-1]) if len(lengths) > 1 else lengths
    mid_a = 0.5 * (luffs[1:] + luffs[:-1]) if len(luffs) > 1 else luffs
    return [(float(a), float(b)) for a in mid_l for b in mid_a]


def measure_interpolation_error(fmap: SwingFrequencyMap, exact, points=None) -> dict[str, dict[str, float]]:
    """Per mode and quantity, the largest error of ``fmap`` against
    ``exact(cable_length_m, luff_rad) -> (MODES, QUANTITIES) array`` at
    ``points`` (default: the cell centres): relative for the frequencies and
    in-plane gains, absolute for the damping ratio; the other plane's gain
    (zero in the linear model) is left out."""
    worst = np.zeros((len(MODES), len(QUANTITIES)))
    relative = np.ones((len(MODES), len(QUANTITIES)), dtype=bool)
    relative[:, QUANTITIES.index("damping_ratio")] = False
    for length, luff in (cell_centres(fmap) if points is None else points):
        got, want = fmap.table_at(length, luff), np.asarray(exact(length, luff), dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.abs(np.where(relative, got / want - 1.0, got - want))
        worst = np.fmax(worst, err)
    out = {}
    for k, name in enumerate(MODES):
        keep = ("freq_hz", "damping_ratio", in_plane_gain(name))
        out[name] = {q: float(worst[k, QUANTITIES.index(q)]) for q in keep}
    return out


# -- modes.csv / modes.parquet --------------------------------------------------------

TABLE_COLUMNS = ("backend", "cable_length", "luff_angle", "mode", *QUANTITIES)
TABLE_CSV, TABLE_PARQUET, TABLE_JSON = "modes.csv", "modes.parquet", "modes.json"


def read_table(directory: Path) -> list[dict]:
    """The rows of a modes directory: modes.parquet if it is there (pyarrow,
    loaded only then), else modes.csv."""
    parquet, text = directory / TABLE_PARQUET, directory / TABLE_CSV
    if parquet.is_file():
        import pyarrow.parquet as pq

        return pq.read_table(parquet).to_pylist()
    if not text.is_file():
        raise FileNotFoundError(f"{directory}: no {TABLE_PARQUET} or {TABLE_CSV} (written by grabtwin modes)")
    with text.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [c for c in TABLE_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{text}: missing columns {', '.join(missing)}")
        return [{c: (row[c] if c in ("backend", "mode") else float(row[c])) for c in TABLE_COLUMNS}
                for row in reader]


def _read_map(cls, directory: Path, backend: str) -> SwingFrequencyMap:
    rows = read_table(directory)
    mine = [r for r in rows if r["backend"] == backend]
    if not mine:
        have = sorted({r["backend"] for r in rows})
        raise ValueError(f"{directory}: no rows of backend {backend!r} (it has {', '.join(have) or 'none'})")
    lengths = sorted({float(r["cable_length"]) for r in mine})
    luffs = sorted({float(r["luff_angle"]) for r in mine})
    table = np.full((len(lengths), len(luffs), len(MODES), len(QUANTITIES)), np.nan)
    seen = np.zeros(table.shape[:3], dtype=bool)
    il, ia = {x: i for i, x in enumerate(lengths)}, {x: i for i, x in enumerate(luffs)}
    for r in mine:
        key = (il[float(r["cable_length"])], ia[float(r["luff_angle"])], MODES.index(r["mode"]))
        table[key] = [float(r[q]) for q in QUANTITIES]
        seen[key] = True
    if not seen.all():
        i, j, k = np.argwhere(~seen)[0]
        raise ValueError(f"{directory}: backend {backend!r} has no row for cable_length {lengths[i]:g}, "
                         f"luff_angle {luffs[j]:g}, mode {MODES[k]} (not a full grid)")
    meta = {}
    if (directory / TABLE_JSON).is_file():
        meta = json.loads((directory / TABLE_JSON).read_text(encoding="utf-8"))
    origin = MapOrigin("free swing", backend, meta.get("hydraulics", "none"), None, None)
    errors = meta.get("interpolation_error")
    return cls(tuple(lengths), tuple(luffs), table, origin, interpolation_error=errors)
