"""Joint tracking controller: makes the slew and luff joints follow the
logged trajectory, as the operator's drives did on the machine.

A PD per joint on the joint inertia J, kd = 3 J w and kp = 3 J w^2 (the
poles of the triple-pole placement this replaced) at w = twice the tracking
bandwidth, the references' (HOLD_TO_TRACKING_BANDWIDTH),
with the luff's static load fed forward from its reference, gravity *
cos(luff_ref) (the boom's weight at its centre of mass and the hanging mass
at the tip), so a replay starts in equilibrium and a luffing boom needs no
integrator to carry its changing weight.

An integrator is kept for what the model does not know (the slew ring's
friction), but slow: at a frequency w an integral gain ki acts as a damping
of -ki / w^2, which must not outweigh kd at any swing mode, or the tracking
loop pumps energy into the swing — the triple pole's ki = J w^3 did, with
damping ratios down to -0.007 on the radial swing at 5 m, and a twin left
running beside the machine for half an hour diverged. ki = kd ws^2 / 4 for
the slowest swing ws of the machine (the pendulum at the longest rope it
pays out) keeps the loop passive down to ws / 2.

Twice the references' bandwidth, because the PD alone must hold the carriage
as stiffly at the swing frequencies as the triple pole's integral term did:
against a locked carriage the sample machine's swing at 5 m is then -8.7e-4
(tangential) and -3.5e-3 (radial) slower, where the triple pole gave -8.8e-4
and -3.2e-3 and a PD at the references' 1 Hz -3.3e-3 and -1.4e-2. (The PD
acts on the twin's own state, so its bandwidth lets no encoder noise in;
the references keep theirs.)

The bandwidth is far above the swing (0.1-0.5 Hz), so the joints follow the
log closely and the swing's reaction shows up in the drive effort — which is
what the pressure signals carry on the real machine — rather than in a
tracking error. It is explicit and stays far from the stability limit of the
step: 3 omega_c dt = 0.08 at 2 Hz and 2 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# ki = kd ws^2 / PASSIVITY_MARGIN: the integrator's negative damping is at
# most a quarter of kd at the slowest swing, and zero net down to ws / 2.
PASSIVITY_MARGIN = 4.0
# The PD's bandwidth over the references' (see the module docstring).
HOLD_TO_TRACKING_BANDWIDTH = 2.0


@dataclass(frozen=True)
class PidGains:
    kp: float
    ki: float
    kd: float
    gravity: float = 0.0  # N.m: the effort gravity * cos(q_ref) is fed forward


def tracking_gains(inertia_kg_m2: float, bandwidth_hz: float, slowest_swing_rad_s: float,
                   gravity_nm: float = 0.0) -> PidGains:
    """The tracking controller's gains (see the module docstring) for a PD
    of bandwidth ``bandwidth_hz``."""
    w = 2.0 * math.pi * bandwidth_hz
    kd = 3.0 * inertia_kg_m2 * w
    return PidGains(kp=3.0 * inertia_kg_m2 * w * w, ki=kd * slowest_swing_rad_s**2 / PASSIVITY_MARGIN, kd=kd,
                    gravity=gravity_nm)


class Pid:
    """PID on position error with a velocity reference (no derivative kick),
    plus the gravity feedforward of its reference."""

    __slots__ = ("kp", "ki", "kd", "gravity", "dt", "integral")

    def __init__(self, gains: PidGains, dt: float, initial_effort: float = 0.0):
        self.kp, self.ki, self.kd, self.gravity, self.dt = gains.kp, gains.ki, gains.kd, gains.gravity, dt
        self.integral = initial_effort  # stored as effort, not as error area

    def __call__(self, q: float, qd: float, q_ref: float, qd_ref: float) -> float:
        e = q_ref - q
        self.integral += self.ki * e * self.dt
        u = self.kp * e + self.kd * (qd_ref - qd) + self.integral
        return u + self.gravity * math.cos(q_ref) if self.gravity else u
