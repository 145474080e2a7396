"""Joint tracking controller: makes the slew and luff joints follow the
logged trajectory, as the operator's drives did on the machine.

A PID per joint with its three closed-loop poles placed together at
-omega_c (s + omega_c)^3 for the joint inertia J:  kd = 3 J w, kp = 3 J w^2,
ki = J w^3. The integrator starts at the static load (gravity on the luff
joint), so a replay starts in equilibrium instead of with a sag transient.

The bandwidth is far above the swing (0.1-0.5 Hz), so the joints follow the
log closely and the swing's reaction shows up in the drive effort — which is
what the pressure signals carry on the real machine — rather than in a
tracking error. It is explicit and stays far from the stability limit of the
step: 3 omega_c dt = 0.04 at 1 Hz and 2 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PidGains:
    kp: float
    ki: float
    kd: float


def pole_placement_gains(inertia_kg_m2: float, bandwidth_hz: float) -> PidGains:
    w = 2.0 * math.pi * bandwidth_hz
    return PidGains(kp=3.0 * inertia_kg_m2 * w * w, ki=inertia_kg_m2 * w**3, kd=3.0 * inertia_kg_m2 * w)


class Pid:
    """PID on position error with a velocity reference (no derivative kick)."""

    __slots__ = ("kp", "ki", "kd", "dt", "integral")

    def __init__(self, gains: PidGains, dt: float, initial_effort: float = 0.0):
        self.kp, self.ki, self.kd, self.dt = gains.kp, gains.ki, gains.kd, dt
        self.integral = initial_effort  # stored as effort, not as error area

    def __call__(self, q: float, qd: float, q_ref: float, qd_ref: float) -> float:
        e = q_ref - q
        self.integral += self.ki * e * self.dt
        return self.kp * e + self.kd * (qd_ref - qd) + self.integral
