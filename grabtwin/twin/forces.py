"""Force laws the URDF cannot express, applied by the twin on top of it.

They are evaluated here, once per step, from the joint state any backend
reports, and handed to the backend as plain joint efforts: the two engines
therefore see the same springs, dampers and friction, to the last bit of the
inputs they are given.
"""

from __future__ import annotations

import math

import numpy as np

# Coulomb friction is regularised with tanh over this slew rate: far below
# any rate the machine moves at (a 90 deg slew in 20 s is ~0.08 rad/s) and
# wide enough that an explicit step at 1-2 ms does not chatter around zero.
FRICTION_SMOOTHING_RAD_S = 1e-3


def dahl_friction_nm(friction_nm: float, step_rad: float, breakaway_nm: float, stiffness_nm_rad: float) -> float:
    """The slew ring's friction torque after the carriage has turned by
    ``step_rad`` from where the ring held ``friction_nm`` (the torque it
    resists the carriage with, of the sign of the motion that built it).
    Dahl's law dF/dtheta = sigma (1 - F / F_c sign(theta')), integrated
    exactly over a monotonic step:

        F = F_c s + (F - F_c s) exp(-sigma |step| / F_c),   s = sign(step).

    A ring that stands keeps its torque; turned a little it resists as a
    spring of stiffness sigma; turned far (|step| >> F_c / sigma) it slides
    at F_c. Unlike the regularised Coulomb law it needs no rate and holds a
    torque below F_c at rest, at any time step; under a vibrating load it
    creeps on slowly, a known property of the law (Dahl, "A solid friction
    model", The Aerospace Corporation, 1968; Olsson et al., "Friction models
    and friction compensation", Eur. J. Control 4, 1998)."""
    if step_rad == 0.0:
        return friction_nm
    s = 1.0 if step_rad > 0.0 else -1.0
    return breakaway_nm * s + (friction_nm - breakaway_nm * s) * math.exp(
        -stiffness_nm_rad * abs(step_rad) / breakaway_nm)


def rope_axial_force_n(stretch_m: float, rest_m: float, stiffness_n_m: float) -> float:
    """Elastic force of the ropes on the stretch joint (tension pulls it shut).
    ``rest_m`` is where the joint sits with the ropes unloaded: non-zero when
    the winch has paid out or hauled in rope since the model was built."""
    return -stiffness_n_m * (stretch_m - rest_m)


def slew_resistance_nm(rate_rad_s: float, friction_nm: float, damping_nm_s: float) -> float:
    """Slew-ring Coulomb friction and viscous damping, opposing the rate."""
    return -friction_nm * math.tanh(rate_rad_s / FRICTION_SMOOTHING_RAD_S) - damping_nm_s * rate_rad_s


def boom_lateral_torque_nm(angle_rad: float, rate_rad_s: float, stiffness_nm_rad: float,
                           damping_nm_s: float) -> float:
    """The boom's sideways bending (its lumped hinge at the pivot): spring and
    structural damper, pulling it back straight."""
    return -stiffness_nm_rad * angle_rad - damping_nm_s * rate_rad_s


# Bending is rotation about the joint's x and y; z is the rope's own axis.
# Twist is left undamped: a rope segment's polar inertia is tiny (1e-3 kg m^2),
# and a damper on it would be stiff enough to break an explicit step.
_BENDING_AXES = np.array([1.0, 1.0, 0.0])


def bending_damping_matrix(damping_nm_s: float, mask: np.ndarray) -> np.ndarray:
    """(n, 3) coefficients C such that the damping torques are C * omega
    (``omega`` (n, 3) in each joint's child frame); ``mask`` (n,) selects the
    inter-segment joints (not the sheave, not the hook). Precomputed once, so
    the per-step cost is one multiplication."""
    return -damping_nm_s * mask[:, None] * _BENDING_AXES[None, :]
