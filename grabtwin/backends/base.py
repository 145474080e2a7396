"""The backend-agnostic physics interface.

A backend loads a URDF and steps it at a fixed timestep. The twin talks to it
in joint space only:

* scalar joints (revolute, continuous, prismatic): one position, one velocity
  and one generalised effort each (N.m or N);
* spherical joints: orientation of the child relative to the parent as a unit
  quaternion (w, x, y, z) and angular velocity (3,), with a torque (3,) in the
  same frame as that velocity, so that ``tau = -c * omega`` is a pure damper in
  every backend whatever frame it uses internally.

Efforts passed to ``apply`` act during the next ``step`` only. A backend
never follows a target on its own: every effort (the drives', the passive
force laws') is computed by the twin and handed over, so the two backends
cannot differ in how a target is followed.

The hot path of a log replay is ``apply``/``step``/``read``; they work on
preallocated numpy arrays and make a handful of calls into the engine.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class SimulationDiverged(RuntimeError):
    """The physics engine produced a state that is not a result."""


@dataclass(frozen=True)
class JointLayout:
    scalar: tuple[str, ...]
    spherical: tuple[str, ...]

    def scalar_index(self, name: str) -> int:
        try:
            return self.scalar.index(name)
        except ValueError:
            raise KeyError(f"no scalar joint {name!r}; joints are {self.scalar}") from None


@dataclass(frozen=True)
class JointState:
    q: Sequence[float]  # scalar joint positions (layout.scalar order)
    qd: Sequence[float]  # scalar joint velocities
    omega: np.ndarray  # (n_spherical, 3) angular velocities; zeros if not read


class Backend(abc.ABC):
    """One loaded model in one physics engine."""

    name: str

    def __init__(self, urdf_path: Path | str, *, timestep_s: float, gravity_m_s2: float):
        if not timestep_s > 0.0:
            raise ValueError(f"timestep_s must be > 0 (got {timestep_s})")
        self.urdf_path = Path(urdf_path)
        self.timestep_s = float(timestep_s)
        self.gravity_m_s2 = float(gravity_m_s2)
        self.layout: JointLayout  # set by the subclass
        self._last_scalar = np.zeros(0)
        self._last_spherical = np.zeros((0, 3))

    # -- state ------------------------------------------------------------
    @abc.abstractmethod
    def set_state(
        self,
        q: dict[str, float],
        qd: dict[str, float] | None = None,
        quats: dict[str, tuple[float, float, float, float]] | None = None,
    ) -> None:
        """Reset joints (unnamed joints keep their state; velocities of the
        spherical joints are set to zero)."""

    @abc.abstractmethod
    def read(self, spherical: bool = True) -> JointState:
        """Joint state now; ``spherical=False`` skips the spherical joints'
        velocities (zeros) where the caller has no use for them."""

    @abc.abstractmethod
    def spherical_quaternions(self) -> np.ndarray:
        """(n_spherical, 4) relative orientations, (w, x, y, z)."""

    @abc.abstractmethod
    def link_com(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World position of a link's centre of mass and its orientation (w, x, y, z)."""

    # -- effort and stepping ---------------------------------------------
    @abc.abstractmethod
    def apply(self, scalar_efforts: np.ndarray, spherical_torques: np.ndarray | None = None) -> None:
        """Efforts for the next step; ``applied_efforts`` reads them back."""

    @abc.abstractmethod
    def step(self, n: int = 1) -> None:
        """Advance n timesteps with the efforts last applied (held constant)."""

    def applied_efforts(self) -> tuple[np.ndarray, np.ndarray]:
        """The scalar efforts and spherical torques of the last ``apply``."""
        return np.array(self._last_scalar, dtype=float), np.array(self._last_spherical, dtype=float).reshape(-1, 3)

    @abc.abstractmethod
    def check(self) -> None:
        """Raise SimulationDiverged if the engine has left the physics."""

    def kinematics_stale(self) -> None:
        """The state was advanced behind the backend's back (a compiled
        loop stepping the engine directly): derived quantities it caches
        must be recomputed before they are read."""

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


# Nothing on a grab moves at 1000 rad/s or m/s; a state beyond these bounds
# is a diverged step, including one that PyBullet's velocity clamp (set far
# above them, at 1e6) would otherwise hold finite and plausible-looking.
MAX_POSITION = 1e6
MAX_VELOCITY = 1e3


def check_finite(backend_name: str, state: JointState) -> None:
    for label, arr, limit in (
        ("position", state.q, MAX_POSITION),
        ("velocity", state.qd, MAX_VELOCITY),
        ("angular velocity", state.omega, MAX_VELOCITY),
    ):
        arr = np.asarray(arr, dtype=float)
        if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > limit):
            raise SimulationDiverged(
                f"{backend_name}: joint {label} diverged (max |x| = {np.nanmax(np.abs(arr)):.3g}); "
                "the timestep is too large for this model or a force law is unstable"
            )
