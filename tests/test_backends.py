"""Each backend's traps, pinned on a minimal model: nothing may brake a
joint that the model leaves free, and a diverged step is an error."""

from __future__ import annotations

import numpy as np
import pytest

from grabtwin.backends.base import SimulationDiverged
from grabtwin.twin.machine import BACKENDS, open_backend

# A free revolute, a free prismatic and a spherical joint, each carrying a
# body; no gravity, no damping declared. Joint motors or default damping in
# an engine would show as a velocity change.
FREE_URDF = """<?xml version="1.0"?>
<robot name="free">
  <mujoco><compiler discardvisual="false" fusestatic="false" inertiafromgeom="false"/></mujoco>
  <link name="base"><inertial><origin xyz="0 0 0"/><mass value="10"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="wheel"><inertial><origin xyz="0 0 0"/><mass value="5"/><inertia ixx="2" iyy="2" izz="3" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="slider"><inertial><origin xyz="0 0 0"/><mass value="4"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="ball"><inertial><origin xyz="0 0 0"/><mass value="3"/><inertia ixx="0.5" iyy="0.7" izz="0.9" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="spin" type="continuous"><parent link="base"/><child link="wheel"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><dynamics damping="0" friction="0"/></joint>
  <joint name="slide" type="prismatic"><parent link="wheel"/><child link="slider"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-100" upper="100" effort="1e9" velocity="1e3"/><dynamics damping="0" friction="0"/></joint>
  <joint name="swivel" type="spherical"><parent link="slider"/><child link="ball"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><dynamics damping="0" friction="0"/></joint>
</robot>
"""


@pytest.fixture
def free_urdf(tmp_path):
    path = tmp_path / "free.urdf"
    path.write_text(FREE_URDF)
    return path


@pytest.mark.parametrize("name", BACKENDS)
def test_free_joints_keep_their_velocity(name, free_urdf):
    with open_backend(name, free_urdf, timestep_s=1e-3, gravity_m_s2=0.0) as be:
        assert be.layout.scalar == ("spin", "slide") and be.layout.spherical == ("swivel",)
        be.set_state({"spin": 0.0, "slide": 0.0}, {"spin": 0.0, "slide": 0.5})
        for _ in range(2000):
            be.apply(np.zeros(2), np.zeros((1, 3)))
            be.step()
        st = be.read()
        # Default joint motors would stop the slider within a few steps and
        # PyBullet's default damping (0.04 /s) would take 8 % off in 2 s.
        assert st.qd[1] == pytest.approx(0.5, rel=1e-9)
        assert st.q[1] == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("name", BACKENDS)
def test_applied_torque_accelerates_as_newton_says(name, free_urdf):
    with open_backend(name, free_urdf, timestep_s=1e-3, gravity_m_s2=0.0) as be:
        be.set_state({"spin": 0.0, "slide": 0.0})
        for _ in range(1000):
            be.apply(np.array([12.0, 0.0]), np.zeros((1, 3)))
            be.step()
        # About the spin axis: wheel izz 3 + slider izz 1 + ball izz 0.9 (ball
        # free to counter-rotate? no: its spherical joint is torque-free, so it
        # keeps zero angular velocity and carries no inertia about the axis).
        inertia = 3.0 + 1.0
        assert be.read().qd[0] == pytest.approx(12.0 / inertia * 1.0, rel=1e-6)
        scalar, _ = be.applied_efforts()
        assert scalar[0] == 12.0


@pytest.mark.parametrize("name", BACKENDS)
def test_divergence_is_an_error_not_a_result(name, free_urdf):
    with open_backend(name, free_urdf, timestep_s=1e-3, gravity_m_s2=0.0) as be:
        be.set_state({"spin": 0.0, "slide": 0.0})
        with pytest.raises(SimulationDiverged, match=name):
            for _ in range(50):
                be.apply(np.array([1e300, 1e300]), np.zeros((1, 3)))
                be.step()
                be.check()


def test_mujoco_refuses_a_model_with_damping_the_urdf_does_not_declare(tmp_path):
    from grabtwin.backends.mujoco.backend import MujocoBackend

    path = tmp_path / "damped.urdf"
    path.write_text(FREE_URDF.replace('<dynamics damping="0" friction="0"/></joint>\n  <joint name="slide"',
                                      '<dynamics damping="5" friction="0"/></joint>\n  <joint name="slide"'))
    with pytest.raises(ValueError, match="joint damping"):
        MujocoBackend(path, timestep_s=1e-3, gravity_m_s2=0.0)


def test_unknown_backend_is_named():
    with pytest.raises(ValueError, match="unknown backend 'ode'"):
        open_backend("ode", "x.urdf", timestep_s=1e-3, gravity_m_s2=9.81)
