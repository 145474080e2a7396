"""The twin of one machine on one backend: model, URDF, engine and the passive
force laws, behind one object.

``Twin.step(slew_effort, luff_effort)`` advances the mechanics by one timestep
with the drive efforts given and everything passive (rope elasticity,
bending damping, slew friction, the boom's lateral spring) added by the twin, so that no backend is ever
asked to model anything on its own.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from grabtwin.backends.base import Backend, JointState
from grabtwin.io.datasheet import Datasheet
from grabtwin.model.parameters import MechanicalModel, ModelOptions, mechanical_model
from grabtwin.model.urdf import BOOM_LATERAL, GRAB_LINK, LUFF, SLEW, STRETCH, rope_joint_names, write_urdf
from grabtwin.twin import forces

BACKENDS = ("pybullet", "mujoco")


def open_backend(name: str, urdf_path: Path, *, timestep_s: float, gravity_m_s2: float) -> Backend:
    # Imported lazily: onboard deployments may carry only PyBullet.
    if name == "pybullet":
        from grabtwin.backends.pybullet.backend import PybulletBackend

        return PybulletBackend(urdf_path, timestep_s=timestep_s, gravity_m_s2=gravity_m_s2)
    if name == "mujoco":
        from grabtwin.backends.mujoco.backend import MujocoBackend

        return MujocoBackend(urdf_path, timestep_s=timestep_s, gravity_m_s2=gravity_m_s2)
    raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")


def _quat_y(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * angle), 0.0, math.sin(0.5 * angle), 0.0)


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def max_stable_timestep_s(model: MechanicalModel) -> float:
    """Largest timestep for which the stiffest mode of the discretised model
    stays inside the stability limit of the engines' semi-implicit Euler
    (omega dt < 2), with a factor 2 margin (omega dt <= 1).

    The stiffest modes are a rope segment rocking about its middle under the
    grab's weight, omega^2 = T l / (m l^2 / 12) = 12 T / (m l) (a rigid rod
    with both ends pulled back by the tension), and the grab bouncing on the
    ropes' axial stiffness. The lower half-segment rides with the grab
    axially (the hook joint is inextensible), so the axial mode is the
    grab's on the ropes' stiffness."""
    tension = model.grab.mass_kg * model.gravity_m_s2
    omega_rock = math.sqrt(12.0 * tension / (model.segment.mass_kg * model.segment_length_m))
    omega_axial = math.sqrt(model.axial_stiffness_n_m / model.grab.mass_kg)
    # The carriage alone on a sticking slew ring's pre-sliding spring (the
    # boom and the load only add inertia).
    sigma = model.slew_friction_stiffness_nm_rad
    omega_ring = 0.0 if sigma is None else math.sqrt(sigma / model.upper_carriage.inertia.izz)
    return 1.0 / max(omega_rock, omega_axial, omega_ring)


class Twin:
    """One machine model loaded in one backend."""

    def __init__(
        self,
        datasheet: Datasheet,
        cable_length_m: float,
        *,
        backend: str = "pybullet",
        timestep_s: float = 2e-3,
        options: ModelOptions = ModelOptions(),
        urdf_dir: Path | None = None,
    ):
        self.datasheet = datasheet
        self.model = mechanical_model(datasheet, cable_length_m, options)
        limit = max_stable_timestep_s(self.model)
        if timestep_s > limit:
            raise ValueError(
                f"timestep {timestep_s * 1e3:.3g} ms is too large for this model: its stiffest mode "
                f"needs <= {limit * 1e3:.3g} ms (fewer rope segments or a smaller timestep)"
            )
        self.timestep_s = timestep_s
        self._tmp = None
        if urdf_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="grabtwin-")
            urdf_dir = Path(self._tmp.name)
        self.urdf_path = write_urdf(self.model, Path(urdf_dir) / "dwhg.urdf")
        self.backend = open_backend(
            backend, self.urdf_path, timestep_s=timestep_s, gravity_m_s2=self.model.gravity_m_s2
        )
        layout = self.backend.layout
        self.i_slew = layout.scalar_index(SLEW)
        self.i_luff = layout.scalar_index(LUFF)
        self.i_stretch = layout.scalar_index(STRETCH)
        # -1: a rigid boom, no lateral hinge.
        rigid = self.model.boom_lateral_stiffness_nm_rad is None
        self.i_lateral = -1 if rigid else layout.scalar_index(BOOM_LATERAL)
        rope = rope_joint_names(self.model)
        # Bending damping acts between segments: rope_1 .. rope_{N-1}.
        mask = np.array([1.0 if n in rope[1:] else 0.0 for n in layout.spherical])
        self._bending = self.model.bending_damping_nm_s > 0.0 and bool(mask.any())
        self._bend_coef = forces.bending_damping_matrix(self.model.bending_damping_nm_s, mask)
        self._bend_torque = np.zeros_like(self._bend_coef)
        self._efforts = np.zeros(len(layout.scalar))
        self.stretch_rest_m = 0.0
        self.stiffness_n_m = self.model.axial_stiffness_n_m
        self.paid_out_m = self.model.cable_length_m  # the length last applied
        # A sticking slew ring's state (forces.dahl_friction_nm): its torque
        # and the slew angle it was reached at (NaN: not stepped yet).
        self.ring_friction_nm = 0.0
        self.ring_angle_rad = math.nan

    # -- placing the machine -------------------------------------------------
    def place(self, slew_rad: float, luff_rad: float, *, slew_rate=0.0, luff_rate=0.0,
              swing_rad: tuple[float, float] = (0.0, 0.0)) -> None:
        """Put the machine at rest in this pose with the grab hanging (plumb,
        or deflected by ``swing_rad`` = (about radial x, about tangential y)
        as one straight rope-and-grab), the ropes at their static stretch."""
        hang = _quat_y(luff_rad)  # undoes the boom's tilt: the rope hangs plumb
        sx, sy = swing_rad
        deflect = _quat_mul(
            (math.cos(0.5 * sx), math.sin(0.5 * sx), 0.0, 0.0), _quat_y(sy)
        )
        self.backend.set_state(
            {SLEW: slew_rad, LUFF: luff_rad, STRETCH: self.stretch_rest_m + self.model.static_stretch_m()},
            {SLEW: slew_rate, LUFF: luff_rate},
            {"rope_0": _quat_mul(hang, deflect)},
        )
        self.unload_ring(slew_rad)

    def unload_ring(self, slew_rad: float) -> None:
        """A sticking slew ring unloaded at this slew angle: where a state is
        set from outside (``place``, a mode survey's start), the ring has not
        been turned there."""
        self.ring_friction_nm, self.ring_angle_rad = 0.0, float(slew_rad)

    def set_paid_out_length(self, cable_length_m: float) -> None:
        """The winch has the rope at this unstretched free length: the rest
        position of the stretch joint and the ropes' stiffness follow."""
        self.stretch_rest_m = cable_length_m - self.model.cable_length_m
        self.stiffness_n_m = self.model.axial_stiffness_at(cable_length_m)
        self.paid_out_m = cable_length_m

    # -- stepping ------------------------------------------------------------
    def read(self) -> JointState:
        # Spherical velocities only feed the bending damper.
        return self.backend.read(spherical=self._bending)

    def step(self, state: JointState, slew_effort: float, luff_effort: float) -> None:
        """One timestep with the drives' efforts; passive forces added here."""
        m = self.model
        e = self._efforts
        if m.slew_friction_stiffness_nm_rad is None:
            e[self.i_slew] = slew_effort + forces.slew_resistance_nm(
                state.qd[self.i_slew], m.slew_friction_nm, m.slew_damping_nm_s
            )
        else:
            q = state.q[self.i_slew]
            if not math.isnan(self.ring_angle_rad):
                self.ring_friction_nm = forces.dahl_friction_nm(
                    self.ring_friction_nm, q - self.ring_angle_rad, m.slew_friction_nm,
                    m.slew_friction_stiffness_nm_rad)
            self.ring_angle_rad = q
            e[self.i_slew] = slew_effort + (-self.ring_friction_nm - m.slew_damping_nm_s * state.qd[self.i_slew])
        e[self.i_luff] = luff_effort
        e[self.i_stretch] = forces.rope_axial_force_n(
            state.q[self.i_stretch], self.stretch_rest_m, self.stiffness_n_m
        )
        if self.i_lateral >= 0:
            e[self.i_lateral] = forces.boom_lateral_torque_nm(
                state.q[self.i_lateral], state.qd[self.i_lateral], m.boom_lateral_stiffness_nm_rad,
                m.boom_lateral_damping_nm_s)
        if self._bending:
            np.multiply(self._bend_coef, state.omega, out=self._bend_torque)
            self.backend.apply(e, self._bend_torque)
        else:
            self.backend.apply(e)
        self.backend.step()

    def grab_com(self) -> np.ndarray:
        return self.backend.link_com(GRAB_LINK)[0]

    def close(self) -> None:
        self.backend.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
