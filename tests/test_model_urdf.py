"""The generated URDF: one model file, the datasheet's bodies, readable by
both engines with the same masses and joints."""

from __future__ import annotations

import math
from xml.etree import ElementTree as ET

import pytest

from conftest import sample
from grabtwin.model.parameters import ModelOptions, default_segments, mechanical_model
from grabtwin.model.urdf import write_urdf


@pytest.fixture
def model():
    ds, _ = sample("sample-01-slew90-L05")
    return ds, mechanical_model(ds, 20.0, ModelOptions(segments=3))


def test_urdf_holds_the_datasheet_bodies(tmp_path, model):
    ds, m = model
    root = ET.parse(write_urdf(m, tmp_path / "m.urdf")).getroot()
    masses = {l.get("name"): float(l.find("inertial/mass").get("value")) for l in root.findall("link")}
    assert masses["boom"] == ds.boom.mass_kg
    assert masses["grab"] == ds.grab.mass_kg
    rope = sum(v for k, v in masses.items() if k.startswith("rope"))
    assert rope == pytest.approx(ds.cable.ropes * ds.cable.linear_density_kg_m * 20.0, rel=1e-12)
    grab = root.find("link[@name='grab']/inertial")
    assert float(grab.find("origin").get("xyz").split()[2]) == -ds.grab.com_below_attachment_m
    g = ds.grab
    ixx = g.inertia_scale * g.mass_kg * (g.width_m**2 + g.height_m**2) / 12
    assert float(grab.find("inertia").get("ixx")) == pytest.approx(ixx, rel=1e-12)
    # No collision shapes: PyBullet would re-derive inertia from them.
    assert root.find(".//collision") is None


def test_joint_chain(tmp_path, model):
    _, m = model
    root = ET.parse(write_urdf(m, tmp_path / "m.urdf")).getroot()
    kinds = {j.get("name"): j.get("type") for j in root.findall("joint")}
    assert kinds["slew"] == "continuous" and kinds["luff"] == "revolute"
    assert [k for k in kinds if kinds[k] == "spherical"] == ["rope_0", "rope_1", "rope_2", "grab_hook"]
    assert kinds["rope_stretch"] == "prismatic"
    # Every joint declares zero damping and friction: no reader may add its own.
    for j in root.findall("joint"):
        assert j.find("dynamics").get("damping") == "0"
    # The ropes' total length is the cable length.
    lengths = 0.0
    for j in root.findall("joint"):
        if j.get("name").startswith("rope_") or j.get("name") == "grab_hook":
            lengths -= float(j.find("origin").get("xyz").split()[2])
    assert lengths == pytest.approx(20.0, rel=1e-12)


def test_both_engines_load_the_same_bodies(tmp_path, model):
    import mujoco
    from grabtwin.backends.pybullet.backend import PybulletBackend, pb

    _, m = model
    path = write_urdf(m, tmp_path / "m.urdf")
    mj = mujoco.MjModel.from_xml_path(str(path))
    with PybulletBackend(path, timestep_s=1e-3, gravity_m_s2=9.81) as bullet:
        for link, joint in bullet._links.items():
            body = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, link)
            assert body >= 0, f"MuJoCo fused or dropped link {link}"
            pb_mass = pb.getDynamicsInfo(bullet._r, joint, physicsClientId=bullet._c)[0]
            assert mj.body_mass[body] == pytest.approx(pb_mass, rel=1e-12)
            pb_inertia = sorted(pb.getDynamicsInfo(bullet._r, joint, physicsClientId=bullet._c)[2])
            assert sorted(mj.body_inertia[body]) == pytest.approx(pb_inertia, rel=1e-9)
    # Visuals survive MuJoCo's import (they are what a user looks at).
    assert mj.ngeom == 3 + m.segments + 2


def test_default_segments_follow_the_convergence_rule():
    assert [default_segments(x) for x in (1.0, 5.0, 12.5, 12.6, 50.0, 100.0)] == [1, 1, 1, 2, 4, 8]


def test_cable_length_outside_the_datasheet_range_is_refused():
    ds, _ = sample("sample-01-slew90-L05")
    with pytest.raises(ValueError, match="length_min_m"):
        mechanical_model(ds, 0.5)
    with pytest.raises(ValueError, match="length_max_m"):
        mechanical_model(ds, ds.cable.length_max_m * 1.01)


def test_axial_stiffness_is_ropes_ea_over_length():
    ds, _ = sample("sample-01-slew90-L05")
    m = mechanical_model(ds, 8.0)
    assert m.axial_stiffness_n_m == pytest.approx(ds.cable.ropes * ds.cable.axial_stiffness_n / 8.0, rel=1e-12)
    assert m.axial_stiffness_at(16.0) == pytest.approx(m.axial_stiffness_n_m / 2, rel=1e-12)
    assert m.static_stretch_m() == pytest.approx(
        (ds.grab.mass_kg + m.rope_half.mass_kg) * ds.machine.gravity_m_s2 / m.axial_stiffness_n_m
    )
    assert math.isfinite(m.bending_damping_nm_s)
