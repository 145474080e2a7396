"""Datasheet -> mechanical model parameters: the one place where the physical
machine is turned into rigid bodies, joints and their numbers.

Everything downstream (the URDF writer, the joint-force laws the twin applies
on top of the URDF, the analytic references) reads a ``MechanicalModel``,
never the datasheet, so that both backends see exactly the same numbers.

Units are SI throughout; angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from grabtwin.io.datasheet import Datasheet

# Default discretisation, from the convergence study in the README ("Rope
# segments", benchmarks/rope_convergence.py): against the continuum heavy
# rope, the fundamental swing mode is converged (1e-4 relative) with a single
# segment at every length; the second (grab-rocking) mode needs segments no
# longer than ~12.5 m to stay within 2e-4 up to 50 m and 5e-4 at 100 m. More
# segments add only stiff string modes (tens of Hz) that cost time and force
# smaller steps on short ropes.
MAX_SEGMENT_LENGTH_M = 12.5


def default_segments(cable_length_m: float) -> int:
    return max(1, math.ceil(cable_length_m / MAX_SEGMENT_LENGTH_M - 1e-9))

# Bending damping is a property of the discretised rope, not of the
# datasheet: it damps the rope's own string modes (tens of Hz) which carry
# no information and would otherwise ring forever. It is expressed as a
# damping ratio of the local segment mode so that it scales with any
# machine and stays inside the stability limit of explicit damping
# (c * dt / I_segment = 2 * zeta * omega * dt, far below 2).
DEFAULT_BENDING_DAMPING_RATIO = 0.02

# Structural damping of the boom's sideways bending, as the damping ratio of
# the boom on its lateral spring alone: welded steel structures lie between
# a few tenths of a per cent and about 2 %; 1 % is an assumption, not a
# measurement. The boom's own mode sits at 1-3 Hz, far above the swing, so
# the figure barely reaches the pendulum; without any, that mode would ring
# forever.
BOOM_LATERAL_DAMPING_RATIO = 0.01


@dataclass(frozen=True)
class ModelOptions:
    """Modelling choices that are not machine data: the rope's discretisation
    and the damping of what the datasheet gives no damping for."""

    segments: int | None = None  # None: default_segments(cable length)
    bending_damping_ratio: float = DEFAULT_BENDING_DAMPING_RATIO
    # Only where the datasheet gives the boom a lateral stiffness.
    boom_damping_ratio: float = BOOM_LATERAL_DAMPING_RATIO

    def __post_init__(self) -> None:
        if self.segments is not None and (not isinstance(self.segments, int) or self.segments < 1):
            raise ValueError(f"segments: must be an integer >= 1 (got {self.segments!r})")
        if not (self.bending_damping_ratio >= 0.0 and math.isfinite(self.bending_damping_ratio)):
            raise ValueError(
                f"bending_damping_ratio: must be finite and >= 0 (got {self.bending_damping_ratio!r})"
            )
        if not (self.boom_damping_ratio >= 0.0 and math.isfinite(self.boom_damping_ratio)):
            raise ValueError(f"boom_damping_ratio: must be finite and >= 0 (got {self.boom_damping_ratio!r})")


@dataclass(frozen=True)
class Inertia:
    """Principal moments about the body's centre of mass, body axes [kg m^2]."""

    ixx: float
    iyy: float
    izz: float


@dataclass(frozen=True)
class Body:
    mass_kg: float
    com_m: tuple[float, float, float]  # in the link frame
    inertia: Inertia


@dataclass(frozen=True)
class MechanicalModel:
    """Rigid-body model of one machine at one built cable length.

    Link frames: the undercarriage is the world frame (origin on the ground on
    the slew axis, z up); the upper carriage frame sits on the slew axis; the
    boom frame sits at the pivot with x along the boom axis (the luff joint
    turns about -y, so a positive angle raises the boom); every rope link and
    the grab have z up along the rope when hanging, with the link origin at its
    upper end; the grab's origin is its rope attachment point.
    """

    gravity_m_s2: float
    upper_carriage: Body
    pivot_radius_m: float
    pivot_height_m: float
    boom: Body
    boom_length_m: float
    luff_min_rad: float
    luff_max_rad: float
    cable_length_m: float  # unstretched free rope length the model is built at
    segments: int
    segment_length_m: float
    segment: Body  # one full rope segment (the lowest is split in two halves)
    rope_half: Body  # each half of the lowest, stretchable segment
    rope_radius_m: float  # of the bundle, for visuals only
    axial_stiffness_n_m: float  # ropes * EA / L, all ropes in parallel
    bending_damping_nm_s: float  # per rope joint, about any axis
    grab: Body
    grab_size_m: tuple[float, float, float]  # thickness (x, radial), width (y), height (z)
    slew_friction_nm: float
    slew_damping_nm_s: float
    # The boom bending sideways, lumped as a hinge at the pivot about the
    # boom's own z axis (in the luff plane, across the boom) with a torsion
    # spring: the tip moves tangentially by boom_length_m per radian. None:
    # a rigid boom, no such joint.
    boom_lateral_stiffness_nm_rad: float | None = None
    boom_lateral_damping_nm_s: float = 0.0
    # The slew ring's pre-sliding stiffness (Dahl, grabtwin.twin.forces.
    # dahl_friction_nm); None: the ring slides at any rate (regularised
    # Coulomb, slew_resistance_nm).
    slew_friction_stiffness_nm_rad: float | None = None

    @property
    def boom_lateral_inertia_kg_m2(self) -> float:
        """The boom about its lateral hinge (the pivot, its own z axis)."""
        return _hinge_inertia(self.boom)

    @property
    def rope_mass_kg(self) -> float:
        return self.segment.mass_kg * self.segments

    @property
    def hanging_weight_n(self) -> float:
        """Weight carried by the stretch joint: grab plus the lowest half segment."""
        return (self.grab.mass_kg + self.rope_half.mass_kg) * self.gravity_m_s2

    def static_stretch_m(self, cable_length_m: float | None = None) -> float:
        """Elongation of the ropes under the hanging weight at rest."""
        return self.hanging_weight_n / self.axial_stiffness_at(cable_length_m)

    def axial_stiffness_at(self, cable_length_m: float | None) -> float:
        """ropes*EA/L at another paid-out length (a hoisting log changes L)."""
        if cable_length_m is None:
            return self.axial_stiffness_n_m
        return self.axial_stiffness_n_m * self.cable_length_m / cable_length_m


def _hinge_inertia(boom: Body) -> float:
    """A boom body about a hinge at its pivot on its own z axis."""
    return boom.inertia.izz + boom.mass_kg * boom.com_m[0] ** 2


def _rod(mass: float, length: float, radius: float) -> Inertia:
    """Solid cylinder along z."""
    transverse = mass * (3.0 * radius**2 + length**2) / 12.0
    return Inertia(transverse, transverse, 0.5 * mass * radius**2)


def box_inertia(mass: float, sx: float, sy: float, sz: float, scale: float = 1.0) -> Inertia:
    return Inertia(
        scale * mass * (sy**2 + sz**2) / 12.0,
        scale * mass * (sx**2 + sz**2) / 12.0,
        scale * mass * (sx**2 + sy**2) / 12.0,
    )


# The datasheet gives the carriage's inertia about the slew axis only; its
# other moments and its mass never enter the dynamics (the slew axis is
# fixed), but a backend needs a well-conditioned body. A radius of gyration of
# a few metres gives a plausible mass; the transverse moments equal the axial
# one so the inertia tensor is valid (triangle inequality).
_CARRIAGE_RADIUS_OF_GYRATION_M = 3.0
# Boom section radius, for its (dynamically irrelevant) axial moment and the
# visuals. The transverse moments are those of a slender rod about its CoM.
_BOOM_SECTION_RADIUS_M = 0.6


def mechanical_model(
    ds: Datasheet, cable_length_m: float, options: ModelOptions = ModelOptions()
) -> MechanicalModel:
    cab = ds.cable
    if not (cab.length_min_m <= cable_length_m <= cab.length_max_m):
        raise ValueError(
            f"cable length {cable_length_m} m is outside the datasheet's range "
            f"[cable] length_min_m..length_max_m = {cab.length_min_m}..{cab.length_max_m} m"
        )
    g = ds.machine.gravity_m_s2
    uc = ds.upper_carriage
    carriage_mass = uc.slew_inertia_kg_m2 / _CARRIAGE_RADIUS_OF_GYRATION_M**2
    upper = Body(
        carriage_mass,
        (0.0, 0.0, ds.boom.pivot_height_m),
        Inertia(uc.slew_inertia_kg_m2, uc.slew_inertia_kg_m2, uc.slew_inertia_kg_m2),
    )
    b = ds.boom
    rod = _rod(b.mass_kg, b.length_m, _BOOM_SECTION_RADIUS_M)
    # The rod lies along the boom's x axis: its axial moment is about x.
    boom = Body(b.mass_kg, (b.com_from_pivot_m, 0.0, 0.0), Inertia(rod.izz, rod.ixx, rod.ixx))

    n = options.segments or default_segments(cable_length_m)
    seg_len = cable_length_m / n
    seg_mass = cab.ropes * cab.linear_density_kg_m * seg_len
    # Bundle radius: the ropes' metal cross-section as one round rope.
    bundle_r = 0.5 * cab.diameter_m * math.sqrt(cab.ropes)
    seg = Body(seg_mass, (0.0, 0.0, -0.5 * seg_len), _rod(seg_mass, seg_len, bundle_r))
    half = Body(
        0.5 * seg_mass, (0.0, 0.0, -0.25 * seg_len), _rod(0.5 * seg_mass, 0.5 * seg_len, bundle_r)
    )
    k_axial = cab.ropes * cab.axial_stiffness_n / cable_length_m

    gr = ds.grab
    grab = Body(
        gr.mass_kg,
        (0.0, 0.0, -gr.com_below_attachment_m),
        box_inertia(gr.mass_kg, gr.thickness_m, gr.width_m, gr.height_m, gr.inertia_scale),
    )

    # Local string mode of one segment under the grab's weight (a bead of the
    # segment's mass between neighbours under tension T): omega = sqrt(2T/(m l)).
    tension = gr.mass_kg * g
    omega_seg = math.sqrt(2.0 * tension / (seg_mass * seg_len))
    i_seg = seg.inertia.ixx + seg_mass * (0.5 * seg_len) ** 2
    c_bend = 2.0 * options.bending_damping_ratio * omega_seg * i_seg

    # A sideways tip force F deflects the tip by F / k_tip; through the
    # hinge at the pivot that is a torsion spring k_tip * L^2.
    lateral = None if b.lateral_stiffness_n_m is None else b.lateral_stiffness_n_m * b.length_m**2
    lateral_damping = 0.0 if lateral is None else 2.0 * options.boom_damping_ratio * math.sqrt(
        lateral * _hinge_inertia(boom))

    return MechanicalModel(
        gravity_m_s2=g,
        upper_carriage=upper,
        pivot_radius_m=b.pivot_radius_m,
        pivot_height_m=b.pivot_height_m,
        boom=boom,
        boom_length_m=b.length_m,
        luff_min_rad=math.radians(b.luff_min_deg),
        luff_max_rad=math.radians(b.luff_max_deg),
        cable_length_m=cable_length_m,
        segments=n,
        segment_length_m=seg_len,
        segment=seg,
        rope_half=half,
        rope_radius_m=bundle_r,
        axial_stiffness_n_m=k_axial,
        bending_damping_nm_s=c_bend,
        grab=grab,
        grab_size_m=(gr.thickness_m, gr.width_m, gr.height_m),
        slew_friction_nm=uc.slew_friction_nm,
        slew_damping_nm_s=uc.slew_damping_nm_s,
        boom_lateral_stiffness_nm_rad=lateral,
        boom_lateral_damping_nm_s=lateral_damping,
        slew_friction_stiffness_nm_rad=uc.slew_friction_stiffness_nm_rad,
    )


def tip_position_m(model: MechanicalModel, luff_rad: float) -> tuple[float, float]:
    """Boom-tip sheave (radius from the slew axis, height above ground)."""
    return (
        model.pivot_radius_m + model.boom_length_m * math.cos(luff_rad),
        model.pivot_height_m + model.boom_length_m * math.sin(luff_rad),
    )


def hanging_mass_kg(model: MechanicalModel) -> float:
    """Everything the tip sheave carries: ropes and grab."""
    return model.rope_mass_kg + model.grab.mass_kg


def static_luff_torque_nm(model: MechanicalModel, luff_rad: float) -> float:
    """Luff torque that holds the boom at rest with the grab hanging still:
    the boom's weight at its CoM plus the hanging mass at the tip."""
    c = math.cos(luff_rad)
    g = model.gravity_m_s2
    return g * c * (model.boom.mass_kg * model.boom.com_m[0] + hanging_mass_kg(model) * model.boom_length_m)


def luff_gravity_moment_nm(model: MechanicalModel) -> float:
    """The static luff torque at a horizontal boom: the static load at luff
    angle q is this times cos(q)."""
    return static_luff_torque_nm(model, 0.0)


def slowest_swing_rad_s(model: MechanicalModel, cable_length_max_m: float) -> float:
    """The grab's swing at the longest rope the machine pays out, as a simple
    pendulum to its centre of mass: the slowest swing the drives must not
    pump (the grab's own rocking puts the first mode a few per cent lower,
    inside the controller's margin, grabtwin.twin.controller)."""
    return math.sqrt(model.gravity_m_s2 / (cable_length_max_m - model.grab.com_m[2]))


def slew_inertia_about_axis_kg_m2(model: MechanicalModel, luff_rad: float) -> float:
    """Carriage and boom about the slew axis, without the hanging ropes and
    grab: the inertia the slew drive sees above the swing frequencies, where
    the grab hangs decoupled on its ropes. Scales the controllers; it is the
    smallest inertia the joint can present, so gains derived from it are the
    ones that bound the explicit step's stability. (The boom's own moment
    about its axis, ~1e-3 of the total, is left out: gains need no more.)"""
    r_com = model.pivot_radius_m + model.boom.com_m[0] * math.cos(luff_rad)
    boom_about_com = model.boom.inertia.iyy * math.cos(luff_rad) ** 2
    return model.upper_carriage.inertia.izz + boom_about_com + model.boom.mass_kg * r_com**2


def luff_inertia_about_pivot_kg_m2(model: MechanicalModel) -> float:
    """The boom about its pivot, without the hanging mass (see above)."""
    b = model.boom
    return b.inertia.iyy + b.mass_kg * b.com_m[0] ** 2
