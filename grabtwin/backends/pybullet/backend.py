"""PyBullet backend: the primary engine, the one that runs onboard.

Traps handled here, each of which would change the physics silently:

* every joint loaded from URDF gets a velocity motor that brakes it to zero
  velocity; scalar motors are switched off with zero force, spherical motors
  with zero gains and zero force;
* every link gets linear and angular damping of 0.04 by default; set to 0;
* inertia is recomputed from collision shapes unless URDF_USE_INERTIA_FROM_FILE;
* joint velocities are clamped to maxJointVelocity (100 rad/s); raised so
  that a clamp can never act as hidden damping;
* the root is loaded as a fixed base (the undercarriage stands on the ground).

Torques set in TORQUE_CONTROL act for the next stepSimulation only, which is
exactly the ``apply``/``step`` contract.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from pathlib import Path

import numpy as np


_LIBC = ctypes.CDLL(None)


@contextlib.contextmanager
def _quiet_stdout():
    """PyBullet's C core prints its build time on import and URDF parser
    notes on load straight to file descriptors 1 and 2; a CLI whose stdout is
    its result and whose stderr is one error line must not carry them."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            try:
                yield
            finally:
                # C stdio buffers what it printed; flush it into /dev/null.
                _LIBC.fflush(None)
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])


with _quiet_stdout():
    import pybullet as pb

from grabtwin.backends.base import Backend, JointLayout, JointState, check_finite


class PybulletBackend(Backend):
    name = "pybullet"

    def __init__(self, urdf_path: Path | str, *, timestep_s: float, gravity_m_s2: float):
        super().__init__(urdf_path, timestep_s=timestep_s, gravity_m_s2=gravity_m_s2)
        self._c = pb.connect(pb.DIRECT)
        c = self._c
        try:
            pb.setPhysicsEngineParameter(fixedTimeStep=self.timestep_s, numSubSteps=0, physicsClientId=c)
            pb.setGravity(0.0, 0.0, -self.gravity_m_s2, physicsClientId=c)
            with _quiet_stdout():
                self._r = pb.loadURDF(
                    str(self.urdf_path), useFixedBase=True,
                    flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c,
                )
        except pb.error as exc:
            pb.disconnect(c)
            raise ValueError(f"{self.urdf_path}: PyBullet could not load the URDF: {exc}") from exc
        r = self._r
        scalar, spherical, self._links = [], [], {}
        for j in range(pb.getNumJoints(r, physicsClientId=c)):
            info = pb.getJointInfo(r, j, physicsClientId=c)
            name, kind = info[1].decode(), info[2]
            self._links[info[12].decode()] = j
            pb.changeDynamics(
                r, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                maxJointVelocity=1e6, physicsClientId=c,
            )
            if kind in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                scalar.append((name, j))
            elif kind == pb.JOINT_SPHERICAL:
                spherical.append((name, j))
            elif kind != pb.JOINT_FIXED:
                raise ValueError(f"{self.urdf_path}: joint {name!r}: unsupported joint type {kind}")
        pb.changeDynamics(r, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        self.layout = JointLayout(tuple(n for n, _ in scalar), tuple(n for n, _ in spherical))
        self._si = [j for _, j in scalar]
        self._bi = [j for _, j in spherical]
        pb.setJointMotorControlArray(
            r, self._si, pb.VELOCITY_CONTROL, forces=[0.0] * len(self._si), physicsClientId=c
        )
        if self._bi:
            pb.setJointMotorControlMultiDofArray(
                r, self._bi, pb.POSITION_CONTROL,
                targetPositions=[[0.0, 0.0, 0.0, 1.0]] * len(self._bi),
                forces=[[0.0, 0.0, 0.0]] * len(self._bi),
                positionGains=[0.0] * len(self._bi), velocityGains=[0.0] * len(self._bi),
                physicsClientId=c,
            )
        self._last_scalar = np.zeros(len(scalar))
        self._last_spherical = np.zeros((len(spherical), 3))
        self._no_omega = np.zeros((len(self._bi), 3))

    def set_state(self, q, qd=None, quats=None):
        c, r = self._c, self._r
        qd = qd or {}
        for name in set(q) | set(qd):
            j = self._si[self.layout.scalar_index(name)]
            pos = q.get(name, pb.getJointState(r, j, physicsClientId=c)[0])
            pb.resetJointState(r, j, pos, qd.get(name, 0.0), physicsClientId=c)
        for name, quat in (quats or {}).items():
            j = self._bi[self.layout.spherical.index(name)]
            w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
            pb.resetJointStateMultiDof(r, j, [x, y, z, w], [0.0, 0.0, 0.0], physicsClientId=c)
        for j in self._bi:
            pos = pb.getJointStateMultiDof(r, j, physicsClientId=c)[0]
            pb.resetJointStateMultiDof(r, j, pos, [0.0, 0.0, 0.0], physicsClientId=c)

    def read(self, spherical: bool = True) -> JointState:
        c, r = self._c, self._r
        ss = pb.getJointStates(r, self._si, physicsClientId=c)
        # Plain lists: the hot loop indexes a few floats, and building numpy
        # arrays here would cost more than the engine's own step.
        q = [s[0] for s in ss]
        qd = [s[1] for s in ss]
        if spherical and self._bi:
            omega = np.array([s[1] for s in pb.getJointStatesMultiDof(r, self._bi, physicsClientId=c)])
        else:
            omega = self._no_omega
        return JointState(q, qd, omega)

    def spherical_quaternions(self):
        bs = pb.getJointStatesMultiDof(self._r, self._bi, physicsClientId=self._c)
        return np.array([[s[0][3], s[0][0], s[0][1], s[0][2]] for s in bs])

    def link_com(self, link):
        try:
            j = self._links[link]
        except KeyError:
            raise KeyError(f"{self.urdf_path}: no link {link!r}") from None
        st = pb.getLinkState(self._r, j, computeForwardKinematics=True, physicsClientId=self._c)
        x, y, z, w = st[1]
        return np.array(st[0]), np.array([w, x, y, z])

    def apply(self, scalar_efforts, spherical_torques=None):
        c, r = self._c, self._r
        efforts = scalar_efforts.tolist() if isinstance(scalar_efforts, np.ndarray) else list(scalar_efforts)
        pb.setJointMotorControlArray(r, self._si, pb.TORQUE_CONTROL, forces=efforts, physicsClientId=c)
        self._last_scalar = efforts
        if spherical_torques is not None:
            torques = np.asarray(spherical_torques, dtype=float).reshape(-1, 3).tolist()
            pb.setJointMotorControlMultiDofArray(
                r, self._bi, pb.TORQUE_CONTROL, forces=torques, physicsClientId=c
            )
            self._last_spherical = torques

    def step(self, n=1):
        # TORQUE_CONTROL efforts are consumed by each stepSimulation; re-apply
        # them so that n steps hold them constant like MuJoCo's nstep does.
        c = self._c
        pb.stepSimulation(physicsClientId=c)
        for _ in range(n - 1):
            self.apply(self._last_scalar, self._last_spherical if len(self._bi) else None)
            pb.stepSimulation(physicsClientId=c)

    def check(self):
        check_finite(self.name, self.read())

    def close(self):
        if self._c is not None and pb.isConnected(self._c):
            pb.disconnect(self._c)
        self._c = None
