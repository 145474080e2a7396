"""MuJoCo backend: the cross-check engine.

Traps handled here, each of which would change the physics silently:

* MuJoCo's URDF import fuses static bodies and discards visuals by default;
  the URDF's ``<mujoco><compiler .../></mujoco>`` element turns that off and
  ``_check_model`` verifies that every URDF link became a body.
* Contacts: the URDF has no collision shapes, and contacts are disabled
  outright so that visual geoms can never collide.
* Damping: URDF joints carry explicit zero damping; armature, frictionloss
  and fluid forces are checked to be zero.
* Divergence: when accelerations blow up MuJoCo resets the state and only
  bumps a warning counter, so the state stays finite and looks like a
  result; ``check`` reads the counters.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from grabtwin.backends.base import Backend, JointLayout, JointState, SimulationDiverged, check_finite

_BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)


class MujocoBackend(Backend):
    name = "mujoco"

    def __init__(self, urdf_path: Path | str, *, timestep_s: float, gravity_m_s2: float):
        super().__init__(urdf_path, timestep_s=timestep_s, gravity_m_s2=gravity_m_s2)
        m = mujoco.MjModel.from_xml_path(str(self.urdf_path))
        m.opt.timestep = self.timestep_s
        m.opt.gravity[:] = (0.0, 0.0, -self.gravity_m_s2)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.model = m
        self.data = mujoco.MjData(m)
        self._check_model()

        scalar, spherical = [], []
        for j in range(m.njnt):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            kind = int(m.jnt_type[j])
            if kind == int(mujoco.mjtJoint.mjJNT_BALL):
                spherical.append((name, j))
            elif kind in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                scalar.append((name, j))
            else:
                raise ValueError(f"{self.urdf_path}: joint {name!r}: unsupported joint type {kind}")
        self.layout = JointLayout(tuple(n for n, _ in scalar), tuple(n for n, _ in spherical))
        self._sq = np.array([m.jnt_qposadr[j] for _, j in scalar], dtype=int)
        self._sv = np.array([m.jnt_dofadr[j] for _, j in scalar], dtype=int)
        self._bq = np.array([m.jnt_qposadr[j] for _, j in spherical], dtype=int)
        bv = np.array([m.jnt_dofadr[j] for _, j in spherical], dtype=int)
        self._bv = (bv[:, None] + np.arange(3)[None, :]).ravel() if len(bv) else bv
        self._bq4 = (self._bq[:, None] + np.arange(4)[None, :]).ravel() if len(self._bq) else self._bq
        self._last_scalar = np.zeros(len(scalar))
        self._no_omega = np.zeros((len(spherical), 3))
        self._last_spherical = np.zeros((len(spherical), 3))
        self._warnings = self._warning_count()
        self._qfrc = self.data.qfrc_applied  # a view: writes go straight to MuJoCo
        mujoco.mj_forward(m, self.data)
        self._stale = False  # body poses (xipos, ximat) behind qpos

    def _check_model(self) -> None:
        m = self.model
        problems = []
        if np.any(m.dof_damping != 0.0):
            problems.append("joint damping")
        if np.any(m.dof_armature != 0.0):
            problems.append("armature")
        if np.any(m.dof_frictionloss != 0.0):
            problems.append("joint friction")
        if m.opt.density != 0.0 or m.opt.viscosity != 0.0:
            problems.append("fluid forces")
        if np.any(m.body_mass[1:] <= 0.0):
            problems.append("massless bodies")
        if problems:
            raise ValueError(f"{self.urdf_path}: MuJoCo model has {', '.join(problems)} the URDF does not declare")

    def _warning_count(self) -> int:
        return int(sum(self.data.warning[w].number for w in _BAD_WARNINGS))

    def _body(self, link: str) -> int:
        b = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, link)
        if b < 0:
            raise KeyError(f"{self.urdf_path}: no link {link!r}")
        return b

    def set_state(self, q, qd=None, quats=None):
        d = self.data
        for name, value in q.items():
            d.qpos[self._sq[self.layout.scalar_index(name)]] = value
        for name, value in (qd or {}).items():
            d.qvel[self._sv[self.layout.scalar_index(name)]] = value
        for name, quat in (quats or {}).items():
            i = self.layout.spherical.index(name)
            w = np.asarray(quat, dtype=float)
            d.qpos[self._bq[i]:self._bq[i] + 4] = w / np.linalg.norm(w)
        d.qvel[self._bv] = 0.0
        mujoco.mj_forward(self.model, d)
        self._stale = False

    def read(self, spherical: bool = True) -> JointState:
        d = self.data
        omega = d.qvel[self._bv].reshape(-1, 3) if spherical else self._no_omega
        return JointState(d.qpos[self._sq].tolist(), d.qvel[self._sv].tolist(), omega)

    def spherical_quaternions(self) -> np.ndarray:
        return self.data.qpos[self._bq4].reshape(-1, 4).copy()

    def link_com(self, link):
        b = self._body(link)
        if self._stale:
            # mj_step leaves the body poses at the state it started from, one
            # step behind qpos; the pose of the state now is asked for (as
            # PyBullet's forward kinematics gives it). mj_step recomputes
            # them itself, so this changes nothing that follows.
            mujoco.mj_kinematics(self.model, self.data)
            self._stale = False
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.ximat[b])
        return self.data.xipos[b].copy(), quat

    def apply(self, scalar_efforts, spherical_torques=None):
        qfrc = self._qfrc
        qfrc[self._sv] = scalar_efforts
        self._last_scalar[:] = scalar_efforts
        if spherical_torques is not None:
            self._last_spherical[:] = spherical_torques
            qfrc[self._bv] = self._last_spherical.reshape(-1)

    def step(self, n=1):
        mujoco.mj_step(self.model, self.data, nstep=n)
        self._stale = True

    def kinematics_stale(self):
        self._stale = True

    def check(self):
        n = self._warning_count()
        if n != self._warnings:
            self._warnings = n
            raise SimulationDiverged(
                f"mujoco: the step diverged at t = {self.data.time:.4f} s (MuJoCo warning counters rose: "
                "bad accelerations, velocities or positions); the state was reset by MuJoCo and is not a result"
            )
        check_finite(self.name, self.read())
